//! Fuzz the board's request loop (`Board::serve`) with arbitrary host
//! bytes. Checked beyond "no panic":
//!
//! 1. every byte the board sends, after the connection preamble, is part
//!    of a valid frame (CRC, COBS, a known message), numbered from 0 with
//!    no gap;
//! 2. each host frame gets the answer the protocol gives it: `Identify`
//!    and `Reset` one `Hello`, `Ping` its `Pong`, a frame the board cannot
//!    decode one `Error(FRAME)`, `Capture` an `ObservationBegin` …
//!    `ObservationEnd` of its `seq` (or `Error(CAMERA)` when the camera
//!    cannot start), a refused `Configure` one `Error(BAD_CONFIG)` naming
//!    a field, an accepted one nothing;
//! 3. a refused `Configure` leaves the previous configuration in force,
//!    an accepted one sets exactly what it says (but the board's image
//!    height), and `Reset` restores the boot configuration.
//!
//! Input: a sequence of operations, each one byte then its data: raw
//! bytes (garbage, delimiters included), a frame with a valid CRC of any
//! tag and body, or a well-formed message (`Identify`, `Reset`, `Ping`,
//! `Capture`, `Configure` from `testkit::configure`). The host bytes are
//! delivered in chunks of 1..=64 bytes; the loop is run to the end of
//! each operation, so its state is checked after every one. The camera
//! delivers a few rows from the input and may fail to start or mid-frame.
#![no_main]

use std::collections::VecDeque;

use glance_board_link::{Board, BoardInfo, Camera, LinkError};
use glance_firmware::testkit::configure::configuration;
use glance_firmware::{Config, StereoCore};
use glance_protocol::{
    encode_frame_vec, encode_raw_frame, BoardMessage, ErrorCode, FrameDecoder, HostMessage,
    CONFIG_FIELDS, CONNECTION_PREAMBLE,
};
use libfuzzer_sys::fuzz_target;

const W: usize = 32;

/// Host bytes, handed out `chunk` at a time; reads fail when they run out.
struct MemLink {
    rx: VecDeque<u8>,
    chunk: usize,
    tx: Vec<u8>,
}

#[derive(Debug)]
struct Drained;
impl core::fmt::Display for Drained {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("drained")
    }
}
impl core::error::Error for Drained {}
impl embedded_io::Error for Drained {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}
impl embedded_io::ErrorType for MemLink {
    type Error = Drained;
}
impl embedded_io::Read for MemLink {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Drained> {
        let n = buf.len().min(self.chunk).min(self.rx.len());
        if n == 0 {
            return Err(Drained);
        }
        for b in buf.iter_mut().take(n) {
            *b = self.rx.pop_front().ok_or(Drained)?;
        }
        Ok(n)
    }
}
impl embedded_io::Write for MemLink {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Drained> {
        self.tx.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Drained> {
        Ok(())
    }
}

/// Rows from the input: `rows` rows of one repeated pair; fails to start
/// or at row `fail_at` on request.
struct FuzzCamera {
    pair: [[u8; W]; 2],
    rows: u16,
    row: u16,
    fail_start: bool,
    fail_at: Option<u16>,
}

impl Camera<W> for FuzzCamera {
    type Error = ();
    fn start_frame(&mut self) -> Result<u32, ()> {
        self.row = 0;
        if self.fail_start {
            Err(())
        } else {
            Ok(1)
        }
    }
    fn next_row(&mut self, l: &mut [u8; W], r: &mut [u8; W]) -> Result<Option<u16>, ()> {
        if self.fail_at == Some(self.row) {
            return Err(());
        }
        if self.row >= self.rows {
            return Ok(None);
        }
        *l = self.pair[0];
        *r = self.pair[1];
        self.row += 1;
        Ok(Some(self.row - 1))
    }
}

fn take<'a>(data: &mut &'a [u8], n: usize) -> &'a [u8] {
    let n = n.min(data.len());
    let (a, b) = data.split_at(n);
    *data = b;
    a
}

fuzz_target!(|data: &[u8]| {
    let mut data = data;
    let head = take(&mut data, 4);
    let h = |i: usize| head.get(i).copied().unwrap_or(0);
    let mut pair = [[0u8; W]; 2];
    for (k, b) in take(&mut data, 2 * W).iter().enumerate() {
        pair[k / W][k % W] = *b;
    }
    let mut camera = FuzzCamera {
        pair,
        rows: (h(0) % 24) as u16,
        row: 0,
        fail_start: h(1) % 17 == 0,
        fail_at: (h(1) % 5 == 0).then_some((h(2) % 24) as u16),
    };
    let mut core = Box::new(StereoCore::<W, 6, 4>::new(Config::DEFAULT));
    let mut board = Board::new(&mut core, BoardInfo { name: "fuzz" });
    let mut link = MemLink {
        rx: VecDeque::new(),
        chunk: (h(3) % 64) as usize + 1,
        tx: Vec::new(),
    };
    // The board's output so far, decoded as the host would.
    let mut out = FrameDecoder::<BoardMessage>::new();
    let mut host = FrameDecoder::<HostMessage>::new();
    let mut next_seq = 0u16;
    let mut preamble = true;
    let mut host_seq = 0u16;
    let boot_height = Config::DEFAULT.rig.height;

    while let Some((&op, rest)) = data.split_first() {
        data = rest;
        let bytes: Vec<u8> = match op % 8 {
            0 => take(&mut data, (op >> 3) as usize).to_vec(),
            1 => {
                let tag = take(&mut data, 1).first().copied().unwrap_or(0);
                let body = take(&mut data, (op >> 3) as usize);
                let mut buf = vec![0u8; body.len() + 16];
                encode_raw_frame(tag, host_seq, body, &mut buf)
                    .map(<[u8]>::to_vec)
                    .unwrap_or_default()
            }
            2 => encode_frame_vec(host_seq, &HostMessage::Identify).unwrap_or_default(),
            3 => encode_frame_vec(host_seq, &HostMessage::Reset).unwrap_or_default(),
            4 => encode_frame_vec(
                host_seq,
                &HostMessage::Ping {
                    nonce: u32::from(op) << 8,
                },
            )
            .unwrap_or_default(),
            5 => encode_frame_vec(host_seq, &HostMessage::Capture { seq: u16::from(op) })
                .unwrap_or_default(),
            _ => {
                let c = configuration(&mut data);
                encode_frame_vec(host_seq, &HostMessage::Configure(c)).unwrap_or_default()
            }
        };
        host_seq = host_seq.wrapping_add(1);
        let before = *board.config();
        link.rx.extend(bytes.iter().copied());
        let LinkError(Drained) = board.serve(&mut link, &mut camera);
        let sent = std::mem::take(&mut link.tx);

        // 1. Valid frames only, numbered from 0.
        let mut body: &[u8] = &sent;
        if preamble && !sent.is_empty() {
            assert_eq!(&sent[..1], &CONNECTION_PREAMBLE, "the preamble comes first");
            body = &sent[1..];
            preamble = false;
        }
        let mut replies = Vec::new();
        for r in out.feed(body) {
            let f = r.expect("every reply is a valid frame");
            assert_eq!(f.seq, next_seq, "board frames numbered without a gap");
            next_seq = next_seq.wrapping_add(1);
            replies.push(f.message);
        }
        assert!(out.stats().errors() == 0);

        // 2 and 3. The answers and the configuration, per host frame.
        // What a decoder of the host's bytes (fed as the board's is, across
        // operations) completes: the messages the board must act on,
        // `None` for a frame it must reject.
        let frames: Vec<Option<HostMessage>> = host
            .feed(&bytes)
            .map(|r| r.ok().map(|f| f.message))
            .collect();
        let after = *board.config();
        let mut expect_config = before;
        let mut r = replies.iter();
        for f in &frames {
            match f {
                None => assert!(
                    matches!(r.next(), Some(BoardMessage::Error(e)) if e.code == ErrorCode::FRAME),
                    "a bad frame is answered with Error(FRAME)"
                ),
                Some(HostMessage::Identify) => {
                    assert!(matches!(r.next(), Some(BoardMessage::Hello(_))))
                }
                Some(HostMessage::Reset) => {
                    expect_config = Config::DEFAULT;
                    assert!(matches!(r.next(), Some(BoardMessage::Hello(_))))
                }
                Some(HostMessage::Ping { nonce }) => {
                    assert!(matches!(r.next(), Some(BoardMessage::Pong(p)) if p.nonce == *nonce))
                }
                Some(HostMessage::Capture { seq }) => {
                    let first = r.next();
                    if let Some(BoardMessage::Error(e)) = first {
                        assert_eq!(e.code, ErrorCode::CAMERA);
                        continue;
                    }
                    assert!(
                        matches!(first, Some(BoardMessage::ObservationBegin(b)) if b.seq == *seq),
                        "{first:?}"
                    );
                    loop {
                        match r.next() {
                            Some(BoardMessage::ObservationEnd(e)) => {
                                assert_eq!(e.seq, *seq);
                                break;
                            }
                            Some(BoardMessage::Mixture(_)) => {}
                            Some(BoardMessage::Error(e)) if e.code == ErrorCode::CAMERA => {}
                            other => panic!("inside an observation: {other:?}"),
                        }
                    }
                }
                Some(HostMessage::Configure(c)) => {
                    let mut cfg = expect_config;
                    match cfg.apply(c) {
                        Ok(()) => {
                            // Exactly what it says, but the board's height.
                            assert_eq!(cfg.rig.height, boot_height);
                            let back = cfg.to_wire();
                            assert_eq!(format!("{back:?}"), format!("{c:?}"));
                            expect_config = cfg;
                        }
                        Err(bad) => {
                            assert_eq!(cfg, expect_config, "a refusal changes nothing");
                            assert!(bad.field < CONFIG_FIELDS);
                            assert!(
                                matches!(r.next(), Some(BoardMessage::Error(e))
                                    if e.code == ErrorCode::BAD_CONFIG && e.detail == bad.field),
                                "a refused Configure is answered with BAD_CONFIG naming its field"
                            );
                        }
                    }
                }
                Some(_) => {}
            }
        }
        assert!(r.next().is_none(), "no reply nobody asked for");
        assert_eq!(after, expect_config, "the configuration in force");
    }
});

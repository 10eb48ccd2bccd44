//! The request loop over an in-memory link and a synthetic camera: what
//! every board (and the simulated one) answers.

extern crate std;

use std::boxed::Box;
use std::collections::VecDeque;
use std::vec::Vec;

use glance_firmware::{Config, Qvga};
use glance_protocol::{
    encode_frame_vec, BoardMessage, ErrorCode, FrameDecoder, HostMessage, CONNECTION_PREAMBLE,
    PROTOCOL_VERSION,
};

use super::*;

/// The host's side of a link held in memory: the bytes the host sent,
/// handed to the board `chunk` at a time; the board's answers collected.
/// When the host's bytes run out, reads fail and [`Board::serve`] returns.
struct MemLink {
    rx: VecDeque<u8>,
    chunk: usize,
    tx: Vec<u8>,
}

/// "No more host bytes": ends the loop under test.
#[derive(Debug, PartialEq)]
struct Drained;

impl core::fmt::Display for Drained {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("no more host bytes")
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
        if self.rx.is_empty() {
            return Err(Drained);
        }
        let n = buf.len().min(self.chunk).min(self.rx.len());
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

/// The host's bytes: the preamble, then `msgs` as consecutive frames.
fn host_bytes(msgs: &[HostMessage]) -> Vec<u8> {
    let mut out = CONNECTION_PREAMBLE.to_vec();
    for (seq, m) in msgs.iter().enumerate() {
        out.extend(encode_frame_vec(seq as u16, m).unwrap());
    }
    out
}

/// Width of the synthetic frames, pixels.
const W: usize = 320;
/// Rows of a synthetic frame.
const H: u16 = 240;

/// Two bright vertical bars on a dark ground, seen 12 px apart by the two
/// cameras; `fail_at`: the row at which the controller fails.
struct Bars {
    frames: u32,
    row: u16,
    fail_at: Option<u16>,
}

#[derive(Debug)]
struct CameraFault;

impl Camera<W> for Bars {
    type Error = CameraFault;
    fn start_frame(&mut self) -> Result<u32, CameraFault> {
        self.row = 0;
        self.frames += 1;
        Ok(self.frames - 1)
    }
    fn next_row(
        &mut self,
        left: &mut [u8; W],
        right: &mut [u8; W],
    ) -> Result<Option<u16>, CameraFault> {
        if self.fail_at == Some(self.row) {
            return Err(CameraFault);
        }
        if self.row >= H {
            return Ok(None);
        }
        let grey = |u: usize| {
            if (100..130).contains(&u) || (200..216).contains(&u) {
                200
            } else {
                40
            }
        };
        for u in 0..W {
            left[u] = grey(u);
            right[u] = grey(u + 12);
        }
        self.row += 1;
        Ok(Some(self.row - 1))
    }
}

/// Serve `msgs` (in chunks of `chunk` bytes) on a fresh board; the board's
/// messages, whether every frame it sent decoded, and the board.
fn serve(msgs: &[HostMessage], chunk: usize, camera: &mut Bars) -> (Vec<BoardMessage>, u32) {
    serve_bytes(host_bytes(msgs), chunk, camera)
}

fn serve_bytes(bytes: Vec<u8>, chunk: usize, camera: &mut Bars) -> (Vec<BoardMessage>, u32) {
    let mut core = Box::new(Qvga::new(Config::DEFAULT));
    let mut board = Board::new(&mut core, BoardInfo { name: "test-board" });
    let mut link = MemLink {
        rx: bytes.into(),
        chunk,
        tx: Vec::new(),
    };
    let LinkError(e) = board.serve(&mut link, camera);
    assert_eq!(e, Drained);
    assert_eq!(
        link.tx.first(),
        Some(&CONNECTION_PREAMBLE[0]),
        "the preamble comes first"
    );
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let mut out = Vec::new();
    for (k, r) in dec.feed(&link.tx).enumerate() {
        let f = r.unwrap();
        assert_eq!(f.seq as usize, k, "frames numbered from 0");
        out.push(f.message);
    }
    (out, board.frames_rejected())
}

fn camera() -> Bars {
    Bars {
        frames: 0,
        row: 0,
        fail_at: None,
    }
}

fn hello_of(m: &BoardMessage) -> &glance_protocol::Hello {
    match m {
        BoardMessage::Hello(h) => h,
        other => panic!("not a Hello: {other:?}"),
    }
}

#[test]
fn silent_until_the_host_speaks() {
    let mut core = Box::new(Qvga::new(Config::DEFAULT));
    let mut board = Board::new(&mut core, BoardInfo { name: "b" });
    let mut link = MemLink {
        rx: VecDeque::new(),
        chunk: 64,
        tx: Vec::new(),
    };
    let _ = board.serve(&mut link, &mut camera());
    assert!(link.tx.is_empty());
}

#[test]
fn identify_and_ping_are_answered() {
    let (got, rejected) = serve(
        &[HostMessage::Identify, HostMessage::Ping { nonce: 0xfeed }],
        7,
        &mut camera(),
    );
    assert_eq!(rejected, 0);
    assert_eq!(got.len(), 2);
    let h = hello_of(&got[0]);
    assert_eq!(h.protocol_version, PROTOCOL_VERSION);
    assert_eq!(h.board.as_str(), "test-board");
    assert_eq!(h.firmware, FIRMWARE_VERSION);
    assert_eq!(h.rig, Config::DEFAULT.rig_params(W as u16));
    assert!(matches!(got[1], BoardMessage::Pong(p) if p.nonce == 0xfeed));
}

#[test]
fn configure_is_applied_and_reset_restores_the_default() {
    let mut set = Config::DEFAULT.to_wire();
    set.rig.sigma_e2 = 0.5;
    let (got, _) = serve(
        &[
            HostMessage::Configure(set),
            HostMessage::Identify,
            HostMessage::Reset,
        ],
        64,
        &mut camera(),
    );
    assert_eq!(got.len(), 2, "Configure is not answered when applied");
    assert_eq!(hello_of(&got[0]).rig.sigma_e2, 0.5);
    assert_eq!(hello_of(&got[1]).rig, Config::DEFAULT.rig_params(W as u16));
}

#[test]
fn a_refused_configure_names_the_field_and_keeps_the_previous_one() {
    let mut good = Config::DEFAULT.to_wire();
    good.rig.sigma_e2 = 0.5;
    let mut bad = good;
    bad.rig.sigma_e2 = f32::NAN;
    bad.thresholds.k = 2;
    let (got, _) = serve(
        &[
            HostMessage::Configure(good),
            HostMessage::Configure(bad),
            HostMessage::Identify,
        ],
        64,
        &mut camera(),
    );
    assert_eq!(got.len(), 2);
    match &got[0] {
        BoardMessage::Error(e) => {
            assert_eq!(e.code, ErrorCode::BAD_CONFIG);
            assert_eq!(e.detail, 17, "rig.sigma_e2 is field 17");
        }
        other => panic!("no BAD_CONFIG: {other:?}"),
    }
    assert_eq!(hello_of(&got[1]).rig.sigma_e2, 0.5, "all or nothing");
}

/// Protocol version 4: `Configure` fields 35–41 set the none model, whose
/// `p_none` each `Mixture` then carries; a bad weight is refused by its
/// index.
#[test]
fn configured_none_weights_set_each_mixtures_p_none() {
    let mut set = Config::DEFAULT.to_wire();
    set.matching.none_w0 = 0.0; // p_none = 1/2 whatever the features
    let mut bad = set;
    bad.matching.none_w3 = 1.0e4;
    let (got, _) = serve(
        &[
            HostMessage::Configure(set),
            HostMessage::Configure(bad),
            HostMessage::Capture { seq: 2 },
        ],
        64,
        &mut camera(),
    );
    match &got[0] {
        BoardMessage::Error(e) => {
            assert_eq!(e.code, ErrorCode::BAD_CONFIG);
            assert_eq!(e.detail, 38, "matching.none_w3 is field 38");
        }
        other => panic!("no BAD_CONFIG: {other:?}"),
    }
    let codes: Vec<u16> = got
        .iter()
        .filter_map(|m| match m {
            BoardMessage::Mixture(m) => Some(m.none_q16),
            _ => None,
        })
        .collect();
    assert!(codes.len() >= 2, "{got:?}");
    assert!(codes.iter().all(|&q| q == 32768), "{codes:?}");
}

#[test]
fn a_capture_streams_begin_mixtures_and_end() {
    let mut cam = camera();
    let (got, _) = serve(&[HostMessage::Capture { seq: 9 }], 64, &mut cam);
    assert!(matches!(
        got.first(),
        Some(BoardMessage::ObservationBegin(b)) if b.seq == 9 && b.frame_id == 0
    ));
    let mixtures: Vec<_> = got
        .iter()
        .filter_map(|m| match m {
            BoardMessage::Mixture(m) => Some(m),
            _ => None,
        })
        .collect();
    assert!(mixtures.len() >= 2, "{got:?}");
    assert!(mixtures.iter().all(|m| !m.hypotheses.is_empty()));
    // The default "none of these" model is off: p_none is exactly 0.
    assert!(mixtures.iter().all(|m| m.none_q16 == 0));
    assert!(mixtures
        .windows(2)
        .all(|w| w[0].segment_index < w[1].segment_index));
    match got.last() {
        Some(BoardMessage::ObservationEnd(e)) => {
            assert_eq!(e.seq, 9);
            assert_eq!(e.mixtures_sent as usize, mixtures.len());
            assert_eq!(e.counters.rows, H as u32);
        }
        other => panic!("no ObservationEnd: {other:?}"),
    }
    assert_eq!(got.len(), mixtures.len() + 2);
    assert_eq!(cam.frames, 1);
}

#[test]
fn a_camera_failure_is_reported_and_the_capture_ended() {
    let mut cam = camera();
    cam.fail_at = Some(100);
    let (got, _) = serve(&[HostMessage::Capture { seq: 1 }], 64, &mut cam);
    assert!(got.iter().any(
        |m| matches!(m, BoardMessage::Error(e) if e.code == ErrorCode::CAMERA && e.detail == 100)
    ));
    assert!(matches!(got.last(), Some(BoardMessage::ObservationEnd(e)) if e.counters.rows == 100));
}

#[test]
fn bad_frames_are_answered_with_an_error_and_counted() {
    let mut bytes = CONNECTION_PREAMBLE.to_vec();
    // Garbage, then a frame whose CRC is broken, then a good Ping.
    bytes.extend([0x13, 0x37, 0xff, 0x00]);
    let mut broken = encode_frame_vec(0, &HostMessage::Identify).unwrap();
    broken[2] ^= 0x40;
    bytes.extend(broken);
    bytes.extend(encode_frame_vec(1, &HostMessage::Ping { nonce: 5 }).unwrap());
    let (got, rejected) = serve_bytes(bytes, 3, &mut camera());
    assert_eq!(rejected, 2);
    let frame_errors = got
        .iter()
        .filter(|m| matches!(m, BoardMessage::Error(e) if e.code == ErrorCode::FRAME))
        .count();
    assert_eq!(frame_errors, 2);
    assert!(matches!(got.last(), Some(BoardMessage::Pong(p)) if p.nonce == 5));
}

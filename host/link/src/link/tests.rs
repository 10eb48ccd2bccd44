//! The link against an in-memory board that answers `Identify` with
//! `Hello`s whose rig carries hostile values.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use glance_protocol::{
    encode_frame_vec, Capacities, FirmwareVersion, FrameDecoder, Hello, RigParams, PROTOCOL_VERSION,
};
use proptest::prelude::*;

use super::*;

/// The default rig with the simulated board's σ_e² (model.md §2.4.3).
fn good_rig() -> RigParams {
    RigParams {
        sigma_e2: 3e-5,
        ..RigParams::default()
    }
}

fn hello(rig: RigParams) -> Hello {
    Hello {
        protocol_version: PROTOCOL_VERSION,
        board: heapless::String::try_from("mem").unwrap_or_default(),
        firmware: FirmwareVersion {
            major: 0,
            minor: 1,
            patch: 0,
        },
        rig,
        capacities: Capacities {
            max_width: 320,
            max_edges_per_row: 96,
            max_chains: 96,
            max_segments: 96,
            max_hypotheses: 4,
        },
    }
}

/// A board in memory: answers each `Identify` with the next rig of
/// `rigs` (the last one again when they run out).
struct MemBoard {
    rigs: VecDeque<RigParams>,
    /// The protocol version its `Hello`s announce.
    version: u16,
    host: FrameDecoder<HostMessage>,
    out: VecDeque<u8>,
    seq: u16,
}

#[derive(Clone)]
struct Shared(Arc<Mutex<MemBoard>>);

impl Read for Shared {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut b = self.0.lock().unwrap();
        if b.out.is_empty() {
            drop(b);
            std::thread::sleep(Duration::from_millis(1));
            return Err(ErrorKind::TimedOut.into());
        }
        let n = buf.len().min(b.out.len());
        for x in buf.iter_mut().take(n) {
            *x = b.out.pop_front().unwrap();
        }
        Ok(n)
    }
}

impl Write for Shared {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        let mut b = self.0.lock().unwrap();
        let msgs: Vec<HostMessage> = b
            .host
            .feed(data)
            .filter_map(|r| r.ok())
            .map(|f| f.message)
            .collect();
        for m in msgs {
            if m == HostMessage::Identify {
                let rig = if b.rigs.len() > 1 {
                    b.rigs.pop_front().unwrap()
                } else {
                    b.rigs[0]
                };
                let mut h = hello(rig);
                h.protocol_version = b.version;
                let frame = encode_frame_vec(b.seq, &BoardMessage::Hello(h)).unwrap();
                b.seq += 1;
                b.out.extend(frame);
            }
        }
        Ok(data.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn open(rigs: Vec<RigParams>) -> Result<Link, LinkError> {
    open_version(rigs, PROTOCOL_VERSION)
}

fn open_version(rigs: Vec<RigParams>, version: u16) -> Result<Link, LinkError> {
    let board = Shared(Arc::new(Mutex::new(MemBoard {
        rigs: rigs.into(),
        version,
        host: FrameDecoder::new(),
        out: VecDeque::new(),
        seq: 0,
    })));
    let mut config = LinkConfig::new("mem");
    config.hello_timeout = Duration::from_millis(30);
    config.hello_attempts = 3;
    config.reconnect_attempts = 1;
    Link::with_opener(
        config,
        Box::new(move || Ok(Box::new(board.clone()) as Box<dyn Transport>)),
    )
}

/// The rig with field `k` (in `RigParams` order, sizes last) set to `v`.
fn with_field(k: usize, v: f32) -> RigParams {
    let mut r = good_rig();
    match k {
        0 => r.f = v,
        1 => r.cx = v,
        2 => r.cy = v,
        3 => r.baseline = v,
        4 => r.mount_height = v,
        5 => r.sigma_e2 = v,
        6 => r.d_min = v,
        _ => r.d_max = v,
    }
    r
}

#[test]
fn a_good_hello_is_taken() {
    let link = open(vec![good_rig()]).unwrap();
    assert_eq!(link.hello().unwrap().rig, good_rig());
    assert_eq!(link.stats().frames_refused, 0);
}

/// A board of the previous protocol version (3: no `p_none` in its
/// mixtures, no none-model weights in its `Configure`) or of a later one
/// is refused at the handshake with an error naming both versions, never
/// talked to.
#[test]
fn a_board_of_another_version_is_a_clear_error() {
    assert_eq!(PROTOCOL_VERSION, 4);
    for board in [3, PROTOCOL_VERSION + 1] {
        let e = match open_version(vec![good_rig()], board) {
            Err(e) => e,
            Ok(_) => panic!("a version {board} board was accepted"),
        };
        let text = e.to_string();
        assert!(
            matches!(e, LinkError::Version(v) if v.board == board && v.host == PROTOCOL_VERSION),
            "{text}"
        );
        assert!(text.contains("host speaks version 4"), "{text}");
        assert!(
            text.contains(&format!("board speaks version {board}")),
            "{text}"
        );
    }
}

#[test]
fn a_board_that_only_sends_hostile_rigs_gets_no_handshake() {
    assert!(matches!(
        open(vec![with_field(0, f32::NAN)]),
        Err(LinkError::NoHello { .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    /// NaN, infinities and out-of-range values in any rig field of a
    /// `Hello` are refused at the link and counted; the next good `Hello`
    /// is the one the link keeps (so the daemon's map and planner get
    /// only a finite rig).
    #[test]
    fn hostile_rigs_are_refused_and_counted(
        k in 0usize..8,
        v in prop_oneof![
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(f32::NEG_INFINITY),
            Just(-1.0f32),
        ],
        zero_size in any::<bool>(),
    ) {
        let mut bad = with_field(k, v);
        if zero_size {
            bad.width = 0;
        }
        // cx, cy may be negative (any finite value), so −1 is no fault there.
        let hostile = !v.is_finite() || zero_size || ![1, 2].contains(&k);
        prop_assert_eq!(crate::wire::rig_params_problem(&bad).is_some(), hostile);
        let link = open(vec![bad, good_rig()]).unwrap();
        let h = link.hello().unwrap();
        if hostile {
            prop_assert_eq!(h.rig, good_rig());
            prop_assert_eq!(link.stats().frames_refused, 1);
        } else {
            prop_assert_eq!(h.rig, bad);
            prop_assert_eq!(link.stats().frames_refused, 0);
        }
        let rig = crate::wire::rig_from_params(&h.rig);
        prop_assert!([rig.f, rig.cx, rig.cy, rig.baseline, rig.sigma_e2, rig.d_min, rig.d_max]
            .iter()
            .all(|x| x.is_finite()));
    }
}

/// A board that takes `lost` `Configure`s before one arrives (a noisy
/// line): the link handshakes again instead of giving up, since only a
/// refusal (`BAD_CONFIG`) is final (a case the soak found: at 1 % byte
/// faults a `Configure` and its `Hello` get through together about one
/// time in seven).
#[test]
fn an_unconfirmed_configuration_is_tried_again() {
    let configures = Arc::new(Mutex::new(0u32));
    struct Lossy {
        inner: Shared,
        configures: Arc<Mutex<u32>>,
        lost: u32,
    }
    impl Read for Lossy {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            self.inner.read(buf)
        }
    }
    impl Write for Lossy {
        fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
            let mut dec = FrameDecoder::<HostMessage>::new();
            for f in dec.feed(data).flatten() {
                if let HostMessage::Configure(c) = f.message {
                    let mut n = self.configures.lock().unwrap();
                    *n += 1;
                    if *n > self.lost {
                        let mut b = self.inner.0.lock().unwrap();
                        let mut rig = good_rig();
                        (rig.f, rig.cx, rig.cy, rig.baseline) =
                            (c.rig.f, c.rig.cx, c.rig.cy, c.rig.baseline);
                        (rig.mount_height, rig.sigma_e2) = (c.rig.mount_height, c.rig.sigma_e2);
                        b.rigs = VecDeque::from([rig]);
                    }
                }
            }
            self.inner.write(data)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let inner = Shared(Arc::new(Mutex::new(MemBoard {
        rigs: VecDeque::from([good_rig()]),
        version: PROTOCOL_VERSION,
        host: FrameDecoder::new(),
        out: VecDeque::new(),
        seq: 0,
    })));
    let mut config = LinkConfig::new("mem");
    config.hello_timeout = Duration::from_millis(20);
    config.hello_attempts = 2;
    config.reconnect_attempts = 4;
    config.backoff_initial = Duration::from_millis(1);
    let mut c = glance_firmware::Config::DEFAULT.to_wire();
    c.rig.sigma_e2 = 0.963;
    config.configuration = Some(c);
    let n = configures.clone();
    let link = Link::with_opener(
        config,
        Box::new(move || {
            Ok(Box::new(Lossy {
                inner: inner.clone(),
                configures: n.clone(),
                lost: 3,
            }) as Box<dyn Transport>)
        }),
    )
    .unwrap();
    assert_eq!(link.hello().unwrap().rig.sigma_e2, 0.963);
    assert_eq!(*configures.lock().unwrap(), 4);
}

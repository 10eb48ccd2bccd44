//! Hardware-in-the-loop tests against the simulated board: the firmware core
//! and the protocol running natively behind a real pseudo-terminal, opened
//! by the host's link through `serialport`, fed by the simulated cameras
//! looking at the demo world.

use std::sync::Arc;
use std::time::Duration;

use glance::demo::DemoScene;
use glance::emulator::{frame_seed, EmulatorConfig, Faults, FirmwareCore, SimBoard};
use glance::link::{Link, LinkConfig, LinkError};
use glance::sim::StereoCamera;
use glance_protocol::PROTOCOL_VERSION;

fn start(config: EmulatorConfig) -> (SimBoard, DemoScene) {
    let scene = DemoScene::builtin().expect("demo scene");
    let board = SimBoard::start(
        Arc::new(scene.world.clone()),
        scene.start_pose(),
        FirmwareCore::new(),
        config,
    )
    .expect("simulated board starts");
    (board, scene)
}

fn open(board: &SimBoard) -> Result<Link, LinkError> {
    let mut c = LinkConfig::new(board.path().to_string_lossy());
    c.capture_timeout = Duration::from_millis(500);
    c.hello_timeout = Duration::from_millis(500);
    c.hello_attempts = 8;
    c.capture_attempts = 24;
    let mut link = Link::open(c)?;
    link.set_logger(Box::new(|_| {}));
    Ok(link)
}

#[test]
fn hil_sim_handshake() {
    let (board, _) = start(EmulatorConfig::default());
    let link = open(&board).expect("handshake");
    let hello = link.hello().expect("a Hello");
    assert_eq!(hello.protocol_version, PROTOCOL_VERSION);
    assert_eq!(hello.board.as_str(), "sim-pty");
    assert_eq!((hello.rig.width, hello.rig.height), (320, 240));
    assert_eq!(link.stats().frames_bad, 0);
    assert_eq!(link.stats().handshakes, 1);
}

#[test]
fn hil_sim_observation_equals_in_process_pipeline() {
    let config = EmulatorConfig {
        seed: 77,
        ..Default::default()
    };
    let (board, scene) = start(config.clone());
    let mut link = open(&board).expect("handshake");
    let obs = link.capture().expect("an observation");
    assert!(obs.is_complete());
    // The same rows, rendered and processed in this process.
    let camera = StereoCamera::new(config.camera, config.noise_sigma);
    let frame = camera.render(
        &scene.world,
        &scene.start_pose(),
        frame_seed(config.seed, obs.frame_id),
    );
    let (mixtures, counters) = FirmwareCore::new().run(obs.frame_id, &frame);
    assert!(mixtures.len() >= 5, "{}", mixtures.len());
    assert_eq!(obs.mixtures, mixtures);
    assert_eq!(obs.counters, counters);
}

#[test]
fn hil_sim_another_protocol_version_is_a_clear_error() {
    let (board, _) = start(EmulatorConfig {
        protocol_version: PROTOCOL_VERSION + 1,
        ..Default::default()
    });
    let e = match open(&board) {
        Err(e) => e,
        Ok(_) => panic!("a board speaking another version was accepted"),
    };
    let text = e.to_string();
    assert!(
        text.contains(&format!("host speaks version {PROTOCOL_VERSION}")),
        "{text}"
    );
    assert!(
        text.contains(&format!("board speaks version {}", PROTOCOL_VERSION + 1)),
        "{text}"
    );
}

#[test]
fn hil_sim_reset_in_mid_observation() {
    let (board, _) = start(EmulatorConfig {
        faults: Faults {
            reset_at_capture: Some(0),
            ..Default::default()
        },
        ..Default::default()
    });
    let mut link = open(&board).expect("handshake");
    let obs = link.capture().expect("an observation after the reset");
    assert_eq!(board.stats().resets_injected, 1);
    assert_eq!(link.stats().board_resets, 1);
    assert_eq!(link.stats().observations_discarded, 1);
    // The broken capture 0 was discarded, capture 1 accepted whole.
    assert_eq!(obs.frame_id, 1);
    assert!(obs.is_complete());
    let sent: Vec<_> = board
        .stats()
        .mixtures
        .into_iter()
        .filter(|m| m.frame_id == 1)
        .map(|m| m.mixture)
        .collect();
    assert_eq!(obs.mixtures, sent);
}

#[test]
fn hil_sim_port_closed_and_reopened() {
    let (board, _) = start(EmulatorConfig {
        faults: Faults {
            close_at_capture: Some(1),
            reopen_after: Duration::from_millis(400),
            ..Default::default()
        },
        ..Default::default()
    });
    let mut link = open(&board).expect("handshake");
    let a = link.capture().expect("first observation");
    let b = link.capture().expect("observation across the pulled cable");
    assert!(a.is_complete() && b.is_complete());
    assert_eq!(b.frame_id, 2, "the cut-off capture 1 is not accepted");
    assert_eq!(board.stats().closes_injected, 1);
    assert!(link.stats().reconnects >= 1);
    assert_eq!(link.stats().handshakes, 2);
}

#[test]
fn hil_sim_byte_faults_are_counted_and_never_accepted() {
    let (board, _) = start(EmulatorConfig {
        faults: Faults {
            corrupt_rate: 0.005,
            drop_rate: 0.005,
            seed: 11,
            ..Default::default()
        },
        ..Default::default()
    });
    let mut link = open(&board).expect("handshake through faults");
    let mut accepted = Vec::new();
    for _ in 0..4 {
        let obs = link.capture().expect("an observation through faults");
        accepted.extend(obs.mixtures);
    }
    let sent = board.stats();
    let st = link.stats().clone();
    assert!(sent.bytes_corrupted > 0 && sent.bytes_dropped > 0);
    assert!(st.frames_bad > 0, "{st:?}");
    // No wrong mixture accepted: each is bit-identical to one sent.
    for m in &accepted {
        assert!(sent.mixtures.iter().any(|s| &s.mixture == m));
    }
    // Every frame sent is either received good or counted missing (the
    // last few after the final good frame may be in neither).
    assert!(st.frames_ok + st.frames_missing <= sent.frames_sent);
    assert!(
        st.frames_ok + st.frames_missing + 4 >= sent.frames_sent,
        "{st:?}, {} sent",
        sent.frames_sent
    );
    assert_eq!(st.mixtures, accepted.len() as u64);
}

//! Hardware-in-the-loop tests against the simulated board: the firmware core
//! and the protocol running natively behind a real pseudo-terminal, opened
//! by the host's link through `serialport`, fed by the simulated cameras
//! looking at the demo world.

use std::sync::Arc;
use std::time::Duration;

use glance_link::{Link, LinkConfig, LinkError};
use glance_protocol::PROTOCOL_VERSION;
use glance_sim::board::{frame_seed, EmulatorConfig, Faults, SimBoard};
use glance_sim::demo::DemoScene;
use glance_sim::native::{FirmwareCore, SIM_CONFIG};
use glance_sim::StereoCamera;

/// A simulated board looking at the demo world from its start, booting
/// with the simulator's calibrated configuration (`SIM_CONFIG`).
fn start(mut config: EmulatorConfig) -> (SimBoard, DemoScene) {
    let scene = DemoScene::builtin().expect("demo scene");
    config.boot = SIM_CONFIG;
    let board = SimBoard::start(Arc::new(scene.world.clone()), scene.start_pose(), config)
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
    let mut config = EmulatorConfig::default();
    config.seed = 77;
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
    let (mixtures, counters) = FirmwareCore::simulated().run(obs.frame_id, &frame);
    assert!(mixtures.len() >= 5, "{}", mixtures.len());
    assert_eq!(obs.mixtures, mixtures);
    assert_eq!(obs.counters, counters);
}

#[test]
fn hil_sim_another_protocol_version_is_a_clear_error() {
    let mut config = EmulatorConfig::default();
    config.protocol_version = PROTOCOL_VERSION + 1;
    let (board, _) = start(config);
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
    let mut config = EmulatorConfig::default();
    config.faults.reset_at_capture = Some(0);
    let (board, _) = start(config);
    let mut link = open(&board).expect("handshake");
    let obs = link.capture().expect("an observation after the reset");
    assert_eq!(board.stats().resets_injected, 1);
    assert_eq!(link.stats().board_resets, 1);
    // Like a real board, the reset one is silent until the host speaks
    // again: capture 0 times out, capture 1 shows the frame numbers
    // starting again (the reset) and is discarded, capture 2 is accepted
    // whole.
    assert_eq!(link.stats().observations_discarded, 2);
    assert_eq!(obs.frame_id, 2);
    assert!(obs.is_complete());
    let sent: Vec<_> = board
        .stats()
        .mixtures
        .into_iter()
        .filter(|m| m.frame_id == 2)
        .map(|m| m.mixture)
        .collect();
    assert_eq!(obs.mixtures, sent);
}

#[test]
fn hil_sim_port_closed_and_reopened() {
    let mut config = EmulatorConfig::default();
    config.faults.close_at_capture = Some(1);
    config.faults.reopen_after = Duration::from_millis(400);
    let (board, _) = start(config);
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
    let mut config = EmulatorConfig::default();
    config.faults.corrupt_rate = 0.005;
    config.faults.drop_rate = 0.005;
    config.faults.seed = 11;
    let (board, _) = start(config);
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

fn demo(fault_rate: f64, faults: Faults) -> glance_sim::demo::DemoReport {
    let mut opts = glance_sim::demo::DemoOptions::new(DemoScene::builtin().expect("scene"));
    opts.fault_rate = fault_rate;
    opts.faults = faults;
    opts.seed = 5;
    let mut log = Vec::new();
    let r = glance_sim::demo::run(&opts, &mut log);
    let text = String::from_utf8_lossy(&log).into_owned();
    r.unwrap_or_else(|e| panic!("demo failed: {e}\n{text}"))
        .report
}

#[test]
fn hil_sim_full_demo_reaches_the_goal() {
    let r = demo(0.0, Faults::default());
    assert!(r.reached_goal, "{r:?}");
    assert_eq!(r.collisions, 0);
    // The demo's loop: the first look leaves the narrow gap undecided,
    // the plan chooses to move and look again (nothing forces it), the
    // robot moves, observes again, and then goes through.
    assert!(r.observations >= 2, "{r:?}");
    let first = &r.steps[0];
    assert!(
        first.action.starts_with("observe narrow gap"),
        "first plan: {}",
        first.action
    );
    let second = &r.steps[1];
    assert!(
        (second.pose.position() - first.pose.position()).norm() > 1.0,
        "moved before looking again: {:?} → {:?}",
        first.pose,
        second.pose
    );
    let last = r.steps.last().expect("steps");
    assert!(
        last.action.starts_with("go through narrow gap"),
        "last plan: {}",
        last.action
    );
    assert_eq!(r.frames_bad, 0);
    assert_eq!(Some(r.frames_ok), r.frames_sent);
    let expected = r.expected_cost_at_start.expect("a plan was made");
    // The realised cost is the driven time plus the observations; without
    // faults it is what the first plan expected when it was right.
    let realised = r.distance / 0.4 + r.observations as f64 * 3.0;
    assert!((r.realized_cost - realised).abs() < 1e-9);
    assert!(r.realized_cost <= expected + 3.0 * (r.observations as f64 - 1.0) + 1e-6);
    let goal = DemoScene::builtin().expect("scene").goal;
    let end = r.path.last().expect("a path");
    assert!((end[0] - goal[0]).hypot(end[1] - goal[1]) < 0.05, "{end:?}");
    // Looking again paid: cheaper than the wide gap right after the first
    // look (its route from the start plus that look).
    let wide = glance_sim::demo::DemoScene::builtin()
        .expect("scene")
        .route_length(0)
        .expect("the wide gap's route")
        / 0.4
        + 3.0;
    assert!(r.realized_cost < wide, "{} vs {wide}", r.realized_cost);
}

#[test]
fn hil_sim_full_demo_through_one_percent_byte_faults() {
    let r = demo(0.01, Faults::default());
    assert!(r.reached_goal, "{r:?}");
    assert!(r.frames_bad > 0, "faults were injected: {r:?}");
    assert_eq!(r.wrong_mixtures_accepted, Some(0));
    // Every frame the board sent is accounted for: received intact or
    // counted missing from the sequence numbers (the few after the last
    // intact frame of a capture may be in neither).
    let sent = r.frames_sent.expect("the simulated board counts");
    assert!(r.frames_ok + r.frames_missing <= sent);
    assert!(
        r.frames_ok + r.frames_missing + 4 * r.observations >= sent,
        "{r:?}"
    );
}

#[test]
fn hil_sim_full_demo_through_a_reset_and_a_pulled_cable() {
    let mut faults = Faults::default();
    faults.reset_at_capture = Some(0);
    // The cable is pulled in the capture after the one the restarted board
    // answers first: pulled in that one, the restarted board's first
    // frames could vanish with the cable, and nothing the host reads would
    // tell a reset from lost frames.
    faults.close_at_capture = Some(2);
    faults.reopen_after = Duration::from_millis(300);
    let r = demo(0.0, faults);
    assert!(r.reached_goal, "{r:?}");
    assert_eq!(r.board_resets, 1, "{r:?}");
    assert!(r.reconnects >= 1);
    assert_eq!(r.wrong_mixtures_accepted, Some(0));
}

#[test]
fn hil_sim_daemon_emits_json_events_and_stops_cleanly() {
    use glance_link::daemon::{self, DaemonConfig, EventWriter, FixedPose};
    use std::sync::atomic::AtomicBool;
    let (board, scene) = start(EmulatorConfig::default());
    let mut link = LinkConfig::new(board.path().to_string_lossy());
    link.capture_timeout = Duration::from_millis(500);
    // The daemon sets the board's quantization model (`--sigma-e2`).
    let mut c = glance_firmware::Config::DEFAULT;
    c.rig.sigma_e2 = 0.5;
    link.configuration = Some(c.to_wire());
    let mut config = DaemonConfig::new(link);
    config.interval = Duration::from_millis(10);
    config.max_observations = Some(2);
    config.detail = true;
    config.prior = Some(scene.prior());
    let mut buf = Vec::new();
    let mut events = EventWriter::new(&mut buf);
    let mut pose = FixedPose(scene.start_pose());
    let n = daemon::run(
        &config,
        &mut pose,
        &mut events,
        Arc::new(AtomicBool::new(false)),
    )
    .expect("daemon runs");
    assert_eq!(n, 2);
    let text = String::from_utf8(buf).expect("utf-8");
    let events: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("every line is one JSON object"))
        .collect();
    let kinds: Vec<&str> = events.iter().filter_map(|e| e["event"].as_str()).collect();
    assert_eq!(kinds.first(), Some(&"handshake"));
    assert_eq!(events[0]["rig"]["sigma_e2"], 0.5, "{}", events[0]);
    assert_eq!(kinds.iter().filter(|k| **k == "observation").count(), 2);
    assert_eq!(kinds.iter().filter(|k| **k == "plan").count(), 2);
    assert_eq!(kinds.last(), Some(&"shutdown"));
    let obs = events
        .iter()
        .find(|e| e["event"] == "observation")
        .expect("observation");
    assert!(obs["detail"].as_array().is_some_and(|d| !d.is_empty()));
    let plan = events.iter().find(|e| e["event"] == "plan").expect("plan");
    assert!(plan["plan"]["expected_cost"]
        .as_f64()
        .is_some_and(|c| c > 0.0));
    assert_eq!(events.last().expect("shutdown")["link"]["frames_bad"], 0);
}

#[test]
fn hil_sim_daemon_stops_on_the_stop_flag() {
    use glance_link::daemon::{self, DaemonConfig, EventWriter, FixedPose};
    use std::sync::atomic::{AtomicBool, Ordering};
    let (board, scene) = start(EmulatorConfig::default());
    let mut config = DaemonConfig::new(LinkConfig::new(board.path().to_string_lossy()));
    config.interval = Duration::from_millis(50);
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let t = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(400));
        s2.store(true, Ordering::SeqCst);
    });
    let mut buf = Vec::new();
    let mut events = EventWriter::new(&mut buf);
    let mut pose = FixedPose(scene.start_pose());
    let n = daemon::run(&config, &mut pose, &mut events, stop).expect("clean stop");
    t.join().expect("timer thread");
    assert!(n >= 1);
    let text = String::from_utf8(buf).expect("utf-8");
    let last: serde_json::Value =
        serde_json::from_str(text.lines().last().expect("a line")).expect("JSON");
    assert_eq!(last["event"], "shutdown");
    assert_eq!(last["reason"], "interrupted");
    assert_eq!(last["observations"], n);
}

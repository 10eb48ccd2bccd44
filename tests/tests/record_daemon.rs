//! The daemon recorded until it is stopped (what Ctrl-C does: the signal
//! handler sets the stop flag): everything the writer thread had queued is
//! in the file, which replays bit for bit.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use glance_link::daemon::{self, DaemonConfig, EventWriter, FixedPose};
use glance_link::LinkConfig;
use glance_record::{replay, FoxgloveRecorder, ReplayOptions};
use glance_sim::board::{EmulatorConfig, SimBoard};
use glance_sim::demo::DemoScene;
use glance_sim::native::SIM_CONFIG;

#[test]
fn record_daemon_stopped_mid_run_is_complete_and_replays_bit_for_bit() {
    let scene = DemoScene::builtin().unwrap();
    let mut emulator = EmulatorConfig::default();
    emulator.boot = SIM_CONFIG;
    let board =
        SimBoard::start(Arc::new(scene.world.clone()), scene.start_pose(), emulator).unwrap();
    let mut link = LinkConfig::new(board.path().to_string_lossy());
    link.capture_timeout = Duration::from_millis(600);
    link.configuration = Some(SIM_CONFIG.to_wire());
    let mut config = DaemonConfig::new(link);
    config.interval = Duration::ZERO;
    config.prior = Some(scene.prior());
    let path =
        std::env::temp_dir().join(format!("glance-record-daemon-{}.mcap", std::process::id()));
    let rec = Arc::new(FoxgloveRecorder::start(Some(&path), None).unwrap());
    let stop = Arc::new(AtomicBool::new(false));
    let stopper = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(1500));
            stop.store(true, Ordering::Relaxed);
        })
    };
    let mut events = EventWriter::new(Vec::new());
    let mut pose = FixedPose(scene.start_pose());
    let n = daemon::run_recorded(&config, &mut pose, &mut events, stop, rec.clone()).unwrap();
    stopper.join().unwrap();
    rec.finish().unwrap();
    drop(board);
    let stats = rec.stats();
    assert!(n >= 1, "no observation in 1.5 s");
    assert_eq!(stats.dropped, 0);
    let bytes = std::fs::read(&path).unwrap();
    let r = replay(&bytes, &ReplayOptions::default()).unwrap();
    assert!(r.identical, "{}", r.to_text());
    assert_eq!(r.damage, None);
    assert_eq!(r.observations, n);
    assert_eq!(r.observations_equal, n);
    assert_eq!(r.plans, n);
    assert_eq!(r.plans_equal, n);
    // Every message the writer took is in the file: an observation and a
    // plan are two each (their JSON and their scene update).
    assert!(
        r.messages >= stats.written,
        "{} < {}",
        r.messages,
        stats.written
    );
    assert!(r.messages <= stats.written + 2 * n, "{r:?} {stats:?}");
    let _ = std::fs::remove_file(&path);
}

//! What recording costs: the daemon on the simulated board (the demo
//! world, its prior map, planning after every observation), run with and
//! without `--record`, alternately, `RUNS` times each; and the demo
//! recorded. Prints one JSON object.
//!
//! ```sh
//! cargo run --release -p glance-record --example bench_record [OBSERVATIONS] [RUNS]
//! ```
//!
//! The daemon's CPU time is its own thread's (`/proc/thread-self/schedstat`,
//! nanoseconds on the CPU): everything the recorder does for `--record`
//! (serialising, the MCAP writer, zstd) runs on that thread, while the
//! simulated board's rendering and core run on another and are left out.
//! The extra CPU is the median over the runs of (recorded − plain) /
//! plain.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use glance_link::daemon::{self, DaemonConfig, EventWriter, FixedPose};
use glance_link::LinkConfig;
use glance_record::FoxgloveRecorder;
use glance_sim::board::{EmulatorConfig, SimBoard};
use glance_sim::demo::{self, DemoOptions, DemoScene};
use glance_sim::native::SIM_CONFIG;

/// Nanoseconds this thread has spent on the CPU.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|t| t.parse().ok()))
        .unwrap_or(0)
}

/// One daemon run of `n` observations; its thread's CPU (s) and, recorded,
/// the file's size.
fn daemon_run(n: u64, record: Option<&std::path::Path>) -> (f64, Option<u64>) {
    let scene = DemoScene::builtin().unwrap();
    let mut config = EmulatorConfig::default();
    config.boot = SIM_CONFIG;
    let board = SimBoard::start(Arc::new(scene.world.clone()), scene.start_pose(), config).unwrap();
    let mut link = LinkConfig::new(board.path().to_string_lossy());
    link.capture_timeout = Duration::from_millis(600);
    link.configuration = Some(SIM_CONFIG.to_wire());
    let mut config = DaemonConfig::new(link);
    config.interval = Duration::ZERO;
    config.max_observations = Some(n);
    config.prior = Some(scene.prior());
    let mut events = EventWriter::new(std::io::sink());
    let mut pose = FixedPose(scene.start_pose());
    let stop = Arc::new(AtomicBool::new(false));
    let t0 = thread_cpu_ns();
    let size = match record {
        Some(path) => {
            let rec = Arc::new(FoxgloveRecorder::start(Some(path), None).unwrap());
            daemon::run_recorded(&config, &mut pose, &mut events, stop, rec.clone()).unwrap();
            rec.finish().unwrap().map(|(_, s)| s)
        }
        None => {
            daemon::run(&config, &mut pose, &mut events, stop).unwrap();
            None
        }
    };
    let cpu = (thread_cpu_ns() - t0) as f64 * 1e-9;
    drop(board);
    (cpu, size)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(40);
    let runs = args.get(1).copied().unwrap_or(5) as usize;
    let path =
        std::env::temp_dir().join(format!("glance-bench-record-{}.mcap", std::process::id()));
    let (mut plain, mut recorded, mut extra, mut sizes) = (vec![], vec![], vec![], vec![]);
    for _ in 0..runs {
        let (a, _) = daemon_run(n, None);
        let (b, size) = daemon_run(n, Some(&path));
        plain.push(a);
        recorded.push(b);
        extra.push((b - a) / a);
        sizes.push(size.unwrap_or(0) as f64);
    }
    // The demo, recorded: its size per observation and per minute of the
    // robot's (simulated) time, the realised cost.
    let demo_path =
        std::env::temp_dir().join(format!("glance-bench-demo-{}.mcap", std::process::id()));
    let rec = Arc::new(FoxgloveRecorder::start(Some(&demo_path), None).unwrap());
    let t = Instant::now();
    let run = demo::run_recorded(
        &DemoOptions::new(DemoScene::builtin().unwrap()),
        &mut std::io::sink(),
        Some(rec.clone()),
    )
    .unwrap();
    let demo_wall = t.elapsed().as_secs_f64();
    let (_, demo_size) = rec.finish().unwrap().unwrap();
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&demo_path);
    let daemon_bytes_per_obs = median(sizes) / n as f64;
    let out = serde_json::json!({
        "daemon_observations": n,
        "runs": runs,
        "daemon_cpu_s_plain": median(plain.clone()),
        "daemon_cpu_s_recorded": median(recorded.clone()),
        "daemon_cpu_extra_fraction": median(extra.clone()),
        "daemon_cpu_extra_each_run": extra,
        "daemon_bytes_per_observation": daemon_bytes_per_obs,
        "daemon_bytes_per_minute_at_1_hz": daemon_bytes_per_obs * 60.0,
        "demo_bytes": demo_size,
        "demo_observations": run.report.observations,
        "demo_robot_seconds": run.report.realized_cost,
        "demo_bytes_per_robot_minute": demo_size as f64 / run.report.realized_cost * 60.0,
        "demo_wall_seconds": demo_wall,
    });
    println!("{out}");
}

//! What recording costs: the daemon on the simulated board (the demo
//! world, its prior map, planning after every observation), run with and
//! without `--record`, `RUNS` pairs, the order within a pair alternating;
//! and the demo recorded. Prints one JSON object: medians over the runs,
//! with the smallest and largest.
//!
//! ```sh
//! cargo run --release -p glance-record --example bench_record [OBSERVATIONS] [RUNS]
//! ```
//!
//! CPU is counted per thread (`/proc/thread-self/schedstat`, nanoseconds
//! on the CPU):
//!
//! - the daemon's thread (link, fusion, planning, and the recorder's calls,
//!   which only copy what they are told into the writer's queue), and its
//!   extra with recording on, (recorded − plain) / plain per pair;
//! - the recorder's writer thread (serialising, the MCAP writer, zstd),
//!   reported separately, and the two together against the plain run;
//! - the whole process (`/proc/self/stat`, 10 ms ticks), the simulated
//!   board's rendering and core included.
//!
//! The recorder's calls are also timed directly on the daemon's thread
//! (wall clock around each call, per method: an upper bound of their CPU),
//! a figure the run-to-run noise of a shared machine does not drown; their
//! time over the rest of the thread's is the daemon's extra CPU the target
//! is checked on.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use glance_link::daemon::{self, DaemonConfig, EventWriter, FixedPose};
use glance_link::link::WireObservation;
use glance_link::record::{PlanOutcome, Recorder, Session, WireFrame};
use glance_link::{LinkConfig, LinkStats};
use glance_model::fusion::WorldMap;
use glance_model::geometry::Pose;
use glance_record::writer::thread_cpu_ns;
use glance_record::FoxgloveRecorder;
use glance_sim::board::{EmulatorConfig, SimBoard};
use glance_sim::demo::{self, DemoOptions, DemoScene};
use glance_sim::native::SIM_CONFIG;

/// The process's CPU time, seconds (all threads, ended ones included).
fn process_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command's closing parenthesis; utime and stime are
    // the 14th and 15th of the line.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<u64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0))
        .collect();
    (f.get(11).unwrap_or(&0) + f.get(12).unwrap_or(&0)) as f64 / 100.0
}

/// The recorder's methods, in [`Timed::ns`]'s order.
const METHODS: [&str; 9] = [
    "wire",
    "session",
    "observation",
    "map",
    "plan",
    "board_log",
    "event",
    "images",
    "pose",
];

/// A recorder that times each call (wall clock) of the one it wraps, per
/// method.
struct Timed {
    inner: Arc<FoxgloveRecorder>,
    ns: [AtomicU64; METHODS.len()],
}

impl Timed {
    fn time(&self, method: usize, f: impl FnOnce(&FoxgloveRecorder)) {
        let t = Instant::now();
        f(&self.inner);
        self.ns[method].fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }
}

impl Recorder for Timed {
    fn wire(&self, x: &WireFrame<'_>) {
        self.time(0, |r| r.wire(x));
    }
    fn session(&self, s: &Session<'_>) {
        self.time(1, |r| r.session(s));
    }
    fn observation(&self, o: &WireObservation, p: &Pose, s: &LinkStats) {
        self.time(2, |r| r.observation(o, p, s));
    }
    fn map(&self, seq: u16, m: &WorldMap) {
        self.time(3, |r| r.map(seq, m));
    }
    fn plan(&self, seq: u16, p: &Pose, o: &PlanOutcome) {
        self.time(4, |r| r.plan(seq, p, o));
    }
    fn board_log(&self, l: &str) {
        self.time(5, |r| r.board_log(l));
    }
    fn event(&self, level: u8, t: &str) {
        self.time(6, |r| r.event(level, t));
    }
    fn images(&self, id: u32, w: u32, h: u32, left: &[u8], right: &[u8]) {
        self.time(7, |r| r.images(id, w, h, left, right));
    }
    fn pose(&self, p: &Pose) {
        self.time(8, |r| r.pose(p));
    }
}

/// One daemon run's figures (seconds).
#[derive(Default)]
struct Run {
    daemon_cpu: f64,
    writer_cpu: f64,
    process_cpu: f64,
    calls: f64,
    calls_by_method: Vec<f64>,
    bytes: u64,
    dropped: u64,
    peak_queued: u64,
}

/// One daemon run of `n` observations, recorded to `record` or not.
fn daemon_run(n: u64, record: Option<&std::path::Path>) -> Run {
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
    let p0 = process_cpu_s();
    let t0 = thread_cpu_ns();
    let mut run = Run::default();
    match record {
        Some(path) => {
            let rec = Arc::new(FoxgloveRecorder::start(Some(path), None).unwrap());
            let timed = Arc::new(Timed {
                inner: rec.clone(),
                ns: Default::default(),
            });
            daemon::run_recorded(&config, &mut pose, &mut events, stop, timed.clone()).unwrap();
            // The daemon's part ends here; finishing (the writer's queue
            // drained, the file closed) is the writer's.
            run.daemon_cpu = (thread_cpu_ns() - t0) as f64 * 1e-9;
            run.bytes = rec.finish().unwrap().map_or(0, |(_, s)| s);
            let st = rec.stats();
            run.writer_cpu = st.writer_cpu_ns as f64 * 1e-9;
            run.dropped = st.dropped;
            run.peak_queued = st.peak_queued;
            run.calls_by_method = timed
                .ns
                .iter()
                .map(|x| x.load(Ordering::Relaxed) as f64 * 1e-9)
                .collect();
            run.calls = run.calls_by_method.iter().sum();
        }
        None => {
            daemon::run(&config, &mut pose, &mut events, stop).unwrap();
            run.daemon_cpu = (thread_cpu_ns() - t0) as f64 * 1e-9;
        }
    }
    run.process_cpu = process_cpu_s() - p0;
    drop(board);
    run
}

/// Median, smallest and largest.
fn spread(v: &[f64]) -> serde_json::Value {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let median = if v.is_empty() {
        f64::NAN
    } else if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    serde_json::json!({
        "median": median,
        "min": v.first(),
        "max": v.last(),
    })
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
    let (mut plain, mut recorded) = (vec![], vec![]);
    for i in 0..runs {
        // Alternate which goes first, so a drift of the machine's load
        // does not favour either.
        if i % 2 == 0 {
            plain.push(daemon_run(n, None));
            recorded.push(daemon_run(n, Some(&path)));
        } else {
            recorded.push(daemon_run(n, Some(&path)));
            plain.push(daemon_run(n, None));
        }
    }
    let per_obs_ms = |v: &[Run], f: fn(&Run) -> f64| -> Vec<f64> {
        v.iter().map(|r| f(r) / n as f64 * 1e3).collect()
    };
    let ratio = |f: fn(&Run) -> f64, g: fn(&Run) -> f64| -> Vec<f64> {
        plain
            .iter()
            .zip(&recorded)
            .map(|(a, b)| (g(b) - f(a)) / f(a))
            .collect()
    };
    let extra_daemon = ratio(|r| r.daemon_cpu, |r| r.daemon_cpu);
    let extra_both = ratio(|r| r.daemon_cpu, |r| r.daemon_cpu + r.writer_cpu);
    let extra_process = ratio(|r| r.process_cpu, |r| r.process_cpu);
    let calls_fraction: Vec<f64> = recorded
        .iter()
        .map(|r| r.calls / (r.daemon_cpu - r.calls))
        .collect();
    let by_method: serde_json::Map<String, serde_json::Value> = METHODS
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let us: Vec<f64> = recorded
                .iter()
                .map(|r| r.calls_by_method.get(i).copied().unwrap_or(0.0) / n as f64 * 1e6)
                .collect();
            (m.to_string(), spread(&us)["median"].clone())
        })
        .collect();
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
    let bytes: Vec<f64> = recorded.iter().map(|r| r.bytes as f64 / n as f64).collect();
    let bytes_per_obs = spread(&bytes)["median"].as_f64().unwrap_or(0.0);
    let out = serde_json::json!({
        "daemon_observations": n,
        "runs": runs,
        "daemon_thread_ms_per_observation_plain": spread(&per_obs_ms(&plain, |r| r.daemon_cpu)),
        "daemon_thread_ms_per_observation_recorded": spread(&per_obs_ms(&recorded, |r| r.daemon_cpu)),
        "daemon_thread_extra_fraction": spread(&extra_daemon),
        "daemon_thread_extra_each_run": extra_daemon,
        "recorder_calls_ms_per_observation": spread(&per_obs_ms(&recorded, |r| r.calls)),
        "recorder_calls_fraction_of_daemon": spread(&calls_fraction),
        "recorder_calls_us_per_observation_by_method": by_method,
        "writer_thread_ms_per_observation": spread(&per_obs_ms(&recorded, |r| r.writer_cpu)),
        "daemon_and_writer_extra_fraction": spread(&extra_both),
        "process_ms_per_observation_plain": spread(&per_obs_ms(&plain, |r| r.process_cpu)),
        "process_ms_per_observation_recorded": spread(&per_obs_ms(&recorded, |r| r.process_cpu)),
        "process_extra_fraction": spread(&extra_process),
        "dropped_messages": recorded.iter().map(|r| r.dropped).sum::<u64>(),
        "writer_queue_peak": recorded.iter().map(|r| r.peak_queued).max(),
        "daemon_bytes_per_observation": bytes_per_obs,
        "daemon_bytes_per_minute_at_1_hz": bytes_per_obs * 60.0,
        "demo_bytes": demo_size,
        "demo_dropped_messages": rec.stats().dropped,
        "demo_observations": run.report.observations,
        "demo_robot_seconds": run.report.realized_cost,
        "demo_bytes_per_robot_minute": demo_size as f64 / run.report.realized_cost * 60.0,
        "demo_wall_seconds": demo_wall,
    });
    println!("{out}");
}

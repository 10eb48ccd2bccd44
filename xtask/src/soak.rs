//! `cargo xtask soak --minutes M [--board sim|qemu] [--fault-rate R]`:
//! the planning daemon (`glance daemon`, its own process) against a board
//! for `M` minutes of continuous capture–fuse–plan cycles, through a wire
//! ([`wire`]) that damages a fraction `R` of the bytes both ways and, at
//! random times (one of each per `--every` seconds), resets the board and
//! pulls the daemon's cable.
//!
//! It reports the cycles (observations fused and planned), the frames
//! lost (rejected or missing, from the daemon's own counts), the
//! recoveries (faults after which the daemon made an observation again),
//! the mixtures accepted and how many of them the board never sent (wrong
//! mixtures accepted, by digest), the daemon's resident memory at the
//! first observation and at the end, and the longest stall (the longest
//! time between two observations, when it began and the injected faults
//! within it). It fails unless: no wrong mixture was
//! accepted, every fault was recovered from, the memory grew by at most
//! [`RSS_GROWTH_BOUND_KIB`], at least one cycle per [`MAX_STALL`] on
//! average was made, no stall exceeded [`MAX_STALL`], and the daemon
//! ended with its `shutdown` event.
//!
//! The daemon runs `--preset spec --sigma-e2 0.963` (the demo's
//! configuration for the synthetic cameras), `--scene host/scenes/demo.toml`
//! (the prior map it plans with) from the scene's start pose, with
//! `--interval 0`, `--capture-timeout 2` (5 with QEMU; a lost
//! `ObservationEnd` costs that long) and `--mixtures` (the digests of
//! what it accepted).
//! The QEMU board's camera shows the start view; the simulated board's
//! renders it with new noise every frame.

mod wire;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use glance_model::rng::SeededRng;
use glance_sim::board::{EmulatorConfig, SimBoard};
use glance_sim::demo::DemoScene;
use glance_sim::qemu::QemuBoard;
use glance_sim::{StereoCamera, World};
use serde_json::Value;

use crate::sh::{self, note, step};
use wire::{Board, Schedule, Wire};

/// Largest growth of the daemon's resident memory from its first
/// observation to the end (KiB): the map of a static scene seen from one
/// pose stops growing, so what is left is the allocator's slack.
pub const RSS_GROWTH_BOUND_KIB: u64 = 8 * 1024;

/// Longest time between two observations that passes: a reset costs the
/// daemon a capture timeout (2 s, 5 s with QEMU) and a handshake, a lost frame of the
/// observation a capture timeout, a pulled cable a reconnect with
/// backoff; several can follow one another at 1 % byte faults.
pub const MAX_STALL: Duration = Duration::from_secs(60);

/// Which board the daemon talks to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BoardKind {
    /// The simulated board (the firmware core natively, behind a pty).
    Sim,
    /// The ARM firmware in QEMU (mps2-an386).
    Qemu,
}

/// Arguments of `cargo xtask soak`.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Minutes to run.
    #[arg(long, default_value_t = 1.0)]
    pub minutes: f64,
    /// The board.
    #[arg(long, value_enum, default_value_t = BoardKind::Sim)]
    pub board: BoardKind,
    /// Fraction of the bytes damaged, each direction (half replaced by
    /// another value, half dropped).
    #[arg(long, default_value_t = 0.01)]
    pub fault_rate: f64,
    /// Seconds per window with one board reset and one port reopening.
    #[arg(long, default_value_t = 60.0)]
    pub every: f64,
    /// Seed of the faults and their times.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write the report (JSON) to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The simulated board as the wire's [`Board`]: a reset is a new board.
struct Sim {
    board: Option<SimBoard>,
    world: Arc<World>,
    scene: DemoScene,
    seed: u64,
}

impl Sim {
    fn start(&mut self) -> Result<(), String> {
        self.board = None;
        self.seed += 1;
        let mut config = EmulatorConfig::default();
        config.seed = self.seed;
        let b = SimBoard::start(self.world.clone(), self.scene.start_pose(), config)
            .map_err(|e| format!("simulated board: {e}"))?;
        self.board = Some(b);
        Ok(())
    }
}

impl Board for Sim {
    fn path(&self) -> String {
        self.board
            .as_ref()
            .map(|b| b.path().to_string_lossy().into_owned())
            .unwrap_or_default()
    }
    fn reset(&mut self) -> Result<(), String> {
        self.start()
    }
}

/// QEMU as the wire's [`Board`]: a reset is a new QEMU process.
struct Qemu {
    board: Option<QemuBoard>,
    elf: PathBuf,
    work: PathBuf,
    frame: glance_sim::StereoFrame,
}

impl Qemu {
    fn start(&mut self) -> Result<(), String> {
        self.board = None;
        self.board = Some(QemuBoard::start(&self.elf, &self.work, &self.frame)?);
        Ok(())
    }
}

impl Board for Qemu {
    fn path(&self) -> String {
        self.board
            .as_ref()
            .map(|b| b.pty.clone())
            .unwrap_or_default()
    }
    fn reset(&mut self) -> Result<(), String> {
        self.start()
    }
}

/// The host build's target folder.
fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| sh::root().join("target"))
}

/// Resident memory of process `pid`, KiB (`VmRSS` of `/proc/PID/status`).
fn rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// What one soak measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SoakReport {
    pub board: String,
    pub minutes: f64,
    pub fault_rate: f64,
    /// Capture–fuse–plan cycles: observations the daemon fused.
    pub cycles: u64,
    /// Plans it made.
    pub plans: u64,
    /// Frames the board sent (intact, before the wire's faults).
    pub frames_sent: u64,
    /// Frames the board sent that the daemon did not receive intact
    /// (`frames_sent` less the daemon's `frames_ok`).
    pub frames_lost: u64,
    /// Of them, those the daemon rejected (CRC, COBS, length, body); the
    /// others were cut by a dropped delimiter or lost at a reset.
    pub frames_bad: u64,
    /// Bytes the wire damaged (both directions).
    pub bytes_damaged: u64,
    /// Bytes the daemon's pty could not take (while it was away).
    pub bytes_unread: u64,
    /// Board resets and port reopenings injected.
    pub resets: usize,
    pub reopens: usize,
    /// Injected faults after which the daemon made an observation again.
    pub recoveries: usize,
    /// Board resets the daemon noticed, and its port reopenings.
    pub board_resets_seen: u64,
    pub reconnects: u64,
    /// Observations the daemon discarded as broken and captured again.
    pub observations_discarded: u64,
    /// Mixtures in accepted observations, and those of them the board
    /// never sent (must be 0).
    pub mixtures_accepted: u64,
    pub wrong_mixtures_accepted: u64,
    /// The daemon's resident memory at its first observation, at the end
    /// and at most, KiB; the bound on the growth.
    pub rss_start_kib: u64,
    pub rss_end_kib: u64,
    pub rss_max_kib: u64,
    pub rss_growth_bound_kib: u64,
    /// Longest time between two observations, when it began (from the
    /// start) and how many injected faults fell in it; from the start to
    /// the first observation; seconds.
    pub longest_stall_s: f64,
    pub longest_stall_from_s: f64,
    pub faults_in_longest_stall: usize,
    pub first_observation_s: f64,
    /// Error events of the daemon (not fatal ones: it recovered).
    pub daemon_errors: u64,
    /// The daemon's own final counts (`LinkStats` of its shutdown event).
    pub daemon_link: Value,
}

/// Run a soak; `Err` names each invariant that failed.
pub fn soak(args: &SoakArgs) -> Result<SoakReport, String> {
    let root = sh::root();
    let seconds = args.minutes * 60.0;
    if !(seconds > 0.0 && seconds.is_finite()) {
        return Err(format!(
            "--minutes {} is not a positive number",
            args.minutes
        ));
    }
    if !(0.0..1.0).contains(&args.fault_rate) {
        return Err(format!("--fault-rate {} is not in [0, 1)", args.fault_rate));
    }
    step("soak: the glance binary (release)");
    sh::run(
        Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
            .current_dir(&root)
            .args(["build", "--release", "-p", "glance", "--bin", "glance"]),
    )?;
    let glance = target_dir().join("release").join("glance");
    let scene_path = root.join("host/scenes/demo.toml");
    let scene = DemoScene::load(&scene_path)?;
    let world = Arc::new(scene.world.clone());
    let pose = scene.start_pose();
    let work = target_dir()
        .join("soak")
        .join(format!("{}", std::process::id()));
    std::fs::create_dir_all(&work).map_err(|e| format!("{}: {e}", work.display()))?;

    let board: Box<dyn Board> = match args.board {
        BoardKind::Sim => {
            let mut b = Sim {
                board: None,
                world: world.clone(),
                scene: scene.clone(),
                seed: args.seed,
            };
            b.start()?;
            Box::new(b)
        }
        BoardKind::Qemu => {
            let elf = glance_sim::qemu::elf_path(&root);
            if !elf.exists() {
                return Err(format!(
                    "--board qemu: no board ELF at {} (build it with `cargo xtask test` or set GLANCE_QEMU_ELF)",
                    elf.display()
                ));
            }
            let camera = StereoCamera::new(glance_model::rig::Rig::default(), 2.0);
            let mut b = Qemu {
                board: None,
                elf,
                work: work.join("qemu"),
                frame: camera.render(&world, &pose, args.seed),
            };
            b.start()?;
            Box::new(b)
        }
    };
    let mut rng = SeededRng::new(args.seed ^ 0x50a6);
    // No fault in the last part of the run: time to see the recovery.
    let tail = (0.2 * seconds).clamp(20.0, 60.0);
    let schedule = Schedule::random(seconds, args.every, tail, &mut rng);
    let wire = Wire::start(
        board,
        work.join("board"),
        args.fault_rate,
        schedule,
        args.seed,
    )?;

    step(&format!(
        "soak: {} min, {:?} board, fault rate {}, daemon on {}",
        args.minutes,
        args.board,
        args.fault_rate,
        wire.path.display()
    ));
    let log = std::fs::File::create(work.join("daemon.log")).map_err(|e| e.to_string())?;
    // QEMU's core is slower and shares the machine: a longer silence.
    let capture_timeout = match args.board {
        BoardKind::Sim => "2",
        BoardKind::Qemu => "5",
    };
    let pose_arg = format!("{},{},{}", pose.x, pose.y, pose.theta.to_degrees());
    let mut daemon = Command::new(&glance)
        .args(["daemon", "--port"])
        .arg(&wire.path)
        .args(["--scene"])
        .arg(&scene_path)
        .args(["--pose", &pose_arg, "--interval", "0", "--mixtures"])
        .args([
            "--preset",
            "spec",
            "--sigma-e2",
            "0.963",
            "--hello-timeout",
            "2",
            "--capture-timeout",
            capture_timeout,
        ])
        .stdout(Stdio::piped())
        .stderr(log)
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", glance.display()))?;
    let pid = daemon.id();
    let (tx, rx) = mpsc::channel::<(Instant, String)>();
    if let Some(out) = daemon.stdout.take() {
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send((Instant::now(), line)).is_err() {
                    break;
                }
            }
        });
    }

    let t0 = Instant::now();
    let deadline = t0 + Duration::from_secs_f64(seconds);
    let mut acc = Accumulator::default();
    let mut next_rss = t0;
    let mut stopped = false;
    loop {
        let now = Instant::now();
        if now >= next_rss {
            if let Some(r) = rss_kib(pid) {
                acc.rss_max = acc.rss_max.max(r);
                if acc.cycles > 0 && acc.rss_start.is_none() {
                    acc.rss_start = Some(r);
                }
                acc.rss_end = r;
            }
            next_rss = now + Duration::from_secs(1);
        }
        if !stopped && now >= deadline {
            wire.stop_faults();
            // SIGTERM: the daemon writes its `shutdown` event and exits.
            #[allow(unsafe_code)]
            // SAFETY: kill(2) on the child this function started.
            unsafe {
                libc::kill(pid as libc::pid_t, libc::SIGTERM);
            }
            stopped = true;
        }
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok((at, line)) => acc.event(at.duration_since(t0).as_secs_f64(), &line),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if stopped && now > deadline + Duration::from_secs(20) {
            let _ = daemon.kill();
            acc.problems
                .push("the daemon did not stop within 20 s of SIGTERM".into());
            break;
        }
    }
    let status = daemon.wait().map_err(|e| e.to_string())?;
    let ws = wire.stop();
    let r = acc.report(args, &ws, status.success());
    match &r {
        Ok(_) => {
            let _ = std::fs::remove_dir_all(&work);
        }
        Err(_) => note(&format!(
            "the daemon's log: {}",
            work.join("daemon.log").display()
        )),
    }
    r
}

/// The daemon's events, as they come.
#[derive(Default)]
struct Accumulator {
    cycles: u64,
    plans: u64,
    errors: u64,
    observations_at: Vec<f64>,
    accepted: Vec<u64>,
    link: Option<Value>,
    shutdown: bool,
    rss_start: Option<u64>,
    rss_end: u64,
    rss_max: u64,
    problems: Vec<String>,
}

impl Accumulator {
    fn event(&mut self, t: f64, line: &str) {
        let Ok(v) = serde_json::from_str::<Value>(line) else {
            self.problems.push(format!("not a JSON event: {line}"));
            return;
        };
        match v["event"].as_str() {
            Some("observation") => {
                self.cycles += 1;
                self.observations_at.push(t);
                for m in v["detail"].as_array().into_iter().flatten() {
                    if let Some(d) = m["digest"].as_u64() {
                        self.accepted.push(d);
                    }
                }
                self.link = Some(v["link"].clone());
            }
            Some("plan") => self.plans += 1,
            Some("error") => {
                self.errors += 1;
                if v["fatal"].as_bool() == Some(true) {
                    self.problems
                        .push(format!("fatal daemon error: {}", v["message"]));
                }
            }
            Some("shutdown") => {
                self.shutdown = true;
                self.link = Some(v["link"].clone());
            }
            _ => {}
        }
    }

    fn report(
        mut self,
        args: &SoakArgs,
        ws: &wire::WireStats,
        exited_ok: bool,
    ) -> Result<SoakReport, String> {
        let link = self.link.clone().unwrap_or(Value::Null);
        let count = |k: &str| link[k].as_u64().unwrap_or(0);
        let wrong = self
            .accepted
            .iter()
            .filter(|d| !ws.sent.contains(d))
            .count() as u64;
        let faults: Vec<f64> = ws.resets_at.iter().chain(&ws.reopens_at).copied().collect();
        let recoveries = faults
            .iter()
            .filter(|&&t| self.observations_at.iter().any(|&o| o > t))
            .count();
        let (stall, stall_from) = self
            .observations_at
            .windows(2)
            .map(|w| (w[1] - w[0], w[0]))
            .fold((0.0f64, 0.0f64), |a, b| if b.0 > a.0 { b } else { a });
        let faults_in_stall = faults
            .iter()
            .filter(|&&t| t >= stall_from && t <= stall_from + stall)
            .count();
        let r = SoakReport {
            board: format!("{:?}", args.board).to_lowercase(),
            minutes: args.minutes,
            fault_rate: args.fault_rate,
            cycles: self.cycles,
            plans: self.plans,
            frames_sent: ws.frames_sent,
            frames_lost: ws.frames_sent.saturating_sub(count("frames_ok")),
            frames_bad: count("frames_bad"),
            bytes_damaged: ws.bytes_damaged,
            bytes_unread: ws.bytes_unread,
            resets: ws.resets_at.len(),
            reopens: ws.reopens_at.len(),
            recoveries,
            board_resets_seen: count("board_resets"),
            reconnects: count("reconnects"),
            observations_discarded: count("observations_discarded"),
            mixtures_accepted: self.accepted.len() as u64,
            wrong_mixtures_accepted: wrong,
            rss_start_kib: self.rss_start.unwrap_or(0),
            rss_end_kib: self.rss_end,
            rss_max_kib: self.rss_max,
            rss_growth_bound_kib: RSS_GROWTH_BOUND_KIB,
            longest_stall_s: stall,
            longest_stall_from_s: stall_from,
            faults_in_longest_stall: faults_in_stall,
            first_observation_s: self.observations_at.first().copied().unwrap_or(f64::NAN),
            daemon_errors: self.errors,
            daemon_link: link.clone(),
        };
        let p = &mut self.problems;
        p.extend(ws.errors.iter().map(|e| format!("wire: {e}")));
        if r.wrong_mixtures_accepted > 0 {
            p.push(format!(
                "{} wrong mixtures accepted",
                r.wrong_mixtures_accepted
            ));
        }
        if r.recoveries < faults.len() {
            p.push(format!(
                "recovered from {} of {} faults",
                r.recoveries,
                faults.len()
            ));
        }
        if r.rss_start_kib == 0 || r.rss_end_kib > r.rss_start_kib + RSS_GROWTH_BOUND_KIB {
            p.push(format!(
                "daemon memory {} KiB at the first observation, {} KiB at the end (bound: +{} KiB)",
                r.rss_start_kib, r.rss_end_kib, RSS_GROWTH_BOUND_KIB
            ));
        }
        let min_cycles = (args.minutes * 60.0 / MAX_STALL.as_secs_f64()).floor() as u64;
        if r.cycles < min_cycles.max(1) {
            p.push(format!("only {} cycles", r.cycles));
        }
        if r.longest_stall_s > MAX_STALL.as_secs_f64() {
            p.push(format!("a stall of {:.1} s", r.longest_stall_s));
        }
        if !self.shutdown || !exited_ok {
            p.push("the daemon did not end with its shutdown event and exit 0".into());
        }
        let json = serde_json::to_string(&r).map_err(|e| e.to_string())?;
        println!("{json}");
        if let Some(path) = &args.json {
            std::fs::write(path, &json).map_err(|e| format!("{}: {e}", path.display()))?;
        }
        if p.is_empty() {
            note(&format!(
                "soak passed: {} cycles, {} frames lost, {} recoveries of {} faults, 0 wrong mixtures of {}, RSS {} → {} KiB, longest stall {:.1} s",
                r.cycles, r.frames_lost, r.recoveries, faults.len(), r.mixtures_accepted, r.rss_start_kib, r.rss_end_kib, r.longest_stall_s
            ));
            Ok(r)
        } else {
            Err(format!("soak failed: {}", p.join("; ")))
        }
    }
}

/// `cargo xtask soak`.
pub fn run(args: &SoakArgs) -> Result<(), String> {
    soak(args).map(|_| ())
}

/// The soak of `cargo xtask test`: one minute on the simulated board at
/// 1 % byte faults, a board reset and a port reopening every 30 s.
pub fn ci() -> Result<SoakReport, String> {
    soak(&SoakArgs {
        minutes: 1.0,
        board: BoardKind::Sim,
        fault_rate: 0.01,
        every: 30.0,
        seed: 1,
        json: None,
    })
}

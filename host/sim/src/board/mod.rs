//! The simulated board: a stereo core and the wire protocol running natively
//! behind a pseudo-terminal pair, fed by the simulated cameras. The host
//! opens [`SimBoard::path`] with `serialport` exactly as it would open
//! `/dev/ttyACM0`.
//!
//! Behaviour, like a real board:
//! - after (re)connection it stays silent until the host's first byte
//!   (bytes sent before the host opens the port are lost on real links);
//! - `Identify` → `Hello`; `Reset` → drops any capture, restores the default
//!   configuration, restarts its frame counter and sends `Hello`;
//!   `Ping` → `Pong`; `Configure` → applied or refused with
//!   `Error(BAD_CONFIG)`; `Capture { seq }` → renders the stereo pair at the
//!   robot's current pose, streams the rows through the core and sends
//!   `ObservationBegin`, one `Mixture` per left segment, `ObservationEnd`;
//!   a frame it cannot decode → `Error(FRAME)`.
//!
//! Fault injection ([`Faults`]) acts on the board → host bytes: each byte is
//! dropped with probability `drop_rate` or replaced by a different random
//! byte with probability `corrupt_rate`; at a chosen capture the board can
//! reset in the middle of the observation, or close the port and reopen it
//! (a pulled cable: the path stays the same, as a USB serial port's does);
//! and it can announce another protocol version. [`BoardStats`] records
//! what was sent and damaged so tests can check the host counted it all.

pub mod firmware_core;
pub mod pty;
pub mod qemu;

pub use firmware_core::{FirmwareCore, SIM_CONFIG, SIM_SIGMA_E2};

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use glance_protocol::{
    BoardMessage, Capacities, Configuration, Counters, ErrorCode, ErrorReport, FirmwareVersion,
    FrameDecoder, FrameEncoder, Hello, HostMessage, Mixture, ObservationBegin, ObservationEnd,
    Pong, RigParams, CONNECTION_PREAMBLE, MAX_FRAME_LEN, PROTOCOL_VERSION,
};

use crate::geometry::Pose;
use crate::rig::Rig;
use crate::sim::noise::SplitMix64;
use crate::sim::{StereoCamera, StereoFrame, World};

use self::pty::Pty;

/// What turns a stereo frame into mixtures on the simulated board: the
/// firmware core in production ([`FirmwareCore`]), a test double in tests.
pub trait BoardCore: Send {
    /// The rig the core was configured for (sent in `Hello`).
    fn rig(&self) -> RigParams;
    /// The core's capacities (sent in `Hello`).
    fn capacities(&self) -> Capacities;
    /// Apply the host's `Configure` (thresholds and rig, all or nothing);
    /// `Err(i)` names the first bad field by its declaration index in
    /// [`Configuration`] (0–11 thresholds, 12–17 rig, 18–34 matching
    /// settings).
    fn configure(&mut self, configuration: &Configuration) -> Result<(), u32>;
    /// Restore the default configuration.
    fn reset_config(&mut self);
    /// Process one frame top to bottom; push one mixture per matched left
    /// segment into `out` (in segment order) and return the counters.
    fn observe(&mut self, frame_id: u32, frame: &StereoFrame, out: &mut Vec<Mixture>) -> Counters;
}

/// Faults the simulated board injects on demand.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Faults {
    /// Probability that a board → host byte is replaced by another value.
    pub corrupt_rate: f64,
    /// Probability that a board → host byte is dropped.
    pub drop_rate: f64,
    /// Seed of the fault generator.
    pub seed: u64,
    /// Reset (as if power-cycled) in the middle of this capture (0-based
    /// count of captures since start).
    pub reset_at_capture: Option<u32>,
    /// Close the port in the middle of this capture and reopen it after
    /// `reopen_after`.
    pub close_at_capture: Option<u32>,
    /// How long the port stays closed.
    pub reopen_after: Duration,
}

/// Settings of a simulated board.
#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    /// Name in `Hello`.
    pub board_name: String,
    /// Protocol version announced in `Hello` (normally [`PROTOCOL_VERSION`]).
    pub protocol_version: u16,
    /// The simulated cameras' true rig (the firmware's own configuration,
    /// sent in `Hello`, is what it believes; they agree by default).
    pub camera: Rig,
    /// Pixel noise of the simulated cameras, grey levels.
    pub noise_sigma: f64,
    /// Seed of the camera noise; frame `i` uses [`frame_seed`]`(seed, i)`.
    pub seed: u64,
    /// Faults to inject.
    pub faults: Faults,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            board_name: "sim-pty".into(),
            protocol_version: PROTOCOL_VERSION,
            camera: Rig::default(),
            noise_sigma: 2.0,
            seed: 1,
            faults: Faults::default(),
        }
    }
}

/// The noise seed of frame `frame_id` on a board seeded with `seed`, so the
/// host can render the identical frame in-process.
pub fn frame_seed(seed: u64, frame_id: u32) -> u64 {
    SplitMix64::new(seed ^ ((frame_id as u64) << 32 | 0x9e37)).next_u64()
}

/// One mixture as the board sent it (for tests that check what the host
/// accepted).
#[derive(Clone, Debug, PartialEq)]
pub struct SentMixture {
    /// The capture's sequence number.
    pub capture_seq: u16,
    /// The camera frame number.
    pub frame_id: u32,
    /// The mixture.
    pub mixture: Mixture,
}

/// What the simulated board did, for tests and the demo's summary.
#[derive(Clone, Debug, Default)]
pub struct BoardStats {
    /// Frames sent (damaged or not).
    pub frames_sent: u64,
    /// Frames with at least one byte dropped or corrupted.
    pub frames_damaged: u64,
    /// Bytes sent before faults (preambles included).
    pub bytes_sent: u64,
    /// Bytes replaced by another value.
    pub bytes_corrupted: u64,
    /// Bytes dropped.
    pub bytes_dropped: u64,
    /// Captures started.
    pub captures: u32,
    /// Resets injected mid-observation.
    pub resets_injected: u32,
    /// Port closures injected.
    pub closes_injected: u32,
    /// Host frames the board could not decode.
    pub host_frames_bad: u64,
    /// Every mixture sent, in order.
    pub mixtures: Vec<SentMixture>,
    /// The robot pose of every capture, by frame id.
    pub capture_poses: Vec<Pose>,
}

struct Shared {
    pose: Mutex<Pose>,
    stats: Mutex<BoardStats>,
    stop: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A running simulated board.
pub struct SimBoard {
    shared: Arc<Shared>,
    dir: PathBuf,
    path: PathBuf,
    thread: Option<JoinHandle<()>>,
}

static NEXT_BOARD: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

impl SimBoard {
    /// Start a board on a new pseudo-terminal, seeing `world` from `pose`.
    pub fn start<C: BoardCore + 'static>(
        world: Arc<World>,
        pose: Pose,
        core: C,
        config: EmulatorConfig,
    ) -> std::io::Result<Self> {
        let n = NEXT_BOARD.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("glance-sim-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("board");
        let pty = Pty::open()?;
        link_path(&pty.slave_path, &path)?;
        let shared = Arc::new(Shared {
            pose: Mutex::new(pose),
            stats: Mutex::new(BoardStats::default()),
            stop: AtomicBool::new(false),
        });
        let rig = config.camera;
        let board = Board {
            world,
            camera: StereoCamera::new(rig, config.noise_sigma),
            frame: StereoFrame::new(rig.width as usize, rig.height as usize),
            core,
            faults_rng: SplitMix64::new(config.faults.seed),
            config,
            shared: shared.clone(),
            path: path.clone(),
            encoder: FrameEncoder::new(),
            mixtures: Vec::new(),
        };
        let thread = std::thread::Builder::new()
            .name("sim-board".into())
            .spawn(move || board.run(pty))?;
        Ok(Self {
            shared,
            dir,
            path,
            thread: Some(thread),
        })
    }

    /// The stable path the host opens (a symlink to the current `/dev/pts/N`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Move the simulated robot (and so the cameras) to `pose`.
    pub fn set_pose(&self, pose: Pose) {
        *lock(&self.shared.pose) = pose;
    }

    /// The robot pose the cameras see from.
    pub fn pose(&self) -> Pose {
        *lock(&self.shared.pose)
    }

    /// A snapshot of what the board did.
    pub fn stats(&self) -> BoardStats {
        lock(&self.shared.stats).clone()
    }

    /// Stop the board and remove its path.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

impl Drop for SimBoard {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Point `path` at `target` atomically (create a new link, rename over).
fn link_path(target: &Path, path: &Path) -> std::io::Result<()> {
    let tmp = path.with_extension("new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, path)
}

/// The host rig model of wire rig parameters.
pub fn rig_from_params(p: &RigParams) -> Rig {
    Rig {
        f: p.f as f64,
        cx: p.cx as f64,
        cy: p.cy as f64,
        baseline: p.baseline as f64,
        width: p.width as u32,
        height: p.height as u32,
        mount_height: p.mount_height as f64,
        sigma_e2: p.sigma_e2 as f64,
        d_min: p.d_min as f64,
        d_max: p.d_max as f64,
    }
}

/// Wire rig parameters of a host rig model.
pub fn params_from_rig(r: &Rig) -> RigParams {
    RigParams {
        f: r.f as f32,
        cx: r.cx as f32,
        cy: r.cy as f32,
        baseline: r.baseline as f32,
        width: r.width.min(u16::MAX as u32) as u16,
        height: r.height.min(u16::MAX as u32) as u16,
        mount_height: r.mount_height as f32,
        sigma_e2: r.sigma_e2 as f32,
        d_min: r.d_min as f32,
        d_max: r.d_max as f32,
    }
}

/// What interrupted a capture.
enum Interrupt {
    None,
    Reset,
    Close,
}

struct Board<C> {
    world: Arc<World>,
    camera: StereoCamera,
    frame: StereoFrame,
    core: C,
    config: EmulatorConfig,
    faults_rng: SplitMix64,
    shared: Arc<Shared>,
    path: PathBuf,
    encoder: FrameEncoder,
    mixtures: Vec<Mixture>,
}

impl<C: BoardCore> Board<C> {
    fn stopping(&self) -> bool {
        self.shared.stop.load(Ordering::Relaxed)
    }

    fn run(mut self, mut pty: Pty) {
        let mut decoder = FrameDecoder::<HostMessage>::new();
        let mut awake = false;
        let mut buf = [0u8; 512];
        while !self.stopping() {
            match pty.wait_readable(Duration::from_millis(20)) {
                Ok(true) => {}
                Ok(false) => continue,
                Err(_) => break,
            }
            let n = match pty.master.read(&mut buf) {
                Ok(0) => continue,
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                // EIO: no process has the slave open (cannot happen while we
                // hold it, but do not spin if it does).
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(20));
                    continue;
                }
            };
            if !awake {
                // The host's first byte: from now on the board talks.
                awake = true;
                self.encoder = FrameEncoder::new();
                self.send_raw(&mut pty, &CONNECTION_PREAMBLE);
            }
            let mut frames = Vec::new();
            decoder.push(&buf[..n], |r| frames.push(r));
            for r in frames {
                let msg = match r {
                    Ok(f) => f.message,
                    Err(e) => {
                        lock(&self.shared.stats).host_frames_bad += 1;
                        self.send(
                            &mut pty,
                            &BoardMessage::Error(ErrorReport {
                                code: ErrorCode::FRAME,
                                detail: e.code() as u32,
                            }),
                        );
                        continue;
                    }
                };
                match self.handle(&mut pty, msg) {
                    Interrupt::None => {}
                    Interrupt::Reset => {
                        decoder.reset();
                        self.reset(&mut pty);
                        break;
                    }
                    Interrupt::Close => {
                        let Some(p) = self.reopen(pty) else { return };
                        pty = p;
                        decoder = FrameDecoder::new();
                        awake = false;
                        break;
                    }
                }
            }
        }
    }

    /// A (simulated) power cycle: counters and configuration back to
    /// defaults, a fresh frame counter, then the start-up `Hello`.
    fn reset(&mut self, pty: &mut Pty) {
        self.core.reset_config();
        self.encoder = FrameEncoder::new();
        self.send_raw(pty, &CONNECTION_PREAMBLE);
        self.send(pty, &BoardMessage::Hello(self.hello()));
    }

    /// Close the port (the host sees the device vanish), wait, and come back
    /// on a new pty behind the same path.
    fn reopen(&mut self, pty: Pty) -> Option<Pty> {
        drop(pty);
        let _ = std::fs::remove_file(&self.path);
        let mut waited = Duration::ZERO;
        let step = Duration::from_millis(10);
        while waited < self.config.faults.reopen_after {
            if self.stopping() {
                return None;
            }
            std::thread::sleep(step);
            waited += step;
        }
        let pty = Pty::open().ok()?;
        link_path(&pty.slave_path, &self.path).ok()?;
        self.core.reset_config();
        Some(pty)
    }

    fn hello(&self) -> Hello {
        let mut board = heapless::String::new();
        for ch in self.config.board_name.chars() {
            if board.push(ch).is_err() {
                break;
            }
        }
        Hello {
            protocol_version: self.config.protocol_version,
            board,
            firmware: FirmwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
            rig: self.core.rig(),
            capacities: self.core.capacities(),
        }
    }

    fn handle(&mut self, pty: &mut Pty, msg: HostMessage) -> Interrupt {
        match msg {
            HostMessage::Identify => {
                let hello = self.hello();
                self.send(pty, &BoardMessage::Hello(hello));
            }
            HostMessage::Reset => {
                self.reset(pty);
            }
            HostMessage::Ping { nonce } => {
                self.send(pty, &BoardMessage::Pong(Pong { nonce }));
            }
            HostMessage::Configure(t) => {
                if let Err(field) = self.core.configure(&t) {
                    self.send(
                        pty,
                        &BoardMessage::Error(ErrorReport {
                            code: ErrorCode::BAD_CONFIG,
                            detail: field,
                        }),
                    );
                }
            }
            HostMessage::Capture { seq } => return self.capture(pty, seq),
        }
        Interrupt::None
    }

    fn capture(&mut self, pty: &mut Pty, seq: u16) -> Interrupt {
        let pose = *lock(&self.shared.pose);
        let frame_id = {
            let mut s = lock(&self.shared.stats);
            let id = s.captures;
            s.captures += 1;
            s.capture_poses.push(pose);
            id
        };
        let seed = frame_seed(self.config.seed, frame_id);
        self.camera
            .render_into(&self.world, &pose, seed, &mut self.frame);
        let mut mixtures = std::mem::take(&mut self.mixtures);
        mixtures.clear();
        let counters = self.core.observe(frame_id, &self.frame, &mut mixtures);
        let interrupt_after = mixtures.len() / 2;
        let interrupt = if self.config.faults.reset_at_capture == Some(frame_id) {
            Interrupt::Reset
        } else if self.config.faults.close_at_capture == Some(frame_id) {
            Interrupt::Close
        } else {
            Interrupt::None
        };
        self.send(
            pty,
            &BoardMessage::ObservationBegin(ObservationBegin { seq, frame_id }),
        );
        let mut sent = 0u16;
        for (i, m) in mixtures.iter().enumerate() {
            if i == interrupt_after && !matches!(interrupt, Interrupt::None) {
                let mut s = lock(&self.shared.stats);
                match interrupt {
                    Interrupt::Reset => s.resets_injected += 1,
                    _ => s.closes_injected += 1,
                }
                drop(s);
                self.mixtures = mixtures;
                return interrupt;
            }
            if self.send(pty, &BoardMessage::Mixture(m.clone())) {
                sent = sent.saturating_add(1);
                lock(&self.shared.stats).mixtures.push(SentMixture {
                    capture_seq: seq,
                    frame_id,
                    mixture: m.clone(),
                });
            }
        }
        self.send(
            pty,
            &BoardMessage::ObservationEnd(ObservationEnd {
                seq,
                mixtures_sent: sent,
                counters,
            }),
        );
        self.mixtures = mixtures;
        Interrupt::None
    }

    /// Encode and send one frame (through the fault injector); `false` if it
    /// could not be encoded.
    fn send(&mut self, pty: &mut Pty, msg: &BoardMessage) -> bool {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let Ok(bytes) = self.encoder.encode(msg, &mut buf) else {
            return false;
        };
        let bytes = bytes.to_vec();
        lock(&self.shared.stats).frames_sent += 1;
        if self.send_raw(pty, &bytes) {
            lock(&self.shared.stats).frames_damaged += 1;
        }
        true
    }

    /// Send bytes through the fault injector; `true` if any was damaged.
    fn send_raw(&mut self, pty: &mut Pty, bytes: &[u8]) -> bool {
        let f = &self.config.faults;
        let (corrupt, drop_rate) = (f.corrupt_rate, f.drop_rate);
        let mut out = Vec::with_capacity(bytes.len());
        let (mut corrupted, mut dropped) = (0u64, 0u64);
        for &b in bytes {
            if drop_rate > 0.0 && self.faults_rng.next_f64() < drop_rate {
                dropped += 1;
                continue;
            }
            if corrupt > 0.0 && self.faults_rng.next_f64() < corrupt {
                let x = (self.faults_rng.next_u64() % 255) as u8 + 1;
                out.push(b ^ x);
                corrupted += 1;
                continue;
            }
            out.push(b);
        }
        {
            let mut s = lock(&self.shared.stats);
            s.bytes_sent += bytes.len() as u64;
            s.bytes_corrupted += corrupted;
            s.bytes_dropped += dropped;
        }
        // A host that is gone makes writes fail or block only until the
        // pty buffer is full; a failed write is a lost frame, as on a wire.
        let _ = pty.master.write_all(&out);
        corrupted + dropped > 0
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use glance_protocol::{Polarity, SegmentGeometry, WireHypothesis};

    /// A test double for the stereo core: one mixture per strong rising
    /// step of the left image's middle row, at a fixed depth. It checks the
    /// transport only; the firmware core's own tests check the vision.
    pub struct StepCore {
        pub configured: Option<Configuration>,
    }

    impl BoardCore for StepCore {
        fn rig(&self) -> RigParams {
            let mut r = RigParams::default();
            if let Some(c) = &self.configured {
                r.f = c.rig.f;
                r.cx = c.rig.cx;
                r.cy = c.rig.cy;
                r.baseline = c.rig.baseline;
                r.mount_height = c.rig.mount_height;
                r.sigma_e2 = c.rig.sigma_e2;
            }
            r
        }
        fn capacities(&self) -> Capacities {
            Capacities {
                max_width: 320,
                max_edges_per_row: 64,
                max_chains: 64,
                max_segments: 64,
                max_hypotheses: 4,
            }
        }
        fn configure(&mut self, c: &Configuration) -> Result<(), u32> {
            // The firmware's own validation (field indices 0–34).
            let mut check = glance_firmware::Config::DEFAULT;
            check.apply(c).map_err(|e| e.field)?;
            self.configured = Some(*c);
            Ok(())
        }
        fn reset_config(&mut self) {
            self.configured = None;
        }
        fn observe(&mut self, _id: u32, frame: &StereoFrame, out: &mut Vec<Mixture>) -> Counters {
            let (row, _) = frame.row(frame.height / 2).unwrap_or((&[], &[]));
            for (u, w) in row.windows(3).enumerate() {
                if w[2] as i32 - w[0] as i32 > 40 && w[1] > w[0] && w[2] >= w[1] {
                    let mut m = Mixture {
                        segment_index: out.len() as u16,
                        segment: SegmentGeometry::new(
                            10,
                            200,
                            191,
                            105.0,
                            u as f32 + 1.0,
                            0.0,
                            50.0,
                            Polarity::Rising,
                        ),
                        ..Default::default()
                    };
                    let h = WireHypothesis::encode(
                        1.0,
                        [u as f32 * 0.01 - 1.6, 3.0],
                        [[1e-4, 0.0], [0.0, 1e-3]],
                    )
                    .unwrap();
                    let _ = m.hypotheses.push(h);
                    out.push(m);
                }
            }
            Counters {
                rows: frame.height as u32,
                ..Default::default()
            }
        }
    }
}

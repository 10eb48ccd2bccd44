//! The simulated board: the boards' own request loop
//! ([`glance_board_link::Board::serve`]) and the firmware core running
//! natively behind a pseudo-terminal pair, fed by the simulated cameras. The
//! host opens [`SimBoard::path`] with `serialport` exactly as it would open
//! `/dev/ttyACM0`, and talks to the code a real board runs.
//!
//! What is simulated around that loop:
//! - the camera (`camera::SimCamera`): each `Capture` renders the stereo
//!   pair at the robot's current pose ([`SimBoard::set_pose`]) with seeded
//!   noise ([`frame_seed`]) and delivers its rows;
//! - the wire (`link::SimLink`, an `embedded_io` link over the pty), which
//!   injects the faults of [`Faults`] into the board → host bytes: each byte
//!   is dropped with probability `drop_rate` or replaced by a different
//!   random byte with probability `corrupt_rate`; at a chosen capture the
//!   board resets in the middle of the observation (a power cycle: the loop
//!   and the core start again at the boot configuration, silent until the
//!   host speaks, frames numbered from 0 again, as a real board), or the
//!   cable is pulled (the port closes and comes back after `reopen_after`
//!   behind the same path, as a USB serial port's does; the board keeps
//!   running); and it can announce another protocol version;
//! - a tap on the wire records what the board sent before any fault
//!   ([`BoardStats`]), so tests can check the host counted it all.

mod camera;
mod link;
pub mod pty;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use glance_board_link::{Board, BoardInfo, LinkError};
use glance_firmware::{Config, Qvga};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::rng::SeededRng;
use glance_protocol::{Mixture, PROTOCOL_VERSION};

use self::camera::SimCamera;
use self::link::{SimLink, SimLinkError};
use self::pty::Pty;
use crate::world::World;

/// Row width of the firmware core the simulated board runs, pixels.
pub const WIDTH: usize = 320;

/// Faults the simulated board injects on demand.
#[derive(Clone, Debug, Default, PartialEq)]
#[non_exhaustive]
pub struct Faults {
    /// Probability that a board → host byte is replaced by another value.
    pub corrupt_rate: f64,
    /// Probability that a board → host byte is dropped.
    pub drop_rate: f64,
    /// Seed of the fault generator.
    pub seed: u64,
    /// Reset (as if power-cycled) in the middle of the capture of this
    /// camera frame (0-based count of captures since start): after its
    /// first `Mixture`, or instead of its `ObservationEnd` when it has none.
    pub reset_at_capture: Option<u32>,
    /// Pull the cable in the middle of the capture of this camera frame
    /// (the same moment) and plug it in again after `reopen_after`.
    pub close_at_capture: Option<u32>,
    /// How long the cable stays pulled.
    pub reopen_after: Duration,
}

/// Settings of a simulated board.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct EmulatorConfig {
    /// Name in `Hello`.
    pub board_name: String,
    /// Protocol version announced in `Hello` (normally [`PROTOCOL_VERSION`];
    /// another one is a fault the wire injects).
    pub protocol_version: u16,
    /// The configuration the firmware boots with (and returns to on a
    /// reset): [`Config::DEFAULT`], as on a real board, unless a test needs
    /// another.
    pub boot: Config,
    /// The simulated cameras' true rig (the firmware's own configuration,
    /// sent in `Hello`, is what it believes; they agree by default). Its
    /// width must be [`WIDTH`].
    pub camera: Rig,
    /// Pixel noise of the simulated cameras, grey levels.
    pub noise_sigma: f64,
    /// Seed of the camera noise; frame `i` uses [`frame_seed`]`(seed, i)`.
    pub seed: u64,
    /// Faults to inject.
    pub faults: Faults,
    /// Gain of the right camera relative to the left (1: equal).
    pub right_gain: f64,
    /// Horizontal blur of the cameras, pixels (0: none).
    pub blur_px: f64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            board_name: "sim-pty".into(),
            protocol_version: PROTOCOL_VERSION,
            boot: Config::DEFAULT,
            camera: Rig::default(),
            noise_sigma: 2.0,
            seed: 1,
            faults: Faults::default(),
            right_gain: 1.0,
            blur_px: 0.0,
        }
    }
}

/// The noise seed of frame `frame_id` on a board seeded with `seed`, so the
/// host can render the identical frame in-process.
pub fn frame_seed(seed: u64, frame_id: u32) -> u64 {
    SeededRng::new(seed ^ ((frame_id as u64) << 32 | 0x9e37)).next_u64()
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
    /// Frames sent (damaged or not; not those written while the cable was
    /// pulled).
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
    /// Cable pulls injected.
    pub closes_injected: u32,
    /// Host frames the board could not decode (its `Error(FRAME)` answers).
    pub host_frames_bad: u64,
    /// Every mixture sent, in order.
    pub mixtures: Vec<SentMixture>,
    /// The robot pose of every capture, by frame id.
    pub capture_poses: Vec<Pose>,
}

/// The world the cameras see and how their noise is seeded: frame `i`
/// uses [`frame_seed`]`(seed, i − first_frame)`.
pub(crate) struct Scene {
    pub(crate) world: Arc<World>,
    pub(crate) seed: u64,
    pub(crate) first_frame: u32,
    pub(crate) right_gain: f64,
}

/// What the board's thread and the host share.
struct Shared {
    scene: Mutex<Scene>,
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
    pub fn start(world: Arc<World>, pose: Pose, config: EmulatorConfig) -> std::io::Result<Self> {
        if config.camera.width as usize != WIDTH {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "the simulated board's core takes {WIDTH}-pixel rows, the camera is {} wide",
                    config.camera.width
                ),
            ));
        }
        let n = NEXT_BOARD.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("glance-sim-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("board");
        let pty = Pty::open()?;
        link::link_path(&pty.slave_path, &path)?;
        let shared = Arc::new(Shared {
            scene: Mutex::new(Scene {
                world,
                seed: config.seed,
                first_frame: 0,
                right_gain: config.right_gain,
            }),
            pose: Mutex::new(pose),
            stats: Mutex::new(BoardStats::default()),
            stop: AtomicBool::new(false),
        });
        let camera = SimCamera::new(&config, shared.clone());
        let link = SimLink::new(pty, path.clone(), &config, shared.clone());
        let thread = std::thread::Builder::new()
            .name("sim-board".into())
            .spawn(move || run(link, camera, config))?;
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

    /// Show the cameras another world from now on (a board kept running
    /// between the worlds of a benchmark): its frames' noise is seeded by
    /// `seed` and their count since this call, so a world's frames do not
    /// depend on what the board saw before; `right_gain` is the right
    /// camera's gain relative to the left.
    pub fn set_world(&self, world: Arc<World>, seed: u64, right_gain: f64) {
        let first_frame = lock(&self.shared.stats).captures;
        *lock(&self.shared.scene) = Scene {
            world,
            seed,
            first_frame,
            right_gain,
        };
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

/// The board's thread: the request loop until the link stops it. A reset
/// is a power cycle: a new core at the boot configuration and a new loop
/// (its frame numbers from 0, silent until the host's next byte).
fn run(mut link: SimLink, mut camera: SimCamera, config: EmulatorConfig) {
    loop {
        let mut core = Box::new(Qvga::new(config.boot));
        let mut board = Board::new(
            &mut core,
            BoardInfo {
                name: &config.board_name,
            },
        );
        let LinkError(e) = board.serve(&mut link, &mut camera);
        match e {
            SimLinkError::Reset => link.power_cycled(),
            SimLinkError::Stopped | SimLinkError::Pty(_) => return,
        }
    }
}

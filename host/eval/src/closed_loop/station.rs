//! The simulated board and the host's link to it, kept running across the
//! worlds of a benchmark: the board is shown each world in turn
//! ([`SimBoard::set_world`]) and the link stays open, as the demo's would
//! (a board reset between worlds costs a handshake, not a new pty).

use std::sync::Arc;

use glance_link::wire::rig_from_params;
use glance_link::{Link, WireObservation};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_sim::board::{EmulatorConfig, Faults, SimBoard};
use glance_sim::World;

/// A running simulated board with the host's link to it.
pub struct Station {
    board: SimBoard,
    link: Link,
    /// The rig the board announced (what fusion and planning use).
    pub rig: Rig,
}

impl Station {
    /// Start a board (cameras with `noise_sigma` grey levels of noise and
    /// `blur_px` of blur; board → host bytes damaged at `fault_rate`) and
    /// open the link to it, configured as the demo configures its board.
    pub fn start(
        noise_sigma: f64,
        blur_px: f64,
        fault_rate: f64,
        seed: u64,
    ) -> Result<Self, String> {
        let world = Arc::new(World::default());
        let camera = Rig::default();
        let mut faults = Faults::default();
        faults.corrupt_rate = fault_rate / 2.0;
        faults.drop_rate = fault_rate / 2.0;
        faults.seed = seed ^ 0xfa17;
        let mut config = EmulatorConfig::default();
        config.seed = seed;
        config.faults = faults;
        config.camera = camera;
        config.noise_sigma = noise_sigma;
        config.blur_px = blur_px;
        let board = SimBoard::start(world, Pose::new(0.0, 0.0, 0.0), config)
            .map_err(|e| format!("cannot start the simulated board: {e}"))?;
        let lc = glance_sim::host_link::link_config(
            board.path().to_string_lossy().into_owned(),
            &camera,
            false,
        );
        let link = Link::open(lc).map_err(|e| e.to_string())?;
        let hello = link
            .hello()
            .cloned()
            .ok_or("no Hello from the simulated board")?;
        let rig = rig_from_params(&hello.rig);
        Ok(Self { board, link, rig })
    }

    /// Show the board `world` from now on, its camera noise seeded by
    /// `seed`, the right camera's gain `right_gain` of the left's.
    pub fn show_world(&self, world: Arc<World>, seed: u64, right_gain: f64) {
        self.board.set_world(world, seed, right_gain);
    }

    /// One observation with the cameras at `true_pose` (the robot's real
    /// pose, which the host does not know).
    pub fn capture(&mut self, true_pose: Pose) -> Result<WireObservation, String> {
        self.board.set_pose(true_pose);
        self.link.capture().map_err(|e| e.to_string())
    }
}

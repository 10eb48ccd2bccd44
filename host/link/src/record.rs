//! The seam between a run (the daemon, the demo) and whatever records or
//! shows it: a [`Recorder`] is told each received frame, the session's
//! settings, every observation, fused map and plan, the board's log and the
//! daemon's events. `glance-record` implements it (an MCAP file and the
//! Foxglove live view); this crate knows only the trait, so the link does
//! not depend on the Foxglove SDK.
//!
//! Every method has an empty default, and all take `&self`: one recorder
//! is shared (`Arc`) by the link (frames, board log) and the loop around
//! it (everything else).

use glance_model::fusion::WorldMap;
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_planner::{Plan, PlannerOptions, PlanningProblem};
use glance_protocol::Hello;

use crate::daemon::brain::{NoPlan, PriorMap};
use crate::link::WireObservation;
use crate::stats::LinkStats;

/// One frame as received (its bytes up to and including the `0x00`
/// delimiter), or the partial frame a reopened port cut off.
#[derive(Clone, Copy, Debug)]
pub struct WireFrame<'a> {
    /// The bytes, exactly as read from the port.
    pub bytes: &'a [u8],
    /// True for a partial frame thrown away (the receiver was reset after
    /// it).
    pub cut: bool,
    /// The link's counts after decoding it.
    pub stats: &'a LinkStats,
}

/// What a run fuses and plans with, recorded once at its start: enough to
/// run the fusion and the planner again on the recorded frames.
#[derive(Clone, Copy, Debug)]
pub struct Session<'a> {
    /// The board's `Hello` (its protocol version, name, rig).
    pub hello: &'a Hello,
    /// The rig fusion and planning use (f64, from the configured `Hello`).
    pub rig: &'a Rig,
    /// The prior map (`None`: the daemon observes without planning).
    pub prior: Option<&'a PriorMap>,
    /// The planner's options.
    pub options: &'a PlannerOptions,
}

/// The outcome of one planning step after an observation.
pub type PlanOutcome = Result<(PlanningProblem, Plan, Vec<String>), NoPlan>;

/// A recording or live view of a run. Times are the recorder's (the wall
/// clock when called).
pub trait Recorder: Send + Sync {
    /// A frame received (or cut off).
    fn wire(&self, _frame: &WireFrame<'_>) {}
    /// The session's settings (after each handshake; fusion and planning
    /// use those of the first).
    fn session(&self, _session: &Session<'_>) {}
    /// An observation accepted, captured from `pose`.
    fn observation(&self, _obs: &WireObservation, _pose: &Pose, _stats: &LinkStats) {}
    /// The map after fusing observation `seq`.
    fn map(&self, _seq: u16, _map: &WorldMap) {}
    /// The plan made (or not) from `pose` after observation `seq`.
    fn plan(&self, _seq: u16, _pose: &Pose, _outcome: &PlanOutcome) {}
    /// A line of the board's decoded defmt log.
    fn board_log(&self, _line: &str) {}
    /// One of the run's own events (a daemon event's JSON, a demo line),
    /// with a level: 1 debug, 2 info, 3 warning, 4 error.
    fn event(&self, _level: u8, _text: &str) {}
    /// The stereo pair a camera delivered for frame `frame_id` (8-bit
    /// grey, row-major, `width × height` each).
    fn images(&self, _frame_id: u32, _width: u32, _height: u32, _left: &[u8], _right: &[u8]) {}
    /// The robot pose now (world frame), between observations too.
    fn pose(&self, _pose: &Pose) {}
}

/// A recorder that records nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoRecorder;

impl Recorder for NoRecorder {}

//! The channels of a recording (and of the live view): topic names, the
//! JSON records glance defines, and their JSON schemas. Channels with a
//! Foxglove well-known schema (scene updates, frame transforms, logs, raw
//! images) carry protobuf; glance's own records carry JSON.

use serde::{Deserialize, Serialize};

use glance_link::daemon::brain::PriorMap;
use glance_link::LinkStats;
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_planner::PlannerOptions;

/// The session: versions, rig, prior map, planner options ([`SessionRecord`], JSON).
pub const SESSION: &str = "/glance/session";
/// Every frame as received ([`WireRecord`], JSON).
pub const WIRE: &str = "/glance/wire";
/// Each accepted observation's mixtures, world frame (JSON: the daemon's
/// `observation` event with every mixture, docs/daemon.md).
pub const OBSERVATION: &str = "/glance/observation";
/// The observation's hypotheses as 2σ ellipses (`foxglove.SceneUpdate`).
pub const OBSERVATION_ELLIPSES: &str = "/glance/observation/ellipses";
/// The fused map as 2σ ellipses (`foxglove.SceneUpdate`).
pub const MAP: &str = "/glance/map";
/// Each planning step: outcome, expected cost, statistics ([`PlanRecord`], JSON).
pub const PLAN: &str = "/glance/plan";
/// The plan's moves as lines, the next one bold (`foxglove.SceneUpdate`).
pub const PLAN_PATH: &str = "/glance/plan/path";
/// `world → base_link → rig` (`foxglove.FrameTransforms`).
pub const TF: &str = "/tf";
/// The board's decoded defmt log (`foxglove.Log`).
pub const BOARD_LOG: &str = "/glance/board_log";
/// The daemon's events and the demo's progress lines (`foxglove.Log`).
pub const EVENTS: &str = "/glance/events";
/// The left camera's image (demo; `foxglove.RawImage`, mono8).
pub const CAMERA_LEFT: &str = "/glance/camera/left";
/// The right camera's image (demo; `foxglove.RawImage`, mono8).
pub const CAMERA_RIGHT: &str = "/glance/camera/right";

/// What a run fused and planned with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionRecord {
    /// The protocol version of the handshake (the board's `Hello`, equal
    /// to the recording host's: the link refuses any other).
    pub protocol_version: u16,
    /// The board's name.
    pub board: String,
    /// The board's firmware version `major.minor.patch`.
    pub firmware: String,
    /// The recording host's glance version.
    pub glance_version: String,
    /// The rig fusion and planning used (px, m).
    pub rig: Rig,
    /// The prior map (`None`: observations only, no plans).
    pub prior: Option<PriorMap>,
    /// The planner's options.
    pub planner: PlannerRecord,
}

/// [`PlannerOptions`] as recorded.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerRecord {
    /// Pruning off.
    pub exhaustive: bool,
    /// The anytime budget, seconds (`None`: unlimited).
    pub budget_s: Option<f64>,
    /// Slices of the undecided band.
    pub undecided_nodes: usize,
    /// Bounds checked against exact values.
    pub check_bounds: bool,
}

impl From<&PlannerOptions> for PlannerRecord {
    fn from(o: &PlannerOptions) -> Self {
        Self {
            exhaustive: o.exhaustive,
            budget_s: o.budget.map(|b| b.as_secs_f64()),
            undecided_nodes: o.undecided_nodes,
            check_bounds: o.check_bounds,
        }
    }
}

impl PlannerRecord {
    /// The options to plan with again. The budget is dropped: a live plan
    /// its budget did not stop is the same as the unlimited search's, and
    /// one it stopped cannot be compared (replay reports it).
    pub fn options(&self) -> PlannerOptions {
        let mut o = PlannerOptions::default();
        o.exhaustive = self.exhaustive;
        o.undecided_nodes = self.undecided_nodes;
        o.check_bounds = self.check_bounds;
        o
    }
}

/// One frame as received.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WireRecord {
    /// Its bytes as read from the port (up to and including the `0x00`
    /// delimiter), base64.
    pub bytes: String,
    /// A partial frame the receiver threw away (the port was reopened).
    pub cut: bool,
    /// The link's counts after decoding it.
    pub link: LinkStats,
}

/// One planning step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanRecord {
    /// The observation it followed.
    pub seq: u16,
    /// The robot pose it plans from.
    pub pose: Pose,
    /// `plan`, `no_gap_seen` or `problem`.
    pub outcome: String,
    /// Why the planner refused the problem (`problem`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Gaps of the prior map not in the map yet.
    #[serde(default)]
    pub unseen: Vec<String>,
    /// The plan (`glance plan --json`'s object: `expected_cost`,
    /// `proven_optimal`, `root`, `stats`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<serde_json::Value>,
}

/// The JSON schema (`jsonschema` encoding) of a glance channel.
pub fn json_schema(topic: &str) -> Option<&'static str> {
    Some(match topic {
        SESSION => {
            r#"{"type":"object","properties":{"protocol_version":{"type":"integer"},"board":{"type":"string"},"firmware":{"type":"string"},"glance_version":{"type":"string"},"rig":{"type":"object"},"prior":{"type":["object","null"]},"planner":{"type":"object"}}}"#
        }
        WIRE => {
            r#"{"type":"object","properties":{"bytes":{"type":"string","contentEncoding":"base64"},"cut":{"type":"boolean"},"link":{"type":"object","properties":{"frames_ok":{"type":"integer"},"frames_bad":{"type":"integer"},"frames_missing":{"type":"integer"},"bad_crc":{"type":"integer"},"cobs":{"type":"integer"},"bad_length":{"type":"integer"},"bad_body":{"type":"integer"},"bytes":{"type":"integer"}}}}}"#
        }
        OBSERVATION => {
            r#"{"type":"object","properties":{"seq":{"type":"integer"},"frame_id":{"type":"integer"},"pose":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"theta":{"type":"number"}}},"mixtures":{"type":"integer"},"hypotheses":{"type":"integer"},"missing":{"type":"integer"},"detail":{"type":"array","items":{"type":"object","properties":{"segment":{"type":"integer"},"column":{"type":"number"},"hypotheses":{"type":"array","items":{"type":"object","properties":{"weight":{"type":"number"},"mean":{"type":"array"},"cov":{"type":"array"}}}}}}},"link":{"type":"object"}}}"#
        }
        PLAN => {
            r#"{"type":"object","properties":{"seq":{"type":"integer"},"pose":{"type":"object"},"outcome":{"type":"string"},"error":{"type":"string"},"unseen":{"type":"array","items":{"type":"string"}},"plan":{"type":"object","properties":{"expected_cost":{"type":"number"},"initial_incumbent":{"type":"number"},"proven_optimal":{"type":"boolean"},"root":{"type":"object"},"stats":{"type":"object"},"candidate_viewpoints":{"type":"integer"}}}}}"#
        }
        _ => return None,
    })
}

/// The schema name of a glance JSON channel.
pub fn schema_name(topic: &str) -> Option<&'static str> {
    Some(match topic {
        SESSION => "glance.Session",
        WIRE => "glance.WireFrame",
        OBSERVATION => "glance.Observation",
        PLAN => "glance.Plan",
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_json_channel_has_a_valid_schema() {
        for t in [SESSION, WIRE, OBSERVATION, PLAN] {
            let s: serde_json::Value = serde_json::from_str(json_schema(t).unwrap()).unwrap();
            assert_eq!(s["type"], "object", "{t}");
            assert!(schema_name(t).unwrap().starts_with("glance."));
        }
        assert!(json_schema(MAP).is_none());
    }

    #[test]
    fn the_budget_is_recorded_and_not_replayed() {
        let mut o = PlannerOptions::default();
        o.budget = Some(std::time::Duration::from_millis(250));
        o.undecided_nodes = 5;
        let r = PlannerRecord::from(&o);
        assert_eq!(r.budget_s, Some(0.25));
        let back = r.options();
        assert_eq!(back.budget, None);
        assert_eq!(back.undecided_nodes, 5);
    }
}

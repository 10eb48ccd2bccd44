//! `glance demo`: the whole loop with no hardware. The demo scene
//! (`host/scenes/demo.toml`, [`DemoScene`]) is rendered by the simulated
//! cameras, streamed row by row into the simulated board behind a real
//! pseudo-terminal, read back over `serialport` by the [`crate::link`], and
//! handed to the daemon loop ([`crate::daemon`]) which fuses, plans and
//! moves the simulated robot until it reaches the goal.
//!
//! The scene file's top level shares its field names with the planner's
//! scene format (`goal`, `max_observations`, `[robot]`, `[detour]`); the
//! world the simulator renders is its `[world]` section
//! ([`crate::sim::World`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::sim::World;

/// The robot section of a demo scene (SPEC §1 defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoRobot {
    /// Start position, metres (world frame).
    pub start: [f64; 2],
    /// Start heading, degrees counter-clockwise from `+x`.
    pub heading_deg: f64,
    /// Robot width `W`, metres.
    #[serde(default = "default_width")]
    pub width: f64,
    /// Speed, m/s.
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// Cost of one observation, seconds.
    #[serde(default = "default_observation_time")]
    pub observation_time: f64,
}

fn default_width() -> f64 {
    0.55
}
fn default_speed() -> f64 {
    0.4
}
fn default_observation_time() -> f64 {
    3.0
}

/// The detour: a route known to be passable (metres, world frame), from the
/// robot's start to the goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoDetour {
    /// Waypoints after the start; the last one is the goal.
    pub route: Vec<[f64; 2]>,
}

/// A demo scene: the task (start, goal, detour) and the world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoScene {
    /// Scene name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Goal position, metres.
    pub goal: [f64; 2],
    /// Most observations a plan may make ahead.
    #[serde(default = "default_max_observations")]
    pub max_observations: u32,
    /// The robot.
    pub robot: DemoRobot,
    /// The detour.
    pub detour: DemoDetour,
    /// What the simulator renders.
    pub world: World,
}

fn default_max_observations() -> u32 {
    3
}

/// The scene shipped with the product (`host/scenes/demo.toml`).
pub const BUILTIN_SCENE: &str = include_str!("../scenes/demo.toml");

impl DemoScene {
    /// Parse and validate a scene; errors name the offending field.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut s: DemoScene = toml::from_str(text).map_err(|e| e.to_string())?;
        s.validate()?;
        Ok(s)
    }

    /// Read a scene file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The built-in demo scene.
    pub fn builtin() -> Result<Self, String> {
        Self::parse(BUILTIN_SCENE).map_err(|e| format!("host/scenes/demo.toml: {e}"))
    }

    /// The robot's start pose.
    pub fn start_pose(&self) -> Pose {
        Pose::new(
            self.robot.start[0],
            self.robot.start[1],
            self.robot.heading_deg.to_radians(),
        )
    }

    fn validate(&mut self) -> Result<(), String> {
        let finite = |v: &[f64; 2]| v.iter().all(|c| c.is_finite());
        if !finite(&self.goal) {
            return Err("goal: coordinates must be finite".into());
        }
        if !finite(&self.robot.start) || !self.robot.heading_deg.is_finite() {
            return Err("robot.start/heading_deg: must be finite".into());
        }
        for (name, v) in [
            ("robot.width", self.robot.width),
            ("robot.speed", self.robot.speed),
            ("robot.observation_time", self.robot.observation_time),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(format!("{name}: {v} must be > 0"));
            }
        }
        if self.detour.route.is_empty() {
            return Err("detour.route: needs at least the goal".into());
        }
        if let Some(last) = self.detour.route.last() {
            if (last[0] - self.goal[0]).hypot(last[1] - self.goal[1]) > 1e-6 {
                return Err("detour.route: must end at the goal".into());
            }
        }
        self.world.validate()?;
        let start = nalgebra::Vector2::new(self.robot.start[0], self.robot.start[1]);
        if self.world.clearance_at(&start) < self.robot.width / 2.0 {
            return Err("robot.start: closer to an obstacle than half the robot width".into());
        }
        Ok(())
    }

    /// Length of the detour from the start, metres.
    pub fn detour_length(&self) -> f64 {
        let mut p = self.robot.start;
        let mut len = 0.0;
        for q in &self.detour.route {
            len += (q[0] - p[0]).hypot(q[1] - p[1]);
            p = *q;
        }
        len
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn builtin_scene_is_the_spec_demo_world() {
        let s = DemoScene::builtin().unwrap();
        let start = Vector2::new(s.robot.start[0], s.robot.start[1]);
        let goal = Vector2::new(s.goal[0], s.goal[1]);
        // Start about 5 m before the gaps (y = 5), goal about 3 m beyond.
        assert!((5.0 - start.y - 5.0).abs() < 0.5);
        assert!(goal.y - 6.0 > 2.0 && goal.y - 5.0 < 4.0);
        // The straight route through the narrow gap is clear for a 0.55 m
        // robot, but not by much; the detour is clear and several metres
        // longer.
        let w = s.robot.width;
        let c = s.world.clearance(&start, &goal);
        assert!(c >= w / 2.0 && c < w / 2.0 + 0.05, "{c}");
        let mut p = start;
        for q in &s.detour.route {
            let q = Vector2::new(q[0], q[1]);
            assert!(
                s.world.clearance(&p, &q) >= w / 2.0,
                "detour leg {p:?} → {q:?}"
            );
            p = q;
        }
        let extra = s.detour_length() - (goal - start).norm();
        assert!(extra > 3.0, "{extra}");
        // The shelf's bars: evenly spaced vertical edges beside the gap.
        let bars = s
            .world
            .vertical_edges()
            .into_iter()
            .filter(|e| e.position.y == 5.0 && e.position.x > 0.6 && e.position.x < 2.0)
            .count();
        assert!(bars >= 12, "{bars}");
    }

    #[test]
    fn a_bad_field_is_named() {
        let bad = BUILTIN_SCENE.replace("width = 0.55", "width = -0.55");
        let e = DemoScene::parse(&bad).unwrap_err();
        assert!(e.contains("robot.width"), "{e}");
        let bad = BUILTIN_SCENE.replace("bar_width = 0.06", "bar_width = 0.5");
        let e = DemoScene::parse(&bad).unwrap_err();
        assert!(e.contains("faces[0].bar_width"), "{e}");
        let bad = BUILTIN_SCENE.replace("[detour]", "[detour]\nspeed = 3");
        let e = DemoScene::parse(&bad).unwrap_err();
        assert!(e.contains("speed"), "{e}");
    }
}

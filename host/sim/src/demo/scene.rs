//! The demo scene (`host/scenes/demo.toml`, [`DemoScene`]): the task
//! (start, goal, detour, where the gaps are expected) and the world the
//! simulator renders.
//!
//! The scene file's top level shares its field names with the planner's
//! scene format (`goal`, `max_observations`, `[robot]`, `[detour]`); the
//! world the simulator renders is its `[world]` section
//! ([`crate::world::World`]).
use std::path::Path;

use serde::{Deserialize, Serialize};

use glance_link::daemon::brain::{GapPrior, PriorMap, ViewpointLattice};
use glance_model::geometry::Pose;
use glance_model::visibility::Obstacle;
use glance_planner::RobotModel;

use crate::world::World;

/// The robot section of a demo scene (model.md §1 defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoRobot {
    /// Start position, metres (world frame).
    pub start: [f64; 2],
    /// Start heading, degrees counter-clockwise from `+x`.
    pub heading_deg: f64,
    /// Robot width `W`, metres.
    #[serde(default = "glance_planner::scene::default_width")]
    pub width: f64,
    /// Speed, m/s.
    #[serde(default = "glance_planner::scene::default_speed")]
    pub speed: f64,
    /// Cost of one observation, seconds.
    #[serde(default = "glance_planner::scene::default_obs_time")]
    pub observation_time: f64,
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
    /// Where the gaps are expected (the prior map).
    #[serde(default)]
    pub gaps: Vec<GapPrior>,
    /// Candidate viewpoints.
    pub viewpoints: ViewpointLattice,
    /// What the simulator renders.
    pub world: World,
}

fn default_max_observations() -> u32 {
    3
}

/// The scene shipped with the product (`host/scenes/demo.toml`).
pub const BUILTIN_SCENE: &str = include_str!("../../../scenes/demo.toml");

impl DemoScene {
    /// Parse and validate a scene; errors name the offending field.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut s: DemoScene = glance_planner::toml_de::from_str(text)?;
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
        for (i, g) in self.gaps.iter().enumerate() {
            if g.route.is_empty() {
                return Err(format!("gaps[{i}].route: needs at least the goal"));
            }
        }
        let l = &self.viewpoints;
        if !l.spacing.is_finite() || l.spacing <= 0.0 || l.x[0] > l.x[1] || l.y[0] > l.y[1] {
            return Err("viewpoints: need x0 <= x1, y0 <= y1 and spacing > 0".into());
        }
        self.world.validate()?;
        let start = nalgebra::Vector2::new(self.robot.start[0], self.robot.start[1]);
        if self.world.clearance_at(&start) < self.robot.width / 2.0 {
            return Err("robot.start: closer to an obstacle than half the robot width".into());
        }
        Ok(())
    }

    /// The prior map the daemon plans with: obstacle outlines, gaps,
    /// detour, viewpoints (not the features: those are observed).
    pub fn prior(&self) -> PriorMap {
        PriorMap {
            obstacles: self
                .world
                .prisms
                .iter()
                .map(|p| Obstacle::polygon((0..p.footprint.len()).map(|i| p.vertex(i)).collect()))
                .collect(),
            gaps: self.gaps.clone(),
            detour: self
                .detour
                .route
                .iter()
                .map(|p| nalgebra::Vector2::new(p[0], p[1]))
                .collect(),
            goal: nalgebra::Vector2::new(self.goal[0], self.goal[1]),
            viewpoints: self.viewpoints.clone(),
            max_observations: self.max_observations,
            robot: RobotModel {
                width: self.robot.width,
                speed: self.robot.speed,
                observation_time: self.robot.observation_time,
                ..RobotModel::default()
            },
        }
    }

    /// Length of the detour from the start, metres.
    pub fn detour_length(&self) -> f64 {
        polyline_from(self.robot.start, &self.detour.route)
    }

    /// Length of the route through gap `gap` (index into `gaps`) from the
    /// start, metres; `None` when there is no such gap.
    pub fn route_length(&self, gap: usize) -> Option<f64> {
        self.gaps
            .get(gap)
            .map(|g| polyline_from(self.robot.start, &g.route))
    }
}

/// Length (m) of the polyline from `start` through `route`.
fn polyline_from(start: [f64; 2], route: &[[f64; 2]]) -> f64 {
    let mut p = start;
    let mut len = 0.0;
    for q in route {
        len += (q[0] - p[0]).hypot(q[1] - p[1]);
        p = *q;
    }
    len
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
        assert!(goal.y - 5.1 > 2.0 && goal.y - 5.0 < 4.0);
        // The route through the narrow gap is clear for a 0.55 m robot, but
        // not by much (0.58 m between the panels); the wide gap's route is
        // clear and longer by more than an observation's worth of driving
        // (3 s at 0.4 m/s); the detour is several metres longer still.
        let w = s.robot.width;
        let legs = |route: &[[f64; 2]]| {
            let mut p = start;
            let mut c = f64::INFINITY;
            for q in route {
                let q = Vector2::new(q[0], q[1]);
                c = c.min(s.world.clearance(&p, &q));
                p = q;
            }
            c
        };
        let narrow = s
            .gaps
            .iter()
            .position(|g| g.name.starts_with("narrow"))
            .unwrap();
        let wide = s
            .gaps
            .iter()
            .position(|g| g.name.starts_with("wide"))
            .unwrap();
        let c = legs(&s.gaps[narrow].route);
        assert!(c >= w / 2.0 && c < w / 2.0 + 0.02, "{c}");
        assert!(legs(&s.gaps[wide].route) >= w / 2.0 + 0.1);
        assert!(legs(&s.detour.route) >= w / 2.0);
        let (ln, lw) = (
            s.route_length(narrow).unwrap(),
            s.route_length(wide).unwrap(),
        );
        assert!(
            lw - ln > s.robot.observation_time * s.robot.speed,
            "{ln} {lw}"
        );
        assert!(s.detour_length() - ln > 4.0, "{}", s.detour_length());
        assert!((s.route_length(narrow).unwrap() - (goal - start).norm()) < 0.5);
        // The shelf's bars: evenly spaced vertical edges beside the gap.
        let bars = s
            .world
            .vertical_edges()
            .into_iter()
            .filter(|e| e.position.y == 5.0 && e.position.x > 0.79 && e.position.x < 2.0)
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

//! The planning problem: the planner's input, built either from a scene
//! file ([`crate::scene`]) or from a live map
//! ([`PlanningProblem::from_map`]), and its validation. All positions are
//! world-frame metres (model.md §1), costs are seconds.

use nalgebra::Vector2;

use glance_model::gauss::Feature;
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::visibility::Obstacle;

use crate::roadmap::{self_intersection, Roadmap};
use crate::tables::{MAX_FEATURES, MAX_GAPS, MAX_HYPOTHESES};

/// The robot as the planner sees it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotModel {
    /// Robot width `W`, metres (eq. 5).
    pub width: f64,
    /// Travel speed, m/s: motion cost = path length / speed.
    pub speed: f64,
    /// Time for one observation (capture, match, fuse), seconds.
    pub observation_time: f64,
    /// Safety margin (m): the robot's centre keeps `width / 2 + margin`
    /// from every obstacle ([`crate::roadmap`]).
    #[serde(default = "default_margin")]
    pub margin: f64,
    /// Turn rate (degrees per second): turning on the spot costs time in
    /// the motion to a viewpoint.
    #[serde(default = "default_turn_rate_deg")]
    pub turn_rate_deg: f64,
}

/// The default turn rate (degrees per second).
pub fn default_turn_rate_deg() -> f64 {
    90.0
}

/// The default safety margin (m): none. Eq. 5 decides a gap's
/// passability against the width `W` alone, so a margin in motion but not
/// in eq. 5 would leave gaps that eq. 5 calls passable undrivable; a scene
/// that wants one sets `robot.margin`.
pub fn default_margin() -> f64 {
    0.0
}

impl Default for RobotModel {
    fn default() -> Self {
        Self {
            width: 0.55,
            speed: 0.4,
            observation_time: 3.0,
            margin: default_margin(),
            turn_rate_deg: default_turn_rate_deg(),
        }
    }
}

impl RobotModel {
    /// Clearance (m) the robot's centre keeps from obstacles:
    /// `width / 2 + margin`.
    pub fn clearance(&self) -> f64 {
        self.width / 2.0 + self.margin
    }
}

/// A gap between two features the robot may drive through.
#[derive(Clone, Debug, PartialEq)]
pub struct Gap {
    /// Human-readable name (for plans and figures).
    pub name: String,
    /// Ids of the two features bounding the gap.
    pub features: [u32; 2],
    /// Route through the gap to the goal: world-frame waypoints (m). The
    /// robot drives straight to `route[0]`, then along the polyline.
    pub route: Vec<Vector2<f64>>,
}

/// The detour: always available, never needs an observation.
#[derive(Clone, Debug, PartialEq)]
pub enum Detour {
    /// Waypoints (m) from wherever the robot is: straight to the first one,
    /// then along the polyline to the goal.
    Route(Vec<Vector2<f64>>),
    /// A fixed time (s) from the start pose; from anywhere else the robot
    /// first drives straight back to the start.
    Cost(f64),
}

/// Length (m) of a polyline.
pub fn polyline_length(route: &[Vector2<f64>]) -> f64 {
    route.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Everything the planner needs. Build it with [`PlanningProblem::from_map`]
/// (the daemon: current map and pose) or from a scene file
/// ([`crate::scene::Scene::problem`]); both validate.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanningProblem {
    /// Where the robot is now (world frame).
    pub pose: Pose,
    /// The pose the current mixtures were captured from: a new viewpoint
    /// resolves an ambiguity when it looks from a different enough direction
    /// (model.md §5). Usually the same as `pose`.
    pub capture: Pose,
    /// The goal (world frame, m); informational, routes end there.
    pub goal: Vector2<f64>,
    /// Width, speed and observation time.
    pub robot: RobotModel,
    /// The stereo rig (quantization model of predicted observations).
    pub rig: Rig,
    /// Heights (m above the floor) `(bottom, top)` of the vertical segments,
    /// used to predict how many image rows they will cover.
    pub segment: (f64, f64),
    /// The uncertain features: mixtures of hypotheses (world frame).
    pub features: Vec<Feature>,
    /// Gaps, each bounded by two features of `features`.
    pub gaps: Vec<Gap>,
    /// The detour.
    pub detour: Detour,
    /// Obstacles: occlude the view; viewpoints inside them are removed.
    pub obstacles: Vec<Obstacle>,
    /// Candidate viewpoints for the next observations (world frame, m).
    pub viewpoints: Vec<Vector2<f64>>,
    /// Largest number of further observations in a plan.
    pub max_observations: u32,
}

/// Why a problem is not plannable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ProblemError {
    /// Path of the offending field, e.g. `gaps[1].features[0]`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> ProblemError {
    ProblemError {
        field: field.into(),
        reason: reason.into(),
    }
}

impl PlanningProblem {
    /// A problem from a live map: the fused `features` (world frame), the
    /// robot `pose` (also taken as the capture pose), the `gaps` (pairs of
    /// feature ids with their routes), the `detour`, the robot and rig, the
    /// candidate `viewpoints` and the observation budget. Obstacles are
    /// optional for a live map (pass an empty list); segment heights default
    /// to `(0, 1)` m. Validates like a scene file.
    #[allow(clippy::too_many_arguments)]
    pub fn from_map(
        pose: Pose,
        features: Vec<Feature>,
        gaps: Vec<Gap>,
        detour: Detour,
        robot: RobotModel,
        rig: Rig,
        viewpoints: Vec<Vector2<f64>>,
        max_observations: u32,
    ) -> Result<Self, ProblemError> {
        let p = Self {
            pose,
            capture: pose,
            goal: gaps
                .first()
                .and_then(|g| g.route.last().copied())
                .unwrap_or(pose.position()),
            robot,
            rig,
            segment: (0.0, 1.0),
            features,
            gaps,
            detour,
            obstacles: Vec::new(),
            viewpoints,
            max_observations,
        };
        p.validate()?;
        Ok(p)
    }

    /// Candidate viewpoints on a lattice: `x` in `[x0, x1]`, `y` in
    /// `[y0, y1]`, `spacing` metres apart, without points inside an obstacle
    /// or closer than `clearance` metres to one.
    pub fn lattice(
        x: (f64, f64),
        y: (f64, f64),
        spacing: f64,
        obstacles: &[Obstacle],
        clearance: f64,
    ) -> Vec<Vector2<f64>> {
        let mut out = Vec::new();
        if spacing <= 0.0 || !spacing.is_finite() {
            return out;
        }
        let nx = ((x.1 - x.0) / spacing + 1e-9).floor().max(0.0) as usize;
        let ny = ((y.1 - y.0) / spacing + 1e-9).floor().max(0.0) as usize;
        for j in 0..=ny {
            for i in 0..=nx {
                let p = Vector2::new(x.0 + i as f64 * spacing, y.0 + j as f64 * spacing);
                if obstacles
                    .iter()
                    .all(|o| !o.contains(&p) && o.boundary_distance(&p) >= clearance)
                {
                    out.push(p);
                }
            }
        }
        out
    }

    /// Check the problem; the error names the field and why.
    pub fn validate(&self) -> Result<(), ProblemError> {
        let r = &self.robot;
        if !(r.width > 0.0 && r.width.is_finite()) {
            return Err(err("robot.width", "must be a positive number of metres"));
        }
        if !(r.speed > 0.0 && r.speed.is_finite()) {
            return Err(err("robot.speed", "must be a positive number of m/s"));
        }
        if !(r.margin >= 0.0 && r.margin.is_finite()) {
            return Err(err(
                "robot.margin",
                "must be a non-negative number of metres",
            ));
        }
        if !(r.turn_rate_deg > 0.0 && r.turn_rate_deg.is_finite()) {
            return Err(err(
                "robot.turn_rate_deg",
                "must be a positive number of degrees per second",
            ));
        }
        if !(r.observation_time >= 0.0 && r.observation_time.is_finite()) {
            return Err(err(
                "robot.observation_time",
                "must be a non-negative number of seconds",
            ));
        }
        if self.features.len() > MAX_FEATURES {
            return Err(err(
                "features",
                format!("at most {MAX_FEATURES} features are supported"),
            ));
        }
        for (i, f) in self.features.iter().enumerate() {
            validate_feature(&format!("features[{i}]"), f)?;
            if self.features[..i].iter().any(|g| g.id == f.id) {
                return Err(err(
                    format!("features[{i}].id"),
                    format!("feature id {} is used twice", f.id),
                ));
            }
        }
        if self.gaps.is_empty() {
            return Err(err("gaps", "at least one gap is needed"));
        }
        if self.gaps.len() > MAX_GAPS {
            return Err(err(
                "gaps",
                format!("at most {MAX_GAPS} gaps are supported"),
            ));
        }
        for (i, g) in self.gaps.iter().enumerate() {
            for (k, id) in g.features.iter().enumerate() {
                if !self.features.iter().any(|f| f.id == *id) {
                    return Err(err(
                        format!("gaps[{i}].features[{k}]"),
                        format!("no feature with id {id}"),
                    ));
                }
            }
            if g.features[0] == g.features[1] {
                return Err(err(
                    format!("gaps[{i}].features"),
                    "a gap needs two different features",
                ));
            }
            validate_route(&format!("gaps[{i}].route"), &g.route)?;
        }
        match &self.detour {
            Detour::Route(route) => validate_route("detour.route", route)?,
            Detour::Cost(c) => {
                if !(*c >= 0.0 && c.is_finite()) {
                    return Err(err(
                        "detour.cost",
                        "must be a non-negative number of seconds",
                    ));
                }
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if !o.closed || o.vertices.len() < 3 {
                return Err(err(
                    format!("obstacles[{i}].polygon"),
                    "needs to be a closed polygon of at least three vertices",
                ));
            }
            if o.vertices
                .iter()
                .any(|p| !(p.x.is_finite() && p.y.is_finite()))
            {
                return Err(err(
                    format!("obstacles[{i}].polygon"),
                    "vertices must be finite",
                ));
            }
            if let Some((a, b)) = self_intersection(o) {
                return Err(err(
                    format!("obstacles[{i}].polygon"),
                    format!("self-intersecting: edges {a} and {b} cross"),
                ));
            }
        }
        self.validate_motion()?;
        if self.max_observations > 8 {
            return Err(err(
                "max_observations",
                "at most 8 observations are supported",
            ));
        }
        if !(self.segment.0.is_finite()
            && self.segment.1.is_finite()
            && self.segment.1 > self.segment.0)
        {
            return Err(err("segment", "top must be above bottom (metres)"));
        }
        let rig = &self.rig;
        if !(rig.f > 0.0 && rig.baseline > 0.0 && rig.d_min > 0.0 && rig.d_max > rig.d_min) {
            return Err(err(
                "rig",
                "needs f > 0, baseline > 0 and 0 < d_min < d_max",
            ));
        }
        if !(rig.sigma_e2 > 0.0 && rig.sigma_e2.is_finite()) {
            return Err(err("rig.sigma_e2", "must be a positive number of px²"));
        }
        Ok(())
    }

    /// The roadmap of the obstacles inflated by the robot's clearance.
    pub fn roadmap(&self) -> Roadmap {
        Roadmap::new(&self.obstacles, self.robot.clearance())
    }

    /// The obstacle `p` lies inside, or comes within the clearance of.
    fn collision(&self, p: &Vector2<f64>) -> Option<String> {
        let c = self.robot.clearance();
        self.obstacles.iter().enumerate().find_map(|(i, o)| {
            if o.closed && o.contains(p) {
                Some(format!("inside obstacles[{i}]"))
            } else if o.boundary_distance(p) < c - 1e-9 {
                Some(format!(
                    "within {c:.3} m (robot width / 2 + margin) of obstacles[{i}]"
                ))
            } else {
                None
            }
        })
    }

    /// The start and the goal are clear of the obstacles, the goal and the
    /// detour's waypoints are reachable, no viewpoint or route waypoint
    /// lies inside an obstacle.
    fn validate_motion(&self) -> Result<(), ProblemError> {
        if self.obstacles.is_empty() {
            return Ok(());
        }
        let start = self.pose.position();
        if let Some(why) = self.collision(&start) {
            return Err(err("robot.start", why));
        }
        if let Some(why) = self.collision(&self.goal) {
            return Err(err("goal", why));
        }
        let inside = |p: &Vector2<f64>| {
            self.obstacles
                .iter()
                .position(|o| o.closed && o.contains(p))
        };
        for (k, v) in self.viewpoints.iter().enumerate() {
            if let Some(i) = inside(v) {
                return Err(err(
                    format!("viewpoints[{k}]"),
                    format!("inside obstacles[{i}]"),
                ));
            }
        }
        for (gi, g) in self.gaps.iter().enumerate() {
            for (k, p) in g.route.iter().enumerate() {
                if let Some(i) = inside(p) {
                    return Err(err(
                        format!("gaps[{gi}].route[{k}]"),
                        format!("inside obstacles[{i}]"),
                    ));
                }
            }
        }
        let map = self.roadmap();
        let from = map.anchor(start);
        if !map.distance(&from, &map.anchor(self.goal)).is_finite() {
            return Err(err(
                "goal",
                "unreachable from robot.start: no collision-free path among the obstacles",
            ));
        }
        if let Detour::Route(r) = &self.detour {
            for (k, p) in r.iter().enumerate() {
                if let Some(why) = self.collision(p) {
                    return Err(err(format!("detour.route[{k}]"), why));
                }
                if !map.distance(&from, &map.anchor(*p)).is_finite() {
                    return Err(err(
                        format!("detour.route[{k}]"),
                        "unreachable from robot.start: no collision-free path among the obstacles",
                    ));
                }
            }
        }
        Ok(())
    }

    /// Index of the feature with `id`.
    pub fn feature_index(&self, id: u32) -> Option<usize> {
        self.features.iter().position(|f| f.id == id)
    }
}

fn validate_feature(path: &str, f: &Feature) -> Result<(), ProblemError> {
    if f.hypotheses.is_empty() {
        return Err(err(
            format!("{path}.hypotheses"),
            "a feature needs at least one hypothesis",
        ));
    }
    if f.hypotheses.len() > MAX_HYPOTHESES {
        return Err(err(
            format!("{path}.hypotheses"),
            format!("at most {MAX_HYPOTHESES} hypotheses are supported"),
        ));
    }
    if !(0.0..=1.0).contains(&f.p_none) {
        return Err(err(format!("{path}.p_none"), "must be in [0, 1]"));
    }
    let mut sum = 0.0;
    for (k, h) in f.hypotheses.iter().enumerate() {
        if !(0.0..=1.0).contains(&h.weight) {
            return Err(err(
                format!("{path}.hypotheses[{k}].weight"),
                "must be in [0, 1]",
            ));
        }
        sum += h.weight;
        let m = h.position.mean;
        if !(m.x.is_finite() && m.y.is_finite()) {
            return Err(err(
                format!("{path}.hypotheses[{k}].mean"),
                "must be finite",
            ));
        }
        if !h.position.is_spd() {
            return Err(err(
                format!("{path}.hypotheses[{k}].cov"),
                "must be symmetric positive definite",
            ));
        }
    }
    if (sum - 1.0).abs() > 1e-6 {
        return Err(err(
            format!("{path}.hypotheses"),
            format!("weights must sum to 1 (they sum to {sum})"),
        ));
    }
    Ok(())
}

fn validate_route(path: &str, route: &[Vector2<f64>]) -> Result<(), ProblemError> {
    if route.is_empty() {
        return Err(err(path, "needs at least one waypoint"));
    }
    if route.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(err(path, "waypoints must be finite"));
    }
    Ok(())
}

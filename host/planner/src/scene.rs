//! Scene files: a planning problem as TOML (the reference scenarios live in
//! `host/scenes/`).
//!
//! Owns the file format, its parsing (serde, unknown fields rejected) and
//! its validation: a bad file is rejected with an error that names the
//! field and why, e.g. `gaps[1].features[0].hypotheses[2].weight: must be
//! in [0, 1]`. All coordinates are world-frame metres (model.md §1), times are
//! seconds, angles degrees (`*_deg`). A scene is parsed from its text
//! ([`Scene::from_toml_str`]); reading the file is the caller's job (the
//! `glance plan` command), so the planner does no I/O.
//!
//! ```toml
//! name = "fig9"
//! max_observations = 2          # further observations allowed in a plan
//! goal = [0.0, 10.0]
//!
//! [robot]
//! start = [-2.5, 0.0]           # where the robot is now
//! heading_deg = 90.0
//! width = 0.55                  # W of eq. 5
//! # margin = 0.02               # m: the centre keeps width/2 + margin from obstacles
//! # turn_rate_deg = 90.0        # turning on the spot, degrees per second
//! speed = 0.4                   # m/s
//! observation_time = 3.0        # s
//! # capture = [-2.5, 0.0]       # where the mixtures were seen (default: start)
//!
//! [segment]                     # heights of the vertical segments (m)
//! bottom = 0.0
//! top = 1.0
//!
//! [rig]                         # optional; any glance_model::rig::Rig field
//! sigma_e2 = 0.0833
//!
//! [[obstacles]]
//! polygon = [[-3.0, 5.0], [-0.4, 5.0], [-0.4, 6.0], [-3.0, 6.0]]
//!
//! [[gaps]]
//! name = "gap"
//! route = [[0.0, 5.0], [0.0, 10.0]]   # through the gap to the goal
//! [[gaps.features]]
//! id = 1
//! [[gaps.features.hypotheses]]
//! weight = 1.0
//! mean = [-0.4, 5.0]
//! cov = [[0.006, 0.0], [0.0, 0.02]]   # or: sigma = 0.05 (isotropic)
//! [[gaps.features]]
//! id = 2                               # a feature shared with another gap
//! # may give only its id here and its hypotheses in one other gap
//!
//! [detour]
//! route = [[-3.5, 4.5], [-3.5, 6.5], [0.0, 10.0]]   # or: cost = 40.0
//!
//! [viewpoints]                  # the candidate lattice
//! x = [-3.0, 3.0]
//! y = [0.0, 4.5]
//! spacing = 0.1
//! # clearance = 0.3             # from obstacles (default: width / 2 + margin)
//! ```

use nalgebra::{Matrix2, Vector2};
use serde::Deserialize;

use glance_model::gauss::{Feature, Gaussian2, Hypothesis};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::visibility::Obstacle;

use crate::problem::{Detour, Gap, PlanningProblem, ProblemError, RobotModel};

/// A scene file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Scene name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Further observations a plan may make.
    pub max_observations: u32,
    /// Goal (m).
    pub goal: [f64; 2],
    /// Robot.
    pub robot: SceneRobot,
    /// Segment heights.
    #[serde(default)]
    pub segment: SceneSegment,
    /// Rig (defaults of model.md §1 for missing fields).
    #[serde(default)]
    pub rig: Rig,
    /// Obstacles.
    #[serde(default)]
    pub obstacles: Vec<SceneObstacle>,
    /// Gaps.
    pub gaps: Vec<SceneGap>,
    /// Detour.
    pub detour: SceneDetour,
    /// Candidate viewpoints.
    pub viewpoints: SceneViewpoints,
}

/// `[robot]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneRobot {
    /// Start position (m).
    pub start: [f64; 2],
    /// Start heading (degrees counter-clockwise from +x).
    pub heading_deg: f64,
    /// Robot width (m).
    #[serde(default = "default_width")]
    pub width: f64,
    /// Speed (m/s).
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// Observation time (s).
    #[serde(default = "default_obs_time")]
    pub observation_time: f64,
    /// Safety margin (m): the robot's centre keeps `width / 2 + margin`
    /// from every obstacle.
    #[serde(default = "crate::problem::default_margin")]
    pub margin: f64,
    /// Turn rate (degrees per second).
    #[serde(default = "crate::problem::default_turn_rate_deg")]
    pub turn_rate_deg: f64,
    /// Where the current mixtures were captured (default: start).
    #[serde(default)]
    pub capture: Option<[f64; 2]>,
    /// Heading at capture (degrees; default: `heading_deg`).
    #[serde(default)]
    pub capture_heading_deg: Option<f64>,
}

/// A scene robot's width when the file leaves it out (m):
/// [`RobotModel`]'s default (also the demo scene's).
pub fn default_width() -> f64 {
    RobotModel::default().width
}
/// A scene robot's speed when the file leaves it out (m/s).
pub fn default_speed() -> f64 {
    RobotModel::default().speed
}
/// A scene robot's observation time when the file leaves it out (s).
pub fn default_obs_time() -> f64 {
    RobotModel::default().observation_time
}

/// `[segment]`: heights of the vertical segments above the floor (m).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneSegment {
    /// Bottom (m).
    pub bottom: f64,
    /// Top (m).
    pub top: f64,
}

impl Default for SceneSegment {
    fn default() -> Self {
        Self {
            bottom: 0.0,
            top: 1.0,
        }
    }
}

/// `[[obstacles]]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneObstacle {
    /// Optional name.
    #[serde(default)]
    pub name: String,
    /// Vertices (m).
    pub polygon: Vec<[f64; 2]>,
}

/// `[[gaps]]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneGap {
    /// Name.
    #[serde(default)]
    pub name: String,
    /// The two features bounding the gap.
    pub features: Vec<SceneFeature>,
    /// Waypoints through the gap to the goal (m).
    pub route: Vec<[f64; 2]>,
}

/// `[[gaps.features]]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneFeature {
    /// Feature id (a feature shared by two gaps has the same id in both).
    pub id: u32,
    /// The mixture; may be empty when given under another gap.
    #[serde(default)]
    pub hypotheses: Vec<SceneHypothesis>,
    /// The probability that its true position is none of the hypotheses
    /// (model.md §4.10); 0 when not given.
    #[serde(default)]
    pub p_none: f64,
}

/// `[[gaps.features.hypotheses]]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneHypothesis {
    /// Weight in `[0, 1]`; a feature's weights sum to 1.
    pub weight: f64,
    /// Mean (m).
    pub mean: [f64; 2],
    /// Covariance (m²), symmetric positive definite.
    #[serde(default)]
    pub cov: Option<[[f64; 2]; 2]>,
    /// Isotropic standard deviation (m), instead of `cov`.
    #[serde(default)]
    pub sigma: Option<f64>,
}

/// `[detour]`: a route or a fixed cost.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneDetour {
    /// Waypoints (m).
    #[serde(default)]
    pub route: Option<Vec<[f64; 2]>>,
    /// Fixed time from the start (s).
    #[serde(default)]
    pub cost: Option<f64>,
}

/// `[viewpoints]`: the candidate lattice.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneViewpoints {
    /// `[x_min, x_max]` (m).
    pub x: [f64; 2],
    /// `[y_min, y_max]` (m).
    pub y: [f64; 2],
    /// Lattice spacing (m).
    pub spacing: f64,
    /// Minimum distance to obstacles (m; default robot width / 2 +
    /// margin: the robot's clearance, nearer points are unreachable).
    #[serde(default)]
    pub clearance: Option<f64>,
}

/// Why a scene file was rejected.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// Not valid TOML or not the scene schema (the message names the
    /// field's path and the line).
    #[error("{0}")]
    Parse(String),
    /// A field has a bad value.
    #[error("{0}")]
    Invalid(#[from] ProblemError),
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> SceneError {
    SceneError::Invalid(ProblemError {
        field: field.into(),
        reason: reason.into(),
    })
}

fn v2(p: &[f64; 2]) -> Vector2<f64> {
    Vector2::new(p[0], p[1])
}

fn finite2(path: &str, p: &[f64; 2]) -> Result<(), SceneError> {
    if p[0].is_finite() && p[1].is_finite() {
        Ok(())
    } else {
        Err(invalid(path, "must be finite"))
    }
}

impl Scene {
    /// An error about `obstacles[i]` also names the obstacle.
    fn name_obstacle(&self, mut e: ProblemError) -> ProblemError {
        for (i, o) in self.obstacles.iter().enumerate() {
            let tag = format!("obstacles[{i}]");
            if !o.name.is_empty()
                && (e.reason.ends_with(&tag)
                    || e.reason.contains(&format!("{tag} "))
                    || e.field.starts_with(&tag))
            {
                e.reason.push_str(&format!(" (obstacle \"{}\")", o.name));
            }
        }
        e
    }

    /// Parse a scene from TOML text (schema errors name the field's path,
    /// [`crate::toml_de`]).
    pub fn from_toml_str(text: &str) -> Result<Scene, SceneError> {
        crate::toml_de::from_str(text).map_err(SceneError::Parse)
    }

    /// Validate and build the planning problem.
    pub fn problem(&self) -> Result<PlanningProblem, SceneError> {
        let r = &self.robot;
        finite2("robot.start", &r.start)?;
        finite2("goal", &self.goal)?;
        if !r.heading_deg.is_finite() {
            return Err(invalid("robot.heading_deg", "must be finite"));
        }
        let pose = Pose::new(r.start[0], r.start[1], r.heading_deg.to_radians());
        let capture = Pose::new(
            r.capture.unwrap_or(r.start)[0],
            r.capture.unwrap_or(r.start)[1],
            r.capture_heading_deg.unwrap_or(r.heading_deg).to_radians(),
        );
        let robot = RobotModel {
            width: r.width,
            speed: r.speed,
            observation_time: r.observation_time,
            margin: r.margin,
            turn_rate_deg: r.turn_rate_deg,
        };

        // Features, defined inline in the gaps.
        let mut features: Vec<Feature> = Vec::new();
        let mut gaps = Vec::new();
        for (gi, g) in self.gaps.iter().enumerate() {
            if g.features.len() != 2 {
                return Err(invalid(
                    format!("gaps[{gi}].features"),
                    format!(
                        "a gap is bounded by exactly two features, found {}",
                        g.features.len()
                    ),
                ));
            }
            for (fi, f) in g.features.iter().enumerate() {
                let path = format!("gaps[{gi}].features[{fi}]");
                if f.hypotheses.is_empty() {
                    continue;
                }
                let mut hyps = Vec::new();
                for (hi, h) in f.hypotheses.iter().enumerate() {
                    let hp = format!("{path}.hypotheses[{hi}]");
                    if !(h.weight.is_finite() && (0.0..=1.0).contains(&h.weight)) {
                        return Err(invalid(format!("{hp}.weight"), "must be in [0, 1]"));
                    }
                    finite2(&format!("{hp}.mean"), &h.mean)?;
                    let cov = match (h.cov, h.sigma) {
                        (Some(_), Some(_)) => {
                            return Err(invalid(hp, "give either `cov` or `sigma`, not both"))
                        }
                        (None, None) => {
                            return Err(invalid(format!("{hp}.cov"), "missing (or give `sigma`)"))
                        }
                        (None, Some(s)) => {
                            if !(s > 0.0 && s.is_finite()) {
                                return Err(invalid(
                                    format!("{hp}.sigma"),
                                    "must be a positive number of metres",
                                ));
                            }
                            Matrix2::identity() * s * s
                        }
                        (Some(c), None) => Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]),
                    };
                    let g2 = Gaussian2::new(v2(&h.mean), cov);
                    if !g2.is_spd() {
                        return Err(invalid(
                            format!("{hp}.cov"),
                            "must be symmetric positive definite",
                        ));
                    }
                    hyps.push(Hypothesis {
                        weight: h.weight,
                        position: g2,
                    });
                }
                let sum: f64 = hyps.iter().map(|h| h.weight).sum();
                if (sum - 1.0).abs() > 1e-6 {
                    return Err(invalid(
                        format!("{path}.hypotheses"),
                        format!("weights must sum to 1 (they sum to {sum})"),
                    ));
                }
                if features.iter().any(|x| x.id == f.id) {
                    return Err(invalid(
                        format!("{path}.hypotheses"),
                        format!(
                            "feature {} already has hypotheses under another gap; give only its id here",
                            f.id
                        ),
                    ));
                }
                features.push(Feature {
                    id: f.id,
                    hypotheses: hyps,
                    p_none: f.p_none,
                });
            }
        }
        for (gi, g) in self.gaps.iter().enumerate() {
            for (fi, f) in g.features.iter().enumerate() {
                if !features.iter().any(|x| x.id == f.id) {
                    return Err(invalid(
                        format!("gaps[{gi}].features[{fi}].hypotheses"),
                        format!("feature {} has no hypotheses in any gap", f.id),
                    ));
                }
            }
            for (k, p) in g.route.iter().enumerate() {
                finite2(&format!("gaps[{gi}].route[{k}]"), p)?;
            }
            gaps.push(Gap {
                name: if g.name.is_empty() {
                    format!("gap {gi}")
                } else {
                    g.name.clone()
                },
                features: [g.features[0].id, g.features[1].id],
                route: g.route.iter().map(v2).collect(),
            });
        }

        let detour = match (&self.detour.route, self.detour.cost) {
            (Some(r), None) => {
                for (k, p) in r.iter().enumerate() {
                    finite2(&format!("detour.route[{k}]"), p)?;
                }
                Detour::Route(r.iter().map(v2).collect())
            }
            (None, Some(c)) => Detour::Cost(c),
            (Some(_), Some(_)) => {
                return Err(invalid("detour", "give either `route` or `cost`, not both"))
            }
            (None, None) => return Err(invalid("detour", "needs `route` or `cost`")),
        };

        let obstacles: Vec<Obstacle> = self
            .obstacles
            .iter()
            .map(|o| Obstacle::polygon(o.polygon.iter().map(v2).collect()))
            .collect();

        let vp = &self.viewpoints;
        finite2("viewpoints.x", &vp.x)?;
        finite2("viewpoints.y", &vp.y)?;
        if vp.x[1] < vp.x[0] {
            return Err(invalid(
                "viewpoints.x",
                "must be [min, max] with min <= max",
            ));
        }
        if vp.y[1] < vp.y[0] {
            return Err(invalid(
                "viewpoints.y",
                "must be [min, max] with min <= max",
            ));
        }
        if !(vp.spacing > 0.0 && vp.spacing.is_finite()) {
            return Err(invalid(
                "viewpoints.spacing",
                "must be a positive number of metres",
            ));
        }
        let count =
            ((vp.x[1] - vp.x[0]) / vp.spacing + 1.0) * ((vp.y[1] - vp.y[0]) / vp.spacing + 1.0);
        if count > 200_000.0 {
            return Err(invalid(
                "viewpoints.spacing",
                format!("the lattice would have {count:.0} points; at most 200000"),
            ));
        }
        let clearance = vp.clearance.unwrap_or(r.width / 2.0 + r.margin);
        if !(clearance >= 0.0 && clearance.is_finite()) {
            return Err(invalid(
                "viewpoints.clearance",
                "must be a non-negative number of metres",
            ));
        }
        let viewpoints = PlanningProblem::lattice(
            (vp.x[0], vp.x[1]),
            (vp.y[0], vp.y[1]),
            vp.spacing,
            &obstacles,
            clearance,
        );
        if viewpoints.is_empty() {
            return Err(invalid(
                "viewpoints",
                "the lattice has no point clear of obstacles",
            ));
        }

        let problem = PlanningProblem {
            pose,
            capture,
            goal: v2(&self.goal),
            robot,
            rig: self.rig,
            segment: (self.segment.bottom, self.segment.top),
            features,
            gaps,
            detour,
            obstacles,
            viewpoints,
            max_observations: self.max_observations,
        };
        problem.validate().map_err(|e| self.name_obstacle(e))?;
        Ok(problem)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = include_str!("../../scenes/wide.toml");

    fn err_of(text: &str) -> String {
        match Scene::from_toml_str(text).and_then(|s| s.problem()) {
            Ok(_) => panic!("accepted a bad scene"),
            Err(e) => e.to_string(),
        }
    }

    /// A bad value inside a value that spans lines is reported with its
    /// field's path (the TOML parser's own message shows only the line it
    /// is on; a case the scene fuzzer found).
    #[test]
    fn errors_inside_multi_line_values_name_the_field() {
        let text = GOOD.replacen("polygon = [", "polygon = [\n  [1.0, \"x\"],", 1);
        let e = err_of(&text);
        assert!(e.starts_with("obstacles[0].polygon[0][1]: "), "{e}");
        let e = err_of(&GOOD.replacen("spacing", "spacing_m", 1));
        assert!(e.starts_with("viewpoints.spacing_m: unknown field"), "{e}");
    }

    #[test]
    fn reference_scenes_load() {
        for (name, text) in [
            ("wide", GOOD),
            ("narrow", include_str!("../../scenes/narrow.toml")),
            ("undecided", include_str!("../../scenes/undecided.toml")),
            ("fig9", include_str!("../../scenes/fig9.toml")),
            ("fig11", include_str!("../../scenes/fig11.toml")),
            ("walls", include_str!("../../scenes/walls.toml")),
        ] {
            let s = Scene::from_toml_str(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            let p = s.problem().unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(!p.viewpoints.is_empty(), "{name}");
        }
        let p = Scene::from_toml_str(include_str!("../../scenes/fig11.toml"))
            .unwrap()
            .problem()
            .unwrap();
        assert!(p.viewpoints.len() >= 1000, "{}", p.viewpoints.len());
        assert_eq!(p.gaps.len(), 2);
        assert_eq!(p.features.iter().filter(|f| f.is_ambiguous()).count(), 3);
        assert!(p.max_observations <= 3);
    }

    #[test]
    fn weight_out_of_range_names_the_field() {
        let bad = GOOD.replacen("weight = 1.0", "weight = 1.5", 1);
        let e = err_of(&bad);
        assert!(
            e.starts_with("gaps[0].features[0].hypotheses[0].weight: must be in [0, 1]"),
            "{e}"
        );
    }

    #[test]
    fn weights_not_summing_to_one_name_the_mixture() {
        let bad = GOOD.replacen("weight = 1.0", "weight = 0.5", 2);
        let e = err_of(&bad);
        assert!(
            e.starts_with("gaps[0].features[0].hypotheses: weights must sum to 1"),
            "{e}"
        );
    }

    #[test]
    fn bad_covariance_names_the_field() {
        let bad = GOOD.replacen("sigma = 0.03", "cov = [[0.01, 0.02], [0.02, 0.01]]", 1);
        let e = err_of(&bad);
        assert!(
            e.contains("hypotheses[0].cov: must be symmetric positive definite"),
            "{e}"
        );
    }

    #[test]
    fn unknown_field_is_rejected_by_name() {
        let bad = GOOD.replacen("[robot]\n", "[robot]\nwheels = 4\n", 1);
        let e = err_of(&bad);
        assert!(e.contains("wheels"), "{e}");
    }

    #[test]
    fn negative_speed_names_the_field() {
        let bad = GOOD.replacen("speed = 0.4", "speed = -1.0", 1);
        assert!(err_of(&bad).starts_with("robot.speed:"), "{}", err_of(&bad));
    }

    #[test]
    fn detour_needs_route_or_cost() {
        let bad = GOOD.replacen("cost = 40.0", "", 1);
        assert!(
            err_of(&bad).starts_with("detour: needs"),
            "{}",
            err_of(&bad)
        );
    }

    #[test]
    fn gap_with_unknown_feature_is_rejected() {
        let bad = GOOD.replacen("id = 2", "id = 1", 1);
        let e = err_of(&bad);
        assert!(e.contains("gaps[0].features"), "{e}");
    }

    #[test]
    fn zero_spacing_names_the_field() {
        let bad = GOOD.replacen("spacing = 0.25", "spacing = 0.0", 1);
        assert!(
            err_of(&bad).starts_with("viewpoints.spacing:"),
            "{}",
            err_of(&bad)
        );
    }

    #[test]
    fn missing_field_is_named() {
        let bad = GOOD.replacen("max_observations = 2\n", "", 1);
        assert!(
            err_of(&bad).contains("max_observations"),
            "{}",
            err_of(&bad)
        );
    }

    #[test]
    fn start_inside_an_obstacle_names_the_field_and_the_obstacle() {
        let bad = GOOD.replacen("start = [0.0, 0.0]", "start = [-1.0, 4.5]", 1);
        let e = err_of(&bad);
        assert!(
            e.starts_with("robot.start: inside obstacles[0] (obstacle \"left\")"),
            "{e}"
        );
        let near = GOOD.replacen("start = [0.0, 0.0]", "start = [-1.0, 3.8]", 1);
        let e = err_of(&near);
        assert!(e.starts_with("robot.start: within 0.275 m"), "{e}");
        assert!(e.contains("obstacles[0] (obstacle \"left\")"), "{e}");
    }

    #[test]
    fn goal_inside_an_obstacle_or_walled_in_is_refused() {
        let bad = GOOD.replacen("goal = [0.0, 8.0]", "goal = [2.0, 4.5]", 1);
        let e = err_of(&bad);
        assert!(
            e.starts_with("goal: inside obstacles[1] (obstacle \"right\")"),
            "{e}"
        );
    }

    #[test]
    fn an_unreachable_goal_is_refused() {
        // Four walls around the goal: it is cut off.
        let mut cut = GOOD.to_string();
        for (x0, y0, x1, y1) in [
            (-1.0, 7.0, 1.0, 7.1),
            (-1.0, 8.9, 1.0, 9.0),
            (-1.0, 7.0, -0.9, 9.0),
            (0.9, 7.0, 1.0, 9.0),
        ] {
            cut.push_str(&format!(
                "\n[[obstacles]]\nname = \"cage\"\npolygon = [[{x0}, {y0}], [{x1}, {y0}], [{x1}, {y1}], [{x0}, {y1}]]\n"
            ));
        }
        let e = err_of(&cut);
        assert!(e.starts_with("goal: unreachable from robot.start"), "{e}");
    }

    #[test]
    fn a_self_intersecting_polygon_names_the_obstacle() {
        let bad = GOOD.replacen(
            "polygon = [[0.6, 4.0], [3.0, 4.0], [3.0, 5.0], [0.6, 5.0]]",
            "polygon = [[0.6, 4.0], [3.0, 5.0], [3.0, 4.0], [0.6, 5.0]]",
            1,
        );
        let e = err_of(&bad);
        assert!(
            e.starts_with(
                "obstacles[1].polygon: self-intersecting: edges 0 and 2 cross (obstacle \"right\")"
            ),
            "{e}"
        );
    }

    #[test]
    fn a_viewpoint_inside_an_obstacle_is_refused() {
        let mut p = Scene::from_toml_str(GOOD).unwrap().problem().unwrap();
        p.viewpoints.push(nalgebra::Vector2::new(2.0, 4.5));
        let e = p.validate().unwrap_err().to_string();
        let k = p.viewpoints.len() - 1;
        assert!(
            e.starts_with(&format!("viewpoints[{k}]: inside obstacles[1]")),
            "{e}"
        );
    }
}

//! The daemon's reasoning between observations: fuse each observation into
//! the world map ([`crate::fusion`]), find the map features that bound the
//! gaps of the prior map, and plan ([`crate::planner`]).
//!
//! The prior map (what the robot knows before looking, from a scene file):
//! the obstacles' outlines (they occlude views and keep viewpoints out),
//! where each gap's two bounding features are expected, each gap's route,
//! the detour and the candidate viewpoint lattice. Where the features *are*
//! — their mixtures of hypotheses — comes only from observations: a gap's
//! edge is the map feature with the most hypothesis weight within
//! [`EDGE_RADIUS`] of the expected edge.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::fusion::{FusionReport, Observation as FusedObservation, ObservedMixture, WorldMap};
use crate::gauss::Feature;
use crate::geometry::Pose;
use crate::link::Observation;
use crate::planner::{self, Detour, Gap, Plan, PlannerOptions, PlanningProblem, RobotModel};
use crate::rig::Rig;
use crate::visibility;

/// Radius (m) around an expected gap edge within which map hypotheses count
/// for that edge.
pub const EDGE_RADIUS: f64 = 0.45;

/// A gap of the prior map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GapPrior {
    /// Name for plans and figures.
    pub name: String,
    /// Expected positions (m, world frame) of its left and right edges.
    pub edges: [[f64; 2]; 2],
    /// Route through it to the goal (m, world frame).
    pub route: Vec<[f64; 2]>,
}

/// The candidate viewpoint lattice.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewpointLattice {
    /// `[x0, x1]`, metres.
    pub x: [f64; 2],
    /// `[y0, y1]`, metres.
    pub y: [f64; 2],
    /// Spacing, metres.
    pub spacing: f64,
}

/// What the robot knows before looking.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorMap {
    /// Obstacle outlines (world frame, m).
    pub obstacles: Vec<Vec<Vector2<f64>>>,
    /// The gaps.
    pub gaps: Vec<GapPrior>,
    /// The detour route to the goal.
    pub detour: Vec<Vector2<f64>>,
    /// The goal.
    pub goal: Vector2<f64>,
    /// Candidate viewpoints.
    pub viewpoints: ViewpointLattice,
    /// Observations a plan may make ahead.
    pub max_observations: u32,
    /// The robot.
    pub robot: RobotModel,
}

/// Fusion and planning state of the daemon.
pub struct Brain {
    /// The prior map.
    pub prior: PriorMap,
    /// The fused map.
    pub map: WorldMap,
    /// The board's rig (from its `Hello`).
    pub rig: Rig,
    fusion_obstacles: Vec<visibility::Obstacle>,
    planner_obstacles: Vec<planner::Obstacle>,
    /// Planner options.
    pub options: PlannerOptions,
}

/// Why no plan could be made.
#[derive(Clone, Debug, PartialEq)]
pub enum NoPlan {
    /// No gap has both edges in the map: only the detour is known passable.
    NoGapSeen,
    /// The planner refused the problem.
    Problem(String),
}

impl Brain {
    /// A brain with an empty map.
    pub fn new(prior: PriorMap, rig: Rig) -> Self {
        let fusion_obstacles = prior
            .obstacles
            .iter()
            .map(|o| visibility::Obstacle {
                vertices: o.clone(),
                closed: true,
            })
            .collect();
        let planner_obstacles = prior
            .obstacles
            .iter()
            .map(|o| planner::Obstacle { polygon: o.clone() })
            .collect();
        Self {
            prior,
            map: WorldMap::new(),
            rig,
            fusion_obstacles,
            planner_obstacles,
            options: PlannerOptions::default(),
        }
    }

    /// Fuse an observation captured at `pose`.
    pub fn fuse(&mut self, pose: &Pose, obs: &Observation) -> FusionReport {
        let mixtures = obs
            .mixtures
            .iter()
            .filter_map(|m| {
                let mut om =
                    ObservedMixture::from_decoded(m.hypotheses.iter().map(|h| h.decode()))?;
                om.segment = Some(crate::fusion::SegmentGeometry {
                    v_top: m.segment.v_top as f64,
                    v_bottom: m.segment.v_bot as f64,
                    column: m.segment.a() as f64,
                    slope: m.segment.c() as f64,
                    contrast: m.segment.contrast() as f64,
                });
                Some(om)
            })
            .collect();
        let fo = FusedObservation::new(*pose, mixtures);
        self.map.fuse(&fo, &self.rig, &self.fusion_obstacles)
    }

    /// The map feature bounding a gap edge expected at `at`: the one with
    /// the most hypothesis weight within [`EDGE_RADIUS`], ties broken by
    /// the nearest hypothesis. `exclude` is a feature already taken.
    pub fn edge_feature(&self, at: &Vector2<f64>, exclude: Option<u32>) -> Option<&Feature> {
        let mut best: Option<(&Feature, f64, f64)> = None;
        for f in self.map.features() {
            if Some(f.id) == exclude {
                continue;
            }
            let mut mass = 0.0;
            let mut nearest = f64::INFINITY;
            for h in &f.hypotheses {
                let d = (h.position.mean - at).norm();
                if d < EDGE_RADIUS {
                    mass += h.weight;
                    nearest = nearest.min(d);
                }
            }
            if mass <= 0.0 {
                continue;
            }
            let better = match best {
                None => true,
                Some((_, m, n)) => mass > m + 1e-9 || ((mass - m).abs() <= 1e-9 && nearest < n),
            };
            if better {
                best = Some((f, mass, nearest));
            }
        }
        best.map(|b| b.0)
    }

    /// The planning problem from the robot at `pose`, and the names of the
    /// gaps left out because an edge is not in the map.
    pub fn problem(&self, pose: &Pose) -> Result<(PlanningProblem, Vec<String>), NoPlan> {
        let mut features: Vec<Feature> = Vec::new();
        let mut gaps = Vec::new();
        let mut unseen = Vec::new();
        for g in &self.prior.gaps {
            let a = Vector2::new(g.edges[0][0], g.edges[0][1]);
            let b = Vector2::new(g.edges[1][0], g.edges[1][1]);
            let fa = self.edge_feature(&a, None).cloned();
            let fb = fa
                .as_ref()
                .and_then(|fa| self.edge_feature(&b, Some(fa.id)).cloned());
            let (Some(fa), Some(fb)) = (fa, fb) else {
                unseen.push(g.name.clone());
                continue;
            };
            for f in [&fa, &fb] {
                if !features.iter().any(|x| x.id == f.id) {
                    features.push(f.clone());
                }
            }
            gaps.push(Gap {
                name: g.name.clone(),
                features: [fa.id, fb.id],
                route: g.route.iter().map(|p| Vector2::new(p[0], p[1])).collect(),
            });
        }
        if gaps.is_empty() {
            return Err(NoPlan::NoGapSeen);
        }
        let l = &self.prior.viewpoints;
        let viewpoints = PlanningProblem::lattice(
            (l.x[0], l.x[1]),
            (l.y[0].max(pose.y), l.y[1]),
            l.spacing,
            &self.planner_obstacles,
            self.prior.robot.width / 2.0,
        );
        let mut p = PlanningProblem::from_map(
            *pose,
            features,
            gaps,
            Detour::Route(self.prior.detour.clone()),
            self.prior.robot,
            self.rig,
            viewpoints,
            self.prior.max_observations,
        )
        .map_err(|e| NoPlan::Problem(e.to_string()))?;
        p.goal = self.prior.goal;
        p.obstacles = self.planner_obstacles.clone();
        p.validate().map_err(|e| NoPlan::Problem(e.to_string()))?;
        Ok((p, unseen))
    }

    /// Plan from `pose`.
    pub fn plan(&self, pose: &Pose) -> Result<(PlanningProblem, Plan, Vec<String>), NoPlan> {
        let (problem, unseen) = self.problem(pose)?;
        let plan = planner::plan(&problem, &self.options);
        Ok((problem, plan, unseen))
    }
}

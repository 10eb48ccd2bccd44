//! The daemon's reasoning between observations: fuse each observation into
//! the world map ([`glance_model::fusion`]), find the map features that
//! bound the gaps of the prior map, and plan ([`glance_planner`]). It sees
//! only model types: what the link received is converted at the crate
//! boundary ([`crate::wire::observation`]).
//!
//! The prior map (what the robot knows before looking, from a scene file):
//! the obstacles' outlines (they occlude views and keep viewpoints out),
//! where each gap's two bounding features are expected, each gap's route,
//! the detour and the candidate viewpoint lattice. Where the features *are*
//! — their mixtures of hypotheses — comes only from observations.
//!
//! Association of a gap edge ([`Brain::edge_feature`]): the prior map says
//! where an edge is expected, as a Gaussian `N(at, Σ_p)` ([`edge_prior`]):
//! [`EDGE_SIGMA_ALONG`] along the line between the gap's two expected
//! edges (the prior outlines say where an obstacle ends across the gap, and
//! an error there changes the width one for one) and [`EDGE_SIGMA_ACROSS`]
//! perpendicular to it (which corner of an obstacle's end face is the
//! silhouette depends on the viewpoint). A map hypothesis `h` can be that
//! edge when its Mahalanobis distance `(μ_h − at)ᵀ (Σ_h + Σ_p)⁻¹ (μ_h − at)`
//! is inside the χ²(2, 0.99) gate (9.21, the fusion gate of model.md §4). The edge is the feature whose
//! nearest hypothesis of weight at least [`EDGE_MIN_WEIGHT`] is nearest in
//! that distance. The planner gets that feature restricted to its
//! hypotheses inside the gate, weights renormalised: a hypothesis that puts
//! the edge outside the gate (typically a false match landing in open floor
//! metres in front of the gap) contradicts the prior map's obstacle
//! outlines and cannot bound the gap. The gate only selects; it never moves
//! a hypothesis or changes the relative weights of those it keeps, so the
//! widths the planner sees are the observed ones. The map itself keeps
//! every hypothesis (fusion and refutation work on all of them).
//!
//! A gap's two edges are chosen together among the features that gate
//! ([`pair`]: the pair's place and its shape), and the planner gets them
//! with their relative covariances (model.md §4.1, §4.9).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use glance_model::fusion::{FusionReport, Observation, WorldMap};
use glance_model::gauss::{Feature, Gaussian2, Hypothesis, CHI2_2_99};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::visibility::Obstacle;
use glance_planner::{Detour, Gap, Plan, PlannerOptions, PlanningProblem, RobotModel};

/// Standard deviation (m) of where the prior map expects a gap edge, along
/// the line through the gap's two expected edges: with the χ²(2, 0.99)
/// gate a precise hypothesis is accepted up to 0.15 m off in that direction.
pub const EDGE_SIGMA_ALONG: f64 = 0.05;

/// Standard deviation (m) of where the prior map expects a gap edge,
/// perpendicular to the gap line (0.46 m gate for a precise hypothesis).
pub const EDGE_SIGMA_ACROSS: f64 = 0.15;

/// Smallest weight of the hypothesis that makes a feature a gap edge's
/// candidate (a feature whose only in-gate hypotheses are unlikely false
/// matches is not the edge).
pub const EDGE_MIN_WEIGHT: f64 = 0.2;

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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PriorMap {
    /// Obstacle outlines (closed polygons, world frame, m).
    pub obstacles: Vec<Obstacle>,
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
    /// Planner options.
    pub options: PlannerOptions,
    /// Plan with the prior map's expected edge ([`edge_prior`], one
    /// hypothesis) where no map feature bounds a gap yet, so that looking
    /// at a gap not seen so far is a choice of the plan (and so is not
    /// looking at all). Off: such gaps are left out of the problem.
    pub plan_unseen: bool,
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
        Self {
            prior,
            map: WorldMap::new(),
            rig,
            options: PlannerOptions::default(),
            plan_unseen: false,
        }
    }

    /// Fuse an observation (its capture pose is in it).
    pub fn fuse(&mut self, obs: &Observation) -> FusionReport {
        self.map.fuse(obs, &self.rig, &self.prior.obstacles)
    }

    /// The map feature bounding edge `side` (0 or 1) of `gap`, restricted
    /// to its hypotheses inside the gate (module docs): among the features
    /// with a hypothesis of weight at least [`EDGE_MIN_WEIGHT`] inside the
    /// χ²(2, 0.99) gate of [`edge_prior`], the one whose such hypothesis is
    /// nearest in Mahalanobis distance. `exclude` is a feature already
    /// taken (the gap's other edge). `None` when no feature passes.
    pub fn edge_feature(
        &self,
        gap: &GapPrior,
        side: usize,
        exclude: Option<u32>,
    ) -> Option<Feature> {
        edge_feature(self.map.features(), &edge_prior(gap, side), exclude)
    }

    /// The planning problem from the robot at `pose`, and the names of the
    /// gaps left out because an edge is not in the map.
    pub fn problem(&self, pose: &Pose) -> Result<(PlanningProblem, Vec<String>), NoPlan> {
        let mut features: Vec<Feature> = Vec::new();
        let mut gaps = Vec::new();
        let mut unseen = Vec::new();
        for g in &self.prior.gaps {
            let [fa, fb] = pair::gap_edges(&self.map, g);
            let (fa, fb) = match (fa, fb) {
                (Some(fa), Some(fb)) => (fa, fb),
                // Both edges from the prior map: a width from one observed
                // edge and one expected edge mixes a world-frame observation
                // (its capture pose's error in it) with the prior's place.
                _ if self.plan_unseen => {
                    unseen.push(g.name.clone());
                    let gi = gaps.len() + unseen.len();
                    let expected = |side: usize| Feature {
                        // Out of the map's range of ids (it counts up from 0).
                        id: u32::MAX - 2 * gi as u32 - side as u32,
                        hypotheses: vec![Hypothesis {
                            weight: 1.0,
                            position: edge_prior(g, side),
                        }],
                        p_none: 0.0,
                    };
                    (expected(0), expected(1))
                }
                _ => {
                    unseen.push(g.name.clone());
                    continue;
                }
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
            &self.prior.obstacles,
            self.prior.robot.clearance(),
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
        p.obstacles = self.prior.obstacles.clone();
        p.validate().map_err(|e| NoPlan::Problem(e.to_string()))?;
        Ok((p, unseen))
    }

    /// Plan from `pose`.
    pub fn plan(&self, pose: &Pose) -> Result<(PlanningProblem, Plan, Vec<String>), NoPlan> {
        let (problem, unseen) = self.problem(pose)?;
        let plan = glance_planner::plan(&problem, &self.options);
        Ok((problem, plan, unseen))
    }
}

/// Where the prior map expects edge `side` (0 or 1) of `gap` (world frame,
/// m and m²): mean at the expected edge, covariance
/// `σ_along² u uᵀ + σ_across² n nᵀ` with `u` the unit vector between the
/// two expected edges and `n ⟂ u` (isotropic [`EDGE_SIGMA_ACROSS`] when the
/// two coincide).
pub fn edge_prior(gap: &GapPrior, side: usize) -> Gaussian2 {
    let e = |i: usize| Vector2::new(gap.edges[i][0], gap.edges[i][1]);
    let at = e(side.min(1));
    let d = e(1) - e(0);
    let n = d.norm();
    if n.is_nan() || n <= 1e-9 {
        return Gaussian2::isotropic(at, EDGE_SIGMA_ACROSS);
    }
    let u = d / n;
    let v = Vector2::new(-u.y, u.x);
    let cov = u * u.transpose() * EDGE_SIGMA_ALONG.powi(2)
        + v * v.transpose() * EDGE_SIGMA_ACROSS.powi(2);
    Gaussian2::new(at, cov)
}

/// Squared Mahalanobis distance (dimensionless) of a hypothesis from the
/// expected edge `prior`.
fn edge_distance2(h: &Gaussian2, prior: &Gaussian2) -> f64 {
    h.mahalanobis2(prior)
}

/// [`Brain::edge_feature`] over any set of features, for an edge expected
/// as `prior` ([`edge_prior`]).
pub fn edge_feature<'a>(
    features: impl Iterator<Item = &'a Feature>,
    at: &Gaussian2,
    exclude: Option<u32>,
) -> Option<Feature> {
    let mut best: Option<(&Feature, f64)> = None;
    for f in features {
        if Some(f.id) == exclude {
            continue;
        }
        let nearest = f
            .hypotheses
            .iter()
            .filter(|h| h.weight >= EDGE_MIN_WEIGHT)
            .map(|h| edge_distance2(&h.position, at))
            .filter(|d2| *d2 <= CHI2_2_99)
            .fold(f64::INFINITY, f64::min);
        if nearest.is_finite() && best.is_none_or(|(_, b)| nearest < b) {
            best = Some((f, nearest));
        }
    }
    let (f, _) = best?;
    let mut kept = f.clone();
    kept.hypotheses
        .retain(|h| edge_distance2(&h.position, at) <= CHI2_2_99);
    let sum: f64 = kept.hypotheses.iter().map(|h| h.weight).sum();
    if sum.is_nan() || sum <= 0.0 {
        return None;
    }
    for h in &mut kept.hypotheses {
        h.weight /= sum;
    }
    Some(kept)
}

pub mod pair;

#[cfg(test)]
mod hostile;
#[cfg(test)]
mod tests {
    use super::*;
    use glance_model::gauss::Hypothesis;
    use nalgebra::Matrix2;

    fn hyp(w: f64, x: f64, y: f64, sx: f64, sy: f64) -> Hypothesis {
        Hypothesis {
            weight: w,
            position: Gaussian2::new(Vector2::new(x, y), Matrix2::new(sx * sx, 0.0, 0.0, sy * sy)),
        }
    }

    fn feature(id: u32, hyps: Vec<Hypothesis>) -> Feature {
        Feature {
            id,
            hypotheses: hyps,
            p_none: 0.0,
        }
    }

    fn gap(a: [f64; 2], b: [f64; 2]) -> GapPrior {
        GapPrior {
            name: "g".into(),
            edges: [a, b],
            route: vec![[0.0, 9.0]],
        }
    }

    #[test]
    fn edge_prior_is_tight_along_the_gap_line() {
        let g = gap([0.0, 5.0], [0.6, 5.0]);
        let p = edge_prior(&g, 1);
        assert_eq!(p.mean, Vector2::new(0.6, 5.0));
        assert!((p.cov[(0, 0)] - EDGE_SIGMA_ALONG.powi(2)).abs() < 1e-15);
        assert!((p.cov[(1, 1)] - EDGE_SIGMA_ACROSS.powi(2)).abs() < 1e-15);
        assert!(p.cov[(0, 1)].abs() < 1e-15);
        // A gap line along y swaps the axes.
        let p = edge_prior(&gap([0.0, 5.0], [0.0, 6.0]), 0);
        assert!((p.cov[(1, 1)] - EDGE_SIGMA_ALONG.powi(2)).abs() < 1e-15);
    }

    #[test]
    fn nearest_in_mahalanobis_distance_wins_over_mass_and_metres() {
        // The demo's case: the edge is expected at the front corner of an
        // end face; the back corner (0.06 m behind, the silhouette) and a
        // shelf bar's edge (0.05 m along the gap line, inside the gap's
        // obstacle) are both observed. The back corner is the edge: an
        // error along the gap line is a width error.
        let g = gap([0.21, 5.0], [0.79, 5.0]);
        let fs = [
            feature(1, vec![hyp(1.0, 0.84, 5.0, 0.004, 0.004)]),
            feature(2, vec![hyp(1.0, 0.79, 5.06, 0.004, 0.004)]),
            feature(3, vec![hyp(1.0, 0.21, 5.1, 0.003, 0.09)]),
        ];
        let e = edge_feature(fs.iter(), &edge_prior(&g, 1), None).unwrap();
        assert_eq!(e.id, 2);
        let e = edge_feature(fs.iter(), &edge_prior(&g, 1), Some(2)).unwrap();
        assert_eq!(e.id, 1);
        // More mass does not win: feature 4 has all its weight in the gate,
        // but 0.1 m off along the gap line.
        let fs = [
            feature(4, vec![hyp(1.0, 0.31, 5.0, 0.003, 0.09)]),
            feature(
                5,
                vec![
                    hyp(0.4, 0.21, 5.05, 0.003, 0.09),
                    hyp(0.6, 0.1, 2.0, 0.002, 0.01),
                ],
            ),
        ];
        let e = edge_feature(fs.iter(), &edge_prior(&g, 0), None).unwrap();
        assert_eq!(e.id, 5);
    }

    #[test]
    fn out_of_gate_hypotheses_are_dropped_and_the_rest_renormalised() {
        // A true corner (0.6 of the weight) and two false matches: one in
        // open floor 3 m in front, one 0.1 m off (inside the gate).
        let fs = [feature(
            7,
            vec![
                hyp(0.3, 0.6, 5.0, 0.003, 0.1),
                hyp(0.5, 0.4, 2.0, 0.002, 0.02),
                hyp(0.2, 0.7, 5.0, 0.003, 0.1),
            ],
        )];
        let g = gap([0.0, 5.0], [0.6, 5.0]);
        let e = edge_feature(fs.iter(), &edge_prior(&g, 1), None).unwrap();
        assert_eq!(e.hypotheses.len(), 2);
        assert!((e.hypotheses[0].weight - 0.6).abs() < 1e-12);
        assert!((e.hypotheses[1].weight - 0.4).abs() < 1e-12);
        assert!(e.hypotheses.iter().all(|h| h.position.mean.y > 4.0));
    }

    #[test]
    fn gate_and_minimum_weight_reject() {
        let at = edge_prior(&gap([0.0, 5.0], [0.0, 6.0]), 0);
        // 1 m away with small covariances: outside the gate.
        let far = [feature(1, vec![hyp(1.0, 1.0, 5.0, 0.01, 0.1)])];
        assert!(edge_feature(far.iter(), &at, None).is_none());
        // In the gate, but only as an unlikely hypothesis.
        let weak = [feature(
            2,
            vec![
                hyp(0.1, 0.0, 5.0, 0.01, 0.1),
                hyp(0.9, 0.3, 1.0, 0.01, 0.02),
            ],
        )];
        assert!(edge_feature(weak.iter(), &at, None).is_none());
        // The gate radius across the gap line for a precise hypothesis:
        // sqrt(9.21) σ_across = 0.455 m.
        let r = (CHI2_2_99).sqrt() * EDGE_SIGMA_ACROSS;
        let inside = [feature(3, vec![hyp(1.0, r - 0.01, 5.0, 1e-4, 1e-4)])];
        let outside = [feature(3, vec![hyp(1.0, r + 0.01, 5.0, 1e-4, 1e-4)])];
        assert!(edge_feature(inside.iter(), &at, None).is_some());
        assert!(edge_feature(outside.iter(), &at, None).is_none());
    }
}

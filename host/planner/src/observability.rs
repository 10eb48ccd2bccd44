//! The seam between the planner and the visibility/disambiguation models:
//! whether a point is seen from a pose (field of view, range, occlusion)
//! and whether a viewpoint resolves a feature's ambiguity (model.md §5).
//!
//! [`Observability`] is the seam; [`ModelObservability`] plugs in the full
//! models of `glance-model` ([`glance_model::visibility`],
//! [`glance_model::disambiguation`]) and is what [`crate::plan`] uses;
//! [`MinimalObservability`] is the planner's own, simpler closed form. The
//! dependency runs one way: the planner knows the models, the models know
//! nothing of the planner.

use nalgebra::{Matrix2, Vector2};

use glance_model::disambiguation::DisambiguationModel;
use glance_model::gauss::{Feature, Gaussian2, CHI2_2_99};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::visibility::{is_visible, Obstacle};

use crate::problem::PlanningProblem;

/// What the planner needs from the visibility and disambiguation models
/// (`Sync`: the parallel search asks from several threads).
pub trait Observability: Sync {
    /// Whether the world point `p` (m) is seen by the rig at `pose`: in the
    /// field of view, in range, not occluded.
    fn visible(&self, pose: &Pose, p: &Vector2<f64>) -> bool;

    /// Whether an observation from `pose` resolves the ambiguity of
    /// `feature` (model.md §5): every hypothesis taken as the true one in turn,
    /// a repeated false match could not be confused with the others.
    fn resolves(&self, pose: &Pose, feature: &Feature) -> bool;
}

/// The planner's own visibility and disambiguation predicate, enough to
/// plan with until the full models are plugged in.
///
/// * Visible: range within `[min_range, max_range]` of the rig, bearing
///   within the half field of view, the sight line not crossing an obstacle
///   (crossings within 2 cm of the point are its own corner).
/// * Resolves (model.md §5, closed form): for each hypothesis `T` and each other
///   hypothesis `F`, a repeated false match lies on the ray from the new
///   left or right optical centre through `T`. On each ray the minimum over
///   positions of the Mahalanobis distance to `F` is found in closed form
///   for the covariance predicted at `T`, then once more with the
///   covariance predicted at that closest point, the position restricted to
///   the rig's depth range. The ambiguity is resolved when the minimum
///   exceeds χ²(2, 0.99) for every pair and every hypothesis is visible.
pub struct MinimalObservability<'a> {
    /// The rig.
    pub rig: &'a Rig,
    /// Occluders.
    pub obstacles: &'a [Obstacle],
    /// Segment heights (m) for the covariance prediction.
    pub segment: (f64, f64),
}

impl<'a> MinimalObservability<'a> {
    /// For a planning problem: its rig, obstacles and segment heights.
    pub fn for_problem(problem: &'a PlanningProblem) -> Self {
        Self {
            rig: &problem.rig,
            obstacles: &problem.obstacles,
            segment: problem.segment,
        }
    }
}

impl Observability for MinimalObservability<'_> {
    fn visible(&self, pose: &Pose, p: &Vector2<f64>) -> bool {
        let c = pose.world_to_camera(p);
        if c.y <= 0.0 {
            return false;
        }
        let range = c.y;
        if range > self.rig.max_range() || range < self.rig.min_range() {
            return false;
        }
        if c.x.atan2(c.y).abs() > self.rig.half_fov() {
            return false;
        }
        let from = pose.position();
        !self
            .obstacles
            .iter()
            .any(|o| o.blocks_within(&from, p, 0.02))
    }

    fn resolves(&self, pose: &Pose, feature: &Feature) -> bool {
        let hs = &feature.hypotheses;
        if hs.len() < 2 {
            return true;
        }
        if hs.iter().any(|h| !self.visible(pose, &h.position.mean)) {
            return false;
        }
        let b = self.rig.baseline / 2.0;
        let cams = [
            pose.camera_to_world(&Vector2::new(-b, 0.0)),
            pose.camera_to_world(&Vector2::new(b, 0.0)),
        ];
        for (i, t) in hs.iter().enumerate() {
            for (j, f) in hs.iter().enumerate() {
                if i == j {
                    continue;
                }
                for c in &cams {
                    if self.min_ray_mahalanobis(pose, c, &t.position.mean, &f.position) <= CHI2_2_99
                    {
                        return false;
                    }
                }
            }
        }
        true
    }
}

impl MinimalObservability<'_> {
    /// Minimum over points `F'` on the ray from optical centre `c` through
    /// `t` (within the depth range) of the Mahalanobis distance between `F'`
    /// (covariance predicted from `pose`) and `f`.
    fn min_ray_mahalanobis(
        &self,
        pose: &Pose,
        c: &Vector2<f64>,
        t: &Vector2<f64>,
        f: &Gaussian2,
    ) -> f64 {
        let dir = t - c;
        let n = dir.norm();
        if n <= 0.0 {
            return 0.0;
        }
        let dir = dir / n;
        // Depth along the optical axis of a point c + s·dir.
        let axis = Vector2::new(pose.theta.cos(), pose.theta.sin());
        let cosang = dir.dot(&axis).max(1e-6);
        let s_lo = self.rig.min_range() / cosang;
        let s_hi = self.rig.max_range() / cosang;
        let (zb, zt) = self.segment;
        let cov_at = |p: &Vector2<f64>| -> Matrix2<f64> {
            self.rig
                .predict_world(pose, p, zb, zt)
                .map(|g| g.cov)
                .unwrap_or_else(|| Matrix2::identity() * 1e-6)
        };
        let mut s = n;
        let mut best = f64::INFINITY;
        for _ in 0..2 {
            let p = c + dir * s;
            let m = match (f.cov + cov_at(&p)).try_inverse() {
                Some(m) => m,
                None => return 0.0,
            };
            // Minimise (c + s d − μ_F)ᵀ M (c + s d − μ_F) over s.
            let q = c - f.mean;
            let a = (dir.transpose() * m * dir)[(0, 0)];
            let bq = (dir.transpose() * m * q)[(0, 0)];
            s = if a > 0.0 { -bq / a } else { n };
            s = s.clamp(s_lo, s_hi);
            let r = c + dir * s - f.mean;
            best = (r.transpose() * m * r)[(0, 0)];
        }
        best
    }
}

/// The full visibility ([`glance_model::visibility`]) and disambiguation
/// ([`glance_model::disambiguation`]) models behind the planner's
/// [`Observability`] seam: plan with
/// `plan_with(&problem, &ModelObservability::for_problem(&problem), &options)`.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelObservability {
    /// The check (rig, segment heights, threshold).
    pub model: DisambiguationModel,
    /// Occluders, world frame.
    pub obstacles: Vec<Obstacle>,
}

impl ModelObservability {
    /// The check `model` among `obstacles` (world frame).
    pub fn new(model: DisambiguationModel, obstacles: &[Obstacle]) -> Self {
        Self {
            model,
            obstacles: obstacles.to_vec(),
        }
    }

    /// For a planning problem: its rig, segment heights and obstacles.
    pub fn for_problem(problem: &PlanningProblem) -> Self {
        Self::new(
            DisambiguationModel::with_heights(problem.rig, problem.segment),
            &problem.obstacles,
        )
    }
}

impl Observability for ModelObservability {
    fn visible(&self, pose: &Pose, p: &Vector2<f64>) -> bool {
        is_visible(&self.model.rig, pose, p, &self.obstacles)
    }

    /// An unambiguous feature has nothing to resolve (true, as the trait
    /// asks); otherwise [`DisambiguationModel::resolves`].
    fn resolves(&self, pose: &Pose, feature: &Feature) -> bool {
        feature.hypotheses.len() < 2 || self.model.resolves(pose, feature, &self.obstacles)
    }
}

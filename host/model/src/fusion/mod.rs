//! The world map of features and its Bayesian update by observations
//! (model.md §4). See `docs/fusion.md` for the model in prose.
//!
//! This module owns [`WorldMap`] (world-frame features, each a mixture of
//! hypotheses), the [`Observation`] it consumes (camera-frame mixtures of one
//! capture plus the capture pose), and the update rule [`WorldMap::fuse`]:
//!
//! 1. **Transform** each observed hypothesis to the world frame with the
//!    capture pose ([`Observation::to_world`]).
//! 2. **Gate**: an observed hypothesis `j` and a map hypothesis `i` may be the
//!    same point when `d_m = (μ_i − ν_j)ᵀ (Σ_i + S_j)⁻¹ (μ_i − ν_j) <` the
//!    χ²(2) 0.99 quantile [`CHI2_2_99`] = 9.21.
//! 3. **Associate** each observed mixture with at most one feature and each
//!    feature with at most one mixture: greedily by decreasing evidence
//!    `Σ_{gated (i,j)} w_i v_j N(μ_i − ν_j; 0, Σ_i + S_j)`.
//! 4. **Fuse** an associated pair by the product of the two mixtures (Bayes
//!    with a flat prior): every gated pair `(i, j)` becomes a hypothesis with
//!    the information-form fused Gaussian ([`fuse_gaussians`]) and weight
//!    `∝ w_i v_j N(μ_i − ν_j; 0, Σ_i + S_j)`. Pairs outside the gate are
//!    inconsistent (one point cannot be at both places) and get weight 0.
//! 5. **Refute or keep** a map hypothesis that no observed hypothesis
//!    confirms: if the viewpoint can see it ([`crate::visibility`]: field of
//!    view, disparity range, not occluded), the true match would have been
//!    among the observed hypotheses, so it loses its weight (weight 0). If the
//!    viewpoint cannot see it, the observation says nothing about it: it keeps
//!    its Gaussian and its prior weight, and the confirmed pairs share the
//!    rest of the mass `1 − Σ w_unseen`.
//!    With "none of these" (a mixture's `p_none`, a feature's
//!    [`Feature::p_none`]) the product has one more state, `∅`, and the
//!    observation's "none" keeps unconfirmed hypotheses in proportion to
//!    its `p_none` (`update` module, model.md §4.10); with every `p_none`
//!    0 the update is the one described here, bit for bit.
//! 6. **Prune** hypotheses below [`PRUNE_EPSILON`], keep at most
//!    [`MAX_HYPOTHESES`], renormalise.
//! 7. Observed mixtures associated with no feature become **new features**.
//!    Features associated with no mixture (out of view, occluded or missed
//!    by the detector) are **left as they were**.
//!
//! With every hypothesis visible the rule is symmetric in map and
//! observation, so fusing two observations in either order gives the same
//! map (tested).
//!
//! **Relative covariance.** Beside each hypothesis's world covariance
//! (which includes the capture pose's uncertainty, step 1) the map keeps
//! its *relative* covariance ([`MapFeature::relative_cov`]): the same
//! fusion of the same pairs with the pose term left out. A rigid error of
//! the capture pose moves every point of one capture together, so it
//! cancels in the distance between two features seen in the same
//! captures: a gap's width (eq. 3) is known to the relative covariance,
//! its place in the world only to the world covariance. A feature's
//! relative covariance is relative to its *anchor*, the latest capture
//! that saw it ([`MapFeature::anchor`]): when a capture updates it, what it
//! knew moves to the new capture's frame with the pose uncertainty gained
//! in between (the odometry increment `Σ_p(new) − Σ_p(anchor)`,
//! [`pose_increment`], through [`pose_term`]) before the fusion, and the
//! new capture becomes its anchor. Two features of one anchor are compared
//! with their relative covariances alone (a gap seen whole in one capture
//! has its width to the sensor's precision); two of different anchors with
//! the increment between the anchors ([`MapFeature::relative_to`]).

mod observation;
mod update;

pub use observation::{
    pose_term, Observation, ObservedHypothesis, ObservedMixture, ObservedSegment,
};
pub use update::{none_density, sanitize_probability, visible_area};

use nalgebra::{Matrix2, Matrix3, Vector2};
use serde::{Deserialize, Serialize};

use crate::gauss::{Feature, Gaussian2, Hypothesis, CHI2_2_99};
use crate::geometry::Pose;
use crate::rig::Rig;
use crate::visibility::{is_visible, Obstacle};

/// Hypotheses whose weight falls below this after an update are pruned and
/// the rest renormalised. 10⁻³ keeps any hypothesis the planner would branch
/// on (a 0.1 % chance costs at most 0.1 % of a detour) and drops refuted ones.
pub const PRUNE_EPSILON: f64 = 1e-3;

/// At most this many hypotheses are kept per feature (the heaviest).
pub const MAX_HYPOTHESES: usize = 8;

/// Tunables of the update; [`Default`] gives the documented constants.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct FusionConfig {
    /// Mahalanobis gate (χ²(2) quantile), dimensionless.
    pub gate: f64,
    /// Pruning threshold on weights.
    pub epsilon: f64,
    /// Largest mixture kept per feature.
    pub max_hypotheses: usize,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            gate: CHI2_2_99,
            epsilon: PRUNE_EPSILON,
            max_hypotheses: MAX_HYPOTHESES,
        }
    }
}

/// Gaussian fusion in information form (model.md §4):
/// `Σ = (Σ_a⁻¹ + Σ_b⁻¹)⁻¹`, `μ = Σ (Σ_a⁻¹ μ_a + Σ_b⁻¹ μ_b)`. The result is
/// symmetrised. `None` when a covariance is singular.
pub fn fuse_gaussians(a: &Gaussian2, b: &Gaussian2) -> Option<Gaussian2> {
    let ia = a.cov.try_inverse()?;
    let ib = b.cov.try_inverse()?;
    let info = ia + ib;
    let cov = info.try_inverse()?;
    let cov = (cov + cov.transpose()) * 0.5;
    let mean = cov * (ia * a.mean + ib * b.mean);
    Some(Gaussian2::new(mean, cov))
}

/// The likelihood that `a` and `b` are the same point:
/// `N(μ_a − μ_b; 0, Σ_a + Σ_b)` (1/m²).
pub fn pair_likelihood(a: &Gaussian2, b: &Gaussian2) -> f64 {
    Gaussian2::new(Vector2::zeros(), a.cov + b.cov).pdf(&(a.mean - b.mean))
}

/// A feature of the map with what the map knows about it besides its mixture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapFeature {
    /// The mixture, world frame; weights sum to 1.
    pub feature: Feature,
    /// Heights above the floor `(z_bottom, z_top)` (m) of the segment, from
    /// the image geometry of the last observation that reported it.
    pub heights: Option<(f64, f64)>,
    /// How many observations have been fused into it.
    pub observations: u32,
    /// Per hypothesis (in order), its covariance (m², world frame) without
    /// the capture poses' uncertainty (module docs, *relative covariance*).
    /// Empty for a feature that did not come from observations: its world
    /// covariances stand.
    #[serde(default)]
    pub relative_cov: Vec<Matrix2<f64>>,
    /// The latest capture that updated it (module docs, *relative
    /// covariance*); `None` for a feature inserted from elsewhere.
    #[serde(default)]
    pub anchor: Option<Capture>,
}

/// A capture as the map remembers it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Capture {
    /// Its number among the map's captures, from 0.
    pub index: u32,
    /// The capture pose, world frame.
    pub pose: Pose,
    /// The capture pose's covariance `(x, y, θ)` (zero for a known pose).
    pub pose_cov: Matrix3<f64>,
}

/// The pose uncertainty gained from capture `a` to capture `b` (both pose
/// covariances of one odometry track): `Σ_b − Σ_a` when that is positive
/// semi-definite (the track's increment), else `Σ_a + Σ_b` (the two are not
/// one track: independent errors).
pub fn pose_increment(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
    let d = b - a;
    let d = (d + d.transpose()) * 0.5;
    let scale = a.norm().max(b.norm()).max(1e-300);
    match d.symmetric_eigen().eigenvalues.min() {
        m if m >= -1e-12 * scale => d,
        _ => a + b,
    }
}

/// Heights `(z_bottom, z_top)` (m) assumed for a feature whose segment
/// geometry was never reported: floor to 1.5 m.
pub const DEFAULT_HEIGHTS: (f64, f64) = (0.0, 1.5);

impl MapFeature {
    /// The mixture with each hypothesis's relative covariance in place of
    /// its world covariance (module docs): what the distance between two
    /// features seen in the same captures is known to.
    pub fn relative(&self) -> Feature {
        let mut f = self.feature.clone();
        if self.relative_cov.len() == f.hypotheses.len() {
            for (h, c) in f.hypotheses.iter_mut().zip(&self.relative_cov) {
                h.position.cov = *c;
            }
        }
        f
    }

    /// [`MapFeature::relative`] for comparing with `other` (e.g. a gap's
    /// other edge): when the two have different anchors, this one's
    /// hypotheses also get the pose uncertainty gained between the anchors
    /// ([`pose_increment`], [`pose_term`] at this anchor's pose).
    pub fn relative_to(&self, other: &MapFeature) -> Feature {
        let mut f = self.relative();
        if let (Some(a), Some(b)) = (&self.anchor, &other.anchor) {
            if a.index != b.index {
                let inc = pose_increment(&b.pose_cov, &a.pose_cov);
                for h in &mut f.hypotheses {
                    let cam = a.pose.world_to_camera(&h.position.mean);
                    h.position.cov += pose_term(&a.pose, &inc, &cam);
                }
            }
        }
        f
    }

    /// The probability that the feature's true position is none of its
    /// hypotheses (model.md §4.10).
    pub fn p_none(&self) -> f64 {
        self.feature.p_none
    }

    /// The segment's heights above the floor, or [`DEFAULT_HEIGHTS`].
    pub fn heights_or_default(&self) -> (f64, f64) {
        self.heights.unwrap_or(DEFAULT_HEIGHTS)
    }

    /// For the planner: the predicted world-frame observation of each
    /// hypothesis (in order) from `pose`, by the quantization model of `rig`
    /// for this segment's heights; `None` for a hypothesis the viewpoint
    /// does not see (field of view, disparity range, occlusion).
    pub fn predict(
        &self,
        rig: &Rig,
        pose: &Pose,
        obstacles: &[Obstacle],
    ) -> Vec<Option<Gaussian2>> {
        let (zb, zt) = self.heights_or_default();
        self.feature
            .hypotheses
            .iter()
            .map(|h| {
                let p = h.position.mean;
                if is_visible(rig, pose, &p, obstacles) {
                    rig.predict_world(pose, &p, zb, zt)
                } else {
                    None
                }
            })
            .collect()
    }
}

/// What one [`WorldMap::fuse`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FusionReport {
    /// `(mixture index, feature id)` of every association.
    pub associated: Vec<(usize, u32)>,
    /// Ids of the features created for unassociated mixtures.
    pub created: Vec<u32>,
    /// Visible map hypotheses that no observed hypothesis confirmed.
    pub refuted: usize,
    /// Unseen map hypotheses kept unchanged in associated features.
    pub kept_unseen: usize,
    /// Hypotheses pruned below ε or beyond the cap.
    pub pruned: usize,
}

/// The world-frame map of features (model.md §4).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorldMap {
    /// The features, in creation order.
    pub features: Vec<MapFeature>,
    /// Update tunables.
    pub config: FusionConfig,
    next_id: u32,
    /// Captures fused so far.
    #[serde(default)]
    captures: u32,
}

impl WorldMap {
    /// An empty map with the default [`FusionConfig`].
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty map with the given tunables.
    pub fn with_config(config: FusionConfig) -> Self {
        Self {
            config,
            ..Self::default()
        }
    }

    /// The features' mixtures, in creation order.
    pub fn features(&self) -> impl Iterator<Item = &Feature> + '_ {
        self.features.iter().map(|f| &f.feature)
    }

    /// The feature with this id.
    pub fn feature(&self, id: u32) -> Option<&MapFeature> {
        self.features.iter().find(|f| f.feature.id == id)
    }

    /// Insert a feature (world frame) as it is, e.g. from a scene's prior
    /// map; returns its id. Hypotheses with non-finite values or a covariance
    /// that is not symmetric positive definite are dropped, weights pruned
    /// and renormalised; `None` (and nothing inserted) when none remains.
    pub fn insert(
        &mut self,
        hypotheses: Vec<Hypothesis>,
        heights: Option<(f64, f64)>,
    ) -> Option<u32> {
        let tracked = hypotheses
            .into_iter()
            .map(|h| (h, h.position.cov))
            .collect();
        self.insert_tracked((tracked, 0.0), heights, None)
    }

    /// [`WorldMap::insert`] with each hypothesis's relative covariance and
    /// the feature's "none of these" probability.
    fn insert_tracked(
        &mut self,
        (hypotheses, p_none): (Vec<Tracked>, f64),
        heights: Option<(f64, f64)>,
        anchor: Option<Capture>,
    ) -> Option<u32> {
        let id = self.next_id;
        let mut hypotheses = hypotheses;
        prune(&mut hypotheses, &self.config);
        if hypotheses.is_empty() {
            return None;
        }
        let (hypotheses, relative_cov) = hypotheses.into_iter().unzip();
        self.next_id = self.next_id.wrapping_add(1);
        self.features.push(MapFeature {
            feature: Feature {
                id,
                hypotheses,
                p_none,
            },
            heights,
            observations: 1,
            relative_cov,
            anchor,
        });
        Some(id)
    }

    /// Fuse one observation into the map (the rule in the module docs).
    /// Visibility of map hypotheses is judged for `rig` at the observation's
    /// pose among `obstacles`.
    pub fn fuse(&mut self, obs: &Observation, rig: &Rig, obstacles: &[Obstacle]) -> FusionReport {
        let cfg = self.config;
        let mut report = FusionReport::default();

        let tracked: Vec<Vec<Tracked>> = obs
            .mixtures
            .iter()
            .map(|m| {
                let mut hs: Vec<Tracked> = m
                    .hypotheses
                    .iter()
                    .map(|h| {
                        let w = Hypothesis {
                            weight: h.weight,
                            position: obs.to_world(&h.position),
                        };
                        let r = obs.pose.covariance_to_world(&h.position.cov);
                        (w, (r + r.transpose()) * 0.5)
                    })
                    .collect();
                hs.retain(|(h, _)| valid(h));
                hs
            })
            .collect();
        // A capture with nothing usable leaves the map as it was.
        if tracked.iter().all(Vec::is_empty) {
            return report;
        }
        let capture = Capture {
            index: self.captures,
            pose: obs.pose,
            pose_cov: obs.pose_cov.unwrap_or_else(Matrix3::zeros),
        };
        self.captures = self.captures.wrapping_add(1);
        let world: Vec<Vec<Hypothesis>> = tracked
            .iter()
            .map(|hs| hs.iter().map(|(h, _)| *h).collect())
            .collect();

        // Evidence of every (mixture, feature) pair with a gated hypothesis pair.
        let mut evidence: Vec<(f64, usize, usize)> = Vec::new();
        for (mi, hs) in world.iter().enumerate() {
            for (fi, f) in self.features.iter().enumerate() {
                let e: f64 = pairs(&f.feature.hypotheses, hs, cfg.gate)
                    .map(|(_, _, _, l)| l)
                    .sum();
                if e > 0.0 {
                    evidence.push((e, mi, fi));
                }
            }
        }
        evidence.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut mixture_taken = vec![false; world.len()];
        let mut feature_taken = vec![false; self.features.len()];
        for &(_, mi, fi) in &evidence {
            if mixture_taken[mi] || feature_taken[fi] {
                continue;
            }
            mixture_taken[mi] = true;
            feature_taken[fi] = true;
            let mf = &mut self.features[fi];
            let ctx = update::UpdateContext {
                capture: &capture,
                rig,
                obstacles,
                cfg: &cfg,
            };
            update::update_feature(mf, &tracked[mi], obs.mixtures[mi].p_none, &ctx, &mut report);
            mf.observations = mf.observations.saturating_add(1);
            if let Some(h) = heights_of(&obs.mixtures[mi], &world[mi], obs, rig) {
                mf.heights = Some(h);
            }
            report.associated.push((mi, mf.feature.id));
        }

        for (mi, hs) in world.iter().enumerate() {
            if mixture_taken[mi] || hs.is_empty() {
                continue;
            }
            let heights = heights_of(&obs.mixtures[mi], hs, obs, rig);
            let p_none = sanitize_probability(obs.mixtures[mi].p_none);
            let new = (tracked[mi].clone(), p_none);
            if let Some(id) = self.insert_tracked(new, heights, Some(capture)) {
                report.created.push(id);
            }
        }
        report.associated.sort_unstable();
        report
    }
}

/// Gated pairs `(i, j, fused, likelihood × weights)` between map hypotheses
/// `a` and observed hypotheses `b`.
fn pairs<'a>(
    a: &'a [Hypothesis],
    b: &'a [Hypothesis],
    gate: f64,
) -> impl Iterator<Item = (usize, usize, Gaussian2, f64)> + 'a {
    a.iter().enumerate().flat_map(move |(i, ha)| {
        b.iter().enumerate().filter_map(move |(j, hb)| {
            let m = ha.position.mahalanobis2(&hb.position);
            if m.is_nan() || m >= gate {
                return None;
            }
            let fused = fuse_gaussians(&ha.position, &hb.position)?;
            let l = ha.weight * hb.weight * pair_likelihood(&ha.position, &hb.position);
            (l > 0.0 && l.is_finite()).then_some((i, j, fused, l))
        })
    })
}

/// A hypothesis with its relative covariance (module docs).
type Tracked = (Hypothesis, Matrix2<f64>);

/// Drop hypotheses below ε (after normalising), keep the heaviest
/// `max_hypotheses`, renormalise. Returns how many were dropped. A feature
/// whose weights are all zero keeps its hypotheses, equally weighted.
fn prune(hypotheses: &mut Vec<Tracked>, cfg: &FusionConfig) -> usize {
    let before = hypotheses.len();
    hypotheses.retain(|(h, _)| valid(h));
    let normalize = |hs: &mut Vec<Tracked>| {
        let s: f64 = hs.iter().map(|(h, _)| h.weight).sum();
        if s > 0.0 {
            hs.iter_mut().for_each(|(h, _)| h.weight /= s);
        }
    };
    let s: f64 = hypotheses.iter().map(|(h, _)| h.weight).sum();
    if s.is_nan() || s <= 0.0 {
        let n = hypotheses.len() as f64;
        for (h, _) in hypotheses.iter_mut() {
            h.weight = 1.0 / n;
        }
    }
    normalize(hypotheses);
    hypotheses.retain(|(h, _)| h.weight >= cfg.epsilon);
    hypotheses.sort_by(|a, b| b.0.weight.total_cmp(&a.0.weight));
    hypotheses.truncate(cfg.max_hypotheses.max(1));
    normalize(hypotheses);
    before - hypotheses.len()
}

/// A usable hypothesis: finite, non-negative weight, finite mean, symmetric
/// positive definite covariance. Anything else is dropped before fusion.
fn valid(h: &Hypothesis) -> bool {
    h.weight.is_finite()
        && h.weight >= 0.0
        && h.position.mean.iter().all(|x| x.is_finite())
        && h.position.cov.iter().all(|x| x.is_finite())
        && h.position.is_spd()
}

/// Heights of the segment behind mixture `m` at the depth of its heaviest
/// hypothesis, if the mixture reports image geometry.
fn heights_of(
    m: &ObservedMixture,
    world: &[Hypothesis],
    obs: &Observation,
    rig: &Rig,
) -> Option<(f64, f64)> {
    let seg = m.segment?;
    let best = world.iter().max_by(|a, b| a.weight.total_cmp(&b.weight))?;
    let z = obs.pose.world_to_camera(&best.position.mean).y;
    (z > 0.0).then(|| seg.heights(rig, z))
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod tests_none;

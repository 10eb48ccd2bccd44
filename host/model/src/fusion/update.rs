//! Steps 4–6 of the update for one associated (feature, mixture) pair,
//! with "none of these" (model.md §4.4–§4.6, §4.10).
//!
//! A feature is a distribution over its hypotheses `H_i` (conditional
//! weights `w_i`) and the state `∅`, "its true position is none of them"
//! (`p = Feature::p_none`). An observed mixture has hypotheses `v_j` and its
//! own `q = ObservedMixture::p_none`. Both "none" components have the same
//! uninformative density `u` ([`none_density`]): uniform over the area the
//! rig sees. The product of the two mixtures then has, besides the gated
//! pairs `(1 − p)(1 − q) w_i v_j N_ij`, the terms
//!
//! - `(H_i, ∅_obs)`: `(1 − p) q u w_i` for every `H_i` the observation
//!   judges (confirmed or visible), which keeps its Gaussian (the
//!   observation's true match was missed, so its hypotheses say nothing
//!   about `H_i`);
//! - `∅`: `p u` (under `∅` the observation is explained by the same `u`,
//!   whichever of its components is true; the map keeps the state unknown
//!   rather than re-seeding the feature from one observation).
//!
//! Unseen hypotheses keep their absolute mass `(1 − p) w_i` and the visible
//! terms share the rest. With `p = q = 0` every extra term is absent and the
//! arithmetic is the update without "none", operation for operation.

use nalgebra::{Matrix2, Vector2};

use super::{pairs, pose_increment, pose_term, prune, Capture, FusionConfig, FusionReport};
use super::{MapFeature, Tracked};
use crate::gauss::{Gaussian2, Hypothesis};
use crate::rig::Rig;
use crate::visibility::{is_visible, Obstacle};

/// The area (m²) of the rig's stereo field of view within its disparity
/// range: at depth `Z` both images see a width `(width − 1) Z / f − b`, so
/// `A = (width − 1)/(2f) (Z_max² − Z_min²) − b (Z_max − Z_min)` with
/// `Z = f b / d` at `d_min` and `d_max`.
pub fn visible_area(rig: &Rig) -> f64 {
    let (z0, z1) = (rig.min_range(), rig.max_range());
    let cols = (rig.width as f64 - 1.0).max(1.0);
    cols / (2.0 * rig.f) * (z1 * z1 - z0 * z0) - rig.baseline * (z1 - z0)
}

/// The density (1/m²) of a "none of these" component (model.md §4.10): the
/// uniform density over [`visible_area`]. A degenerate rig gives 1 m⁻².
pub fn none_density(rig: &Rig) -> f64 {
    let a = visible_area(rig);
    if a.is_finite() && a > 0.0 {
        1.0 / a
    } else {
        1.0
    }
}

/// A probability from outside data: NaN and values below 0 are 0, above 1
/// are 1.
pub fn sanitize_probability(p: f64) -> f64 {
    if p.is_nan() {
        0.0
    } else {
        p.clamp(0.0, 1.0)
    }
}

/// The relative covariance of the fusion of two hypotheses whose relative
/// covariances are `a` and `b` (information form, as
/// [`super::fuse_gaussians`]); `a` when singular.
pub(super) fn fuse_relative(a: &Matrix2<f64>, b: &Matrix2<f64>) -> Matrix2<f64> {
    let g = |c: &Matrix2<f64>| Gaussian2::new(Vector2::zeros(), *c);
    super::fuse_gaussians(&g(a), &g(b)).map_or(*a, |f| f.cov)
}

/// Hypothesis `i`'s covariance relative to `capture`: re-anchoring at this
/// capture, what the feature knew relative to its old anchor moves to this
/// capture's frame with the pose uncertainty gained in between (module
/// docs of `fusion`).
pub(super) fn relative_at(mf: &MapFeature, capture: &Capture, i: usize) -> Matrix2<f64> {
    let feature = &mf.feature;
    let h = &feature.hypotheses[i];
    let own = mf
        .relative_cov
        .get(i)
        .copied()
        .filter(|_| mf.relative_cov.len() == feature.hypotheses.len())
        .unwrap_or(h.position.cov);
    match mf.anchor {
        Some(a) => {
            let inc = pose_increment(&a.pose_cov, &capture.pose_cov);
            own + pose_term(
                &capture.pose,
                &inc,
                &capture.pose.world_to_camera(&h.position.mean),
            )
        }
        None => own,
    }
}

/// What the update needs to know besides the feature and the mixture.
pub(super) struct UpdateContext<'a> {
    pub capture: &'a Capture,
    pub rig: &'a Rig,
    pub obstacles: &'a [Obstacle],
    pub cfg: &'a FusionConfig,
}

/// Update `mf` with its associated mixture `observed` (world frame, with
/// relative covariances) whose "none of these" probability is `q`.
pub(super) fn update_feature(
    mf: &mut MapFeature,
    observed: &[Tracked],
    q: f64,
    ctx: &UpdateContext<'_>,
    report: &mut FusionReport,
) {
    let (capture, cfg) = (ctx.capture, ctx.cfg);
    let p = sanitize_probability(mf.feature.p_none);
    let q = sanitize_probability(q);
    let feature = &mf.feature;
    let relative = |i: usize| relative_at(mf, capture, i);
    let seen: Vec<Hypothesis> = observed.iter().map(|(h, _)| *h).collect();
    let gated: Vec<_> = pairs(&feature.hypotheses, &seen, cfg.gate).collect();
    let mut confirmed = vec![false; feature.hypotheses.len()];
    for &(i, _, _, _) in &gated {
        confirmed[i] = true;
    }
    let mut unseen: Vec<Tracked> = Vec::new();
    let mut judged: Vec<usize> = Vec::new();
    for (i, h) in feature.hypotheses.iter().enumerate() {
        if confirmed[i] {
            judged.push(i);
            continue;
        }
        if is_visible(ctx.rig, &capture.pose, &h.position.mean, ctx.obstacles) {
            report.refuted += 1;
            judged.push(i);
        } else {
            unseen.push((*h, relative(i)));
        }
    }
    report.kept_unseen += unseen.len();
    // Absolute masses: the prior's hypotheses carry `1 − p` in all.
    let keep = 1.0 - p;
    if p > 0.0 {
        for (h, _) in &mut unseen {
            h.weight *= keep;
        }
    }
    let unseen_mass: f64 = unseen.iter().map(|(h, _)| h.weight).sum();
    let confirmed_mass = (1.0 - unseen_mass).max(0.0);
    // The visible terms, unnormalised (module docs).
    let u = none_density(ctx.rig);
    let pair_factor = keep * (1.0 - q);
    let missed: Vec<(usize, f64)> = if q > 0.0 {
        judged
            .iter()
            .map(|&i| (i, keep * q * u * feature.hypotheses[i].weight))
            .filter(|&(_, t)| t > 0.0)
            .collect()
    } else {
        Vec::new()
    };
    let none_term = if p > 0.0 { p * u } else { 0.0 };
    let pair_term = |l: f64| {
        if pair_factor == 1.0 {
            l
        } else {
            pair_factor * l
        }
    };
    let mut total: f64 = gated.iter().map(|g| pair_term(g.3)).sum();
    for &(_, t) in &missed {
        total += t;
    }
    if none_term > 0.0 {
        total += none_term;
    }
    let share = |t: f64| {
        if total > 0.0 {
            confirmed_mass * t / total
        } else {
            0.0
        }
    };
    let mut next: Vec<Tracked> = gated
        .iter()
        .map(|&(i, j, position, l)| {
            let h = Hypothesis {
                weight: share(pair_term(l)),
                position,
            };
            (h, fuse_relative(&relative(i), &observed[j].1))
        })
        .collect();
    next.extend(missed.iter().map(|&(i, t)| {
        let h = Hypothesis {
            weight: share(t),
            position: feature.hypotheses[i].position,
        };
        (h, relative(i))
    }));
    next.extend(unseen);
    let none_mass = if none_term > 0.0 {
        share(none_term)
    } else {
        0.0
    };
    let p_none = if none_mass > 0.0 {
        let hyp_mass: f64 = next.iter().map(|(h, _)| h.weight).sum();
        none_mass / (none_mass + hyp_mass)
    } else {
        0.0
    };
    if none_mass > 0.0 && next.iter().all(|(h, _)| h.weight <= 0.0) {
        // Certainly none of its hypotheses: the feature keeps what it was
        // thought to be, with p_none = 1.
        next = (0..feature.hypotheses.len())
            .map(|i| (feature.hypotheses[i], relative(i)))
            .collect();
    }
    report.pruned += prune(&mut next, cfg);
    let (hypotheses, relative_cov) = next.into_iter().unzip();
    mf.feature.hypotheses = hypotheses;
    mf.feature.p_none = sanitize_probability(p_none);
    mf.relative_cov = relative_cov;
    if mf.anchor.is_some() {
        mf.anchor = Some(*capture);
    }
}

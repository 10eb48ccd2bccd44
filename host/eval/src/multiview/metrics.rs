//! The metrics of a fused map after each added position (the JSON fields
//! of `glance eval multiview`).
//!
//! * `ambiguous_before` / `ambiguous_after`: features with more than one
//!   hypothesis of weight ≥ 0.1, before and after this position was fused;
//!   `ambiguous_first_look`: those of them the first look created.
//! * `false_refuted` / `true_refuted`: of the hypotheses that entered the
//!   map at earlier positions (when their feature was created) and are
//!   false / true by the ground truth ([`super::truth`]), the fraction that
//!   no longer has a descendant in its feature ([`FusedMap::survives`]).
//!   `None` before there is any.
//! * `top1_error`: of the features the first look created (the single
//!   pair's segments, so that the figure compares with the single pair's)
//!   whose heaviest hypothesis has a verdict, the fraction where it is
//!   false; `top1_error_all` the same over every feature of the map (later
//!   looks add the segments the first did not match, and a mixture that
//!   gates with no feature, typically one whose hypotheses are all false,
//!   becomes a feature of its own); `no_true_hypothesis`: of the first
//!   look's judged features, the fraction with no true hypothesis at all (a
//!   floor under `top1_error` that fusion cannot lower: it only reweighs
//!   and removes).
//! * `z`: per feature of the first look with a true hypothesis, the one
//!   nearest the truth, `z = (d − d_gt) / σ_d` in the reference pair's
//!   disparity, `σ_d = |∂d/∂y| σ_y` from its fused covariance; `z_std`
//!   over all of them, `z_std_multi` over those fused from at least two
//!   positions.

use serde::Serialize;

use super::geometry::Geometry;
use super::sequence::{is_ambiguous, FusedMap, PositionObservation};
use super::truth::{Truth, Verdict};

/// The map after one position (module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepMetrics {
    /// The position added (the pair's left view).
    pub position: usize,
    /// Its rig's `x` in the world frame, mm.
    pub offset_mm: f64,
    /// Features in the map.
    pub features: usize,
    /// Mixtures of this position associated with a feature.
    pub associated: usize,
    /// Features this position created.
    pub created: usize,
    /// Visible hypotheses this position left unconfirmed (refuted by the
    /// update).
    pub refuted_by_update: usize,
    /// Ambiguous features before this position.
    pub ambiguous_before: usize,
    /// Ambiguous features after it.
    pub ambiguous_after: usize,
    /// Of them, features the first look created.
    pub ambiguous_first_look: usize,
    /// False hypotheses entered at earlier positions.
    pub false_hypotheses: usize,
    /// Fraction of them removed.
    pub false_refuted: Option<f64>,
    /// True hypotheses entered at earlier positions.
    pub true_hypotheses: usize,
    /// Fraction of them removed.
    pub true_refuted: Option<f64>,
    /// Of the false hypotheses not removed, those in a feature no later
    /// position was associated with (fusion leaves such a feature as it
    /// was: the update refutes only within an associated feature).
    pub false_kept_unassociated: usize,
    /// Of `false_kept_unassociated`, those in a feature that entered the
    /// map without any true hypothesis.
    pub false_kept_unassociated_without_true: usize,
    /// The same for the true hypotheses not removed.
    pub true_kept_unassociated: usize,
    /// False hypotheses kept in a feature a later position was associated
    /// with: a later capture confirmed them (a repeated false match close
    /// enough to gate, or a hypothesis unseen from there).
    pub false_kept_confirmed: usize,
    /// Median `|d − d_gt|` of those, px.
    pub false_kept_confirmed_error: Option<f64>,
    /// Features of the first look whose heaviest hypothesis has a verdict.
    pub judged: usize,
    /// Fraction of `judged` whose heaviest hypothesis is false.
    pub top1_error: Option<f64>,
    /// Every feature whose heaviest hypothesis has a verdict.
    pub judged_all: usize,
    /// Fraction of `judged_all` whose heaviest hypothesis is false.
    pub top1_error_all: Option<f64>,
    /// Fraction of `judged` without any true hypothesis.
    pub no_true_hypothesis: Option<f64>,
    /// Features in the z sample.
    pub z_count: usize,
    /// Mean of z.
    pub z_mean: Option<f64>,
    /// Standard deviation of z (about its mean).
    pub z_std: Option<f64>,
    /// Features fused from at least two positions in the z sample.
    pub z_count_multi: usize,
    /// Standard deviation of their z.
    pub z_std_multi: Option<f64>,
}

/// Counts of one [`FusedMap::add`] for [`step_metrics`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepCounts {
    /// Ambiguous features before the step.
    pub ambiguous_before: usize,
    /// Mixtures associated.
    pub associated: usize,
    /// Features created.
    pub created: usize,
    /// Hypotheses the update refuted.
    pub refuted: usize,
}

fn mean_std(xs: &[f64]) -> (Option<f64>, Option<f64>) {
    if xs.is_empty() {
        return (None, None);
    }
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (Some(m), Some(v.sqrt()))
}

fn median(xs: &mut [f64]) -> Option<f64> {
    xs.sort_by(f64::total_cmp);
    xs.get(xs.len() / 2).copied().filter(|m| m.is_finite())
}

fn rate(num: usize, den: usize) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

/// The metrics of `map` just after its last position was added.
pub fn step_metrics(
    map: &FusedMap,
    counts: StepCounts,
    geometry: &Geometry,
    truth: &Truth<'_>,
) -> StepMetrics {
    let step = map.positions.len().saturating_sub(1);
    let position = map.positions.last().copied().unwrap_or(0);
    let (mut n_false, mut gone_false, mut n_true, mut gone_true) = (0, 0, 0, 0);
    let (mut false_unassociated, mut true_unassociated) = (0, 0);
    let mut false_unassociated_without_true = 0;
    let mut confirmed_errors = Vec::new();
    for (id, t) in map.tracks.iter().filter(|(_, t)| t.step < step) {
        let unassociated = map.map.feature(*id).is_some_and(|f| f.observations <= 1);
        let without_true = t.entered.iter().all(|(_, v)| *v != Verdict::True);
        for (g, v) in &t.entered {
            let gone = !map.survives(*id, g);
            let kept_alone = usize::from(!gone && unassociated);
            match v {
                Verdict::False => {
                    n_false += 1;
                    gone_false += usize::from(gone);
                    false_unassociated += kept_alone;
                    false_unassociated_without_true += kept_alone * usize::from(without_true);
                    if !gone && !unassociated {
                        let j = truth.judge(&t.rows, &g.mean);
                        confirmed_errors.push(j.nearest.map_or(f64::NAN, f64::abs));
                    }
                }
                Verdict::True => {
                    n_true += 1;
                    gone_true += usize::from(gone);
                    true_unassociated += kept_alone;
                }
                Verdict::Unknown => {}
            }
        }
    }
    let (mut judged, mut wrong, mut none_true) = (0, 0, 0);
    let (mut judged_all, mut wrong_all) = (0, 0);
    let mut ambiguous_first_look = 0;
    let (mut z, mut z_multi) = (Vec::new(), Vec::new());
    for mf in &map.map.features {
        let Some(track) = map.tracks.get(&mf.feature.id) else {
            continue;
        };
        let hs = &mf.feature.hypotheses;
        let judged_h: Vec<_> = hs
            .iter()
            .map(|h| (h, truth.judge(&track.rows, &h.position.mean)))
            .collect();
        let Some((_, top)) = judged_h
            .iter()
            .max_by(|a, b| a.0.weight.total_cmp(&b.0.weight))
        else {
            continue;
        };
        if top.verdict != Verdict::Unknown {
            judged_all += 1;
            wrong_all += usize::from(top.verdict == Verdict::False);
        }
        if track.step > 0 {
            continue;
        }
        ambiguous_first_look += usize::from(is_ambiguous(&mf.feature));
        if top.verdict != Verdict::Unknown {
            judged += 1;
            wrong += usize::from(top.verdict == Verdict::False);
            none_true += usize::from(judged_h.iter().all(|(_, j)| j.verdict != Verdict::True));
        }
        let nearest = judged_h
            .iter()
            .filter_map(|(h, j)| j.residual.map(|(r, _)| (h, r)))
            .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
        if let Some((h, r)) = nearest {
            let y = h.position.mean.y;
            let sigma = geometry.disparity_slope(y).abs() * h.position.cov[(1, 1)].max(0.0).sqrt();
            if sigma > 0.0 && sigma.is_finite() {
                z.push(r / sigma);
                if mf.observations >= 2 {
                    z_multi.push(r / sigma);
                }
            }
        }
    }
    let (z_mean, z_std) = mean_std(&z);
    StepMetrics {
        position,
        offset_mm: 1000.0 * geometry.pose(position).x,
        features: map.map.features.len(),
        associated: counts.associated,
        created: counts.created,
        refuted_by_update: counts.refuted,
        ambiguous_before: counts.ambiguous_before,
        ambiguous_after: map.ambiguous(),
        ambiguous_first_look,
        false_hypotheses: n_false,
        false_refuted: rate(gone_false, n_false),
        true_hypotheses: n_true,
        true_refuted: rate(gone_true, n_true),
        false_kept_unassociated: false_unassociated,
        false_kept_unassociated_without_true: false_unassociated_without_true,
        true_kept_unassociated: true_unassociated,
        false_kept_confirmed: confirmed_errors.len(),
        false_kept_confirmed_error: median(&mut confirmed_errors),
        judged,
        top1_error: rate(wrong, judged),
        judged_all,
        top1_error_all: rate(wrong_all, judged_all),
        no_true_hypothesis: rate(none_true, judged),
        z_count: z.len(),
        z_mean,
        z_std,
        z_count_multi: z_multi.len(),
        z_std_multi: mean_std(&z_multi).1,
    }
}

/// How the captures of two positions agree on the same segments, without
/// ground truth in the comparison: for every true hypothesis the first
/// look entered and the true hypothesis of position `k` on the same edge
/// (same polarity, shared rows, the nearest column in the reference view,
/// within 1 px there), the squared disparity difference over its
/// predicted variance, `(d_a − d_b)² / (σ_a² + σ_b²)`. For independent
/// errors with the predicted σ its median is 0.455 (χ²(1)); `ratio` is the
/// measured median over that, so `ratio < 1` means the two captures' errors
/// are correlated (or σ is too large; the single pair's `z_std` tells which),
/// and fusing them as independent makes the fused σ too small.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Consistency {
    /// The other position.
    pub position: usize,
    /// Same-edge pairs found.
    pub pairs: usize,
    /// Median of the normalised squared difference over 0.455.
    pub ratio: Option<f64>,
}

/// [`Consistency`] of the first look of `first` with `other`.
pub fn consistency(
    first: &FusedMap,
    other: &PositionObservation,
    geometry: &Geometry,
    truth: &Truth<'_>,
) -> Consistency {
    let reference = geometry.reference;
    let sigma_d = |g: &glance_model::gauss::Gaussian2| {
        geometry.disparity_slope(g.mean.y).abs() * g.cov[(1, 1)].max(0.0).sqrt()
    };
    let mut theirs = Vec::new();
    for (m, rows) in other.observation.mixtures.iter().zip(&other.rows) {
        for h in other.observation.world_hypotheses(m) {
            if truth.judge(rows, &h.position.mean).verdict == Verdict::True {
                theirs.push((h.position, *rows));
            }
        }
    }
    let mut q = Vec::new();
    for t in first.tracks.values().filter(|t| t.step == 0) {
        for (g, v) in &t.entered {
            if *v != Verdict::True {
                continue;
            }
            let u = geometry.column(reference, &g.mean);
            let best = theirs
                .iter()
                .filter(|(_, r)| {
                    r.rising == t.rows.rising && r.v_top <= t.rows.v_bot && r.v_bot >= t.rows.v_top
                })
                .map(|(h, _)| (h, (geometry.column(reference, &h.mean) - u).abs()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((h, _)) = best.filter(|b| b.1 <= 1.0) {
                let diff =
                    geometry.stored_disparity(g.mean.y) - geometry.stored_disparity(h.mean.y);
                let var = sigma_d(g).powi(2) + sigma_d(h).powi(2);
                if var > 0.0 {
                    q.push(diff * diff / var);
                }
            }
        }
    }
    q.sort_by(f64::total_cmp);
    Consistency {
        position: other.position,
        pairs: q.len(),
        ratio: q.get(q.len() / 2).map(|m| m / 0.455),
    }
}

/// Fuse `observations` in `order` (positions), with the metrics after each.
pub fn run_order(
    order: &[usize],
    observations: &[PositionObservation],
    geometry: &Geometry,
    truth: &Truth<'_>,
) -> (FusedMap, Vec<StepMetrics>) {
    let mut map = FusedMap::new();
    let mut steps = Vec::new();
    for &k in order {
        let Some(obs) = observations.iter().find(|o| o.position == k) else {
            continue;
        };
        let ambiguous_before = map.ambiguous();
        let r = map.add(obs, truth);
        let counts = StepCounts {
            ambiguous_before,
            associated: r.associated.len(),
            created: r.created.len(),
            refuted: r.refuted,
        };
        steps.push(step_metrics(&map, counts, geometry, truth));
    }
    (map, steps)
}

//! Per-scene metrics of the core's mixtures against ground truth.
//!
//! All quantities are in disparity pixels. A hypothesis is *correct* when
//! `|d − d_gt| <= 1 px` ([`TOLERANCE`]). For each left segment with ground
//! truth:
//! - recall: some hypothesis is correct;
//! - top-1 error: the highest-weight hypothesis is not correct (a segment
//!   with no hypothesis at all counts as an error);
//! - true weight: the weight of the correct hypothesis nearest the truth
//!   (0 when none);
//! - `z = (d − d_gt) / σ_d` of that hypothesis, `σ_d² = σ_l² + σ_r²` from
//!   the quantization model (model.md §2.4).

use serde::Serialize;

/// A hypothesis seen in disparity space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DisparityHypothesis {
    /// Normalised weight in the segment's mixture.
    pub weight: f64,
    /// Disparity `u_l − u_r`, pixels.
    pub d: f64,
    /// Predicted standard deviation of `d`, pixels.
    pub sigma_d: f64,
}

/// Correctness tolerance, pixels (Middlebury's bad-1 threshold).
pub const TOLERANCE: f64 = 1.0;

/// How one segment fared.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// No ground truth under the rule.
    NoTruth,
    /// The highest-weight hypothesis is correct.
    Top1Correct,
    /// A correct hypothesis exists but is not the highest-weight one.
    Recalled,
    /// No hypothesis is correct.
    Missed,
}

/// The evaluation of one segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentScore {
    /// The outcome.
    pub outcome: Outcome,
    /// Weight of the correct hypothesis nearest the truth (0 if none).
    pub true_weight: f64,
    /// `(d − d_gt, σ_d)` of that hypothesis.
    pub residual: Option<(f64, f64)>,
}

/// The highest-weight hypothesis (the last of equal ones, as
/// `Iterator::max_by` gives), `None` for an empty mixture.
pub fn top_hypothesis(hyps: &[DisparityHypothesis]) -> Option<&DisparityHypothesis> {
    hyps.iter().max_by(|a, b| a.weight.total_cmp(&b.weight))
}

/// Score one segment's hypotheses against its ground truth.
pub fn score(hyps: &[DisparityHypothesis], truth: Option<f64>) -> SegmentScore {
    let Some(gt) = truth else {
        return SegmentScore {
            outcome: Outcome::NoTruth,
            true_weight: 0.0,
            residual: None,
        };
    };
    let nearest = hyps
        .iter()
        .filter(|h| (h.d - gt).abs() <= TOLERANCE)
        .min_by(|a, b| (a.d - gt).abs().total_cmp(&(b.d - gt).abs()));
    let top = top_hypothesis(hyps);
    let outcome = match (nearest, top) {
        (None, _) => Outcome::Missed,
        (Some(_), Some(t)) if (t.d - gt).abs() <= TOLERANCE => Outcome::Top1Correct,
        (Some(_), _) => Outcome::Recalled,
    };
    SegmentScore {
        outcome,
        true_weight: nearest.map_or(0.0, |h| h.weight),
        residual: nearest.map(|h| (h.d - gt, h.sigma_d)),
    }
}

/// The metrics of one scene (the keys of `glance eval stereo --json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SceneMetrics {
    /// Left segments the core reported.
    pub segments: usize,
    /// Of these, with ground truth.
    pub with_gt: usize,
    /// Fraction of `with_gt` with a correct hypothesis.
    pub recall: f64,
    /// Of `with_gt`, the segments whose truth the right camera sees
    /// ([`super::occlusion`]; filled by `report::evaluate`, 0 otherwise).
    pub visible: usize,
    /// Fraction of `visible` with a correct hypothesis (0 when none).
    pub recall_visible: f64,
    /// Fraction of `with_gt` whose highest-weight hypothesis is wrong.
    pub top1_error: f64,
    /// Mean over `with_gt` of the correct hypothesis' weight (0 if none).
    pub mean_true_weight: f64,
    /// Number of correct hypotheses with a positive `σ_d` (the z sample).
    pub z_count: usize,
    /// Mean of z.
    pub z_mean: f64,
    /// Standard deviation of z (about its mean).
    pub z_std: f64,
    /// Fraction of the z sample with `|z| <= 2`.
    pub z_within_2: f64,
    /// Mean of `(d − d_gt)² / σ_d²`: the factor by which the σ_e² used
    /// should be multiplied for `E[z²] = 1` (the calibration statistic).
    pub z2_mean: f64,
    /// z's standard deviation when the ground truth's own quantization
    /// (`step²/12`) is added to `σ_d²`.
    pub z_std_gtq: f64,
    /// Mean predicted `σ_d` of the correct hypotheses, pixels.
    pub sigma_d_mean: f64,
    /// RMS of `d − d_gt` of the correct hypotheses, pixels.
    pub residual_rms: f64,
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// Aggregate segment scores; `gt_step` is the ground truth's quantization
/// step, pixels (0 for float ground truth).
pub fn aggregate(scores: &[SegmentScore], gt_step: f64) -> SceneMetrics {
    let with: Vec<&SegmentScore> = scores
        .iter()
        .filter(|s| s.outcome != Outcome::NoTruth)
        .collect();
    let n = with.len().max(1) as f64;
    let count = |f: &dyn Fn(&SegmentScore) -> bool| with.iter().filter(|s| f(s)).count() as f64;
    let residuals: Vec<(f64, f64)> = with
        .iter()
        .filter_map(|s| s.residual)
        .filter(|&(_, s)| s > 0.0 && s.is_finite())
        .collect();
    let z: Vec<f64> = residuals.iter().map(|&(r, s)| r / s).collect();
    let gtq = gt_step * gt_step / 12.0;
    let zq: Vec<f64> = residuals
        .iter()
        .map(|&(r, s)| r / (s * s + gtq).sqrt())
        .collect();
    let (z_mean, z_std) = mean_std(&z);
    let zn = z.len().max(1) as f64;
    let nan_if_empty = |x: f64| if z.is_empty() { f64::NAN } else { x };
    SceneMetrics {
        segments: scores.len(),
        with_gt: with.len(),
        recall: count(&|s| s.outcome != Outcome::Missed) / n,
        visible: 0,
        recall_visible: 0.0,
        top1_error: count(&|s| s.outcome != Outcome::Top1Correct) / n,
        mean_true_weight: with.iter().map(|s| s.true_weight).sum::<f64>() / n,
        z_count: z.len(),
        z_mean,
        z_std,
        z_within_2: nan_if_empty(z.iter().filter(|z| z.abs() <= 2.0).count() as f64 / zn),
        z2_mean: nan_if_empty(z.iter().map(|z| z * z).sum::<f64>() / zn),
        z_std_gtq: mean_std(&zq).1,
        sigma_d_mean: nan_if_empty(residuals.iter().map(|r| r.1).sum::<f64>() / zn),
        residual_rms: nan_if_empty((residuals.iter().map(|r| r.0 * r.0).sum::<f64>() / zn).sqrt()),
    }
}

/// The quantization step of a ground-truth map: the smallest gap between
/// distinct known values, pixels (0 when the values are effectively
/// continuous, gap below 1/64 px).
pub fn gt_step(values: impl Iterator<Item = f32>) -> f64 {
    let mut v: Vec<f32> = values.filter(|d| d.is_finite()).collect();
    v.sort_by(f32::total_cmp);
    v.dedup();
    let gap = v
        .windows(2)
        .map(|w| f64::from(w[1] - w[0]))
        .fold(f64::INFINITY, f64::min);
    if gap.is_finite() && gap >= 1.0 / 64.0 {
        gap
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(weight: f64, d: f64, sigma_d: f64) -> DisparityHypothesis {
        DisparityHypothesis { weight, d, sigma_d }
    }

    #[test]
    fn outcomes() {
        assert_eq!(score(&[h(1.0, 10.0, 0.1)], None).outcome, Outcome::NoTruth);
        let s = score(&[h(0.7, 10.2, 0.1), h(0.3, 30.0, 0.1)], Some(10.0));
        assert_eq!(s.outcome, Outcome::Top1Correct);
        assert_eq!(s.true_weight, 0.7);
        let (r, sd) = s.residual.unwrap();
        assert!((r - 0.2).abs() < 1e-12 && sd == 0.1);
        let s = score(&[h(0.3, 10.9, 0.1), h(0.7, 30.0, 0.1)], Some(10.0));
        assert_eq!(s.outcome, Outcome::Recalled);
        assert_eq!(s.true_weight, 0.3);
        let s = score(&[h(1.0, 11.5, 0.1)], Some(10.0));
        assert_eq!(s.outcome, Outcome::Missed);
        assert_eq!(s.residual, None);
        assert_eq!(score(&[], Some(10.0)).outcome, Outcome::Missed);
        // The nearest correct hypothesis is the true one.
        let s = score(&[h(0.5, 10.8, 0.1), h(0.5, 9.9, 0.1)], Some(10.0));
        assert_eq!(s.residual.map(|r| (r.0 * 10.0).round()), Some(-1.0));
    }

    #[test]
    fn aggregate_counts_and_z_statistics() {
        let scores = vec![
            score(&[h(1.0, 10.1, 0.1)], Some(10.0)), // z = 1
            score(&[h(0.4, 19.8, 0.1), h(0.6, 5.0, 0.1)], Some(20.0)), // z = -2, top-1 wrong
            score(&[h(1.0, 50.0, 0.1)], Some(20.0)), // missed
            score(&[h(1.0, 50.0, 0.1)], None),       // no truth
            score(&[h(1.0, 30.3, 0.1)], Some(30.0)), // z = 3
        ];
        let m = aggregate(&scores, 0.0);
        assert_eq!(m.segments, 5);
        assert_eq!(m.with_gt, 4);
        assert!((m.recall - 0.75).abs() < 1e-12);
        assert!((m.top1_error - 0.5).abs() < 1e-12);
        assert!((m.mean_true_weight - (1.0 + 0.4 + 0.0 + 1.0) / 4.0).abs() < 1e-12);
        assert_eq!(m.z_count, 3);
        // z = {1, -2, 3}: mean 2/3, population std sqrt(38/9)
        assert!((m.z_mean - 2.0 / 3.0).abs() < 1e-9);
        assert!((m.z_std - (38.0f64 / 9.0).sqrt()).abs() < 1e-9);
        assert!((m.z_within_2 - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.z2_mean - 14.0 / 3.0).abs() < 1e-9);
        // Adding ground-truth quantization shrinks z.
        let q = aggregate(&scores, 1.0);
        assert!(q.z_std_gtq < m.z_std);
    }

    #[test]
    fn empty_scene_has_nan_z_and_zero_rates() {
        let m = aggregate(&[], 0.0);
        assert_eq!((m.segments, m.with_gt), (0, 0));
        assert_eq!(m.recall, 0.0);
        assert!(m.z_std.is_nan() && m.z_within_2.is_nan());
    }

    #[test]
    fn gt_step_of_quarter_integer_and_float_maps() {
        assert_eq!(gt_step([12.5f32, 12.75, 13.0, 12.5].into_iter()), 0.25);
        assert_eq!(gt_step([5.0f32, 7.0, 6.0, f32::NAN].into_iter()), 1.0);
        assert_eq!(gt_step([7.19f32, 7.1901, 9.0].into_iter()), 0.0);
        assert_eq!(gt_step([3.0f32].into_iter()), 0.0);
    }
}

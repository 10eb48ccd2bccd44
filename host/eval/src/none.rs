//! Fitting and scoring "none of these" (model.md §3.10): the logistic
//! model of `glance_firmware::matching::NoneModel` fitted to the segments
//! of a set of scenes, and its Brier score and reliability diagram against
//! what happened (the truth missing from a mixture).
//!
//! A *sample* is a left segment with ground truth and at least one
//! hypothesis: its features ([`glance_firmware::matching::none_features`])
//! and whether no hypothesis is within 1 px of the truth. A mixture
//! without hypotheses has `p_none = 1` by construction and is left out of
//! the fit and of both scores (counting it would flatter the model against
//! the constant base rate).

use glance_firmware::matching::{none_features, NoneModel, NONE_FEATURES};
use glance_firmware::Thresholds;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::metrics::Outcome;
use super::report::SceneEval;
use super::run::CoreRun;

/// One segment for the fit: its features and whether the truth is missing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoneSample {
    /// [`none_features`] of its mixture.
    pub x: [f32; NONE_FEATURES],
    /// No hypothesis within 1 px of the truth.
    pub missing: bool,
    /// The `p_none` the core gave it (the model it ran with).
    pub p_core: f64,
}

/// The samples of one core run, from its evaluation
/// ([`evaluate`](super::report::evaluate) of the same run: one detail per
/// segment, in the run's order).
pub fn samples(run: &CoreRun, eval: &SceneEval) -> Vec<NoneSample> {
    let th: &Thresholds = &run.config.thresholds;
    run.segments
        .iter()
        .zip(&eval.details)
        .filter(|(s, d)| !s.mixture.hypotheses.is_empty() && d.gt.is_some())
        .map(|(s, d)| NoneSample {
            x: none_features(&s.mixture, th),
            missing: d.outcome == Outcome::Missed,
            p_core: f64::from(s.mixture.p_none),
        })
        .collect()
}

/// Ridge strength of the fit on the non-bias weights (in units of the
/// log-likelihood of one sample, times the sample count): small enough
/// not to matter with hundreds of samples, large enough to keep a
/// separable or constant feature finite.
pub const RIDGE: f64 = 1e-3;

/// Newton steps of the fit at most.
const STEPS: usize = 50;

/// The logistic regression of `missing` on the features (Newton–Raphson
/// on the ridge-penalised log-likelihood). `None` without samples.
pub fn fit(samples: &[NoneSample]) -> Option<NoneModel> {
    if samples.is_empty() {
        return None;
    }
    let n = samples.len() as f64;
    let mut w = DVector::<f64>::zeros(NONE_FEATURES);
    // Start at the base rate: the bias alone.
    let rate = samples.iter().filter(|s| s.missing).count() as f64 / n;
    let rate = rate.clamp(1e-3, 1.0 - 1e-3);
    w[0] = (rate / (1.0 - rate)).ln();
    for _ in 0..STEPS {
        let mut grad = DVector::<f64>::zeros(NONE_FEATURES);
        let mut hess = DMatrix::<f64>::zeros(NONE_FEATURES, NONE_FEATURES);
        for s in samples {
            let x = DVector::from_iterator(NONE_FEATURES, s.x.iter().map(|&v| f64::from(v)));
            let p = sigmoid(w.dot(&x));
            let y = if s.missing { 1.0 } else { 0.0 };
            grad += &x * (p - y);
            hess += &x * x.transpose() * (p * (1.0 - p)).max(1e-9);
        }
        for i in 1..NONE_FEATURES {
            grad[i] += RIDGE * n * w[i];
            hess[(i, i)] += RIDGE * n;
        }
        hess[(0, 0)] += 1e-9 * n;
        let step = hess.cholesky()?.solve(&grad);
        w -= &step;
        if step.amax() < 1e-8 {
            break;
        }
    }
    if !w.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut model = NoneModel::OFF;
    for (m, v) in model.w.iter_mut().zip(w.iter()) {
        *m = *v as f32;
    }
    Some(model)
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// `p_none` of a sample under `model` (the firmware's arithmetic).
pub fn predict(model: &NoneModel, s: &NoneSample) -> f64 {
    f64::from(model.p_of(&s.x))
}

/// Number of bins of the reliability diagram.
pub const BINS: usize = 10;

/// How well the predicted `p_none` of a set of samples matches what
/// happened.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct NoneScore {
    /// Samples scored.
    pub samples: usize,
    /// Of these, truth missing.
    pub missing: usize,
    /// Mean of `(p − missing)²`.
    pub brier: f64,
    /// The same for the constant prediction `base_rate`.
    pub base_brier: f64,
    /// The constant it was compared with (the training samples' rate of
    /// "truth missing").
    pub base_rate: f64,
    /// Mean predicted `p_none`.
    pub mean_p: f64,
    /// The reliability diagram: per bin of predicted `p` (width 1/[`BINS`]),
    /// `(count, mean predicted, observed rate)`.
    pub reliability: Vec<(usize, f64, f64)>,
}

/// Score predictions `p` (one per sample) against the samples, with the
/// constant `base_rate` as the reference.
pub fn score_predictions(samples: &[NoneSample], p: &[f64], base_rate: f64) -> NoneScore {
    let n = samples.len().min(p.len());
    let mut out = NoneScore {
        samples: n,
        base_rate,
        reliability: vec![(0, 0.0, 0.0); BINS],
        ..NoneScore::default()
    };
    if n == 0 {
        return out;
    }
    let mut sums = vec![(0usize, 0.0f64, 0.0f64); BINS];
    for (s, &p) in samples.iter().zip(p) {
        let y = if s.missing { 1.0 } else { 0.0 };
        out.missing += usize::from(s.missing);
        out.brier += (p - y) * (p - y);
        out.base_brier += (base_rate - y) * (base_rate - y);
        out.mean_p += p;
        let bin = ((p * BINS as f64) as usize).min(BINS - 1);
        sums[bin].0 += 1;
        sums[bin].1 += p;
        sums[bin].2 += y;
    }
    let nf = n as f64;
    out.brier /= nf;
    out.base_brier /= nf;
    out.mean_p /= nf;
    out.reliability = sums
        .into_iter()
        .map(|(c, p, y)| {
            if c == 0 {
                (0, 0.0, 0.0)
            } else {
                (c, p / c as f64, y / c as f64)
            }
        })
        .collect();
    out
}

/// The rate of "truth missing" among `samples` (0 without samples).
pub fn base_rate(samples: &[NoneSample]) -> f64 {
    if samples.is_empty() {
        0.0
    } else {
        samples.iter().filter(|s| s.missing).count() as f64 / samples.len() as f64
    }
}

/// Score `model` on `samples` against the constant `base_rate`.
pub fn score_model(model: &NoneModel, samples: &[NoneSample], base_rate: f64) -> NoneScore {
    let p: Vec<f64> = samples.iter().map(|s| predict(model, s)).collect();
    score_predictions(samples, &p, base_rate)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples whose truth is missing with probability `sigmoid(2 − 3 x₃)`
    /// (x₃ = the best weight): the fit finds the generating weights and
    /// beats the base rate.
    #[test]
    fn the_fit_recovers_a_known_model_and_beats_the_base_rate() {
        let mut rng = glance_model::rng::SeededRng::new(7);
        let mut s = Vec::new();
        for _ in 0..4000 {
            let w = rng.next_f64() as f32;
            let mut x = [0.0f32; NONE_FEATURES];
            x[0] = 1.0;
            x[3] = w;
            x[1] = (rng.next_f64() * 2.0) as f32;
            let p = sigmoid(2.0 - 3.0 * f64::from(w));
            s.push(NoneSample {
                x,
                missing: rng.next_f64() < p,
                p_core: 0.0,
            });
        }
        let m = fit(&s).expect("fits");
        assert!((m.w[0] - 2.0).abs() < 0.4, "{:?}", m.w);
        assert!((m.w[3] + 3.0).abs() < 0.5, "{:?}", m.w);
        assert!(m.w[1].abs() < 0.2, "{:?}", m.w);
        let sc = score_model(&m, &s, base_rate(&s));
        assert!(sc.brier < sc.base_brier, "{sc:?}");
        // Calibrated: each well-filled bin's observed rate is near its mean.
        for &(c, p, y) in &sc.reliability {
            if c > 200 {
                assert!((p - y).abs() < 0.08, "{:?}", sc.reliability);
            }
        }
        let total: usize = sc.reliability.iter().map(|b| b.0).sum();
        assert_eq!(total, s.len());
    }

    #[test]
    fn a_constant_label_and_no_samples_stay_finite() {
        assert!(fit(&[]).is_none());
        let s: Vec<NoneSample> = (0..50)
            .map(|i| NoneSample {
                x: [1.0, i as f32 / 10.0, 0.0, 1.0, 2.0, 3.0, 0.0],
                missing: false,
                p_core: 0.0,
            })
            .collect();
        let m = fit(&s).expect("finite with the ridge");
        assert!(m.w.iter().all(|w| w.is_finite()));
        assert!(s.iter().all(|x| predict(&m, x) < 0.05));
        let sc = score_predictions(&[], &[], 0.5);
        assert_eq!(sc.samples, 0);
    }
}

//! "None of these": the chance that no hypothesis of a mixture is the true
//! match (model.md §3.10).
//!
//! A left segment's twin may be missing from the right segments (occluded,
//! outside the right image, broken below `N_min`, below the gradient
//! threshold), and then every hypothesis the matcher offers is a false
//! match. The matcher cannot see that directly, but what it does see tells
//! it apart: few candidates, a weak best score, a short or faint left
//! segment, a disparity range cut by the left border. [`NoneModel`] is a
//! logistic regression on those [`features`] whose weights are fitted on
//! data (`glance eval stereo`, docs/evaluation.md) and sent to the board in
//! the thresholds.
//!
//! ```
//! use glance_firmware::matching::{NoneModel, Mixture};
//! use glance_firmware::Thresholds;
//! // No hypothesis at all: certainly none of these.
//! assert_eq!(NoneModel::OFF.p_none(&Mixture::EMPTY, &Thresholds::DEFAULT), 1.0);
//! ```

use super::Mixture;
use crate::config::Thresholds;

/// Number of features (and weights) of [`NoneModel`].
pub const NONE_FEATURES: usize = 7;

/// The names of the features, in order (the `--set` names of the weights
/// are `none_w0` … `none_w6`).
pub const NONE_FEATURE_NAMES: [&str; NONE_FEATURES] = [
    "bias",
    "ln(1 + candidates)",
    "ln(best score)",
    "best weight",
    "ln(edge points)",
    "ln(1 + |contrast|)",
    "border cut",
];

/// Logits are clamped to `±LOGIT_MAX`: at or below `−LOGIT_MAX` `p_none` is
/// exactly 0, otherwise it is in about `[1.1e-7, 1 − 1.1e-7]`.
pub const LOGIT_MAX: f32 = 16.0;

/// A logistic model of "none of these":
/// `p_none = 1 / (1 + exp(−w · features(m)))`, and 1 for a mixture without
/// hypotheses.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NoneModel {
    /// Weights, one per feature of [`features`] (the first is the bias).
    pub w: [f32; NONE_FEATURES],
}

impl NoneModel {
    /// Off: every mixture with a hypothesis has `p_none = 0`, as the
    /// paper's model assumes.
    pub const OFF: NoneModel = NoneModel {
        w: [-LOGIT_MAX, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    };

    /// The probability that no hypothesis of `m` is the true match, given
    /// the thresholds it was matched with (the disparity range).
    pub fn p_none(&self, m: &Mixture, th: &Thresholds) -> f32 {
        if m.hypotheses.is_empty() {
            return 1.0;
        }
        self.p_of(&features(m, th))
    }

    /// `p_none` for the features `x` of a mixture with hypotheses.
    pub fn p_of(&self, x: &[f32; NONE_FEATURES]) -> f32 {
        let mut z = 0.0f32;
        for (w, x) in self.w.iter().zip(x.iter()) {
            z += w * x;
        }
        // A non-finite weight (never sent by a checked Configure) reads as
        // "no information": the clamp keeps the result a probability.
        let z = if z.is_finite() { z } else { 0.0 };
        if z <= -LOGIT_MAX {
            // Saturated (and [`OFF`](Self::OFF)): exactly 0.
            return 0.0;
        }
        let z = z.min(LOGIT_MAX);
        1.0 / (1.0 + libm::expf(-z))
    }
}

impl Default for NoneModel {
    fn default() -> Self {
        Self::OFF
    }
}

/// The features of mixture `m` (see [`NONE_FEATURE_NAMES`]); every one is
/// finite for any mixture.
///
/// - `ln(1 + candidates)`: candidates that passed every gate;
/// - `ln(best score)`: the unnormalised score of the best hypothesis,
///   floored at `1e-6`;
/// - `best weight`: its weight (1: unambiguous);
/// - `ln(edge points)` and `ln(1 + |contrast|)` of the left segment;
/// - `border cut`: the fraction of the disparity range `[d_min, d_max]`
///   whose right column `u − d` would be left of the right image (the twin
///   of a segment near the left border may be out of view).
pub fn features(m: &Mixture, th: &Thresholds) -> [f32; NONE_FEATURES] {
    let best = m.hypotheses.first();
    let score = best.map_or(0.0, |h| h.image.score);
    let weight = best.map_or(0.0, |h| h.weight);
    let score = if score.is_finite() { score } else { 0.0 };
    let range = th.d_max - th.d_min;
    let cut = if range > 0.0 && range.is_finite() {
        ((th.d_max - m.geometry.u) / range).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let contrast = m.geometry.contrast;
    let contrast = if contrast.is_finite() { contrast } else { 0.0 };
    [
        1.0,
        libm::logf(1.0 + m.candidates as f32),
        libm::logf(score.max(1e-6)),
        if weight.is_finite() { weight } else { 0.0 },
        libm::logf((m.geometry.n as f32).max(1.0)),
        libm::logf(1.0 + libm::fabsf(contrast)),
        if cut.is_finite() { cut } else { 0.0 },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::{Hypothesis, ImageMatch};

    fn one(score: f32, weight: f32, candidates: u16, u: f32) -> Mixture {
        let mut m = Mixture::EMPTY;
        m.candidates = candidates;
        m.geometry.u = u;
        m.geometry.n = 20;
        m.geometry.contrast = 30.0;
        let h = Hypothesis {
            weight,
            mean: [0.0, 1.0],
            cov: [[1e-4, 0.0], [0.0, 1e-3]],
            image: ImageMatch {
                right: 0,
                v_m: 10.0,
                u_left: u,
                u_right: u - 10.0,
                var_left: 0.1,
                var_right: 0.1,
                rho: 1.0,
                score,
            },
        };
        m.hypotheses.push(h).expect("room for one");
        m
    }

    #[test]
    fn off_is_zero_for_a_match_and_one_without() {
        let th = Thresholds::DEFAULT;
        let p = NoneModel::OFF.p_none(&one(0.9, 1.0, 1, 200.0), &th);
        assert_eq!(p, 0.0);
        assert_eq!(NoneModel::OFF.p_none(&Mixture::EMPTY, &th), 1.0);
    }

    #[test]
    fn features_are_finite_on_hostile_values() {
        let th = Thresholds::DEFAULT;
        for (s, w, u) in [
            (f32::NAN, f32::NAN, f32::NAN),
            (f32::INFINITY, 1.0, f32::NEG_INFINITY),
            (0.0, 0.0, -1e30),
            (-3.0, 2.0, 1e30),
        ] {
            let m = one(s, w, u16::MAX, u);
            let x = features(&m, &th);
            assert!(x.iter().all(|x| x.is_finite()), "{x:?}");
            let model = NoneModel {
                w: [f32::MAX, f32::MAX, -f32::MAX, 1.0, 1.0, 1.0, 1.0],
            };
            let p = model.p_none(&m, &th);
            assert!((0.0..=1.0).contains(&p), "{p}");
        }
    }

    #[test]
    fn the_border_cut_is_the_share_of_the_range_out_of_view() {
        let mut th = Thresholds::DEFAULT;
        th.d_min = 0.0;
        th.d_max = 40.0;
        assert_eq!(features(&one(1.0, 1.0, 1, 10.0), &th)[6], 0.75);
        assert_eq!(features(&one(1.0, 1.0, 1, 100.0), &th)[6], 0.0);
        assert_eq!(features(&one(1.0, 1.0, 1, -5.0), &th)[6], 1.0);
    }

    #[test]
    fn a_weight_moves_the_probability_its_way() {
        let th = Thresholds::DEFAULT;
        let m = one(0.5, 0.6, 3, 200.0);
        let mut model = NoneModel {
            w: [0.0; NONE_FEATURES],
        };
        assert!((model.p_none(&m, &th) - 0.5).abs() < 1e-6);
        model.w[1] = 1.0; // more candidates: more likely none
        assert!(model.p_none(&m, &th) > 0.5);
        model.w[1] = 0.0;
        model.w[3] = -2.0; // a dominant best hypothesis: less likely none
        assert!(model.p_none(&m, &th) < 0.5);
    }
}

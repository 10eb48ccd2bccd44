//! Stereo matching of segments and the mixtures it produces (model.md §3).
//!
//! For a left segment `l`, every right segment `r` of the same polarity is a
//! candidate when, with `[v0, v1]` the rows both cover and
//! `v_m = (v0 + v1)/2`:
//! - the overlap ratio `ρ = (v1 − v0 + 1) / max(rows_l, rows_r) >= ρ_min`
//!   (with `rho_shorter`, the gate uses `min(rows_l, rows_r)` instead),
//! - the disparity `d = u_l(v_m) − u_r(v_m)` lies in `[d_min, d_max]`,
//! - `|c_l − c_r| <= Δc_max` and `|ln(k_l/k_r)| <= 3 σ_k` (contrasts `k`),
//!
//! (tested cheapest first, see [`Gate`]). The core does not test every
//! pair: [`ColumnIndex`] sorts the right segments by polarity and column so
//! that each left segment meets only those its disparity range and rows
//! allow (an exact pre-filter: the same mixtures as the full scan). With
//! the uniqueness term, the pass that finds each right segment's best
//! score can keep the candidates it found ([`CandidateCache`], when the
//! core has room for them) for the matching pass, which then tests no pair
//! again.
//!
//! Its score is `s = ρ · exp(−Δc²/2σ_c²) · exp(−ln(k_l/k_r)²/2σ_k²)`, times
//! the intensity similarity of the two sides of the edge when `sigma_i > 0`
//! and the uniqueness term when `uniqueness > 0`
//! ([`match_segment_unique`]; both off in the default thresholds, on in
//! the real-camera preset); with `merge_d > 0` collinear right pieces
//! within `merge_d` of disparity add their scores to one hypothesis. The `K`
//! best (ties: lower right index first) are kept and weighted
//! `w = s / Σ_kept s` (normalising over all candidates and then
//! renormalising over the kept ones gives the same weights).
//!
//! With `support > 0` (the real-camera preset), the mixtures of a frame then
//! support one another before they are emitted ([`Support`]: a hypothesis
//! whose disparity agrees with those of the nearby left segments gains
//! weight, PMF-style relaxation); it changes weights, not hypotheses.
//!
//! The `*_into` forms of the matchers fill a caller's [`Mixture`] (the
//! core builds every mixture of a frame in one buffer); the others return
//! a new one, the same.
//!
//! Triangulation: `Z = f b / d`, `X = b s / (2 d)`, `s = u_l + u_r − 2 cx`;
//! covariance `J diag(σ_l², σ_r²) Jᵀ`, `J` as in model.md §3, with the column
//! variances of [`column_vars`] (model.md §2.4 plus half of `corr_var` each).
//!
//! **Overlap approximation.** model.md §2.4 asks for the column of each segment
//! from its edges in the overlap rows. The firmware keeps only whole-segment
//! sums, so it evaluates each segment's *whole* fit at `v_m`, with the exact
//! variance of that estimate, `σ² (1/n + (v_m − v̄)²/S_vv)`. For a straight
//! edge this estimate is unbiased and at least as precise as the
//! overlap-only fit (it uses more edge points), and its stated variance is
//! its true variance; the test `tests::partial_overlap_variance_is_truthful`
//! checks that on a partly occluded edge. What it does not capture is a
//! segment that bends outside the overlap.

mod assemble;
mod cache;
mod columns;
mod none;
mod score;
mod support;
#[cfg(test)]
mod tests;

pub(crate) use assemble::match_segment_kept_into;
pub use assemble::{
    match_segment, match_segment_found, match_segment_found_into, match_segment_indexed,
    match_segment_replay, match_segment_replay_into, match_segment_traced,
    match_segment_traced_into, match_segment_unique,
};
pub use cache::{
    best_left_scores, best_left_scores_indexed, best_left_scores_kept, best_left_scores_lent,
    CandidateCache, Kept, LentCandidates,
};
pub use columns::{ColumnIndex, Window, BANDED_WINDOW, BAND_ROWS};
pub use none::{
    features as none_features, NoneModel, LOGIT_MAX, NONE_FEATURES, NONE_FEATURE_NAMES,
};
pub use score::{candidate, column_vars, triangulate, Candidate, Gate};
pub use support::{Support, MAX_SUPPORT_ITERATIONS};

use crate::edge::Polarity;
use crate::segment::Segment;
use crate::MAX_HYPOTHESES;

/// One match hypothesis: a weighted 2-D Gaussian floor position in the
/// camera frame (`X` right, `Z` forward, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Hypothesis {
    /// Weight in `(0, 1]`; the weights of a mixture sum to 1.
    pub weight: f32,
    /// Mean `[X, Z]`, metres.
    pub mean: [f32; 2],
    /// Covariance `[[XX, XZ], [XZ, ZZ]]`, m².
    pub cov: [[f32; 2]; 2],
    /// The image measurement behind it.
    pub image: ImageMatch,
}

/// Image-side numbers of a hypothesis (for evaluation and debugging).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ImageMatch {
    /// Index of the right segment in this frame's right segment list.
    pub right: u16,
    /// Row `v_m` at which both columns are evaluated.
    pub v_m: f32,
    /// Left column `u_l(v_m)`, px.
    pub u_left: f32,
    /// Right column `u_r(v_m)`, px.
    pub u_right: f32,
    /// Variance of `u_l`, px².
    pub var_left: f32,
    /// Variance of `u_r`, px².
    pub var_right: f32,
    /// Overlap ratio `ρ`.
    pub rho: f32,
    /// Unnormalised score `s`.
    pub score: f32,
}

impl ImageMatch {
    /// Disparity `d = u_l − u_r`, px.
    pub fn disparity(&self) -> f32 {
        self.u_left - self.u_right
    }

    /// Variance of the disparity, px² (`σ_l² + σ_r²`).
    pub fn var_disparity(&self) -> f32 {
        self.var_left + self.var_right
    }
}

/// Image geometry of a left segment, as carried by its mixture.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SegmentGeometry {
    /// First row (inclusive).
    pub v_top: u16,
    /// Last row (inclusive).
    pub v_bot: u16,
    /// Column of the fit at the mean row, px.
    pub u: f32,
    /// Mean row `v̄`.
    pub v_mean: f32,
    /// Slope, px per row.
    pub slope: f32,
    /// Mean contrast, grey levels.
    pub contrast: f32,
    /// Gradient polarity.
    pub polarity: Polarity,
    /// Number of edge points.
    pub n: u16,
}

impl From<&Segment> for SegmentGeometry {
    fn from(s: &Segment) -> Self {
        Self {
            v_top: s.v_top,
            v_bot: s.v_bot,
            u: s.u_mean,
            v_mean: s.v_mean,
            slope: s.slope,
            contrast: s.contrast,
            polarity: s.polarity,
            n: s.n,
        }
    }
}

/// The observation of one left segment: its geometry and up to
/// [`MAX_HYPOTHESES`] hypotheses (none if it has no candidate match).
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Mixture {
    /// Index of the left segment in this frame's left segment list.
    pub index: u16,
    /// Image geometry of the left segment.
    pub geometry: SegmentGeometry,
    /// Hypotheses, best score first.
    pub hypotheses: heapless::Vec<Hypothesis, MAX_HYPOTHESES>,
    /// Candidates that passed all gates (kept ones included).
    pub candidates: u16,
    /// The probability that none of the hypotheses is the true match
    /// ([`NoneModel`]; 1 without hypotheses). Set by the core as it emits
    /// the mixture; the matchers leave it 0.
    pub p_none: f32,
}

impl Mixture {
    /// No segment, no hypothesis (`const`; a buffer the matchers fill).
    pub const EMPTY: Mixture = Mixture {
        index: 0,
        geometry: SegmentGeometry {
            v_top: 0,
            v_bot: 0,
            u: 0.0,
            v_mean: 0.0,
            slope: 0.0,
            contrast: 0.0,
            polarity: Polarity::Rising,
            n: 0,
        },
        hypotheses: heapless::Vec::new(),
        candidates: 0,
        p_none: 0.0,
    };

    /// Sum of the weights (1 unless there are no hypotheses).
    pub fn weight_sum(&self) -> f32 {
        self.hypotheses.iter().map(|h| h.weight).sum()
    }

    /// Drop the hypotheses whose weight is not positive (a score that
    /// underflowed to 0 beside a positive one, or a relaxed weight that
    /// rounded to 0): they carry no probability, so the others' weights
    /// still sum to 1, and every hypothesis has a weight in `(0, 1]`.
    /// They count as candidates not kept (`Counters::candidates_dropped`).
    pub fn drop_weightless(&mut self) {
        self.hypotheses.retain(|h| h.weight > 0.0);
    }
}

//! Stereo matching of segments and the mixtures it produces (SPEC §3).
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
//! covariance `J diag(σ_l², σ_r²) Jᵀ`, `J` as in SPEC §3, with the column
//! variances of [`column_vars`] (SPEC §2.4 plus half of `corr_var` each).
//!
//! **Overlap approximation.** SPEC §2.4 asks for the column of each segment
//! from its edges in the overlap rows. The firmware keeps only whole-segment
//! sums, so it evaluates each segment's *whole* fit at `v_m`, with the exact
//! variance of that estimate, `σ² (1/n + (v_m − v̄)²/S_vv)`. For a straight
//! edge this estimate is unbiased and at least as precise as the
//! overlap-only fit (it uses more edge points), and its stated variance is
//! its true variance; the test `tests::partial_overlap_variance_is_truthful`
//! checks that on a partly occluded edge. What it does not capture is a
//! segment that bends outside the overlap.

use crate::config::Config;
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
    };

    /// Sum of the weights (1 unless there are no hypotheses).
    pub fn weight_sum(&self) -> f32 {
        self.hypotheses.iter().map(|h| h.weight).sum()
    }
}

/// Triangulate columns `(u_l, u_r)` with variances `(var_l, var_r)`:
/// mean `[X, Z]` (m) and covariance (m²), or `None` if `d <= 0`.
pub fn triangulate(
    cfg: &Config,
    ul: f32,
    ur: f32,
    var_l: f32,
    var_r: f32,
) -> Option<([f32; 2], [[f32; 2]; 2])> {
    let rig = &cfg.rig;
    let d = ul - ur;
    let positive = d > 0.0; // false for NaN too
    if !positive {
        return None;
    }
    let s = ul + ur - 2.0 * rig.cx;
    let b = rig.baseline;
    let z = rig.f * b / d;
    let x = b * s / (2.0 * d);
    let d2 = d * d;
    let j00 = b * (d - s) / (2.0 * d2);
    let j01 = b * (d + s) / (2.0 * d2);
    let j10 = -rig.f * b / d2;
    let j11 = rig.f * b / d2;
    let cxx = j00 * j00 * var_l + j01 * j01 * var_r;
    let cxz = j00 * j10 * var_l + j01 * j11 * var_r;
    let czz = j10 * j10 * var_l + j11 * j11 * var_r;
    Some(([x, z], [[cxx, cxz], [cxz, czz]]))
}

/// Variances of the columns `u_l(v_m)`, `u_r(v_m)` of a match, px²: SPEC
/// §2.4's `σ² (1/n + (v_m − v̄)²/S_vv)` of each segment plus half of
/// [`Thresholds::corr_var`](crate::Thresholds::corr_var) each (a NaN,
/// infinite or negative `corr_var` adds nothing).
pub fn column_vars(cfg: &Config, l: &Segment, r: &Segment, v_m: f32) -> (f32, f32) {
    let c = cfg.thresholds.corr_var;
    let half = if c > 0.0 && c.is_finite() {
        0.5 * c
    } else {
        0.0
    };
    (l.var_at(v_m) + half, r.var_at(v_m) + half)
}

/// Add the score of a further piece `r` (index `ri`, overlap ratio `rho`,
/// score `score`) of the right edge of kept hypothesis `j`; if the piece
/// overlaps more, its geometry replaces the hypothesis'. Keeps `kept`
/// sorted by descending score.
#[allow(clippy::too_many_arguments)]
fn merge_piece(
    cfg: &Config,
    kept: &mut heapless::Vec<Hypothesis, MAX_HYPOTHESES>,
    j: usize,
    l: &Segment,
    r: &Segment,
    ri: usize,
    v_m: f32,
    rho: f32,
    score: f32,
) {
    let Some(h) = kept.get_mut(j) else {
        return;
    };
    let total = h.image.score + score;
    if rho > h.image.rho {
        let (ul, ur) = (l.u_at(v_m), r.u_at(v_m));
        let (var_l, var_r) = column_vars(cfg, l, r, v_m);
        if let Some((mean, cov)) = triangulate(cfg, ul, ur, var_l, var_r) {
            h.mean = mean;
            h.cov = cov;
            h.image = ImageMatch {
                right: ri.min(u16::MAX as usize) as u16,
                v_m,
                u_left: ul,
                u_right: ur,
                var_left: var_l,
                var_right: var_r,
                rho,
                score: total,
            };
        }
    }
    h.image.score = total;
    // Bubble up to keep the order.
    let mut i = j;
    while i > 0 {
        let (Some(a), Some(b)) = (kept.get(i - 1), kept.get(i)) else {
            break;
        };
        if a.image.score >= b.image.score {
            break;
        }
        kept.swap(i - 1, i);
        i -= 1;
    }
}

/// The gate of SPEC §3 a right segment failed as a candidate for a left
/// one. [`candidate`] tests them cheapest first: polarity, shared rows
/// (failing as `Overlap`), disparity, direction, overlap ratio, contrast.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Gate {
    /// Different gradient polarity.
    Polarity,
    /// No shared row, or overlap ratio below `ρ_min`.
    Overlap,
    /// Disparity outside `[d_min, d_max]`.
    Disparity,
    /// Slope difference above `Δc_max`.
    Direction,
    /// Contrast ratio beyond `3 σ_k` (or a non-positive contrast).
    Contrast,
}

/// A right segment that passed every gate of SPEC §3 for a left segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Row `v_m` in the middle of the shared rows.
    pub v_m: f32,
    /// Left column `u_l(v_m)`, px.
    pub u_left: f32,
    /// Right column `u_r(v_m)`, px.
    pub u_right: f32,
    /// Overlap ratio `ρ` (against the longer segment, SPEC §3).
    pub rho: f32,
    /// Unnormalised score `s`.
    pub score: f32,
}

impl Candidate {
    /// All zero (`const`; an unused slot).
    pub const EMPTY: Candidate = Candidate {
        v_m: 0.0,
        u_left: 0.0,
        u_right: 0.0,
        rho: 0.0,
        score: 0.0,
    };
}

/// `f32::max`. On the Cortex-M4 that is a call of `libm`'s `fmaxf` (`y`
/// when `x` is NaN or smaller, else `x`), done here inline; elsewhere it
/// stays `x.max(y)` (the same value but for the order of `-0` and `+0`,
/// which the matcher never compares: its differences of equal values are
/// `+0`).
#[cfg(glance_m4)]
#[inline(always)]
fn fmax(x: f32, y: f32) -> f32 {
    if x.is_nan() || x < y {
        y
    } else {
        x
    }
}

/// `f32::max` (see the Cortex-M4 form).
#[cfg(not(glance_m4))]
#[inline(always)]
fn fmax(x: f32, y: f32) -> f32 {
    x.max(y)
}

/// [`fmax`] for a `y` that is not NaN, in one comparison on the
/// Cortex-M4 (`x >= y` is false exactly when `x` is NaN or smaller).
#[cfg(glance_m4)]
#[inline(always)]
fn fmax_num(x: f32, y: f32) -> f32 {
    if x >= y {
        x
    } else {
        y
    }
}

/// [`fmax`] for a `y` that is not NaN.
#[cfg(not(glance_m4))]
#[inline(always)]
fn fmax_num(x: f32, y: f32) -> f32 {
    x.max(y)
}

/// The rows `[v0, v1]` segments `l` and `r` both cover (`None` without a
/// shared row).
#[inline(always)]
fn shared_rows(l: &Segment, r: &Segment) -> Option<(u16, u16)> {
    let v0 = l.v_top.max(r.v_top);
    let v1 = l.v_bot.min(r.v_bot);
    (v1 >= v0).then_some((v0, v1))
}

/// The middle `v_m` of the shared rows `[v0, v1]` and the columns
/// `u_l(v_m)`, `u_r(v_m)` there (px): the [`Candidate`]'s, bit for bit.
#[inline(always)]
fn columns_at_middle(l: &Segment, r: &Segment, v0: u16, v1: u16) -> (f32, f32, f32) {
    let v_m = 0.5 * (v0 as f32 + v1 as f32);
    (v_m, l.u_at(v_m), r.u_at(v_m))
}

/// The number of shared rows `[v0, v1]` and the overlap ratio `ρ`
/// (against the longer segment): the [`Candidate`]'s, bit for bit.
#[inline(always)]
fn overlap_ratio(l: &Segment, r: &Segment, v0: u16, v1: u16) -> (f32, f32) {
    let overlap = (v1 - v0) as f32 + 1.0;
    let longer = l.rows().max(r.rows()) as f32;
    (overlap, overlap / longer)
}

impl Candidate {
    /// The candidate [`candidate`] finds for `l` and `r` when it passes
    /// every gate with score `score`, computed again from the segments
    /// (the same bits: the same expressions on the same values) without
    /// the gates and the score's `libm` calls. `None` without a shared
    /// row (never the case for a pair that passed).
    #[inline(always)]
    pub fn rebuild(l: &Segment, r: &Segment, score: f32) -> Option<Candidate> {
        let (v0, v1) = shared_rows(l, r)?;
        let (v_m, u_left, u_right) = columns_at_middle(l, r, v0, v1);
        let (_, rho) = overlap_ratio(l, r, v0, v1);
        Some(Candidate {
            v_m,
            u_left,
            u_right,
            rho,
            score,
        })
    }
}

/// Test right segment `r` as a candidate for left segment `l` (module
/// docs): its score, or the first gate it fails.
pub fn candidate(cfg: &Config, l: &Segment, r: &Segment) -> Result<Candidate, Gate> {
    Scorer::new(cfg).candidate(l, r)
}

/// What [`candidate`] takes from the thresholds, with the score's
/// constants computed once (the same expressions, so the same bits) for
/// the many pairs of a frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Scorer {
    d_min: f32,
    d_max: f32,
    dc_max: f32,
    rho_shorter: bool,
    rho_min: f32,
    /// `3 σ_k`.
    contrast_gate: f32,
    /// `1 / max(2 σ_c², MIN_POSITIVE)`, `1 / max(2 σ_k², MIN_POSITIVE)`.
    inv_2sc2: f32,
    inv_2sk2: f32,
    /// `σ_i > 0`, and `2 σ_i²`.
    sides: bool,
    two_si2: f32,
    /// `σ_i,far > 0`, and `2 σ_i,far²`.
    far: bool,
    two_sf2: f32,
}

impl Scorer {
    /// The constants of `cfg`'s thresholds.
    #[inline(always)]
    pub(crate) fn new(cfg: &Config) -> Self {
        let th = &cfg.thresholds;
        Self {
            d_min: th.d_min,
            d_max: th.d_max,
            dc_max: th.dc_max,
            rho_shorter: th.rho_shorter,
            rho_min: th.rho_min,
            contrast_gate: 3.0 * th.sigma_k,
            inv_2sc2: 1.0 / fmax_num(2.0 * th.sigma_c * th.sigma_c, f32::MIN_POSITIVE),
            inv_2sk2: 1.0 / fmax_num(2.0 * th.sigma_k * th.sigma_k, f32::MIN_POSITIVE),
            sides: th.sigma_i > 0.0,
            two_si2: 2.0 * th.sigma_i * th.sigma_i,
            far: th.sigma_i_far > 0.0,
            two_sf2: 2.0 * th.sigma_i_far * th.sigma_i_far,
        }
    }

    /// [`candidate`].
    pub(crate) fn candidate(&self, l: &Segment, r: &Segment) -> Result<Candidate, Gate> {
        if r.polarity != l.polarity {
            return Err(Gate::Polarity);
        }
        let (v0, v1) = shared_rows(l, r).ok_or(Gate::Overlap)?;
        // The cheap gates first (most pairs fail the disparity range); the
        // divisions of the overlap ratio and the logarithm of the contrast
        // ratio only for the few left.
        let (v_m, ul, ur) = columns_at_middle(l, r, v0, v1);
        let d = ul - ur;
        if !(d >= self.d_min && d <= self.d_max && d > 0.0) {
            return Err(Gate::Disparity);
        }
        let dc = l.slope - r.slope;
        let ok = libm::fabsf(dc) <= self.dc_max;
        if !ok {
            return Err(Gate::Direction);
        }
        let (overlap, rho) = overlap_ratio(l, r, v0, v1);
        let rho_gate = if self.rho_shorter {
            overlap / l.rows().min(r.rows()).max(1) as f32
        } else {
            rho
        };
        let ok = rho_gate >= self.rho_min; // NaN thresholds reject
        if !ok {
            return Err(Gate::Overlap);
        }
        if !(l.contrast > 0.0 && r.contrast > 0.0) {
            return Err(Gate::Contrast);
        }
        let lk = libm::logf(l.contrast / r.contrast);
        let ok = libm::fabsf(lk) <= self.contrast_gate;
        if !ok {
            return Err(Gate::Contrast);
        }
        let mut score =
            rho * libm::expf(-dc * dc * self.inv_2sc2) * libm::expf(-lk * lk * self.inv_2sk2);
        if self.sides {
            let e0 = l.sides[0] - r.sides[0];
            let e1 = l.sides[1] - r.sides[1];
            let (near, far) = if e0 * e0 <= e1 * e1 {
                (e0, e1)
            } else {
                (e1, e0)
            };
            score *= libm::expf(-near * near / self.two_si2);
            if self.far {
                score *= libm::expf(-far * far / self.two_sf2);
            }
        }
        Ok(Candidate {
            v_m,
            u_left: ul,
            u_right: ur,
            rho,
            score,
        })
    }
}

/// For every right segment, the best score any left segment gives it
/// (0 when it is nobody's candidate), into `best` (one slot per right
/// segment; extra right segments are ignored). The uniqueness term of
/// [`match_segment_unique`] divides by it.
pub fn best_left_scores(cfg: &Config, lefts: &[Segment], rights: &[Segment], best: &mut [f32]) {
    for b in best.iter_mut() {
        *b = 0.0;
    }
    for l in lefts {
        score_into_best(cfg, l, rights, 0..rights.len(), best);
    }
}

/// [`best_left_scores`] over the windows of a built [`ColumnIndex`]:
/// the same result, without testing pairs whose disparity cannot be in
/// range.
pub fn best_left_scores_indexed<const S: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
) {
    best_left_scores_kept(
        cfg,
        lefts,
        rights,
        index,
        best,
        &mut CandidateCache::<0>::new(),
    );
}

/// [`best_left_scores_indexed`] that also keeps every candidate it finds
/// in `cache` (while it fits), so that the matching pass can take them
/// from there ([`CandidateCache::take`]) instead of testing the pairs again.
pub fn best_left_scores_kept<const S: usize, const P: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
    cache: &mut CandidateCache<P>,
) {
    best_left_scores_into(cfg, lefts, rights, index, best, cache);
}

/// [`best_left_scores_kept`] into the compact store the support lends
/// while it is off ([`Support::lend`]).
pub fn best_left_scores_lent<const S: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
    cache: &mut LentCandidates<'_>,
) {
    best_left_scores_into(cfg, lefts, rights, index, best, cache);
}

/// Where the uniqueness pass keeps the candidates it finds, left segment
/// after left segment ([`CandidateCache`], [`LentCandidates`]).
trait Keep {
    /// Forget everything (a new frame).
    fn clear(&mut self);
    /// Start keeping the next left segment's candidates.
    fn begin(&mut self);
    /// Keep candidate `c` of right segment `ri` (or give up, on this left
    /// segment and every later one).
    fn push(&mut self, ri: usize, c: Candidate);
    /// The current left segment's candidates are all found.
    fn end(&mut self);
}

impl<const P: usize> Keep for CandidateCache<P> {
    fn clear(&mut self) {
        CandidateCache::clear(self);
    }
    #[inline(always)]
    fn begin(&mut self) {
        CandidateCache::begin(self);
    }
    #[inline(always)]
    fn push(&mut self, ri: usize, c: Candidate) {
        CandidateCache::push(self, ri, c);
    }
    #[inline(always)]
    fn end(&mut self) {
        CandidateCache::end(self);
    }
}

fn best_left_scores_into<const S: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
    cache: &mut impl Keep,
) {
    for b in best.iter_mut() {
        *b = 0.0;
    }
    cache.clear();
    let scorer = Scorer::new(cfg);
    for l in lefts {
        cache.begin();
        for ri in index.window(cfg, l, rights) {
            let Some(r) = rights.get(ri) else {
                continue;
            };
            if let Ok(c) = scorer.candidate(l, r) {
                if let Some(b) = best.get_mut(ri) {
                    if c.score > *b {
                        *b = c.score;
                    }
                }
                cache.push(ri, c);
            }
        }
        cache.end();
    }
}

/// The candidates of a frame's left segments as the uniqueness pass
/// ([`best_left_scores_kept`]) found them, for the matching pass: per
/// left segment, in order, a header slot (its number of candidates) and
/// its candidates (right index and [`Candidate`], in increasing right
/// index), while they fit in the `P` slots. From the first left segment
/// that does not fit on, nothing is kept and those are matched over their
/// [`ColumnIndex::window`] again: the same candidates, so the same
/// mixtures. With `P = 0` (the boards' instances) nothing is ever kept.
///
/// Memory: 24 bytes per slot (`24 P`).
#[derive(Clone, Debug)]
pub struct CandidateCache<const P: usize> {
    /// Per slot: a right index, or a header's candidate count.
    right: [u16; P],
    /// Per slot: the candidate (unused in a header slot).
    candidate: [Candidate; P],
    /// Slots in use.
    len: u16,
    /// Left segments `0..complete` are kept whole.
    complete: u16,
    /// The header slot of the left segment being kept ([`NONE`] if it is
    /// not kept).
    head: u16,
    /// The next slot [`take`](Self::take) reads, and the left segment it
    /// belongs to ([`NONE`]: out of order, nothing more to take).
    read: u16,
    next_left: u16,
    /// A left segment did not fit: no later one is kept.
    full: bool,
}

/// No slot (a [`CandidateCache`] index field).
const NONE: u16 = u16::MAX;

impl<const P: usize> Default for CandidateCache<P> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const P: usize> CandidateCache<P> {
    const CHECK: () = assert!(P < NONE as usize, "at most 65534 slots");

    /// An empty cache (`const`; with `P = 0` twelve bytes).
    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK;
        Self {
            right: [0; P],
            candidate: [Candidate::EMPTY; P],
            len: 0,
            complete: 0,
            head: 0,
            read: 0,
            next_left: 0,
            full: false,
        }
    }

    /// Forget everything (a new frame).
    pub fn clear(&mut self) {
        self.len = 0;
        self.complete = 0;
        self.head = NONE;
        self.read = 0;
        self.next_left = 0;
        self.full = P == 0;
    }

    /// Start keeping the next left segment's candidates.
    fn begin(&mut self) {
        self.head = NONE;
        if self.full || self.len as usize >= P {
            self.full = true;
            return;
        }
        self.head = self.len;
        self.len += 1;
    }

    /// Keep candidate `c` of right segment `ri` for the current left
    /// segment (or give up on it, and on every later one, when full).
    fn push(&mut self, ri: usize, c: Candidate) {
        if self.head == NONE {
            return;
        }
        let at = self.len as usize;
        match (
            u16::try_from(ri),
            self.right.get_mut(at),
            self.candidate.get_mut(at),
        ) {
            (Ok(r), Some(slot_r), Some(slot_c)) => {
                *slot_r = r;
                *slot_c = c;
                self.len += 1;
            }
            _ => {
                self.len = self.head;
                self.head = NONE;
                self.full = true;
            }
        }
    }

    /// The current left segment's candidates are all kept.
    fn end(&mut self) {
        let head = core::mem::replace(&mut self.head, NONE);
        if head == NONE {
            return;
        }
        let count = self.len - head - 1;
        match self.right.get_mut(head as usize) {
            Some(slot) if self.complete < NONE - 1 => {
                *slot = count;
                self.complete += 1;
            }
            _ => {
                self.len = head;
                self.full = true;
            }
        }
    }

    /// Read the kept candidates again from the first left segment (the
    /// support's second matching pass).
    pub fn rewind(&mut self) {
        self.read = 0;
        self.next_left = 0;
    }

    /// The kept candidates of left segment `li`, or `None` if it was not
    /// kept. The left segments must be taken in order from 0 (after a
    /// [`clear`](Self::clear) or a [`rewind`](Self::rewind)), each once, as
    /// a matching pass visits them; any other order gets `None` from there
    /// on.
    pub fn take(&mut self, li: usize) -> Option<Kept<'_>> {
        if li != self.next_left as usize || li >= self.complete as usize {
            self.next_left = NONE;
            return None;
        }
        let first = self.read as usize + 1;
        let end = first + *self.right.get(self.read as usize)? as usize;
        let right = self.right.get(first..end)?;
        let candidate = self.candidate.get(first..end)?;
        self.read = end as u16;
        self.next_left += 1;
        Some(Kept { right, candidate })
    }
}

/// The kept candidates of one left segment ([`CandidateCache::take`]).
#[derive(Clone, Copy, Debug)]
pub struct Kept<'a> {
    /// Right indices, increasing.
    right: &'a [u16],
    /// Their candidates.
    candidate: &'a [Candidate],
}

impl<'a> Kept<'a> {
    /// All of them (right index, candidate), in increasing right index:
    /// what [`match_segment_traced`] finds in the window.
    pub fn all(self) -> impl Iterator<Item = (usize, Candidate)> + 'a {
        self.right
            .iter()
            .zip(self.candidate)
            .map(|(&ri, &c)| (ri as usize, c))
    }

    /// Those of the right segments `changes`, in that order: what
    /// [`match_segment_replay`] finds for a trace (a right segment without
    /// a kept candidate has none, and is left out as the replay leaves it).
    pub fn only(self, changes: &'a [u16]) -> impl Iterator<Item = (usize, Candidate)> + 'a {
        changes.iter().filter_map(move |&ri| {
            let k = self.right.binary_search(&ri).ok()?;
            Some((ri as usize, *self.candidate.get(k)?))
        })
    }
}

/// The candidates of a frame's left segments as the uniqueness pass
/// ([`best_left_scores_lent`]) found them, for the matching pass, in
/// memory the neighbourhood support lends while it is off
/// ([`Support::lend`]): per candidate only its right index and score
/// (the rest is cheap to compute again, [`Candidate::rebuild`]), per left
/// segment their count, while they fit. As with [`CandidateCache`], from
/// the first left segment that does not fit on nothing is kept, and those
/// are matched over their [`ColumnIndex::window`] again: the same
/// candidates, so the same mixtures.
///
/// Capacity: `min(right.len(), score.len() / 2)` candidates (each score
/// is two `u16` halves) of `counts.len()` left segments; `4 S` candidates
/// of `S` left segments in a `Support<S>`'s memory.
#[derive(Debug)]
pub struct LentCandidates<'a> {
    /// Per kept left segment, its number of candidates.
    counts: &'a mut [u16],
    /// Per slot, the right index of a candidate.
    right: &'a mut [u16],
    /// Per slot `k`, the score's bits: high half at `2k`, low at `2k + 1`.
    score: &'a mut [u16],
    /// Slots in use.
    len: usize,
    /// The first slot of the left segment being kept.
    start: usize,
    /// Left segments `0..complete` are kept whole.
    complete: usize,
    /// A left segment did not fit: no later one is kept.
    full: bool,
    /// The next slot [`take`](Self::take) reads, and the left segment it
    /// belongs to (`usize::MAX`: out of order, nothing more to take).
    read: usize,
    next_left: usize,
}

impl<'a> LentCandidates<'a> {
    /// An empty store over the given memory (its contents are ignored).
    pub fn new(counts: &'a mut [u16], right: &'a mut [u16], score: &'a mut [u16]) -> Self {
        Self {
            counts,
            right,
            score,
            len: 0,
            start: 0,
            complete: 0,
            full: false,
            read: 0,
            next_left: 0,
        }
    }

    /// Candidate slots.
    pub fn capacity(&self) -> usize {
        self.right.len().min(self.score.len() / 2)
    }

    /// Left segments kept whole.
    pub fn kept(&self) -> usize {
        self.complete
    }

    /// The kept candidates of left segment `li` (right index and score, in
    /// increasing right index), or `None` if it was not kept. In order
    /// from 0, each once, as for [`CandidateCache::take`].
    pub fn take(&mut self, li: usize) -> Option<impl Iterator<Item = (usize, f32)> + '_> {
        if li != self.next_left || li >= self.complete {
            self.next_left = usize::MAX;
            return None;
        }
        let first = self.read;
        let end = first + *self.counts.get(li)? as usize;
        let right = self.right.get(first..end)?;
        let score = self.score.get(2 * first..2 * end)?;
        self.read = end;
        self.next_left += 1;
        Some(right.iter().zip(score.chunks_exact(2)).map(|(&ri, s)| {
            let bits = (*s.first().unwrap_or(&0) as u32) << 16 | *s.get(1).unwrap_or(&0) as u32;
            (ri as usize, f32::from_bits(bits))
        }))
    }
}

impl Keep for LentCandidates<'_> {
    fn clear(&mut self) {
        self.len = 0;
        self.start = 0;
        self.complete = 0;
        self.full = self.capacity() == 0;
        self.read = 0;
        self.next_left = 0;
    }

    #[inline(always)]
    fn begin(&mut self) {
        self.start = self.len;
    }

    #[inline(always)]
    fn push(&mut self, ri: usize, c: Candidate) {
        if self.full {
            return;
        }
        let at = self.len;
        let bits = c.score.to_bits();
        match (
            u16::try_from(ri),
            self.right.get_mut(at),
            self.score.get_mut(2 * at..2 * at + 2),
        ) {
            (Ok(r), Some(slot_r), Some(slot_s)) => {
                *slot_r = r;
                slot_s.copy_from_slice(&[(bits >> 16) as u16, bits as u16]);
                self.len += 1;
            }
            _ => {
                self.len = self.start;
                self.full = true;
            }
        }
    }

    #[inline(always)]
    fn end(&mut self) {
        if self.full {
            return;
        }
        let count = self.len - self.start;
        match (u16::try_from(count), self.counts.get_mut(self.complete)) {
            (Ok(c), Some(slot)) => {
                *slot = c;
                self.complete += 1;
            }
            _ => {
                self.len = self.start;
                self.full = true;
            }
        }
    }
}

fn score_into_best(
    cfg: &Config,
    l: &Segment,
    rights: &[Segment],
    indices: impl Iterator<Item = usize>,
    best: &mut [f32],
) {
    for ri in indices {
        let (Some(r), Some(b)) = (rights.get(ri), best.get_mut(ri)) else {
            continue;
        };
        if let Ok(c) = candidate(cfg, l, r) {
            if c.score > *b {
                *b = c.score;
            }
        }
    }
}

/// Column range `[min, max]` of a segment's fitted line over its rows, px
/// (the fit is affine in `v`, so its extremes are at the end rows).
fn column_span(s: &Segment) -> (f32, f32) {
    let a = s.u_at(s.v_top as f32);
    let b = s.u_at(s.v_bot as f32);
    if a <= b {
        (a, b)
    } else {
        (b, a)
    }
}

/// Right segments sorted by their leftmost column, so that the candidates
/// of a left segment are found by binary search rather than by testing
/// every right segment (the matching step was `O(left × right)`). The
/// short ones (at most [`BAND_ROWS`] rows) are sorted band by band of
/// their first row, so that a left segment looks only at the bands whose
/// short segments can share a row with it, and at the long ones.
///
/// The window of left segment `l`, with column span `[a_l, b_l]`, holds
/// every right segment whose span `[a_r, b_r]` can give a disparity in
/// `[d_min, d_max]`: `b_r >= a_l − d_max − 1` and `a_r <= b_l − d_min + 1`
/// (1 px of slack against rounding), of the same polarity, covering at
/// least one of its rows. It is an exact pre-filter: a right segment
/// outside it fails the polarity, overlap or disparity gate of
/// [`candidate`], so the
/// mixtures are the same as with the full scan, and the window is given
/// in increasing right index so that ties keep the same order. Right
/// segments with a non-finite span cannot pass a finite disparity gate
/// and are left out; with a non-finite `d_min` or `d_max` the window is
/// every right segment.
///
/// Unbanded (the boards' case), a table of column buckets per polarity
/// (in the window scratch's words beyond its bit set) gives a window's
/// first and last entry without a binary search; the window is the same.
///
/// Memory: eighteen bytes per right segment slot (`18 S`).
#[derive(Clone, Debug)]
pub struct ColumnIndex<const S: usize> {
    /// Indexed right segments by group (0: long, or all when not banded;
    /// `1 + band` for the short ones), polarity, then increasing `a_r`:
    /// each entry is `group << 49 | falling << 48 | key(a_r) << 16 |
    /// index` ([`entry`]), with `key` the order-preserving map of an `f32`
    /// to a `u32`, so one integer sort orders them (ties by index) and one
    /// binary search per group finds a column.
    order: [u64; S],
    /// Per right index: `b_r` and the rows, for the window's tests.
    spans: [Span; S],
    /// Entries of `order` in use.
    len: usize,
    /// Right segments indexed (the length of the slice given to `build`).
    rights: usize,
    /// Largest `b_r − a_r` over the indexed long and short segments, px.
    max_extent: [f32; 2],
    /// The short segments are sorted by band (else all are in group 0).
    banded: bool,
    /// Unbanded: the entries of the rising polarity (they come first).
    rising: usize,
    /// Unbanded: the column buckets of [`starts`](Self::starts), their
    /// count (0: none), first column and width, px.
    buckets: usize,
    bucket_x0: f32,
    bucket_px: f32,
    /// Scratch: the window being read, a bit set over right indices
    /// (bit `i % 16` of word `i / 16`; all clear between windows), in the
    /// first `S / 16` words; after them, when unbanded, per polarity and
    /// bucket edge `x0 + c · px` the entries of that polarity whose
    /// `a_r` is below it (so that a window finds its first and last entry
    /// without a binary search).
    window: [u16; S],
}

/// What the window needs of a right segment without reading it.
#[derive(Clone, Copy, Debug)]
struct Span {
    /// Rightmost column of the fit over the segment's rows, px.
    b: f32,
    /// First and last row.
    v_top: u16,
    v_bot: u16,
}

/// An entry of [`ColumnIndex::order`]: group (bits 49..), polarity (bit
/// 48), column key (bits 16..48), right index (bits 0..16).
fn entry(group: u16, polarity: Polarity, key: u32, index: u16) -> u64 {
    (group as u64) << 49
        | ((polarity == Polarity::Falling) as u64) << 48
        | (key as u64) << 16
        | index as u64
}

/// Rows of a band of [`ColumnIndex`]: a right segment of at most this many
/// rows is indexed in the band of its first row (group `1 + v_top /
/// BAND_ROWS`), a longer one in group 0.
pub const BAND_ROWS: u16 = 64;

/// Mean window length, in right segments, above which [`ColumnIndex`]
/// sorts the short segments by band.
pub const BANDED_WINDOW: f32 = 64.0;

/// The [`ColumnIndex`] group of a right segment over rows `v_top..=v_bot`.
fn group(v_top: u16, v_bot: u16) -> u16 {
    if v_bot.saturating_sub(v_top) < BAND_ROWS {
        1 + v_top / BAND_ROWS
    } else {
        0
    }
}

/// Order-preserving map of a finite `f32` to a `u32` (`a < b` ⇔
/// `key(a) < key(b)`; `-0.0` sorts just before `0.0`).
fn key(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

impl<const S: usize> Default for ColumnIndex<S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize> ColumnIndex<S> {
    /// An empty index (`const`, all zero: fits `.bss`).
    pub const fn new() -> Self {
        Self {
            order: [0; S],
            spans: [Span {
                b: 0.0,
                v_top: 0,
                v_bot: 0,
            }; S],
            len: 0,
            rights: 0,
            max_extent: [0.0; 2],
            banded: false,
            rising: 0,
            buckets: 0,
            bucket_x0: 0.0,
            bucket_px: 0.0,
            window: [0; S],
        }
    }

    /// Index `rights` (at most `S` of them, and at most `u16::MAX`;
    /// the rest are left out of every window, as they have no slot) for
    /// the disparity range of `cfg` in `width`-pixel rows. The short
    /// segments are sorted by band only when a window would otherwise hold
    /// many of them (more than [`BANDED_WINDOW`] on average, NaN ranges
    /// never): each band costs a window two more binary searches. Either
    /// way a window holds the same segments.
    pub fn build(&mut self, cfg: &Config, width: usize, rights: &[Segment]) {
        let n = rights.len().min(S).min(u16::MAX as usize);
        self.rights = n;
        // Segments of one polarity (about half) within a window's reach of
        // a column, for segments spread over the `width`-pixel rows.
        let th = &cfg.thresholds;
        let reach = th.d_max - th.d_min + 2.0;
        let per_window = 0.5 * n as f32 * reach / width.max(1) as f32;
        self.build_sorted(rights, per_window > BANDED_WINDOW);
    }

    /// Lend the index's sorted entries as scratch memory (`S` words):
    /// whoever writes them must [`clear`](Self::clear) or
    /// [`build`](Self::build) the index before its next window.
    pub fn lend(&mut self) -> &mut [u64] {
        &mut self.order
    }

    /// Empty the index: every window is empty until the next
    /// [`build`](Self::build).
    pub fn clear(&mut self) {
        self.len = 0;
        self.rights = 0;
        self.rising = 0;
        self.buckets = 0;
    }

    /// [`build`](Self::build) with the banding chosen (tests force both).
    fn build_sorted(&mut self, rights: &[Segment], banded: bool) {
        let n = self.rights;
        self.len = 0;
        self.max_extent = [0.0; 2];
        self.banded = banded;
        for (i, r) in rights.iter().take(n).enumerate() {
            let (a, b) = column_span(r);
            if !(a.is_finite() && b.is_finite()) {
                continue;
            }
            if let (Some(slot), Some(span)) = (self.order.get_mut(self.len), self.spans.get_mut(i))
            {
                *span = Span {
                    b,
                    v_top: r.v_top,
                    v_bot: r.v_bot,
                };
                let g = if self.banded {
                    group(r.v_top, r.v_bot)
                } else {
                    0
                };
                *slot = entry(g, r.polarity, key(a), i as u16);
                self.len += 1;
                let m = &mut self.max_extent[(g > 0) as usize];
                *m = fmax_num(*m, b - a); // b − a finite
            }
        }
        if let Some(order) = self.order.get_mut(..self.len) {
            order.sort_unstable();
        }
        self.starts();
    }

    /// Words of `window` that hold the bit set.
    const BIT_WORDS: usize = S.div_ceil(16);

    /// Fill the bucket table of an unbanded index (none when banded, or
    /// without room for at least two buckets).
    fn starts(&mut self) {
        self.buckets = 0;
        if self.banded || self.len == 0 {
            return;
        }
        let order = self.order.get(..self.len).unwrap_or(&[]);
        let falling = |e: u64| (e >> 48) & 1 == 1;
        self.rising = order.partition_point(|&e| !falling(e));
        let per = (S.saturating_sub(Self::BIT_WORDS) / 2).min(u16::MAX as usize);
        if per < 3 || self.len > u16::MAX as usize {
            return;
        }
        let nb = per - 1;
        // The columns of the entries' `a_r` (from their keys: the first
        // and last of each polarity).
        let unkey = |k: u32| {
            f32::from_bits(if k & 0x8000_0000 != 0 {
                k & 0x7FFF_FFFF
            } else {
                !k
            })
        };
        let a_of = |e: u64| unkey((e >> 16) as u32);
        let ends = [
            order.first(),
            order.get(self.rising.wrapping_sub(1)),
            order.get(self.rising),
            order.last(),
        ];
        let (mut x0, mut x1) = (f32::INFINITY, f32::NEG_INFINITY);
        for e in ends.into_iter().flatten() {
            x0 = x0.min(a_of(*e));
            x1 = x1.max(a_of(*e));
        }
        let px = (x1 + 1.0 - x0) / nb as f32;
        // The edges `x0 + c · px` and a window's bucket `(x − x0) / px` are
        // then exact to far less than the bucket of slack.
        let magnitude = libm::fabsf(x0) + libm::fabsf(x1) + 1.0;
        if !(px.is_finite() && px >= magnitude * (1.0 / 1_048_576.0)) {
            return;
        }
        self.bucket_x0 = x0;
        self.bucket_px = px;
        // Per polarity, the entries below each edge (a merge of the sorted
        // entries with the increasing edges).
        for (p, part) in [(0, 0..self.rising), (1, self.rising..self.len)] {
            let entries = order.get(part).unwrap_or(&[]);
            let mut below = 0usize;
            for c in 0..per {
                let edge = key(x0 + c as f32 * px);
                while entries
                    .get(below)
                    .is_some_and(|&e| ((e >> 16) as u32) < edge)
                {
                    below += 1;
                }
                if c == nb {
                    // The last edge is past every entry (whatever the
                    // rounding of `x0 + nb · px`).
                    below = entries.len();
                }
                if let Some(slot) = self.window.get_mut(Self::BIT_WORDS + p * per + c) {
                    *slot = below as u16;
                }
            }
        }
        self.buckets = nb;
    }

    /// Entries of polarity `p` below the bucket edge at or below `x`
    /// (`down`), or at or above it (else), with one bucket of slack
    /// against rounding: a lower bound, or an upper bound, of those whose
    /// `a_r < x`.
    #[inline(always)]
    fn bucket_count(&self, p: usize, x: f32, down: bool) -> usize {
        let nb = self.buckets;
        let t = (x - self.bucket_x0) / self.bucket_px;
        let c = if down {
            // floor − 1, at least 0.
            if t >= 1.0 {
                ((t as usize).saturating_sub(1)).min(nb)
            } else {
                0
            }
        } else if t >= 0.0 {
            // floor + 2, at most `nb` (the last edge is past every entry).
            ((t as usize).saturating_add(2)).min(nb)
        } else {
            1.min(nb)
        };
        self.window
            .get(Self::BIT_WORDS + p * (nb + 1) + c)
            .map_or(0, |&n| n as usize)
    }

    /// The right indices that can be candidates of `l` (see the type's
    /// docs), in increasing order. `rights` must be the slice given to
    /// [`build`](Self::build).
    pub fn window(&mut self, cfg: &Config, l: &Segment, rights: &[Segment]) -> Window<'_> {
        let th = &cfg.thresholds;
        let n = self.rights.min(rights.len());
        let mut first_word = usize::MAX;
        let mut last_word = 0;
        let mut mark = |bits: &mut [u16; S], i: usize| {
            if let Some(w) = bits.get_mut(i / 16) {
                *w |= 1 << (i % 16);
                first_word = first_word.min(i / 16);
                last_word = last_word.max(i / 16);
            }
        };
        if !(th.d_min.is_finite() && th.d_max.is_finite()) {
            for i in 0..n {
                mark(&mut self.window, i);
            }
        } else {
            let (a_l, b_l) = column_span(l);
            let lo = a_l - th.d_max - 1.0; // b_r must reach this
            let hi = b_l - th.d_min + 1.0; // a_r must not pass this
            if lo.is_finite() && hi.is_finite() {
                let order = self.order.get(..self.len).unwrap_or(&[]);
                // The long segments, then the bands whose short segments
                // (first row in `v_top − BAND_ROWS + 1 ..= v_bot`) can
                // share a row with `l`.
                let bands = if self.banded {
                    l.v_top.saturating_sub(BAND_ROWS - 1) / BAND_ROWS..=l.v_bot / BAND_ROWS
                } else {
                    #[allow(clippy::reversed_empty_ranges)]
                    {
                        1..=0
                    }
                };
                if self.buckets > 0 {
                    // Unbanded: one group, its entries of `l`'s polarity
                    // from the bucket table.
                    let p = (l.polarity == Polarity::Falling) as usize;
                    let base = if p == 1 { self.rising } else { 0 };
                    let extent = self.max_extent[0];
                    let first = base + self.bucket_count(p, lo - extent, true);
                    let end = base + self.bucket_count(p, hi, false);
                    let hi_key = key(hi);
                    for &e in order.get(first..end.max(first)).unwrap_or(&[]) {
                        let i = (e & 0xffff) as usize;
                        if ((e >> 16) as u32) <= hi_key
                            && self.spans.get(i).is_some_and(|sp| {
                                sp.b >= lo && sp.v_top <= l.v_bot && sp.v_bot >= l.v_top
                            })
                        {
                            mark(&mut self.window, i);
                        }
                    }
                    return Window::over(&mut self.window, first_word, last_word);
                }
                let groups = core::iter::once(0).chain(bands.map(|b| b + 1));
                for g in groups {
                    let extent = self.max_extent[(g > 0) as usize];
                    let start_at = entry(g, l.polarity, key(lo - extent), 0);
                    let end_at = entry(g, l.polarity, key(hi), u16::MAX);
                    let first = order.partition_point(|&e| e < start_at);
                    let end = order.partition_point(|&e| e <= end_at);
                    for &e in order.get(first..end.max(first)).unwrap_or(&[]) {
                        let i = (e & 0xffff) as usize;
                        // The disparity and row-overlap gates' necessary
                        // parts.
                        if self.spans.get(i).is_some_and(|sp| {
                            sp.b >= lo && sp.v_top <= l.v_bot && sp.v_bot >= l.v_top
                        }) {
                            mark(&mut self.window, i);
                        }
                    }
                }
            }
        }
        Window::over(&mut self.window, first_word, last_word)
    }
}

/// The right indices of a [`ColumnIndex::window`], in increasing order
/// (a bit set over the right indices, cleared as it is read and when it
/// is dropped, so the next window starts empty).
pub struct Window<'a> {
    bits: &'a mut [u16],
    pos: usize,
    end: usize,
}

impl<'a> Window<'a> {
    /// The window over `bits`' words `first_word..=last_word` (none when
    /// `first_word` is `usize::MAX`: nothing was marked).
    fn over(bits: &'a mut [u16], first_word: usize, last_word: usize) -> Self {
        let (pos, end) = if first_word == usize::MAX {
            (0, 0)
        } else {
            (first_word, last_word + 1)
        };
        Window { bits, pos, end }
    }
}

impl Iterator for Window<'_> {
    type Item = usize;
    fn next(&mut self) -> Option<usize> {
        while self.pos < self.end {
            let w = self.bits.get_mut(self.pos)?;
            if *w != 0 {
                let b = w.trailing_zeros() as usize;
                *w &= *w - 1;
                return Some(self.pos * 16 + b);
            }
            self.pos += 1;
        }
        None
    }
}

impl Drop for Window<'_> {
    fn drop(&mut self) {
        for w in self.bits.get_mut(self.pos..self.end).unwrap_or(&mut []) {
            *w = 0;
        }
    }
}

/// Build the mixture of left segment `l` against all right segments.
pub fn match_segment(cfg: &Config, index: u16, l: &Segment, rights: &[Segment]) -> Mixture {
    match_segment_unique(cfg, index, l, rights, &[])
}

/// [`match_segment`] with the uniqueness term: with `best[j]` the best
/// score right segment `j` gets from any left segment
/// ([`best_left_scores`]), a candidate's score is multiplied by
/// `(s / best[j])^γ`, `γ` = [`Thresholds::uniqueness`](crate::Thresholds::uniqueness):
/// a right edge that another left edge matches better is less likely this
/// one's twin (each edge has at most one twin). Right segments without a
/// slot in `best`, and `γ = 0`, get no term.
pub fn match_segment_unique(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    best: &[f32],
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_over(
        cfg,
        index,
        l,
        rights,
        0..rights.len(),
        best,
        &mut |_| {},
        &mut m,
    );
    m
}

/// [`match_segment_unique`] over the window of a built [`ColumnIndex`]:
/// the same mixture, without testing right segments whose disparity
/// cannot be in range.
pub fn match_segment_indexed<const S: usize>(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    columns: &mut ColumnIndex<S>,
    best: &[f32],
) -> Mixture {
    match_segment_traced(cfg, index, l, rights, columns, best, &mut |_| {})
}

/// [`match_segment_indexed`] that also calls `changed(ri)`, in order, for
/// every right segment `ri` that changed the mixture being built (a kept
/// hypothesis or a piece merged into one). Matching only those right
/// segments, in that order ([`match_segment_replay`]), builds the same
/// hypotheses: the other candidates left the state of the matcher as it
/// was, so leaving them out changes nothing after them either.
#[allow(clippy::too_many_arguments)]
pub fn match_segment_traced<const S: usize>(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    columns: &mut ColumnIndex<S>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_segment_traced_into(cfg, index, l, rights, columns, best, changed, &mut m);
    m
}

/// [`match_segment_traced`] into `out` (its previous content replaced;
/// the core's way, without a copy of the mixture).
#[allow(clippy::too_many_arguments)]
pub fn match_segment_traced_into<const S: usize>(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    columns: &mut ColumnIndex<S>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
    out: &mut Mixture,
) {
    let window = columns.window(cfg, l, rights);
    match_over(cfg, index, l, rights, window, best, changed, out);
}

/// The mixture of [`match_segment_traced`] again, from the right segments
/// it reported (`changes`) and its candidate count `candidates`.
pub fn match_segment_replay(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    best: &[f32],
    changes: &[u16],
    candidates: u16,
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_segment_replay_into(cfg, index, l, rights, best, changes, candidates, &mut m);
    m
}

/// [`match_segment_replay`] into `out` (its previous content replaced).
#[allow(clippy::too_many_arguments)]
pub fn match_segment_replay_into(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    best: &[f32],
    changes: &[u16],
    candidates: u16,
    out: &mut Mixture,
) {
    let indices = changes.iter().map(|&ri| ri as usize);
    match_over(cfg, index, l, rights, indices, best, &mut |_| {}, out);
    out.candidates = candidates;
}

/// [`match_segment_found_into`] over the right indices `indices`
/// (increasing), each tested by [`candidate`].
#[allow(clippy::too_many_arguments)]
fn match_over(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    indices: impl Iterator<Item = usize>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
    out: &mut Mixture,
) {
    let scorer = Scorer::new(cfg);
    let found = indices.filter_map(|ri| {
        let c = scorer.candidate(l, rights.get(ri)?).ok()?;
        Some((ri, c))
    });
    match_segment_found_into(cfg, index, l, rights, found, best, changed, out);
}

/// The matcher proper: the mixture of left segment `l` from its
/// candidates `found` (right index and [`Candidate`], in increasing right
/// index), calling `changed(ri)` for every right segment that changed the
/// kept hypotheses. [`match_segment_traced`] gives it the candidates of
/// its window; the candidates a [`CandidateCache`] kept give the same
/// mixture without testing a pair.
pub fn match_segment_found(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    found: impl Iterator<Item = (usize, Candidate)>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_segment_found_into(cfg, index, l, rights, found, best, changed, &mut m);
    m
}

/// [`match_segment_found`] into `out` (its previous content replaced).
#[allow(clippy::too_many_arguments)]
pub fn match_segment_found_into(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    found: impl Iterator<Item = (usize, Candidate)>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
    out: &mut Mixture,
) {
    let th = &cfg.thresholds;
    let k_keep = th.k_clamped();
    out.index = index;
    out.geometry = SegmentGeometry::from(l);
    out.hypotheses.clear();
    let kept = &mut out.hypotheses;
    let mut candidates: u16 = 0;
    for (ri, c) in found {
        let Some(r) = rights.get(ri) else {
            continue;
        };
        let Candidate {
            v_m,
            u_left: ul,
            u_right: ur,
            rho,
            score,
        } = c;
        let mut score = score;
        if th.uniqueness > 0.0 {
            if let Some(&b) = best.get(ri) {
                if b > 0.0 && score < b {
                    // `powf(x, 1)` is `x` for every `x` that is not NaN
                    // (`libm`'s first special case), and `score / b` is
                    // not NaN here (`0 <= score < b`).
                    let x = score / b;
                    score *= if th.uniqueness == 1.0 {
                        x
                    } else {
                        libm::powf(x, th.uniqueness)
                    };
                }
            }
        }
        let d = ul - ur;
        candidates = candidates.saturating_add(1);
        // Another piece of an already kept right edge: add its score.
        let merge_d = th.merge_d;
        if merge_d > 0.0 {
            if let Some(j) = kept
                .iter()
                .position(|h| libm::fabsf(h.image.disparity() - d) <= merge_d)
            {
                merge_piece(cfg, kept, j, l, r, ri, v_m, rho, score);
                changed(ri);
                continue;
            }
        }
        // Insert into the sorted top-K (descending score, stable).
        let pos = kept
            .iter()
            .position(|h| h.image.score < score)
            .unwrap_or(kept.len());
        if pos >= k_keep {
            continue;
        }
        let (var_l, var_r) = column_vars(cfg, l, r, v_m);
        let Some((mean, cov)) = triangulate(cfg, ul, ur, var_l, var_r) else {
            continue;
        };
        let h = Hypothesis {
            weight: 0.0,
            mean,
            cov,
            image: ImageMatch {
                right: ri.min(u16::MAX as usize) as u16,
                v_m,
                u_left: ul,
                u_right: ur,
                var_left: var_l,
                var_right: var_r,
                rho,
                score,
            },
        };
        if kept.len() >= k_keep {
            kept.pop();
        }
        // `insert`, without its `memmove` call: at the end, then moved
        // down to `pos` (at most K − 1 swaps).
        if kept.push(h).is_err() {
            // Unreachable: a slot was freed above.
            continue;
        }
        let mut j = kept.len() - 1;
        while j > pos {
            kept.swap(j - 1, j);
            j -= 1;
        }
        changed(ri);
    }
    let total: f32 = kept.iter().map(|h| h.image.score).sum();
    let uniform = 1.0 / kept.len().max(1) as f32;
    for h in kept.iter_mut() {
        h.weight = if total > 0.0 {
            h.image.score / total
        } else {
            uniform
        };
    }
    out.candidates = candidates;
}

/// Most relaxation steps of [`Support`] (a larger
/// [`Thresholds::support_iterations`](crate::Thresholds::support_iterations)
/// acts as this).
pub const MAX_SUPPORT_ITERATIONS: u8 = 16;

/// Fixed-point scale of a stored weight (`u16`, `1` = 1/65535).
const WEIGHT_ONE: f32 = 65535.0;
/// Fixed-point scale of a stored disparity, steps per pixel (`u16`:
/// 0 = no hypothesis, disparities up to 4095.9 px).
const DISPARITY_STEPS: f32 = 16.0;

/// Neighbourhood support between the mixtures of one frame (figural
/// continuity, after Pollard, Mayhew & Frisby's PMF): the left segments
/// near one another mostly lie on the same surface, so a hypothesis whose
/// disparity agrees with the hypotheses of the nearby left segments is
/// more likely the true match than one that agrees with none.
///
/// **Relaxation step.** With `w_i(h)` the weight of hypothesis `h` (disparity
/// `d`) of left segment `i`, and `j` every other left segment within
/// `support_gap` rows of `i`'s rows and within `support_radius` px of its
/// column (`Δu = u_i(v_m) − u_j(v_m)` at `v_m`, the middle of their shared
/// rows, or of the gap between them):
/// `w_i(h) ← w_i(h) · (1 + β Σ_j max { w_j(h') : h' compatible with h })`,
/// then renormalised over `i`'s hypotheses, `β` =
/// [`Thresholds::support`](crate::Thresholds::support). `h'` (disparity
/// `d'`) is compatible with `h` when the disparity gradient is within the
/// limit `g` = `support_dg`: `|d − d'| <= g · max(|Δu − (d − d')/2|, 1)`
/// (the separation in the cyclopean image, at least 1 px, so collinear
/// pieces of one edge must agree within `g` px). All segments are updated
/// from the previous step's weights (Jacobi order: the result does not
/// depend on the order of the segments), `support_iterations` times.
///
/// **Use.** [`record`](Self::record) every mixture of the frame,
/// [`relax`](Self::relax), then [`apply`](Self::apply) the relaxed weights
/// to the same mixtures (recomputed: the matcher is deterministic, so
/// hypothesis `k` of a mixture is the recorded one). The support changes
/// weights and their order, never the hypotheses themselves, so recall is
/// unchanged. To recompute a mixture cheaply, trace its first match
/// ([`begin_trace`](Self::begin_trace), [`match_segment_traced`] calling
/// [`trace`](Self::trace), [`end_trace`](Self::end_trace)) and rebuild it
/// from the [`replay`](Self::replay) with [`match_segment_replay`] (only
/// the right segments that changed it; the same mixture).
///
/// **Cost.** [`relax`](Self::relax) finds each segment's neighbours once
/// per frame (the left segments sorted by `u_mean`, a window of them per
/// segment, the row and column tests), with the `K × K` compatibility of
/// their hypotheses as a bit mask; each step is then a weighted maximum
/// and sum over that list, `O(iterations · pairs · K)`. Neighbours that do
/// not fit in the pool (`S` of them, at most 255 per segment) are searched
/// again at every step, with the same result. Memory: disparities and two
/// buffers of weights in 16-bit fixed point, the order, the neighbour pool
/// (4 bytes a neighbour) and counts, and the trace store (`S` entries of
/// 2 bytes, per traced mixture its index, candidate count, change count
/// and changes; mixtures beyond it are matched again in full): `33 S`
/// bytes (3.1 KiB for the 96-segment QVGA core).
/// Weights are stored at least 1/65535, so a relaxed weight stays in
/// `(0, 1]`.
#[derive(Clone, Debug)]
pub struct Support<const S: usize> {
    /// Disparity of each recorded hypothesis, 1/16 px (0: no hypothesis).
    disparity: [[u16; MAX_HYPOTHESES]; S],
    /// Weights, 1/65535: buffer `current` holds the latest step.
    weight: [[[u16; MAX_HYPOTHESES]; S]; 2],
    /// Which buffer of `weight` is the latest (0 or 1).
    current: usize,
    /// Left segments recorded (one past the largest recorded index).
    len: usize,
    /// Scratch of [`relax`](Self::relax): the recorded left segments'
    /// indices by increasing `u_mean` (so each segment meets only those
    /// whose column can be within the radius).
    order: [u16; S],
    /// Largest [`reach`] of the recorded left segments, px.
    reach_max: f32,
    /// Scratch of [`relax`](Self::relax): the neighbours of the left
    /// segments, found once per frame (the tests and the compatibility of
    /// the hypotheses do not change between steps), segment after segment
    /// in the order a step visits them.
    pairs: [Pair; S],
    /// How many of `pairs` are each segment's neighbours (they follow the
    /// previous segment's).
    pair_count: [u8; S],
    /// Segments `0..cached` have their neighbours in `pairs`; the later ones
    /// (the pool was full) are stepped by searching their neighbours again,
    /// with the same result.
    cached: usize,
    /// The first pass's trace of each mixture, for
    /// [`replay`](Self::replay): per recorded segment `[i, candidates,
    /// count]` then the `count` right indices that changed it, segment
    /// after segment while they fit.
    replay: [u16; S],
    /// Entries of `replay` in use.
    replay_len: usize,
    /// Where [`replay`](Self::replay) reads next.
    replay_at: usize,
    /// Head of the trace being made.
    trace_head: usize,
    /// End of the last complete trace.
    replay_done: usize,
    /// The segment being traced does not fit in `replay` (nor any later).
    replay_full: bool,
}

/// A neighbour `j` of a left segment `i` in [`Support`], with the
/// compatibility of their hypotheses: bit `k · K + k'` is set when
/// hypothesis `k` of `i` is compatible with hypothesis `k'` of `j`
/// (`K` = [`MAX_HYPOTHESES`]). Neighbours with no compatible hypothesis
/// give no support and are not stored.
#[derive(Clone, Copy, Debug)]
struct Pair {
    /// Left segment index of the neighbour.
    j: u16,
    /// Compatibility bits.
    mask: u16,
}

const _: () = assert!(MAX_HYPOTHESES * MAX_HYPOTHESES <= 16);

/// Neighbour `k` of [`Support`]'s pool: `pairs[k]`, then two a word in
/// `extra` (`j` in bits 0..16 and `mask` in bits 16..32 of each half).
#[inline(always)]
fn get_pair(pairs: &[Pair], extra: &[u64], k: usize) -> Option<Pair> {
    match pairs.get(k) {
        Some(&p) => Some(p),
        None => {
            let e = k - pairs.len();
            let half = (*extra.get(e / 2)? >> (32 * (e % 2))) as u32;
            Some(Pair {
                j: half as u16,
                mask: (half >> 16) as u16,
            })
        }
    }
}

/// Store neighbour `k` (see [`get_pair`]); false if there is no room.
fn put_pair(pairs: &mut [Pair], extra: &mut [u64], k: usize, p: Pair) -> bool {
    if let Some(slot) = pairs.get_mut(k) {
        *slot = p;
        return true;
    }
    let e = k - pairs.len();
    let Some(w) = extra.get_mut(e / 2) else {
        return false;
    };
    let shift = 32 * (e % 2);
    let half = (p.j as u64 | (p.mask as u64) << 16) << shift;
    *w = (*w & !(0xFFFF_FFFFu64 << shift)) | half;
    true
}

/// How far, px, a left segment's fitted column can be from its `u_mean`
/// at the row where [`Support`] compares it with a neighbour (within its
/// rows, or up to half the gap `gap` beyond them), plus 1 px of slack; NaN
/// when the slope or the mean row is not finite.
fn reach(s: &Segment, gap: u16) -> f32 {
    let rows = fmax(s.v_mean - s.v_top as f32, s.v_bot as f32 - s.v_mean);
    libm::fabsf(s.slope) * (rows + 0.5 * gap as f32 + 1.0) + 1.0
}

/// Recorded disparities (1/16 px, 0 = none) in px.
fn disparities_px(ds: &[u16; MAX_HYPOTHESES]) -> [f32; MAX_HYPOTHESES] {
    let mut d = [0.0f32; MAX_HYPOTHESES];
    for (x, &q) in d.iter_mut().zip(ds.iter()) {
        *x = q as f32 / DISPARITY_STEPS;
    }
    d
}

/// PMF's disparity-gradient test of two hypotheses whose disparities
/// differ by `dd` px, on left segments `du` px apart:
/// `|dd| <= dg · max(|du − dd/2|, 1)` (the cyclopean separation).
#[inline(always)]
fn compatible(du: f32, dd: f32, dg: f32) -> bool {
    let sep = fmax_num(libm::fabsf(du - 0.5 * dd), 1.0);
    libm::fabsf(dd) <= dg * sep
}

impl<const S: usize> Default for Support<S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize> Support<S> {
    /// Empty (cheap and `const`, all bytes zero).
    pub const fn new() -> Self {
        Self {
            disparity: [[0; MAX_HYPOTHESES]; S],
            weight: [[[0; MAX_HYPOTHESES]; S]; 2],
            current: 0,
            len: 0,
            order: [0; S],
            reach_max: 0.0,
            pairs: [Pair { j: 0, mask: 0 }; S],
            pair_count: [0; S],
            cached: 0,
            replay: [0; S],
            replay_len: 0,
            replay_at: 0,
            trace_head: 0,
            replay_done: 0,
            replay_full: false,
        }
    }

    /// Whether the thresholds turn the support on (`β > 0`, finite, and
    /// at least one step).
    pub fn enabled(cfg: &Config) -> bool {
        let th = &cfg.thresholds;
        th.support > 0.0 && th.support.is_finite() && th.support_iterations > 0
    }

    /// Lend the support's memory, while it is off, as a store of the
    /// uniqueness pass's candidates ([`LentCandidates`]: `4 S` of them, of
    /// `S` left segments). Nothing recorded survives: the support must be
    /// [`clear`](Self::clear)ed before it is used again (as a frame with
    /// it on does first).
    pub fn lend(&mut self) -> LentCandidates<'_> {
        self.len = 0;
        self.replay_len = 0;
        self.replay_done = 0;
        LentCandidates::new(
            &mut self.order,
            self.disparity.as_flattened_mut(),
            self.weight.as_flattened_mut().as_flattened_mut(),
        )
    }

    /// Forget the recorded mixtures (start of a frame).
    pub fn clear(&mut self) {
        self.len = 0;
        self.current = 0;
        self.replay_len = 0;
        self.replay_at = 0;
        self.trace_head = 0;
        self.replay_done = 0;
        self.replay_full = false;
    }

    /// Start the trace of the mixture of left segment `i` (then
    /// [`trace`](Self::trace) each change, then
    /// [`end_trace`](Self::end_trace)).
    pub fn begin_trace(&mut self, i: usize) {
        let at = self.replay_len;
        match (u16::try_from(i), self.replay.get_mut(at..at + 3)) {
            (Ok(i), Some(head)) if !self.replay_full => {
                head.copy_from_slice(&[i, 0, 0]);
                self.trace_head = at;
                self.replay_len += 3;
            }
            _ => self.replay_full = true,
        }
    }

    /// Trace one right segment that changed the mixture being traced
    /// (from [`match_segment_traced`]).
    pub fn trace(&mut self, ri: usize) {
        if self.replay_full {
            return;
        }
        match (u16::try_from(ri), self.replay.get_mut(self.replay_len)) {
            (Ok(ri), Some(slot)) => {
                *slot = ri;
                self.replay_len += 1;
            }
            _ => self.replay_full = true,
        }
    }

    /// End the trace of the mixture `m` begun with
    /// [`begin_trace`](Self::begin_trace).
    pub fn end_trace(&mut self, m: &Mixture) {
        if self.replay_full {
            return;
        }
        let head = self.trace_head;
        let count = self.replay_len.saturating_sub(head + 3);
        match (
            u16::try_from(count),
            self.replay.get_mut(head + 1..head + 3),
        ) {
            (Ok(c), Some(h)) => {
                h.copy_from_slice(&[m.candidates, c]);
                self.replay_done = self.replay_len;
            }
            _ => self.replay_full = true,
        }
    }

    /// The complete trace of the mixture of left segment `i`: its
    /// candidate count and the right segments that changed it (for
    /// [`match_segment_replay`]); `None` when it was not traced or did not
    /// fit. Traces are read in the order they were made.
    pub fn replay(&mut self, i: usize) -> Option<(u16, &[u16])> {
        let at = self.replay_at;
        let head = self.replay.get(at..at + 3)?;
        let (seg, candidates, count) = (*head.first()?, *head.get(1)?, *head.get(2)?);
        let end = at + 3 + count as usize;
        if seg as usize != i || end > self.replay_done {
            return None;
        }
        self.replay_at = end;
        Some((candidates, self.replay.get(at + 3..end)?))
    }

    /// Record the mixture of left segment `i` (its hypotheses' disparities
    /// and weights). Indices beyond the capacity `S` are ignored (their
    /// mixtures get no support and give none).
    pub fn record(&mut self, i: usize, m: &Mixture) {
        let (Some(ds), Some(ws)) = (
            self.disparity.get_mut(i),
            self.weight.get_mut(0).and_then(|b| b.get_mut(i)),
        ) else {
            return;
        };
        *ds = [0; MAX_HYPOTHESES];
        *ws = [0; MAX_HYPOTHESES];
        for ((d, w), h) in ds.iter_mut().zip(ws.iter_mut()).zip(m.hypotheses.iter()) {
            // `as` saturates (NaN to 0); a positive disparity is at least 1.
            *d = ((h.image.disparity() * DISPARITY_STEPS) as u16).max(1);
            *w = quantize_weight(h.weight);
        }
        // Left segments recorded out of order leave empty slots between.
        for k in self.len..i {
            if let (Some(d), Some(w)) = (
                self.disparity.get_mut(k),
                self.weight.get_mut(0).and_then(|b| b.get_mut(k)),
            ) {
                *d = [0; MAX_HYPOTHESES];
                *w = [0; MAX_HYPOTHESES];
            }
        }
        self.len = self.len.max(i + 1);
        self.current = 0;
    }

    /// Run the relaxation (type docs) over the recorded mixtures, with the
    /// left segments `lefts` of the frame (index `i` = mixture `i`).
    pub fn relax(&mut self, cfg: &Config, lefts: &[Segment]) {
        self.relax_with(cfg, lefts, S, &mut []);
    }

    /// [`relax`](Self::relax) with more room for neighbours: `extra`
    /// (memory the caller does not need meanwhile, two neighbours a word)
    /// holds those that do not fit the `S` of the pool. The same weights;
    /// fewer segments search their neighbours at every step. True if it
    /// wrote to `extra`.
    pub fn relax_lent(&mut self, cfg: &Config, lefts: &[Segment], extra: &mut [u64]) -> bool {
        self.relax_with(cfg, lefts, usize::MAX, extra)
    }

    /// Every mixture of the first pass was traced whole (so the second
    /// pass replays all of them and needs no [`ColumnIndex`]).
    pub fn traced_all(&self) -> bool {
        !self.replay_full
    }

    /// [`relax`](Self::relax) with at most `pool` neighbours kept (the tests
    /// compare a full pool, a partly full one and none).
    fn relax_with(
        &mut self,
        cfg: &Config,
        lefts: &[Segment],
        pool: usize,
        extra: &mut [u64],
    ) -> bool {
        let th = &cfg.thresholds;
        if !Self::enabled(cfg) {
            return false;
        }
        let beta = th.support;
        let radius = th.support_radius;
        let gap = th.support_gap;
        let dg = th.support_dg;
        let n = self.len.min(lefts.len()).min(S).min(u16::MAX as usize + 1);
        let steps = th.support_iterations.min(MAX_SUPPORT_ITERATIONS);
        let key = |i: u16| lefts.get(i as usize).map_or(f32::NAN, |s| s.u_mean);
        let order = self.order.get_mut(..n).unwrap_or(&mut []);
        for (k, o) in order.iter_mut().enumerate() {
            *o = k as u16;
        }
        // `total_cmp` is a total order (NaN columns sort to the ends).
        order.sort_unstable_by(|&a, &b| key(a).total_cmp(&key(b)));
        self.reach_max = lefts
            .iter()
            .take(n)
            .map(|s| reach(s, gap))
            .filter(|r| r.is_finite())
            .fold(0.0, f32::max);
        let lent = self.find_pairs(n, lefts, radius, gap, dg, pool, extra);
        for _ in 0..steps {
            let src = self.current & 1;
            let dst = src ^ 1;
            let mut at = 0;
            for i in 0..n {
                let new = if i < self.cached {
                    let count = self.pair_count.get(i).map_or(0, |&c| c as usize);
                    at += count;
                    self.step_cached(i, src, beta, at - count..at, extra)
                } else {
                    self.step(i, n, lefts, src, beta, radius, gap, dg)
                };
                if let Some(w) = self.weight.get_mut(dst).and_then(|b| b.get_mut(i)) {
                    *w = new;
                }
            }
            self.current = dst;
        }
        lent
    }

    /// The slice of `order` (the first `n`) whose `u_mean` can be within
    /// the radius of left segment `l` (all of it when the bounds are not
    /// finite).
    fn window<'a>(
        order: &'a [u16; S],
        reach_max: f32,
        n: usize,
        lefts: &[Segment],
        l: &Segment,
        radius: f32,
        gap: u16,
    ) -> &'a [u16] {
        let order = order.get(..n).unwrap_or(&[]);
        let slack = radius + reach(l, gap) + reach_max;
        let (lo, hi) = (l.u_mean - slack, l.u_mean + slack);
        let key = |o: u16| lefts.get(o as usize).map_or(f32::NAN, |s| s.u_mean);
        if lo.is_finite() && hi.is_finite() {
            let first = order.partition_point(|&o| key(o).total_cmp(&lo).is_lt());
            let end = order.partition_point(|&o| key(o).total_cmp(&hi).is_le());
            order.get(first..end.max(first)).unwrap_or(&[])
        } else {
            order
        }
    }

    /// Whether left segment `j` (`lefts[j]`, recorded) is a neighbour of
    /// left segment `i` (`l`): another segment with a hypothesis, rows
    /// within `gap` of each other, and columns within `radius` px at the
    /// middle of the shared rows. Then `j`'s recorded disparities and the
    /// column difference `du = u_l − u_j`, px, there.
    fn neighbour(
        &self,
        i: usize,
        l: &Segment,
        j: usize,
        lefts: &[Segment],
        radius: f32,
        gap: u16,
    ) -> Option<(&[u16; MAX_HYPOTHESES], f32)> {
        let (r, dj) = (lefts.get(j)?, self.disparity.get(j)?);
        if j == i
            || dj.first().is_none_or(|&q| q == 0)
            || r.v_top > l.v_bot.saturating_add(gap)
            || l.v_top > r.v_bot.saturating_add(gap)
        {
            return None;
        }
        let v_m = 0.5 * (l.v_top.max(r.v_top) as f32 + l.v_bot.min(r.v_bot) as f32);
        let du = l.u_at(v_m) - r.u_at(v_m);
        // NaN: not a neighbour.
        (libm::fabsf(du) <= radius).then_some((dj, du))
    }

    /// Fill `pairs` with the neighbours of the first `n` left segments
    /// (those with at least two hypotheses; the others keep their weights)
    /// and the compatibility of their hypotheses, as [`step`](Self::step)
    /// finds them, until the pool (`S`, then two a word in `extra`; at most
    /// `pool`) is full; sets `cached`. True if it wrote to `extra`.
    #[allow(clippy::too_many_arguments)]
    fn find_pairs(
        &mut self,
        n: usize,
        lefts: &[Segment],
        radius: f32,
        gap: u16,
        dg: f32,
        pool: usize,
        extra: &mut [u64],
    ) -> bool {
        let cap = S.saturating_add(2 * extra.len()).min(pool);
        let mut len = 0usize;
        self.cached = 0;
        for i in 0..n {
            let (Some(l), Some(&ds)) = (lefts.get(i), self.disparity.get(i)) else {
                return len > S;
            };
            let mut count = 0u8;
            if ds.get(1).is_some_and(|&q| q != 0) {
                let d = disparities_px(&ds);
                for &o in Self::window(&self.order, self.reach_max, n, lefts, l, radius, gap) {
                    let j = o as usize;
                    let Some((dj, du)) = self.neighbour(i, l, j, lefts, radius, gap) else {
                        continue;
                    };
                    // Branch-free over all `K × K` (the recorded
                    // hypotheses are a prefix: disparity 0 marks the end).
                    let dj_px = disparities_px(dj);
                    let mut mask = 0u16;
                    for (k, (&dk, &q)) in d.iter().zip(ds.iter()).enumerate() {
                        let mut row = 0u16;
                        for (kj, (&dj_k, &qj)) in dj_px.iter().zip(dj.iter()).enumerate() {
                            let ok = compatible(du, dk - dj_k, dg) && qj != 0;
                            row |= (ok as u16) << kj;
                        }
                        if q != 0 {
                            mask |= row << (k * MAX_HYPOTHESES);
                        }
                    }
                    if mask == 0 {
                        // Adds nothing to any hypothesis' support.
                        continue;
                    }
                    if len >= cap {
                        return len > S; // pool full: segments from `i` on search again
                    }
                    if count == u8::MAX {
                        return len > S; // too many to count: the same
                    }
                    if !put_pair(&mut self.pairs, extra, len, Pair { j: o, mask }) {
                        return len > S; // (cannot happen: `len < cap`)
                    }
                    len += 1;
                    count += 1;
                }
            }
            if let Some(c) = self.pair_count.get_mut(i) {
                *c = count;
            }
            self.cached = i + 1;
        }
        len > S
    }

    /// [`step`](Self::step) of a segment whose neighbours are
    /// `pairs[range]` (`i < cached`): the same weights.
    fn step_cached(
        &self,
        i: usize,
        src: usize,
        beta: f32,
        range: core::ops::Range<usize>,
        extra: &[u64],
    ) -> [u16; MAX_HYPOTHESES] {
        let (Some(ds), Some(buf)) = (self.disparity.get(i), self.weight.get(src)) else {
            return [0; MAX_HYPOTHESES];
        };
        let Some(&ws) = buf.get(i) else {
            return [0; MAX_HYPOTHESES];
        };
        if ds.get(1).is_none_or(|&q| q == 0) {
            return ws;
        }
        let mut support = [0.0f32; MAX_HYPOTHESES];
        for p in range.filter_map(|k| get_pair(&self.pairs, extra, k)) {
            // A hypothesis without a compatible one (or a neighbour
            // without a slot, which cannot happen) adds exactly 0.
            let wj = buf.get(p.j as usize).copied().unwrap_or_default();
            let mut best = [0u16; MAX_HYPOTHESES];
            for (k, b) in best.iter_mut().enumerate() {
                // Only the compatible ones (few of the `K`): the largest
                // weight among them, 0 without one (weights are not
                // negative, so the same as the maximum over all with the
                // others masked to 0).
                let mut row = (p.mask >> (k * MAX_HYPOTHESES)) & ((1 << MAX_HYPOTHESES) - 1);
                while row != 0 {
                    let kj = row.trailing_zeros() as usize;
                    row &= row - 1;
                    if let Some(&w) = wj.get(kj) {
                        *b = (*b).max(w);
                    }
                }
            }
            for (s, &b) in support.iter_mut().zip(best.iter()) {
                *s += b as f32 / WEIGHT_ONE;
            }
        }
        renormalise(ds, &ws, &support, beta)
    }

    /// One segment's weights after one step (from buffer `src`).
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        i: usize,
        n: usize,
        lefts: &[Segment],
        src: usize,
        beta: f32,
        radius: f32,
        gap: u16,
        dg: f32,
    ) -> [u16; MAX_HYPOTHESES] {
        let (Some(l), Some(ds), Some(buf)) =
            (lefts.get(i), self.disparity.get(i), self.weight.get(src))
        else {
            return [0; MAX_HYPOTHESES];
        };
        let Some(&ws) = buf.get(i) else {
            return [0; MAX_HYPOTHESES];
        };
        // Fewer than two hypotheses: renormalising leaves the weights as
        // they are.
        if ds.get(1).is_none_or(|&q| q == 0) {
            return ws;
        }
        let d = disparities_px(ds);
        let mut support = [0.0f32; MAX_HYPOTHESES];
        for &o in Self::window(&self.order, self.reach_max, n, lefts, l, radius, gap) {
            let j = o as usize;
            let Some((dj, du)) = self.neighbour(i, l, j, lefts, radius, gap) else {
                continue;
            };
            let Some(wj) = buf.get(j) else {
                continue;
            };
            // The neighbour's disparities in px once, not once per `k`.
            let dj_px = disparities_px(dj);
            for (k, s) in support.iter_mut().enumerate() {
                let Some(&dk) = d.get(k) else {
                    continue;
                };
                if ds.get(k).is_none_or(|&q| q == 0) {
                    continue;
                }
                let mut best = 0u16;
                for ((&qj, &w), &dq) in dj.iter().zip(wj.iter()).zip(dj_px.iter()) {
                    if qj == 0 {
                        break;
                    }
                    // The weight first: the test is pure, and most weights
                    // after the first compatible one are no larger.
                    if w > best && compatible(du, dk - dq, dg) {
                        best = w;
                    }
                }
                *s += best as f32 / WEIGHT_ONE;
            }
        }
        renormalise(ds, &ws, &support, beta)
    }

    /// Give mixture `m` of left segment `i` its relaxed weights: weight
    /// `k` is the relaxed weight of recorded hypothesis `k` (renormalised),
    /// each score is scaled with its weight (so `w = s / Σ s` still holds),
    /// and the hypotheses are put back in descending score order (stable).
    /// A mixture that does not match the record (another hypothesis count)
    /// or an index beyond the record is left as it is.
    pub fn apply(&self, i: usize, m: &mut Mixture) {
        if i >= self.len {
            return;
        }
        let (Some(ds), Some(ws)) = (
            self.disparity.get(i),
            self.weight.get(self.current & 1).and_then(|b| b.get(i)),
        ) else {
            return;
        };
        let recorded = ds.iter().take_while(|&&q| q > 0).count();
        if recorded != m.hypotheses.len() || recorded == 0 {
            return;
        }
        let total_w: f32 = ws.iter().take(recorded).map(|&w| w as f32).sum();
        let total_s: f32 = m.hypotheses.iter().map(|h| h.image.score).sum();
        if total_w <= 0.0 {
            return;
        }
        for (h, &w) in m.hypotheses.iter_mut().zip(ws.iter()) {
            h.weight = w as f32 / total_w;
            if total_s > 0.0 && total_s.is_finite() {
                h.image.score = h.weight * total_s;
            }
        }
        // Insertion sort, descending weight, stable (at most K entries).
        let hs = &mut m.hypotheses;
        for a in 1..hs.len() {
            let mut b = a;
            while b > 0 {
                let (Some(x), Some(y)) = (hs.get(b - 1), hs.get(b)) else {
                    break;
                };
                if x.weight >= y.weight {
                    break;
                }
                hs.swap(b - 1, b);
                b -= 1;
            }
        }
    }
}
/// Weights `ws` (of hypotheses with disparity `ds` > 0) times
/// `1 + β · support`, renormalised and quantised (`ws` when the total is
/// not positive and finite).
fn renormalise(
    ds: &[u16; MAX_HYPOTHESES],
    ws: &[u16; MAX_HYPOTHESES],
    support: &[f32; MAX_HYPOTHESES],
    beta: f32,
) -> [u16; MAX_HYPOTHESES] {
    let mut new = [0.0f32; MAX_HYPOTHESES];
    let mut total = 0.0f32;
    for k in 0..MAX_HYPOTHESES {
        if ds.get(k).is_some_and(|&q| q > 0) {
            let (Some(&w), Some(&s), Some(x)) = (ws.get(k), support.get(k), new.get_mut(k)) else {
                continue;
            };
            *x = w as f32 / WEIGHT_ONE * (1.0 + beta * s);
            total += *x;
        }
    }
    if !(total > 0.0 && total.is_finite()) {
        return *ws;
    }
    let mut out = [0u16; MAX_HYPOTHESES];
    for k in 0..MAX_HYPOTHESES {
        if ds.get(k).is_some_and(|&q| q > 0) {
            if let (Some(o), Some(&x)) = (out.get_mut(k), new.get(k)) {
                *o = quantize_weight(x / total);
            }
        }
    }
    out
}

/// A weight in `[0, 1]` as 1/65535 steps, at least 1 (NaN: 1).
fn quantize_weight(w: f32) -> u16 {
    ((w * WEIGHT_ONE + 0.5) as u16).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Thresholds;

    /// A deterministic xorshift64 stream of `f32` in `[0, 1)` from `seed`.
    fn xorshift(seed: u64) -> impl FnMut() -> f32 {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f32 / (1u64 << 53) as f32
        }
    }

    fn seg(v_top: u16, v_bot: u16, u: f32) -> Segment {
        let n = v_bot - v_top + 1;
        let nf = n as f32;
        Segment {
            v_top,
            v_bot,
            n,
            polarity: Polarity::Rising,
            u_mean: u,
            v_mean: 0.5 * (v_top as f32 + v_bot as f32),
            slope: 0.0,
            s_vv: nf * (nf * nf - 1.0) / 12.0,
            rms: 0.1,
            contrast: 40.0,
            sides: [60.0, 120.0],
            var_edge: 0.01,
        }
    }

    /// A right edge broken into three pieces of 30 rows under a 100-row
    /// left segment: SPEC's gate (ρ against the longer segment) drops every
    /// piece; the real-camera preset offers them and merges them into one
    /// hypothesis at the true disparity, beside a distractor.
    #[test]
    fn broken_right_edge_is_one_hypothesis_with_the_real_camera_preset() {
        let l = seg(0, 99, 100.0);
        let rights = [
            seg(0, 29, 80.0),
            seg(35, 64, 80.2),
            seg(70, 99, 79.9),
            seg(40, 69, 60.0), // another edge, 40 px disparity
        ];
        let mut cfg = Config::DEFAULT;
        let m = match_segment(&cfg, 0, &l, &rights);
        assert!(m.hypotheses.is_empty(), "{m:?}");
        cfg.thresholds = Thresholds::REAL_CAMERA;
        let m = match_segment(&cfg, 0, &l, &rights);
        assert_eq!(m.candidates, 4);
        assert_eq!(m.hypotheses.len(), 2, "{m:?}");
        let top = &m.hypotheses[0];
        assert!((top.image.disparity() - 20.0).abs() < 0.3, "{top:?}");
        // Three pieces' scores against one: three times the weight.
        assert!((top.weight - 0.75).abs() < 0.01, "{m:?}");
        assert!((m.weight_sum() - 1.0).abs() < 1e-5);
        let other = &m.hypotheses[1];
        assert!((other.image.disparity() - 40.0).abs() < 1e-3);
    }

    /// Two right edges with the same geometry and contrast: the intensity
    /// term picks the one whose sides look like the left edge's (only one
    /// side needs to agree: at an occlusion edge the other side is another
    /// surface), the uniqueness term demotes a right edge another left
    /// edge matches better, and `corr_var` adds to the disparity variance.
    #[test]
    fn intensity_uniqueness_and_correlated_variance() {
        let l = seg(0, 99, 100.0); // sides [60, 120]
        let mut twin = seg(0, 99, 80.0);
        twin.sides = [150.0, 121.0]; // right side agrees, left is occluded
        let mut other = seg(0, 99, 70.0);
        other.sides = [90.0, 150.0];
        let rights = [other, twin];
        let mut cfg = Config::DEFAULT;
        cfg.thresholds.rho_shorter = true;
        let m = match_segment(&cfg, 0, &l, &rights);
        assert_eq!(m.hypotheses.len(), 2);
        assert!((m.hypotheses[0].weight - 0.5).abs() < 1e-6, "{m:?}");
        cfg.thresholds.sigma_i = 10.0;
        let m = match_segment(&cfg, 0, &l, &rights);
        let top = &m.hypotheses[0];
        assert!((top.image.disparity() - 20.0).abs() < 1e-4, "{m:?}");
        assert!(top.weight > 0.98, "{m:?}");
        // Uniqueness: a second left edge whose sides equal the twin's
        // claims it; the first left edge's weight on it drops.
        cfg.thresholds.sigma_i = 40.0;
        let mut l2 = seg(0, 99, 95.0);
        l2.sides = twin.sides;
        let lefts = [l, l2];
        let mut best = [0.0f32; 2];
        best_left_scores(&cfg, &lefts, &rights, &mut best);
        let plain = match_segment(&cfg, 0, &l, &rights);
        cfg.thresholds.uniqueness = 1.0;
        let unique = match_segment_unique(&cfg, 0, &l, &rights, &best);
        let score = |m: &Mixture| {
            m.hypotheses
                .iter()
                .find(|h| h.image.right == 1)
                .map_or(0.0, |h| h.image.score)
        };
        let (p, u) = (score(&plain), score(&unique));
        assert!(best[1] > p, "{best:?} {p}");
        assert!((u - p * p / best[1]).abs() < 1e-5, "{p} {u} {best:?}");
        // Correlated variance.
        let v0 = plain.hypotheses[0].image.var_disparity();
        cfg.thresholds.corr_var = 0.1;
        let m = match_segment(&cfg, 0, &l, &rights);
        let v1 = m.hypotheses[0].image.var_disparity();
        assert!((v1 - v0 - 0.1).abs() < 1e-6, "{v0} {v1}");
        cfg.thresholds.corr_var = f32::NAN;
        let m = match_segment(&cfg, 0, &l, &rights);
        assert_eq!(m.hypotheses[0].image.var_disparity(), v0);
    }

    /// A mixture of left segment `index` (column 100 px) with hypotheses
    /// `(weight, disparity)`, best first.
    fn mixture(index: u16, l: &Segment, hyps: &[(f32, f32)]) -> Mixture {
        let mut hypotheses = heapless::Vec::new();
        for &(w, d) in hyps {
            let h = Hypothesis {
                weight: w,
                mean: [0.0, 1.0],
                cov: [[1.0, 0.0], [0.0, 1.0]],
                image: ImageMatch {
                    right: 0,
                    v_m: l.v_mean,
                    u_left: l.u_mean,
                    u_right: l.u_mean - d,
                    var_left: 0.01,
                    var_right: 0.01,
                    rho: 1.0,
                    score: 2.0 * w,
                },
            };
            hypotheses.push(h).unwrap();
        }
        Mixture {
            index,
            geometry: SegmentGeometry::from(l),
            hypotheses,
            candidates: hyps.len() as u16,
        }
    }

    fn support_cfg() -> Config {
        let mut cfg = Config::REAL_CAMERA;
        cfg.thresholds.support = 1.0;
        cfg
    }

    /// Record, relax and apply: the mixtures with their relaxed weights.
    fn relaxed(cfg: &Config, lefts: &[Segment], mixtures: &[Mixture]) -> std::vec::Vec<Mixture> {
        let mut sup = Support::<8>::new();
        sup.clear();
        for (i, m) in mixtures.iter().enumerate() {
            sup.record(i, m);
        }
        sup.relax(cfg, lefts);
        mixtures
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let mut m = m.clone();
                sup.apply(i, &mut m);
                m
            })
            .collect()
    }

    fn top_disparity(m: &Mixture) -> f32 {
        m.hypotheses[0].image.disparity()
    }

    /// Four left edges 10 px apart on one surface (disparity 20): the
    /// second's matcher prefers a wrong twin at 60 px. The neighbours'
    /// support makes 20 its top hypothesis; the weights stay a
    /// distribution in (0, 1], best first, and the hypotheses themselves
    /// (geometry, disparity) are unchanged. An isolated edge far away
    /// keeps its weights; with `support` 0 nothing changes.
    #[test]
    fn support_resolves_an_ambiguous_edge_from_its_neighbours() {
        let lefts = [
            seg(0, 99, 100.0),
            seg(0, 99, 110.0),
            seg(10, 89, 120.0),
            seg(0, 99, 130.0),
            seg(0, 99, 300.0),
        ];
        let ms = [
            mixture(0, &lefts[0], &[(0.9, 20.0), (0.1, 75.0)]),
            mixture(1, &lefts[1], &[(0.55, 60.0), (0.45, 20.2)]),
            mixture(2, &lefts[2], &[(0.8, 19.8), (0.2, 8.0)]),
            mixture(3, &lefts[3], &[(0.7, 20.0), (0.3, 45.0)]),
            mixture(4, &lefts[4], &[(0.6, 20.0), (0.4, 50.0)]),
        ];
        let cfg = support_cfg();
        let out = relaxed(&cfg, &lefts, &ms);
        assert!((top_disparity(&out[1]) - 20.2).abs() < 1e-4, "{:?}", out[1]);
        assert!(out[1].hypotheses[0].weight > 0.9, "{:?}", out[1]);
        for (a, b) in ms.iter().zip(out.iter()) {
            assert!((b.weight_sum() - 1.0).abs() < 1e-5, "{b:?}");
            assert!(b
                .hypotheses
                .iter()
                .all(|h| h.weight > 0.0 && h.weight <= 1.0));
            assert!(b.hypotheses.windows(2).all(|w| w[0].weight >= w[1].weight));
            assert!(b
                .hypotheses
                .windows(2)
                .all(|w| w[0].image.score >= w[1].image.score));
            // Same hypotheses, maybe reordered.
            for h in &a.hypotheses {
                assert!(b
                    .hypotheses
                    .iter()
                    .any(|g| g.image.disparity() == h.image.disparity() && g.mean == h.mean));
            }
        }
        // The isolated edge: its weights, to the 1/65535 fixed point.
        for (h, w) in out[4].hypotheses.iter().zip([0.6, 0.4]) {
            assert!((h.weight - w).abs() < 1e-4, "{:?}", out[4]);
        }
        // Off: unchanged, bit for bit.
        let mut off = cfg;
        off.thresholds.support = 0.0;
        let mut sup = Support::<8>::new();
        for (i, m) in ms.iter().enumerate() {
            sup.record(i, m);
        }
        sup.relax(&off, &lefts);
        assert!(!Support::<8>::enabled(&off));
        assert!(!Support::<8>::enabled(&Config::DEFAULT));
    }

    /// The disparity-gradient limit: two edges 10 px apart, the first sure
    /// of 20 px. A second edge torn between 40 and 22 px gains on 22
    /// (gradient 2 / 9 px of cyclopean separation, within 0.5), and a
    /// second edge torn between 40 and 27 px gains nothing (7 / 6.5,
    /// beyond): its weights stay.
    #[test]
    fn support_respects_the_disparity_gradient_limit() {
        let lefts = [seg(0, 99, 100.0), seg(0, 99, 110.0)];
        let cfg = support_cfg();
        let sure = mixture(0, &lefts[0], &[(0.99, 20.0), (0.01, 80.0)]);
        let near = mixture(1, &lefts[1], &[(0.6, 40.0), (0.4, 22.0)]);
        let out = relaxed(&cfg, &lefts, &[sure.clone(), near]);
        assert!((top_disparity(&out[1]) - 22.0).abs() < 1e-4, "{:?}", out[1]);
        let far = mixture(1, &lefts[1], &[(0.6, 40.0), (0.4, 27.0)]);
        let out = relaxed(&cfg, &lefts, &[sure.clone(), far]);
        assert!((top_disparity(&out[1]) - 40.0).abs() < 1e-4, "{:?}", out[1]);
        assert!(
            (out[1].hypotheses[0].weight - 0.6).abs() < 1e-4,
            "{:?}",
            out[1]
        );
        // Too far apart (radius 20 px), or rows too far apart (gap 20).
        for other in [seg(0, 99, 125.0), seg(130, 160, 110.0)] {
            let lefts = [lefts[0], other];
            let near = mixture(1, &other, &[(0.6, 40.0), (0.4, 20.0)]);
            let out = relaxed(&cfg, &lefts, &[sure.clone(), near]);
            assert!((top_disparity(&out[1]) - 40.0).abs() < 1e-4, "{:?}", out[1]);
        }
        // A collinear piece below, within the gap, supports.
        let piece = seg(110, 150, 100.0);
        let lefts = [lefts[0], piece];
        let m = mixture(1, &piece, &[(0.6, 40.0), (0.4, 20.3)]);
        let out = relaxed(&cfg, &lefts, &[sure, m]);
        assert!((top_disparity(&out[1]) - 20.3).abs() < 1e-4, "{:?}", out[1]);
    }

    /// Jacobi order: relabelling the left segments gives the same relaxed
    /// weights (to the fixed point); and random mixtures, including
    /// non-finite columns and disparities, mismatched and unrecorded
    /// mixtures, never panic and keep the weights a distribution.
    #[test]
    fn support_is_order_free_and_total() {
        let mut rnd = xorshift(0x2545_f491_4f6c_dd1d_u64);
        let cfg = support_cfg();
        for trial in 0..200 {
            let n = 1 + (rnd() * 8.0) as usize;
            let mut lefts = std::vec::Vec::new();
            let mut ms = std::vec::Vec::new();
            for i in 0..n {
                let top = (rnd() * 60.0) as u16;
                let mut l = seg(top, top + 5 + (rnd() * 60.0) as u16, 100.0 + rnd() * 60.0);
                l.slope = (rnd() - 0.5) * 0.2;
                if trial % 17 == 0 && i == 0 {
                    l.u_mean = f32::NAN;
                }
                let k = (rnd() * 4.999) as usize;
                let mut hyps = std::vec::Vec::new();
                let mut total = 0.0;
                for _ in 0..k {
                    let w = 0.05 + rnd();
                    total += w;
                    let d = if trial % 23 == 0 {
                        f32::INFINITY
                    } else {
                        1.0 + rnd() * 40.0
                    };
                    hyps.push((w, d));
                }
                for h in hyps.iter_mut() {
                    h.0 /= total;
                }
                hyps.sort_by(|a, b| b.0.total_cmp(&a.0));
                ms.push(mixture(i as u16, &l, &hyps));
                lefts.push(l);
            }
            let out = relaxed(&cfg, &lefts, &ms);
            // Reverse the labels.
            let rl: std::vec::Vec<Segment> = lefts.iter().rev().copied().collect();
            let rm: std::vec::Vec<Mixture> = ms.iter().rev().cloned().collect();
            let back = relaxed(&cfg, &rl, &rm);
            for (a, b) in out.iter().zip(back.iter().rev()) {
                assert_eq!(a.hypotheses.len(), b.hypotheses.len());
                for (x, y) in a.hypotheses.iter().zip(b.hypotheses.iter()) {
                    assert!(
                        (x.weight - y.weight).abs() < 5e-4,
                        "trial {trial}: {a:?} {b:?}"
                    );
                }
                if !a.hypotheses.is_empty() {
                    assert!((a.weight_sum() - 1.0).abs() < 1e-4, "{a:?}");
                    assert!(a
                        .hypotheses
                        .iter()
                        .all(|h| h.weight > 0.0 && h.weight <= 1.0));
                }
            }
        }
        // Mismatched, unrecorded, out-of-capacity: left as they are.
        let l = seg(0, 9, 100.0);
        let mut sup = Support::<2>::new();
        sup.record(0, &mixture(0, &l, &[(1.0, 20.0)]));
        sup.record(5, &mixture(5, &l, &[(1.0, 20.0)]));
        sup.relax(&cfg, &[l]);
        let mut m = mixture(0, &l, &[(0.7, 20.0), (0.3, 30.0)]);
        let before = m.clone();
        sup.apply(0, &mut m);
        sup.apply(1, &mut m);
        sup.apply(7, &mut m);
        assert_eq!(m, before);
    }

    /// The neighbours cached once per frame give bit for bit the weights of
    /// searching them at every step, with the pool full, partly full
    /// (segments after the overflow search again) or empty.
    #[test]
    fn cached_neighbours_give_the_searched_weights() {
        let mut rnd = xorshift(0x1234_5678_9abc_def1_u64);
        let (mut cached_some, mut partial, mut complete) = (0usize, 0usize, 0usize);
        let mut lent_more = 0usize;
        for trial in 0..150 {
            let mut cfg = support_cfg();
            cfg.thresholds.support_radius = 10.0 + rnd() * 40.0;
            cfg.thresholds.support_dg = 0.1 + rnd();
            cfg.thresholds.support_iterations = 1 + (rnd() * 8.0) as u8;
            let n = 1 + (rnd() * 30.0) as usize;
            let mut lefts = std::vec::Vec::new();
            let mut ms = std::vec::Vec::new();
            for i in 0..n {
                let top = (rnd() * 80.0) as u16;
                let mut l = seg(top, top + 3 + (rnd() * 50.0) as u16, 100.0 + rnd() * 80.0);
                l.slope = (rnd() - 0.5) * 0.5;
                let k = (rnd() * 4.999) as usize;
                let mut hyps = std::vec::Vec::new();
                let mut total = 0.0;
                for _ in 0..k {
                    let w = 0.05 + rnd();
                    total += w;
                    hyps.push((w, 5.0 + rnd() * 10.0));
                }
                for h in hyps.iter_mut() {
                    h.0 /= total;
                }
                hyps.sort_by(|a, b| b.0.total_cmp(&a.0));
                ms.push(mixture(i as u16, &l, &hyps));
                lefts.push(l);
            }
            let run_lent = |pool: usize, extra: usize| {
                let mut sup = Support::<32>::new();
                for (i, m) in ms.iter().enumerate() {
                    sup.record(i, m);
                }
                // Lent words that are not zero (the pool overwrites them).
                let mut lent = std::vec![u64::MAX; extra];
                sup.relax_with(&cfg, &lefts, pool, &mut lent);
                let out: std::vec::Vec<Mixture> = ms
                    .iter()
                    .enumerate()
                    .map(|(i, m)| {
                        let mut m = m.clone();
                        sup.apply(i, &mut m);
                        m
                    })
                    .collect();
                (std::format!("{out:?}"), sup.cached)
            };
            let run = |pool: usize| run_lent(pool, 0);
            // No pool: only the segments before the first neighbour count
            // as cached (they have none).
            let (searched, _) = run(0);
            let (partly, some) = run((trial % 7) * 3);
            // The whole pool (32 neighbours): all segments on some trials.
            let (full, all) = run(usize::MAX);
            partial += (some < n) as usize;
            complete += (all == n) as usize;
            assert_eq!(searched, full, "trial {trial}");
            assert_eq!(searched, partly, "trial {trial}");
            // Lent memory beyond the pool (32 + 2 · 5 neighbours): the same.
            let (lent, more) = run_lent(usize::MAX, 5);
            assert_eq!(searched, lent, "trial {trial}");
            assert!(more >= all);
            lent_more += (more > all) as usize;
            cached_some += some;
        }
        assert!(cached_some > 0 && partial > 0 && complete > 0 && lent_more > 0);
    }

    /// Up to 30 left and 64 right near-vertical segments of one polarity
    /// in a 200 × 160 px patch, and the real-camera thresholds with a
    /// random disparity range and `K`: frames with many candidates per
    /// left segment (pieces to merge, uniqueness terms, dropped ones).
    fn random_real_camera_frame(
        rnd: &mut impl FnMut() -> f32,
    ) -> (
        heapless::Vec<Segment, 64>,
        heapless::Vec<Segment, 64>,
        Config,
    ) {
        fn make(rnd: &mut impl FnMut() -> f32) -> Segment {
            let top = (rnd() * 100.0) as u16;
            let len = 2 + (rnd() * 60.0) as u16;
            let mut s = seg(top, top + len, rnd() * 200.0);
            s.slope = (rnd() - 0.5) * 0.2;
            s.contrast = 30.0 + rnd() * 20.0;
            s.sides = [rnd() * 255.0, rnd() * 255.0];
            s
        }
        let n = (rnd() * 30.0) as usize;
        let lefts: heapless::Vec<Segment, 64> = (0..n).map(|_| make(rnd)).collect();
        let n = (rnd() * 64.0) as usize;
        let rights: heapless::Vec<Segment, 64> = (0..n).map(|_| make(rnd)).collect();
        let mut cfg = Config::DEFAULT;
        cfg.thresholds = Thresholds::REAL_CAMERA;
        cfg.thresholds.d_min = 0.0;
        cfg.thresholds.d_max = 60.0 + rnd() * 60.0;
        cfg.thresholds.k = 1 + (rnd() * 4.0) as u8;
        (lefts, rights, cfg)
    }

    /// Matching again only the right segments a traced match reported, in
    /// their order, gives the same mixture (merged pieces, uniqueness and
    /// dropped candidates included); the trace store reports only complete
    /// traces, in order.
    #[test]
    fn replayed_trace_is_the_same_mixture() {
        let mut rnd = xorshift(0x0bad_cafe_dead_beef_u64);
        let mut index = ColumnIndex::<64>::new();
        let (mut shorter, mut replayed, mut missing) = (0usize, 0usize, 0usize);
        for trial in 0..200 {
            let (lefts, rights, cfg) = random_real_camera_frame(&mut rnd);
            index.build(&cfg, 320, &rights);
            let mut best = [0.0f32; 64];
            best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best);
            // 64 entries: too few for every trace on many trials.
            let mut sup = Support::<64>::new();
            sup.clear();
            let mut expected = std::vec::Vec::new();
            for (i, l) in lefts.iter().enumerate() {
                sup.begin_trace(i);
                let mut changes = std::vec::Vec::new();
                let m = match_segment_traced(
                    &cfg,
                    i as u16,
                    l,
                    &rights,
                    &mut index,
                    &best,
                    &mut |ri| {
                        changes.push(ri as u16);
                        sup.trace(ri)
                    },
                );
                sup.end_trace(&m);
                let plain = match_segment_indexed(&cfg, i as u16, l, &rights, &mut index, &best);
                assert_eq!(std::format!("{m:?}"), std::format!("{plain:?}"));
                let again =
                    match_segment_replay(&cfg, i as u16, l, &rights, &best, &changes, m.candidates);
                assert_eq!(
                    std::format!("{again:?}"),
                    std::format!("{m:?}"),
                    "trial {trial}"
                );
                shorter += (changes.len() < m.candidates as usize) as usize;
                expected.push((m, changes));
            }
            for (i, l) in lefts.iter().enumerate() {
                let Some((candidates, changes)) = sup.replay(i) else {
                    missing += 1;
                    continue;
                };
                replayed += 1;
                let (m, ch) = &expected[i];
                assert_eq!(changes, &ch[..]);
                let again =
                    match_segment_replay(&cfg, i as u16, l, &rights, &best, changes, candidates);
                assert_eq!(std::format!("{again:?}"), std::format!("{m:?}"));
            }
        }
        assert!(shorter > 0 && replayed > 0 && missing > 0);
    }

    #[test]
    fn kept_candidates_give_the_window_mixtures() {
        let mut rnd = xorshift(0x5eed_f00d_1234_9876_u64);
        let mut index = ColumnIndex::<64>::new();
        // 64 slots hold every candidate of most trials; 12 run out part way.
        let mut roomy = CandidateCache::<64>::new();
        let mut tight = CandidateCache::<12>::new();
        let mut counts = [0usize; 2];
        for _ in 0..200 {
            let (lefts, rights, cfg) = random_real_camera_frame(&mut rnd);
            index.build(&cfg, 320, &rights);
            let mut best = [0.0f32; 64];
            best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best);
            let frame = (&cfg, &lefts[..], &rights[..], &best[..]);
            let a = check_kept(&mut roomy, frame, &mut index);
            let b = check_kept(&mut tight, frame, &mut index);
            for (c, n) in counts.iter_mut().zip([a.0 + b.0, a.1 + b.1]) {
                *c += n;
            }
        }
        assert!(counts[0] > 0 && counts[1] > 0, "kept / not kept {counts:?}");
        // Out of order: nothing (the caller falls back to the window).
        let mut cache = CandidateCache::<64>::new();
        cache.clear();
        assert!(cache.take(1).is_none());
        assert!(cache.take(0).is_none());
    }

    /// The uniqueness term's shortcut for `γ = 1`: `libm::powf(x, 1)` is
    /// `x`, bit for bit, over `[0, 1]` (every 97th `f32` there, and the
    /// ends).
    #[test]
    fn powf_of_one_is_the_identity() {
        let one = 1.0f32.to_bits();
        for bits in (0..=one).step_by(97).chain([one, 1]) {
            let x = f32::from_bits(bits);
            assert_eq!(libm::powf(x, 1.0).to_bits(), bits, "{x:e}");
        }
    }

    /// The support's lent memory keeps the uniqueness pass's candidates as
    /// right index and score, and the candidates rebuilt from them give
    /// the window's mixtures bit for bit, with room for all, for some
    /// (the rest fall back to the window) and for none; out of order,
    /// nothing is taken.
    #[test]
    fn lent_candidates_give_the_window_mixtures() {
        let mut rnd = xorshift(0x0bad_cafe_5eed_1234_u64);
        let mut index = ColumnIndex::<64>::new();
        let mut sup = Support::<64>::new();
        let (mut kept, mut not_kept, mut trials_cut) = (0usize, 0usize, 0usize);
        for trial in 0..200 {
            let (lefts, rights, cfg) = random_real_camera_frame(&mut rnd);
            index.build(&cfg, 320, &rights);
            let mut best = [0.0f32; 64];
            best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best);
            // The support's own memory, and smaller stores over it.
            let mut lent = sup.lend();
            assert_eq!(lent.capacity(), 4 * 64);
            let (mut counts, mut right, mut score) = ([0u16; 64], [0u16; 64], [0u16; 128]);
            let cut = 1 + trial % 8;
            let mut small = LentCandidates::new(&mut counts, &mut right[..cut], &mut score);
            let mut none = LentCandidates::new(&mut [], &mut [], &mut []);
            for store in [&mut lent, &mut small, &mut none] {
                let mut again = [0.0f32; 64];
                best_left_scores_lent(&cfg, &lefts, &rights, &mut index, &mut again, store);
                assert_eq!(again.map(f32::to_bits), best.map(f32::to_bits));
                if store.kept() < lefts.len() {
                    trials_cut += 1;
                }
                for (i, l) in lefts.iter().enumerate() {
                    let plain =
                        match_segment_indexed(&cfg, i as u16, l, &rights, &mut index, &best);
                    let Some(found) = store.take(i) else {
                        not_kept += 1;
                        continue;
                    };
                    kept += 1;
                    let found = found.map(|(ri, s)| {
                        let c = Candidate::rebuild(l, &rights[ri], s).expect("a shared row");
                        assert_eq!(Ok(c), candidate(&cfg, l, &rights[ri]));
                        (ri, c)
                    });
                    let m =
                        match_segment_found(&cfg, i as u16, l, &rights, found, &best, &mut |_| {});
                    assert_eq!(std::format!("{m:?}"), std::format!("{plain:?}"), "left {i}");
                }
            }
        }
        assert!(
            kept > 0 && not_kept > 0 && trials_cut > 0,
            "{kept} {not_kept} {trials_cut}"
        );
        let mut lent = sup.lend();
        lent.clear();
        assert!(lent.take(1).is_none());
        assert!(lent.take(0).is_none(), "out of order: nothing more");
        // The support works after lending its memory.
        sup.clear();
        assert!(sup.replay(0).is_none());
    }

    /// Fill `cache` by the uniqueness pass of `frame` and check, for every
    /// left segment it kept, that its candidates give the window's mixture
    /// and trace, and after a rewind the replay's mixture for that trace.
    /// Returns how many left segments were kept and how many not.
    fn check_kept<const P: usize>(
        cache: &mut CandidateCache<P>,
        (cfg, lefts, rights, best): (&Config, &[Segment], &[Segment], &[f32]),
        index: &mut ColumnIndex<64>,
    ) -> (usize, usize) {
        let mut again = [0.0f32; 64];
        best_left_scores_kept(cfg, lefts, rights, index, &mut again, cache);
        let bits = |b: &[f32]| b.iter().map(|x| x.to_bits()).collect::<std::vec::Vec<_>>();
        assert_eq!(bits(&again), bits(best));
        let (mut kept, mut not_kept) = (0, 0);
        let mut traces = std::vec::Vec::new();
        for (i, l) in lefts.iter().enumerate() {
            let mut traced = std::vec::Vec::new();
            let plain = match_segment_traced(cfg, i as u16, l, rights, index, best, &mut |ri| {
                traced.push(ri as u16)
            });
            let mut changes = std::vec::Vec::new();
            match cache.take(i) {
                Some(k) => {
                    kept += 1;
                    let m =
                        match_segment_found(cfg, i as u16, l, rights, k.all(), best, &mut |ri| {
                            changes.push(ri as u16)
                        });
                    assert_eq!(std::format!("{m:?}"), std::format!("{plain:?}"), "left {i}");
                    assert_eq!(changes, traced);
                }
                None => not_kept += 1,
            }
            traces.push((traced, plain.candidates));
        }
        cache.rewind();
        for (i, l) in lefts.iter().enumerate() {
            let (changes, candidates) = &traces[i];
            let replay = match_segment_replay(cfg, i as u16, l, rights, best, changes, *candidates);
            if let Some(k) = cache.take(i) {
                let mut m = match_segment_found(
                    cfg,
                    i as u16,
                    l,
                    rights,
                    k.only(changes),
                    best,
                    &mut |_| {},
                );
                m.candidates = *candidates;
                assert_eq!(
                    std::format!("{m:?}"),
                    std::format!("{replay:?}"),
                    "left {i}"
                );
            }
        }
        (kept, not_kept)
    }

    #[test]
    fn right_thresholds_replace_only_where_set() {
        let t = Thresholds::DEFAULT.for_right();
        assert_eq!(t, Thresholds::DEFAULT);
        let t = Thresholds {
            t_g_right: 9,
            n_min_right: 4,
            ..Thresholds::DEFAULT
        }
        .for_right();
        assert_eq!((t.t_g, t.n_min), (9, 4));
        let r = Thresholds::REAL_CAMERA.for_right();
        assert_eq!((r.n_min, r.r_max, r.c_max), (5, 2.0, 0.3));
        assert_eq!(r.t_g, Thresholds::DEFAULT.t_g);
    }

    /// The column index is an exact pre-filter: on random segment sets
    /// (slanted, short, long, both polarities, a few non-finite ones) and
    /// random disparity ranges (including non-finite ones), the indexed
    /// best scores and mixtures equal those of the full scan, bit for bit.
    #[test]
    fn column_index_matches_the_full_scan() {
        let mut rnd = xorshift(0x9e37_79b9_7f4a_7c15_u64);
        let mut index = ColumnIndex::<64>::new();
        let mut small = ColumnIndex::<5>::new();
        let best_full_few = |cfg: &Config, lefts: &[Segment], few: &[Segment]| {
            let mut b = [0.0f32; 5];
            best_left_scores(cfg, lefts, few, &mut b);
            b.map(f32::to_bits)
        };
        let mut windows = 0usize;
        let mut full = 0usize;
        // Trials without and with the bucket table.
        let mut bucketed = [0usize; 2];
        for trial in 0..300 {
            let make = |rnd: &mut dyn FnMut() -> f32| {
                let top = (rnd() * 200.0) as u16;
                let len = 2 + (rnd() * 80.0) as u16;
                let mut s = seg(top, top + len, rnd() * 320.0);
                s.slope = (rnd() - 0.5) * 0.4;
                s.contrast = 20.0 + rnd() * 40.0;
                s.sides = [rnd() * 255.0, rnd() * 255.0];
                if rnd() < 0.5 {
                    s.polarity = Polarity::Falling;
                }
                let odd = rnd();
                if odd < 0.02 {
                    s.u_mean = f32::NAN;
                } else if odd < 0.03 {
                    // Far columns: the bucket table's range overflows.
                    s.u_mean = if rnd() < 0.5 { 3.0e38 } else { -3.0e38 };
                } else if odd < 0.04 {
                    s.u_mean = -1.0e6;
                } else if odd < 0.05 {
                    // Clustered far columns: buckets finer than an ulp.
                    s.u_mean = 1.0e6 + rnd();
                }
                s
            };
            let lefts: heapless::Vec<Segment, 64> = (0..(rnd() * 40.0) as usize)
                .map(|_| make(&mut rnd))
                .collect();
            let rights: heapless::Vec<Segment, 64> = (0..(rnd() * 64.0) as usize)
                .map(|_| make(&mut rnd))
                .collect();
            let mut cfg = Config::DEFAULT;
            cfg.thresholds = if trial % 2 == 0 {
                Thresholds::REAL_CAMERA
            } else {
                Thresholds::DEFAULT
            };
            cfg.thresholds.d_min = rnd() * 20.0 - 2.0;
            cfg.thresholds.d_max = cfg.thresholds.d_min + rnd() * 120.0;
            if trial % 37 == 0 {
                cfg.thresholds.d_max = f32::INFINITY;
            }
            // Both layouts of the index (the scenes are too small for
            // `build` to choose the bands).
            index.build(&cfg, 320, &rights);
            if trial % 3 == 0 {
                index.build_sorted(&rights, true);
            }
            bucketed[(index.buckets > 0) as usize] += 1;
            let mut best_full = [0.0f32; 64];
            let mut best_indexed = [0.0f32; 64];
            best_left_scores(&cfg, &lefts, &rights, &mut best_full);
            best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best_indexed);
            assert_eq!(best_full.map(f32::to_bits), best_indexed.map(f32::to_bits));
            for (i, l) in lefts.iter().enumerate() {
                let a = match_segment_unique(&cfg, i as u16, l, &rights, &best_full);
                let b = match_segment_indexed(&cfg, i as u16, l, &rights, &mut index, &best_full);
                assert_eq!(
                    std::format!("{a:?}"),
                    std::format!("{b:?}"),
                    "trial {trial}, left {i}"
                );
                windows += index.window(&cfg, l, &rights).count();
                full += rights.len();
            }
            // An index too small for a bucket table (the sorted search),
            // over the right segments it has slots for.
            let few = &rights[..rights.len().min(5)];
            small.build(&cfg, 320, few);
            let mut best_few = [0.0f32; 5];
            best_left_scores_indexed(&cfg, &lefts, few, &mut small, &mut best_few);
            assert_eq!(best_full_few(&cfg, &lefts, few), best_few.map(f32::to_bits));
            for (i, l) in lefts.iter().enumerate() {
                let a = match_segment_unique(&cfg, i as u16, l, few, &best_few);
                let b = match_segment_indexed(&cfg, i as u16, l, few, &mut small, &best_few);
                assert_eq!(
                    std::format!("{a:?}"),
                    std::format!("{b:?}"),
                    "trial {trial}"
                );
            }
        }
        // The index does prune (else this test checks nothing useful).
        assert!(windows * 2 < full, "windows {windows} of {full}");
        assert!(bucketed[0] > 50 && bucketed[1] > 100, "{bucketed:?}");
    }
}

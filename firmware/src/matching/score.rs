//! The candidate gates and the score of a pair of segments (model.md §3), and
//! the triangulation of a match with its linearised covariance.

use nalgebra::{Matrix2, Vector2};

use crate::arch::fmax_num;
use crate::config::Config;
use crate::segment::Segment;

/// Triangulate columns `(u_l, u_r)` with variances `(var_l, var_r)`:
/// mean `[X, Z]` (m) and covariance (m²), or `None` if `d <= 0` or the
/// result is not a usable Gaussian: a mean that is not finite, or a
/// covariance that is not numerically positive definite in `f32` (a
/// diagonal entry not positive, `XX·ZZ` below the smallest normal `f32`
/// or not finite, or `XX·ZZ <= XZ² (1 + 2⁻²⁰)`, i.e. a correlation within
/// about 5·10⁻⁷ of ±1; with the `f32` rounding of the products that margin
/// makes the exact determinant of the returned entries positive). Only
/// extreme rigs reach these (a baseline or variances so small that the
/// entries underflow).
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
    // The Jacobian's columns, ∂(X, Z)/∂u_l and ∂(X, Z)/∂u_r; then
    // `Σ = J diag(σ_l², σ_r²) Jᵀ = σ_l² j_l j_lᵀ + σ_r² j_r j_rᵀ`.
    let j_l = Vector2::new(b * (d - s) / (2.0 * d2), -rig.f * b / d2);
    let j_r = Vector2::new(b * (d + s) / (2.0 * d2), rig.f * b / d2);
    let cov: Matrix2<f32> = j_l * j_l.transpose() * var_l + j_r * j_r.transpose() * var_r;
    let (xx, xz, zz) = (cov[(0, 0)], cov[(0, 1)], cov[(1, 1)]);
    let p = xx * zz;
    let spd = xx > 0.0
        && zz > 0.0
        && p.is_finite()
        && p >= f32::MIN_POSITIVE
        && p > xz * xz * (1.0 + 1.0 / 1_048_576.0);
    if !(spd && x.is_finite() && z.is_finite()) {
        return None;
    }
    Some(([x, z], cov.transpose().into()))
}

/// Variances of the columns `u_l(v_m)`, `u_r(v_m)` of a match, px²: model.md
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

/// The gate of model.md §3 a right segment failed as a candidate for a left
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

/// A right segment that passed every gate of model.md §3 for a left segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Row `v_m` in the middle of the shared rows.
    pub v_m: f32,
    /// Left column `u_l(v_m)`, px.
    pub u_left: f32,
    /// Right column `u_r(v_m)`, px.
    pub u_right: f32,
    /// Overlap ratio `ρ` (against the longer segment, model.md §3).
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

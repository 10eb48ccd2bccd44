//! Edge points on one image row (model.md §2.1): horizontal differentiation
//! `g(u) = I(u+1) − I(u−1)`, local maxima of `|g|` with `|g| >= T_g`,
//! sub-pixel position (a four-sample centroid, see [`EdgeScanner`]),
//! polarity and contrast.
//!
//! [`EdgeScanner`] is the plain reference (one column at a time);
//! [`scan_row`], the one the core uses, finds exactly the same points many
//! columns at a time (word-parallel threshold test, then the local-maximum
//! test and the sub-pixel fit only where it passes: per edge point with
//! integer math and one division on the Cortex-M4F, eight edge points at
//! once in vector lanes on x86-64). Columns are fixed point in
//! 1/[`SUBPIXEL`] px.

/// Fixed-point scale of sub-pixel columns: a column `u` px is stored as
/// `u * SUBPIXEL`.
pub const SUBPIXEL: i32 = 256;

/// Per-edge variance of the sub-pixel column, px², of the detector on
/// noise-free 8-bit edges (the quantization error, model.md §2.4): area-sampled
/// step edges at uniformly random sub-pixel positions, contrast uniform in
/// 24..200 grey levels, intensities rounded to 8 bits. Measured by
/// `edge::tests::sigma_e2_measured_on_synthetic_edges`: 3.0e-5 px², i.e.
/// σ_e ≈ 0.0055 px, against 1/12 px² for integer localisation (on such an
/// edge the four-sample centroid of the central differences is exact, so only
/// the 8-bit rounding remains). Pixel noise is not part of it: it enters
/// per segment through the fit residual, see
/// [`Segment::var_edge`](crate::segment::Segment::var_edge).
pub const SIGMA_E2: f32 = 3.0e-5;

mod scan;
#[cfg(test)]
mod tests;

#[cfg(any(test, not(glance_m4)))]
use scan::scan_row_wide;
#[cfg(any(test, not(glance_m4)))]
pub(crate) use scan::{edge_at_fast, maxima16};
#[cfg(any(test, feature = "testkit", glance_m4))]
pub(crate) use scan::{edge_at_fast_with, passes};

/// Sign of the gradient at an edge point (the wire type, so segments and
/// mixtures need no conversion): `Rising` is `g > 0`, dark to bright left
/// to right.
pub use glance_protocol::Polarity;

/// One edge point of a row. `repr(C)`: the Cortex-M4F scan stores
/// `u_fx`, `contrast` and `sides` (bytes 0..8) with one `STRD`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C)]
pub struct EdgePoint {
    /// Sub-pixel column, 1/[`SUBPIXEL`] px.
    pub u_fx: i32,
    /// Contrast `|g(u)|` at the integer maximum, grey levels (1..=255).
    pub contrast: u16,
    /// Mean intensity on each side of the edge, grey levels: `[left,
    /// right]` = the rounded means of `I(u−5..=u−2)` and `I(u+2..=u+5)`
    /// around the integer maximum `u` (columns clamped to the row),
    /// outside the gradient's support.
    pub sides: [u8; 2],
    /// Gradient sign.
    pub polarity: Polarity,
}

impl EdgePoint {
    /// A zero edge point (to fill buffers).
    pub const EMPTY: EdgePoint = EdgePoint {
        u_fx: 0,
        contrast: 0,
        polarity: Polarity::Rising,
        sides: [0, 0],
    };

    /// Sub-pixel column, px.
    pub fn u(&self) -> f32 {
        self.u_fx as f32 / SUBPIXEL as f32
    }
}

#[inline(always)]
fn grad(row: &[u8], u: usize) -> i32 {
    // Callers guarantee 1 <= u <= len-2; `get` keeps it panic-free anyway.
    match (row.get(u.wrapping_sub(1)), row.get(u + 1)) {
        (Some(&a), Some(&b)) => b as i32 - a as i32,
        _ => 0,
    }
}

/// Iterator over the edge points of one row, in increasing column order.
///
/// Columns 1..=len−2 are examined (the differentiation needs both
/// neighbours); a neighbour `|g|` outside the row counts as 0. A local
/// maximum is `|g(u)| > σ g(u−1)` and `|g(u)| >= σ g(u+1)` with `σ = sign g(u)`
/// (a plateau yields one point, its left end).
///
/// **Sub-pixel position (a documented deviation from model.md §2.1's
/// parabola).** Let `p, p+1` be the maximum and its larger neighbour. The
/// column is the centroid of the signed samples `g(p−1..=p+2)`. On an
/// area-sampled step edge `g` is non-zero on three pixels, which lie in
/// that window whichever pixel noise made the maximum, so the centroid is
/// exact without noise and continuous across the pair boundary. The
/// 3-sample parabola is also exact without noise, but under noise it jumps
/// when the maximum flips to the neighbour: on a 40-grey-level edge with
/// σ_n = 3 it is biased by 0.014 px, against 0.0005 px for the centroid,
/// and that bias does not average out along a vertical segment (it made
/// the stereo NEES too large). The centroid's per-edge variance is about
/// `3.5 σ_n²/C²` px² (parabola `1.5 σ_n²/C²`); the segment's residual
/// variance measures it either way. If the window is degenerate
/// (neighbouring edges of opposite sign) the parabola is used.
#[derive(Clone, Debug)]
pub struct EdgeScanner<'a> {
    row: &'a [u8],
    u: usize,
    t: i32,
}

impl<'a> EdgeScanner<'a> {
    /// Scan `row` with gradient threshold `t_g` (grey levels; 0 acts as 1).
    pub fn new(row: &'a [u8], t_g: u8) -> Self {
        Self {
            row,
            u: 1,
            t: t_g.max(1) as i32,
        }
    }
}

impl Iterator for EdgeScanner<'_> {
    type Item = EdgePoint;

    fn next(&mut self) -> Option<EdgePoint> {
        let row = self.row;
        let n = row.len();
        let t = self.t;
        let span = (2 * t - 2) as u32;
        loop {
            let start = self.u;
            if n < 3 || start + 1 >= n {
                self.u = n;
                return None;
            }
            // I(u−1) and I(u+1) for u = start..=n−2.
            let lo = row.get(start - 1..n - 2)?;
            let hi = row.get(start + 1..n)?;
            let Some(pos) = lo
                .iter()
                .zip(hi)
                .position(|(&a, &b)| (b as i32 - a as i32 + t - 1) as u32 > span)
            else {
                self.u = n;
                return None;
            };
            let u = start + pos;
            self.u = u + 1;
            if let Some(e) = edge_at(row, u) {
                return Some(e);
            }
        }
    }
}

/// The edge point at column `u` if `u` is a local maximum of `|g|` (the
/// caller has checked `|g(u)| >= T_g`); `None` otherwise or if `u` is not
/// in `1..=len−2`.
#[inline(never)]
pub(crate) fn edge_at(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_with(row, u, subpixel)
}

/// [`edge_at`] with the sub-pixel step `sub` ([`subpixel`], or its body
/// inlined where a caller wants its own copy).
#[inline(always)]
pub(crate) fn edge_at_with(
    row: &[u8],
    u: usize,
    sub: impl Fn(&[u8], usize, i32, i32, i32, i32) -> EdgePoint,
) -> Option<EdgePoint> {
    let n = row.len();
    if u == 0 || u + 1 >= n {
        return None;
    }
    let gc = grad(row, u);
    // Neighbours signed along the polarity (not |g|): folding the
    // small neighbour values by `abs` would bias the sub-pixel
    // position under noise.
    let sign = if gc > 0 { 1 } else { -1 };
    let ac = gc * sign;
    let al = if u >= 2 { grad(row, u - 1) * sign } else { 0 };
    let ar = if u + 2 < n {
        grad(row, u + 1) * sign
    } else {
        0
    };
    if !(ac > al && ac >= ar) {
        return None;
    }
    Some(sub(row, u, sign, ac, al, ar))
}

/// Sub-pixel offset of the edge from column `u`, in 1/[`SUBPIXEL`] px:
/// the centroid of the four signed gradients `s = g(p−1..=p+2)` around the
/// pair of largest central samples, `shift = (p − u) · SUBPIXEL`; with a
/// degenerate window (neighbouring edges of opposite sign, `Σ s <= ac/2`)
/// the parabola through the maximum `ac` and its neighbours `al`, `ar`.
#[inline(always)]
pub(crate) fn centroid(s: [i32; 4], shift: i32, ac: i32, al: i32, ar: i32) -> i32 {
    let [s0, s1, s2, s3] = s;
    let den = s0 + s1 + s2 + s3;
    if den * 2 > ac {
        // Rounded (not truncated) division: truncation would bias
        // every column by −1/512 px.
        let num = (-s0 + s2 + 2 * s3) * SUBPIXEL;
        floor_div_clamped(2 * num + den, den) + shift
    } else {
        let den = al - 2 * ac + ar;
        let num = (al - ar) * (SUBPIXEL / 2);
        (if den != 0 { num / den } else { 0 }).clamp(-SUBPIXEL / 2, SUBPIXEL / 2)
    }
}

/// `floor(x / (2·den))` clamped to `−SUBPIXEL/2 ..= 3·SUBPIXEL/2`, for
/// the centroid's `x = 2·num + den` (`1 <= den <= 1020`; `|num| <=
/// 4·255·SUBPIXEL`, so `|x| < 2^19`).
///
/// On the Cortex-M4F an integer division (one instruction). Elsewhere (an
/// integer division costs tens of cycles on x86) a multiplication by a
/// reciprocal from [`RECIPROCAL`], exact for these operands: with `d =
/// 2·den`, `x' = x + 128·d` (`0 < x' < 2^20` whenever the result is above
/// the clamp's low end) and `m = ceil(2^31 / d)`, `floor(x'·m / 2^31) =
/// floor(x'/d)` for every `0 <= x' < 2^20` because `m·d − 2^31 < d <=
/// 2^11 = 2^(31−20)` (Granlund and Montgomery's condition).
/// `floor_div_matches_integer_division` also checks it at both sides of
/// every multiple of every `d` in the range.
#[inline(always)]
fn floor_div_clamped(x: i32, den: i32) -> i32 {
    #[cfg(glance_m4)]
    {
        crate::arch::cortex_m4::fmath::floor_div_clamped(x, den)
    }
    #[cfg(not(glance_m4))]
    {
        floor_div_mul(x, den)
    }
}

/// Largest centroid denominator `den` (four gradients of at most 255).
#[cfg(any(test, not(glance_m4)))]
const DEN_MAX: usize = 4 * 255;

/// `RECIPROCAL[den] = ceil(2^31 / (2·den))` for `den = 1..=1020` (entry
/// 0 unused): the multipliers of [`floor_div_mul`].
#[cfg(any(test, not(glance_m4)))]
static RECIPROCAL: [u32; DEN_MAX + 1] = {
    let mut t = [0u32; DEN_MAX + 1];
    let mut den = 1;
    while den <= DEN_MAX {
        let d = 2 * den as u64;
        t[den] = (1u64 << 31).div_ceil(d) as u32;
        den += 1;
    }
    t
};

/// The multiply-by-reciprocal twin of [`floor_div_clamped`] (hosts;
/// tested on every target).
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
pub(crate) fn floor_div_mul(x: i32, den: i32) -> i32 {
    const LO: i32 = SUBPIXEL / 2;
    let xs = x.wrapping_add(2 * LO * den);
    let m = RECIPROCAL.get(den as usize).copied().unwrap_or(0);
    if xs <= 0 || m == 0 {
        return -LO;
    }
    let q = ((xs as u64 * m as u64) >> 31) as i32;
    q.min(2 * SUBPIXEL) - LO
}

/// The edge point at local maximum `u` with gradient sign `sign`, signed
/// `|g(u)| = ac` and signed neighbours `al`, `ar`.
#[inline(never)]
pub(crate) fn subpixel(row: &[u8], u: usize, sign: i32, ac: i32, al: i32, ar: i32) -> EdgePoint {
    subpixel_body(row, u, sign, ac, al, ar)
}

/// The body of [`subpixel`].
#[inline(always)]
pub(crate) fn subpixel_body(
    row: &[u8],
    u: usize,
    sign: i32,
    ac: i32,
    al: i32,
    ar: i32,
) -> EdgePoint {
    let n = row.len();
    // Sub-pixel: centroid of the four signed samples around the
    // pair of largest central samples (p, p+1). On an
    // area-sampled step the support of g is 3 pixels and lies
    // inside this window whichever of the two the noise made
    // the maximum, so the estimate is exact without noise and
    // has no jump at the pair boundary; its noise bias is
    // second order, `≤ 0.5 σ_n²/C²` px (a 3-point parabola on
    // the maximum has a bias about 5 times larger).
    let p = if ar > al { u } else { u - 1 };
    let s = |k: usize| -> i32 {
        // `k` may be usize::MAX (p − 1 for p = 0): no `k + 1` here.
        if k >= 1 && k < n.saturating_sub(1) {
            grad(row, k) * sign
        } else {
            0
        }
    };
    let window = [s(p.wrapping_sub(1)), s(p), s(p + 1), s(p + 2)];
    let delta = centroid(window, (p as i32 - u as i32) * SUBPIXEL, ac, al, ar);
    let px = |k: usize| row.get(k.min(n.saturating_sub(1))).copied().unwrap_or(0) as u16;
    let left = px(u.saturating_sub(5)) + px(u.saturating_sub(4));
    let left = (left + px(u.saturating_sub(3)) + px(u.saturating_sub(2)) + 2) / 4;
    let right = (px(u + 2) + px(u + 3) + px(u + 4) + px(u + 5) + 2) / 4;
    EdgePoint {
        u_fx: u as i32 * SUBPIXEL + delta,
        contrast: ac as u16,
        sides: [left as u8, right as u8],
        polarity: if sign > 0 {
            Polarity::Rising
        } else {
            Polarity::Falling
        },
    }
}

/// Splat a byte into the four lanes of a word.
#[cfg(test)]
const fn splat(b: u8) -> u32 {
    (b as u32) * 0x0101_0101
}

/// Find all edge points of `row` (exactly those [`EdgeScanner`] yields, in
/// the same order) into `out`; returns how many were stored and how many
/// did not fit.
///
/// The columns with `|g| >= T_g` are found many at a time, exactly, and
/// only those get the local-maximum test. On the Cortex-M4F (module `m4`):
/// sixteen columns per step with the DSP instruction `UQSUB8`
/// (`|B − A| ⊖ (T_g − 1)` per byte lane on the words `A` = `I(u−1..u+3)`,
/// `B` = `I(u+1..u+5)`), then the local-maximum test of a flagged word's
/// four columns at once (`USUB8`/`SEL` lane selects), and the sub-pixel
/// centroid of each edge point from halfword gradients (`SSUB16`,
/// `SMUAD`/`SMLAD`) with the side means by `USADA8`. Elsewhere sixteen
/// columns per step with plain code the compiler vectorises, local maxima
/// included (`maxima16`); then, on x86-64 (module `x86`), the sub-pixel fit
/// and the side intensities of eight edge points at once in SSE2 lanes,
/// and on other hosts per edge point (`interior_edge`). All use `edge_at`
/// within five pixels of the row's ends.
pub fn scan_row(row: &[u8], t_g: u8, out: &mut [EdgePoint]) -> (usize, u32) {
    #[cfg(glance_m4)]
    {
        crate::arch::cortex_m4::edge::scan_row(row, t_g, out)
    }
    #[cfg(not(glance_m4))]
    {
        scan_row_wide(row, t_g, out, false)
    }
}

/// [`scan_row`] by the portable word-parallel scan of hosts, whatever the
/// target has (the reference the x86-64 SSE2 scan is checked against;
/// `testkit::paths`).
#[cfg(all(any(test, feature = "testkit"), not(glance_m4)))]
pub(crate) fn scan_row_portable(row: &[u8], t_g: u8, out: &mut [EdgePoint]) -> (usize, u32) {
    scan_row_wide(row, t_g, out, true)
}

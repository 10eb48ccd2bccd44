//! Edge points on one image row (SPEC §2.1): horizontal differentiation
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
/// noise-free 8-bit edges (the quantization error, SPEC §2.4): area-sampled
/// step edges at uniformly random sub-pixel positions, contrast uniform in
/// 24..200 grey levels, intensities rounded to 8 bits. Measured by
/// `edge::tests::sigma_e2_measured_on_synthetic_edges`: 3.0e-5 px², i.e.
/// σ_e ≈ 0.0055 px, against 1/12 px² for integer localisation (on such an
/// edge the four-sample centroid of the central differences is exact, so only
/// the 8-bit rounding remains). Pixel noise is not part of it: it enters
/// per segment through the fit residual, see
/// [`Segment::var_edge`](crate::segment::Segment::var_edge).
pub const SIGMA_E2: f32 = 3.0e-5;

#[cfg(any(test, glance_m4))]
mod m4;
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod x86;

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
/// **Sub-pixel position (a documented deviation from SPEC §2.1's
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
fn edge_at(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_with(row, u, subpixel)
}

/// [`edge_at`] with the sub-pixel step `sub` ([`subpixel`], or its body
/// inlined where a caller wants its own copy).
#[inline(always)]
fn edge_at_with(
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
fn centroid(s: [i32; 4], shift: i32, ac: i32, al: i32, ar: i32) -> i32 {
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
        x.div_euclid(2 * den).clamp(-SUBPIXEL / 2, 3 * SUBPIXEL / 2)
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
fn floor_div_mul(x: i32, den: i32) -> i32 {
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
fn subpixel(row: &[u8], u: usize, sign: i32, ac: i32, al: i32, ar: i32) -> EdgePoint {
    subpixel_body(row, u, sign, ac, al, ar)
}

/// The body of [`subpixel`].
#[inline(always)]
fn subpixel_body(row: &[u8], u: usize, sign: i32, ac: i32, al: i32, ar: i32) -> EdgePoint {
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

/// Exact `|g(u)| >= t` test of one column (same arithmetic as the
/// [`EdgeScanner`]).
#[inline(always)]
fn passes(a: u8, b: u8, t: i32, span: u32) -> bool {
    (b as i32 - a as i32 + t - 1) as u32 > span
}

/// The edge point at column `u`, which has `|g(u)| >= T_g`, if `u` is a
/// local maximum; exactly [`edge_at`] for every `u`, with a fast path for
/// the interior columns `3..=len−4` ([`interior_edge`]).
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
fn edge_at_fast(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_fast_with(row, u, edge_at)
}

/// [`edge_at_fast`] with `near_end` (exactly [`edge_at`]) for the columns
/// within five pixels of the row's ends.
#[inline(always)]
fn edge_at_fast_with(
    row: &[u8],
    u: usize,
    near_end: impl Fn(&[u8], usize) -> Option<EdgePoint>,
) -> Option<EdgePoint> {
    match u
        .checked_sub(5)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<11>())
    {
        Some(w) => interior_edge(w, 0, u),
        None => near_end(row, u),
    }
}

/// [`edge_at`] for an interior column `u` (`5 <= u <= len−6`) whose
/// eleven bytes `I(u−5..=u+5)` are `w[k..k+11]` (the caller's chunk of the
/// row): the five gradients `g(u−2..=u+2)` from those bytes, the
/// local-maximum test, the sub-pixel centroid reusing them and the side
/// intensities (no second look at the row, and no clamping: all columns
/// are inside the row).
#[inline(always)]
fn interior_edge<const N: usize>(w: &[u8; N], k: usize, u: usize) -> Option<EdgePoint> {
    let px = |j: usize| w.get(k + j).copied().unwrap_or(0);
    let i = |j: usize| px(j + 2) as i32;
    // g(c) = I(c+1) − I(c−1) with I(c) = i(c − u + 3); all five columns
    // lie in 1..=len−2, so none is an outside zero.
    let g0 = i(4) - i(2);
    let neg = g0 < 0;
    let sg = |g: i32| if neg { -g } else { g };
    let (ac, al, ar) = (sg(g0), sg(i(3) - i(1)), sg(i(5) - i(3)));
    if !(ac > al && ac >= ar) {
        return None;
    }
    // The same centroid as `subpixel`, p = u (ar > al) or u − 1. Hosts
    // choose without a branch (the side is a coin toss on real images);
    // the Cortex-M4 branches (fewer instructions, cheap branches).
    let delta = if cfg!(glance_m4) {
        let (s0, s1, s2, s3, shift) = if ar > al {
            (al, ac, ar, sg(i(6) - i(4)), 0)
        } else {
            (sg(i(2) - i(0)), al, ac, ar, -SUBPIXEL)
        };
        centroid([s0, s1, s2, s3], shift, ac, al, ar)
    } else {
        let m = -((ar > al) as i32);
        let pick = |right: i32, left: i32| left ^ ((right ^ left) & m);
        let (gl, gr) = (sg(i(2) - i(0)), sg(i(6) - i(4)));
        let window = [pick(al, gl), pick(ac, al), pick(ar, ac), pick(gr, ar)];
        centroid(window, pick(0, -SUBPIXEL), ac, al, ar)
    };
    // Side means of I(u−5..=u−2) and I(u+2..=u+5), rounded (as `subpixel`).
    let side =
        |j: usize| (px(j) as u16 + px(j + 1) as u16 + px(j + 2) as u16 + px(j + 3) as u16 + 2) / 4;
    Some(EdgePoint {
        u_fx: u as i32 * SUBPIXEL + delta,
        contrast: ac as u16,
        sides: [side(0) as u8, side(7) as u8],
        polarity: if neg {
            Polarity::Falling
        } else {
            Polarity::Rising
        },
    })
}

/// Bit `k` set iff `|hi[k] − lo[k]| > t1`, i.e. column `u + k` of a chunk
/// passes `|g| >= T_g` (`lo` = `I(u−1..)`, `hi` = `I(u+1..)`). Plain code
/// that the host compiler vectorises (the threshold test alone; tests).
#[cfg(test)]
fn mask16(lo: &[u8; 16], hi: &[u8; 16], t1: u8) -> u32 {
    let mut any = 0u8;
    for k in 0..16 {
        any |= lo[k].abs_diff(hi[k]).saturating_sub(t1);
    }
    if any == 0 {
        return 0;
    }
    let mut m = 0u32;
    for k in 0..16 {
        m |= ((lo[k].abs_diff(hi[k]) > t1) as u32) << k;
    }
    m
}

/// Bit `k` set iff interior column `u + k` (`k < 16`) is an edge point:
/// `|g| > t1` and a local maximum in the sense of [`EdgeScanner`], with
/// `w` = `I(u−3..u+19)`. Per column, with `P = max(g, 0)` and
/// `N = max(−g, 0)` (saturating byte differences), a rising point is
/// `P(u) > t1`, `P(u) > P(u−1)`, `P(u) >= P(u+1)` (a neighbour of the
/// other sign has `P = 0`, which the signed test also passes), a falling
/// one the same with `N`. Plain lane-by-lane code on byte arrays, which
/// the host compiler turns into a few vector instructions.
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
fn maxima16<const EARLY: bool>(w: &[u8; 22], t1: u8) -> u32 {
    // Byte views `I(u−3+o ..)`, sixteen lanes each.
    let at = |o: usize| -> [u8; 16] {
        let mut v = [0u8; 16];
        v.copy_from_slice(&w[o..o + 16]);
        v
    };
    let (a, b, c, d, e, f) = (at(1), at(3), at(2), at(4), at(3), at(5));
    // Lane k: g(u−1+k) = b − a, g(u+k) = d − c, g(u+1+k) = f − e.
    // With `EARLY`, first the threshold alone: most chunks of a real image
    // have no column with |g| >= T_g (the x86-64 scan takes no branch per
    // chunk, and does without).
    if EARLY {
        let mut any = 0u8;
        for k in 0..16 {
            any |= d[k].abs_diff(c[k]).saturating_sub(t1);
        }
        if any == 0 {
            return 0;
        }
    }
    let mut hit = [0u8; 16];
    for k in 0..16 {
        let (pl, pc, pr) = (
            b[k].saturating_sub(a[k]),
            d[k].saturating_sub(c[k]),
            f[k].saturating_sub(e[k]),
        );
        let (nl, nc, nr) = (
            a[k].saturating_sub(b[k]),
            c[k].saturating_sub(d[k]),
            e[k].saturating_sub(f[k]),
        );
        // x > y as (x ⊖ y) != 0, x >= y as (y ⊖ x) == 0; `&`, not `&&`:
        // no branches, so the loop vectorises.
        let rising = (pc.saturating_sub(t1) != 0)
            & (pc.saturating_sub(pl) != 0)
            & (pr.saturating_sub(pc) == 0);
        let falling = (nc.saturating_sub(t1) != 0)
            & (nc.saturating_sub(nl) != 0)
            & (nr.saturating_sub(nc) == 0);
        hit[k] = (rising | falling) as u8;
    }
    // Bytes of 0/1 to bits: one multiplication per eight lanes (lane `k`
    // lands on bit 56 + k of the product, without carries).
    const GATHER: u64 = 0x0102_0408_1020_4080;
    let mut lo = [0u8; 8];
    let mut hi = [0u8; 8];
    lo.copy_from_slice(&hit[..8]);
    hi.copy_from_slice(&hit[8..]);
    let lo = (u64::from_le_bytes(lo).wrapping_mul(GATHER) >> 56) as u32;
    let hi = (u64::from_le_bytes(hi).wrapping_mul(GATHER) >> 56) as u32;
    lo | hi << 8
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
        m4::scan_row(row, t_g, out)
    }
    #[cfg(not(glance_m4))]
    {
        scan_row_wide(row, t_g, out, false)
    }
}

/// [`scan_row`] of hosts: the interior columns sixteen per step (on
/// x86-64 [`x86::interior`], with the sub-pixel fits eight at a time;
/// elsewhere, or with `portable`, [`interior16`] and one fit per edge
/// point), the columns near the ends one at a time.
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
fn scan_row_wide(row: &[u8], t_g: u8, out: &mut [EdgePoint], portable: bool) -> (usize, u32) {
    let n = row.len();
    let mut len = 0usize;
    let mut dropped = 0u32;
    if n < 3 {
        return (0, 0);
    }
    let t = t_g.max(1) as i32;
    let span = (2 * t - 2) as u32;
    let t1 = (t - 1) as u8;
    let scalar = |u: usize| match (row.get(u.wrapping_sub(1)), row.get(u + 1)) {
        (Some(&a), Some(&b)) => passes(a, b, t, span),
        _ => false,
    };
    let push = |out: &mut [EdgePoint], len: &mut usize, dropped: &mut u32, e: Option<EdgePoint>| {
        if let Some(e) = e {
            if let Some(slot) = out.get_mut(*len) {
                *slot = e;
                *len += 1;
            } else {
                *dropped = dropped.saturating_add(1);
            }
        }
    };
    // Columns 1..=4 (not interior), one at a time.
    let mut u = 1usize;
    while u < 5 && u + 1 < n {
        if scalar(u) {
            push(out, &mut len, &mut dropped, edge_at(row, u));
        }
        u += 1;
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    if !portable {
        // SAFETY: `x86::interior` only needs SSE2, which this target has
        // (the module exists only with `target_feature = "sse2"`).
        #[allow(unsafe_code)]
        let next = unsafe { x86::interior(row, u, t1, out, &mut len, &mut dropped) };
        u = next;
    }
    if portable || cfg!(not(all(target_arch = "x86_64", target_feature = "sse2"))) {
        u = interior16(row, u, t1, |c| {
            push(out, &mut len, &mut dropped, edge_at_fast(row, c))
        });
    }
    // The last few columns, one at a time.
    while u + 1 < n {
        if scalar(u) {
            push(out, &mut len, &mut dropped, edge_at_fast(row, u));
        }
        u += 1;
    }
    (len, dropped)
}

/// The interior columns from `u` (`>= 5`) sixteen per step with
/// [`maxima16`] while the bytes `I(u−5..u+21)` exist (hosts: the compiler
/// vectorises it); `found(c)` for every edge point's column `c`, in
/// increasing order. Returns the first column not examined.
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
fn interior16(row: &[u8], mut u: usize, t1: u8, mut found: impl FnMut(usize)) -> usize {
    while let Some(w) = u
        .checked_sub(3)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<22>())
        .filter(|_| u + 21 <= row.len())
    {
        let mut m = maxima16::<true>(w, t1);
        while m != 0 {
            let k = m.trailing_zeros() as usize & 15;
            m &= m - 1;
            found(u + k);
        }
        u += 16;
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testkit::{step_row, SplitMix64};

    #[test]
    fn finds_ideal_step_exactly() {
        let mut row = [0u8; 64];
        for phase in 0..16 {
            let u_edge = 30.0 + phase as f32 / 16.0 - 0.5;
            step_row(&mut row, u_edge, 40.0, 200.0, 0.0, &mut SplitMix64::new(1));
            let e: heapless::Vec<EdgePoint, 8> = EdgeScanner::new(&row, 16).collect();
            assert_eq!(e.len(), 1, "phase {phase}: {e:?}");
            assert_eq!(e[0].polarity, Polarity::Rising);
            assert!((e[0].u() - u_edge).abs() < 0.02, "{} vs {u_edge}", e[0].u());
        }
        step_row(&mut row, 20.3, 200.0, 40.0, 0.0, &mut SplitMix64::new(1));
        let e: heapless::Vec<EdgePoint, 8> = EdgeScanner::new(&row, 16).collect();
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].polarity, Polarity::Falling);
        assert!(e[0].contrast >= 150);
    }

    /// The word-parallel scanner finds exactly what the plain iterator
    /// finds, on random, stepped, saturated and flat rows, at thresholds
    /// 0..=255, and counts what does not fit.
    #[test]
    fn scan_row_matches_reference_scanner() {
        let mut rng = SplitMix64::new(77);
        let mut out = [EdgePoint::EMPTY; 400];
        for case in 0..3000usize {
            let n = (rng.next_u64() % 330) as usize;
            let mut buf = [0u8; 330];
            let row = &mut buf[..n];
            let kind = case % 4;
            let mut level = rng.range(0.0, 255.0);
            for p in row.iter_mut() {
                *p = match kind {
                    0 => rng.next_u64() as u8,
                    1 => {
                        if rng.uniform() < 0.05 {
                            level = rng.range(0.0, 255.0);
                        }
                        (level + 3.0 * rng.gauss()).clamp(0.0, 255.0) as u8
                    }
                    2 => {
                        if rng.next_u64() & 1 == 0 {
                            0
                        } else {
                            255
                        }
                    }
                    _ => 100 + (rng.next_u64() % 5) as u8,
                };
            }
            let t = if case % 7 == 0 {
                (rng.next_u64() % 256) as u8
            } else {
                [1u8, 2, 3, 8, 15, 16, 17, 40][case % 8]
            };
            let want: std::vec::Vec<EdgePoint> = EdgeScanner::new(row, t).collect();
            // Capacities below, at and between the x86-64 batches of eight.
            let cap = match case % 10 {
                0 => 3,
                5 => case % 19,
                _ => out.len(),
            };
            for scanner in ["m4", "portable", "host"] {
                let (len, dropped) = match scanner {
                    "m4" => m4::scan_row(row, t, &mut out[..cap]),
                    "portable" => scan_row_wide(row, t, &mut out[..cap], true),
                    _ => scan_row_wide(row, t, &mut out[..cap], false),
                };
                assert_eq!(
                    &out[..len],
                    &want[..len.min(want.len())],
                    "case {case} t {t} {scanner}"
                );
                assert_eq!(len + dropped as usize, want.len(), "case {case}");
            }
        }
    }

    /// The word-parallel threshold tests flag exactly the columns with
    /// `|g| >= T_g`.
    #[test]
    fn lane_tests_are_exact() {
        let mut rng = SplitMix64::new(78);
        for case in 0..20_000usize {
            let mut lo = [0u8; 16];
            let mut hi = [0u8; 16];
            let spread = [2u64, 8, 20, 256][case % 4];
            let base = (rng.next_u64() % 200) as u8;
            for p in lo.iter_mut().chain(hi.iter_mut()) {
                *p = base.saturating_add((rng.next_u64() % spread) as u8);
            }
            let t = [1u8, 2, 5, 16, 17, 40, 200, 255][case % 8];
            let (tt, span) = (t as i32, (2 * t as i32 - 2) as u32);
            let want = |k: usize| passes(lo[k], hi[k], tt, span);
            let w = m4::word_at(&lo, 4);
            let x = m4::word_at(&hi, 4);
            let lanes = m4::lanes_over(w, x, splat(t - 1));
            for k in 0..4 {
                assert_eq!(lanes >> (8 * k) & 0xff != 0, want(4 + k), "case {case}");
            }
            let m = mask16(&lo, &hi, t - 1);
            for k in 0..16 {
                assert_eq!(m >> k & 1 != 0, want(k), "case {case} lane {k}");
            }
            // maxima16 on a 22-byte chunk: exactly the interior edge points.
            let mut w = [0u8; 22];
            for (i, p) in w.iter_mut().enumerate() {
                *p = if i < 16 { lo[i] } else { hi[i - 16] };
            }
            let m = maxima16::<true>(&w, t - 1);
            assert_eq!(m, maxima16::<false>(&w, t - 1));
            for k in 0..16 {
                let c = k + 3;
                let want = passes(w[c - 1], w[c + 1], tt, span) && edge_at(&w, c).is_some();
                assert_eq!(m >> k & 1 != 0, want, "case {case} maxima lane {k}");
            }
            // maxima4 (the Cortex-M4F word test): columns c0..c0+4 of the
            // same chunk, one bit (bit 7) per lane.
            for c0 in [2usize, 6, 10, 14] {
                let at = |i: usize| m4::word_at(&w, i);
                let m = m4::maxima4(
                    at(c0 - 2),
                    at(c0 - 1),
                    at(c0),
                    at(c0 + 1),
                    at(c0 + 2),
                    splat(t),
                );
                assert_eq!(m & !0x8080_8080, 0, "case {case}");
                // maxima4x (the same test given the threshold lanes): a
                // non-zero byte exactly at maxima4's lanes.
                let tm = splat(t - 1);
                let x = m4::lanes_over(at(c0 - 1), at(c0 + 1), tm);
                let mx = m4::maxima4x(
                    at(c0 - 2),
                    at(c0 - 1),
                    at(c0),
                    at(c0 + 1),
                    at(c0 + 2),
                    x,
                    tm,
                );
                for k in 0..4 {
                    assert_eq!(
                        mx >> (8 * k) & 0xff != 0,
                        m >> (8 * k + 7) & 1 != 0,
                        "case {case} maxima4x column {}",
                        c0 + k
                    );
                }
                for k in 0..4 {
                    let c = c0 + k;
                    let want = passes(w[c - 1], w[c + 1], tt, span) && edge_at(&w, c).is_some();
                    assert_eq!(
                        m >> (8 * k + 7) & 1 != 0,
                        want,
                        "case {case} maxima4 column {c}"
                    );
                }
            }
        }
    }

    /// The portable twins of the DSP instructions (which the Cortex-M4F
    /// scan runs as `asm!`) on hand-computed operands, from the ARMv7-M
    /// manual's definitions (the board's self-check in `cargo xtask bench
    /// firmware` compares the instructions themselves with the reference
    /// scanner).
    #[test]
    fn dsp_twins_follow_the_instruction_definitions() {
        use m4::*;
        // Byte lanes, lane 0 first: [10, 200, 0, 255] ⊖ [20, 100, 5, 0].
        assert_eq!(uqsub8(0xff00_c80a, 0x0005_6414), 0xff00_6400);
        // a >= b per lane (unsigned): lanes 1 and 3 take x, 0 and 2 take y.
        assert_eq!(
            sel_ge(0xff00_c80a, 0x0005_6414, 0x4433_2211, 0x8877_6655),
            0x4477_2255
        );
        assert_eq!(
            sel_ge2(0x0101_0101, 0x0100_0200, 1, 2, 3, 4),
            (
                sel_ge(0x0101_0101, 0x0100_0200, 1, 2),
                sel_ge(0x0101_0101, 0x0100_0200, 3, 4)
            )
        );
        // Halfwords [lo, hi]: [3, −2] − [5, 7] = [−2, −9].
        let h = |lo: i16, hi: i16| (lo as u16 as u32) | ((hi as u16 as u32) << 16);
        assert_eq!(ssub16(h(3, -2), h(5, 7)), h(-2, -9));
        assert_eq!(smuad(h(3, -2), h(5, 7)), 15 - 14);
        assert_eq!(smlad(h(3, -2), h(5, 7), 100), 101);
        assert_eq!(smusd(h(3, -2), h(5, 7)), 15 + 14);
        assert_eq!(smultb(h(3, -2), h(5, 7)), -10);
        assert_eq!(usada8(0xff00_c80a, 0x0005_6414, 2), 2 + 10 + 100 + 5 + 255);
        assert_eq!(lanes_over(0x0000_0010, 0x0000_0020, splat(15)), 1);
    }

    /// The reciprocal floor division of the centroid equals the integer
    /// one (`div_euclid`, then the clamp) at every divisor `d = 2..=2040` and
    /// at both sides of every multiple `k·d` in the reachable numerator
    /// range (plus random numerators): since a correctly rounded division
    /// is monotone in the numerator, these are the only candidates for a
    /// difference.
    #[test]
    fn floor_div_matches_integer_division() {
        let int = |x: i32, d: i32| x.div_euclid(d).clamp(-SUBPIXEL / 2, 3 * SUBPIXEL / 2);
        let x_max = 2 * 4 * 255 * SUBPIXEL + 1020;
        let mut checked = 0u64;
        for den in 1..=DEN_MAX as i32 {
            let d = 2 * den;
            // x = k·d − 1 and k·d from below the clamp's low end to above
            // the high end, and the whole numerator range's ends.
            let k_lo = -SUBPIXEL / 2 - 2;
            let k_hi = 3 * SUBPIXEL / 2 + 2;
            for k in k_lo..=k_hi {
                for x in [k * d - 1, k * d, k * d + 1] {
                    assert_eq!(floor_div_mul(x, den), int(x, d), "x {x} d {d}");
                    checked += 1;
                }
            }
            for x in [-x_max, x_max, 0, 1, -1] {
                assert_eq!(floor_div_mul(x, den), int(x, d), "x {x} d {d}");
            }
        }
        let mut rng = SplitMix64::new(79);
        for _ in 0..200_000 {
            let den = 1 + (rng.next_u64() % DEN_MAX as u64) as i32;
            let d = 2 * den;
            let x = (rng.next_u64() % (2 * x_max as u64 + 1)) as i32 - x_max;
            assert_eq!(floor_div_mul(x, den), int(x, d), "x {x} d {d}");
        }
        assert!(checked > 1_500_000);
    }

    /// The Cortex-M4F scan's row ends (`m4::left_end` for rows of at least
    /// 12 pixels, `m4::right_end` for at least 28, the plain `edge_at`
    /// below): every length 0..=72 around both limits, with edges, plateaus,
    /// opposite-polarity neighbours and saturated pixels packed into the
    /// first and last six columns (where the virtual bytes past the row
    /// and the clamped side means are used), at thresholds across 0..=255.
    #[test]
    fn m4_row_ends_match_reference_scanner() {
        let mut rng = SplitMix64::new(80);
        let mut out = [EdgePoint::EMPTY; 80];
        let mut points = 0usize;
        for n in 0..=72usize {
            for case in 0..60usize {
                let mut buf = [0u8; 72];
                let row = &mut buf[..n];
                for (i, p) in row.iter_mut().enumerate() {
                    let end = i < 6 || i + 6 >= n;
                    *p = match case % 5 {
                        0 => rng.next_u64() as u8,
                        1 if end => [0u8, 255][(rng.next_u64() & 1) as usize],
                        2 if end => [10u8, 10, 200, 200, 10, 90][(i + case) % 6],
                        3 if end => (rng.next_u64() % 48) as u8 + 100,
                        _ => 100 + (rng.next_u64() % 3) as u8,
                    };
                }
                let t = [0u8, 1, 2, 3, 16, 40, 128, 255][case % 8];
                let want: std::vec::Vec<EdgePoint> = EdgeScanner::new(row, t).collect();
                let cap = if case % 6 == 5 { case % 4 } else { out.len() };
                let (len, dropped) = m4::scan_row(row, t, &mut out[..cap]);
                assert_eq!(
                    &out[..len],
                    &want[..len.min(want.len())],
                    "n {n} case {case}"
                );
                assert_eq!(len + dropped as usize, want.len(), "n {n} case {case}");
                points += want.len();
            }
        }
        assert!(points > 10_000, "{points} points");
    }

    #[test]
    fn threshold_boundary() {
        // |g| = 16 exactly passes T_g = 16, 15 does not.
        let row = [0u8, 0, 0, 16, 16, 16];
        assert_eq!(EdgeScanner::new(&row, 16).count(), 1);
        assert_eq!(EdgeScanner::new(&row, 17).count(), 0);
        let row = [100u8, 100, 100, 84, 84, 84];
        assert_eq!(EdgeScanner::new(&row, 16).count(), 1);
        assert_eq!(EdgeScanner::new(&[], 16).count(), 0);
        assert_eq!(EdgeScanner::new(&[1, 200], 16).count(), 0);
        assert_eq!(EdgeScanner::new(&[0, 255, 0], 0).count(), 0);
    }

    /// Measures [`SIGMA_E2`]: noise-free, area-sampled step edges at random
    /// sub-pixel positions and contrasts, 8-bit rounding; the mean squared
    /// error of the detected column.
    #[test]
    fn sigma_e2_measured_on_synthetic_edges() {
        let mut rng = SplitMix64::new(0x005e_ede2);
        let mut row = [0u8; 48];
        let (mut sum2, mut sum, mut count) = (0.0f64, 0.0f64, 0u32);
        for _ in 0..20_000 {
            let u_edge = 20.0 + rng.uniform();
            let lo = 10.0 + 40.0 * rng.uniform();
            let contrast = 24.0 + 176.0 * rng.uniform();
            let (a, b) = if rng.uniform() < 0.5 {
                (lo, lo + contrast)
            } else {
                (lo + contrast, lo)
            };
            step_row(&mut row, u_edge, a, b, 0.0, &mut rng);
            let mut it = EdgeScanner::new(&row, 16);
            let Some(e) = it.next() else {
                panic!("edge lost")
            };
            assert!(it.next().is_none());
            let err = (e.u() - u_edge) as f64;
            sum += err;
            sum2 += err * err;
            count += 1;
        }
        let mse = sum2 / count as f64;
        let bias = sum / count as f64;
        std::println!("sigma_e2 measured: {mse:.3e} px^2 (bias {bias:.2e} px)");
        assert!(bias.abs() < 0.01);
        let documented = SIGMA_E2 as f64;
        assert!(
            (mse - documented).abs() <= 0.3 * documented,
            "measured {mse:.3e} vs documented {documented:.3e}"
        );
    }
}

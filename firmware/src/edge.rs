//! Edge points on one image row (SPEC §2.1): horizontal differentiation
//! `g(u) = I(u+1) − I(u−1)`, local maxima of `|g|` with `|g| >= T_g`,
//! sub-pixel position (a four-sample centroid, see [`EdgeScanner`]),
//! polarity and contrast.
//!
//! The hot loop ([`EdgeScanner`]) is one subtraction, one add and one
//! unsigned compare per pixel: `|g| >= T` is tested as
//! `(g + T − 1) as u32 > 2T − 2`. Everything else (local-maximum test,
//! sub-pixel fit) runs only for the few pixels that pass, with integer math
//! (one division per edge point). Columns are fixed point in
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

/// Sign of the gradient at an edge point (the wire type, so segments and
/// mixtures need no conversion): `Rising` is `g > 0`, dark to bright left
/// to right.
pub use glance_protocol::Polarity;

/// One edge point of a row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EdgePoint {
    /// Sub-pixel column, 1/[`SUBPIXEL`] px.
    pub u_fx: i32,
    /// Contrast `|g(u)|` at the integer maximum, grey levels (1..=255).
    pub contrast: u16,
    /// Gradient sign.
    pub polarity: Polarity,
    /// Mean intensity on each side of the edge, grey levels: `[left,
    /// right]` = the rounded means of `I(u−5..=u−2)` and `I(u+2..=u+5)`
    /// around the integer maximum `u` (columns clamped to the row),
    /// outside the gradient's support.
    pub sides: [u8; 2],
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
    Some(subpixel(row, u, sign, ac, al, ar))
}

/// The edge point at local maximum `u` with gradient sign `sign`, signed
/// `|g(u)| = ac` and signed neighbours `al`, `ar`.
#[inline(never)]
fn subpixel(row: &[u8], u: usize, sign: i32, ac: i32, al: i32, ar: i32) -> EdgePoint {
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
    let (s0, s1, s2, s3) = (s(p.wrapping_sub(1)), s(p), s(p + 1), s(p + 2));
    let den = s0 + s1 + s2 + s3;
    // Rounded (not truncated) division: truncation would bias
    // every column by −1/512 px.
    let delta = if den * 2 > ac {
        let num = (-s0 + s2 + 2 * s3) * SUBPIXEL;
        (2 * num + den)
            .div_euclid(2 * den)
            .clamp(-SUBPIXEL / 2, 3 * SUBPIXEL / 2)
            + (p as i32 - u as i32) * SUBPIXEL
    } else {
        // Degenerate window (neighbouring edges of opposite
        // sign): parabola through the maximum.
        let den = al - 2 * ac + ar;
        let num = (al - ar) * (SUBPIXEL / 2);
        (if den != 0 { num / den } else { 0 }).clamp(-SUBPIXEL / 2, SUBPIXEL / 2)
    };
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
const fn splat(b: u8) -> u32 {
    (b as u32) * 0x0101_0101
}

/// Exact `|g(u)| >= t` test of one column (same arithmetic as the
/// [`EdgeScanner`]).
#[inline(always)]
fn passes(a: u8, b: u8, t: i32, span: u32) -> bool {
    (b as i32 - a as i32 + t - 1) as u32 > span
}

const HI: u32 = 0x8080_8080;
const LO7: u32 = 0x7f7f_7f7f;

/// Little-endian word of `row[i..i+4]` (one unaligned 32-bit load).
#[inline(always)]
fn word(row: &[u8], i: usize) -> Option<u32> {
    row.get(i..)
        .and_then(|s| s.first_chunk::<4>())
        .map(|w| u32::from_le_bytes(*w))
}

/// Non-zero iff some column of the group whose words are `a` = `I(u−1..u+3)`
/// and `b` = `I(u+1..u+5)` may have `|g| >= T_g` (see [`scan_row`]).
#[inline(always)]
fn flag(a: u32, b: u32, bias: u32) -> u32 {
    let z = (((a >> 1) & LO7) | HI) - ((b >> 1) & LO7);
    let s = !z & HI;
    let m = s - (s >> 7);
    (((z ^ m) & LO7) + bias) & HI
}

/// The first group start `>= u` (in steps of 4) that is flagged, or the
/// first one that does not fit the row. Kept small so the constants stay
/// in registers; two groups per iteration.
#[inline(never)]
fn skip_flat(row: &[u8], mut u: usize, bias: u32) -> usize {
    while let (Some(a0), Some(b0), Some(a1), Some(b1)) = (
        word(row, u.wrapping_sub(1)),
        word(row, u + 1),
        word(row, u + 3),
        word(row, u + 5),
    ) {
        if flag(a0, b0, bias) | flag(a1, b1, bias) != 0 {
            if flag(a0, b0, bias) != 0 {
                return u;
            }
            return u + 4;
        }
        u += 8;
    }
    // Fewer than 8 columns left: one group, if it fits.
    match (word(row, u.wrapping_sub(1)), word(row, u + 1)) {
        (Some(a), Some(b)) if flag(a, b, bias) == 0 => u + 4,
        _ => u,
    }
}

/// Little-endian 64-bit word of `row[i..i+8]`.
#[inline(always)]
fn word64(row: &[u8], i: usize) -> Option<u64> {
    row.get(i..)
        .and_then(|s| s.first_chunk::<8>())
        .map(|w| u64::from_le_bytes(*w))
}

/// [`skip_flat`] eight columns per step with 64-bit words (64-bit hosts);
/// `bias` is the 32-bit lane constant. Returns a group start `>= u` that
/// may hold a column with `|g| >= T_g` (never skips one).
#[inline(never)]
fn skip_flat64(row: &[u8], mut u: usize, bias: u32) -> usize {
    const HI64: u64 = 0x8080_8080_8080_8080;
    const LO64: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    let bias = bias as u64 * 0x1_0000_0001;
    while let (Some(a), Some(b)) = (word64(row, u.wrapping_sub(1)), word64(row, u + 1)) {
        let z = (((a >> 1) & LO64) | HI64) - ((b >> 1) & LO64);
        let s = !z & HI64;
        let m = s - (s >> 7);
        if (((z ^ m) & LO64) + bias) & HI64 != 0 {
            return u;
        }
        u += 8;
    }
    skip_flat(row, u, bias as u32)
}

/// Find all edge points of `row` (exactly those [`EdgeScanner`] yields, in
/// the same order) into `out`; returns how many were stored and how many
/// did not fit.
///
/// The hot loop tests four columns per step with 32-bit word arithmetic
/// ("SIMD within a register", safe Rust): with `A` = bytes `I(u−1..u+3)`
/// and `B` = bytes `I(u+1..u+5)`, it computes per byte lane the halved
/// difference `|B/2 − A/2|` (minus at most 1) and flags the group if any
/// lane reaches `⌈(T_g−1)/2⌉ − 1`. That never misses a column with
/// `|g| >= T_g`; flagged groups are then checked column by column with the
/// exact test, and only passing columns get the local-maximum test and the
/// sub-pixel fit. About a dozen instructions per four pixels on a
/// Cortex-M4 in flat regions.
pub fn scan_row(row: &[u8], t_g: u8, out: &mut [EdgePoint]) -> (usize, u32) {
    let n = row.len();
    let mut len = 0usize;
    let mut dropped = 0u32;
    if n < 3 {
        return (0, 0);
    }
    let t = t_g.max(1) as i32;
    let span = (2 * t - 2) as u32;
    let h = ((t - 1 + 1) / 2 - 1).max(0) as u8; // ⌈(t−1)/2⌉ − 1
    let bias = splat(128 - h.min(127));
    let mut push = |e: EdgePoint, len: &mut usize| {
        if let Some(slot) = out.get_mut(*len) {
            *slot = e;
            *len += 1;
        } else {
            dropped = dropped.saturating_add(1);
        }
    };
    let mut u = 1usize;
    // Groups u..u+3 need bytes u−1..=u+4.
    while u + 5 <= n {
        // In textured runs the next group is usually flagged too: test it
        // here before paying for a call into the skip loop.
        let dense = matches!(
            (word(row, u - 1), word(row, u + 1)),
            (Some(a), Some(b)) if flag(a, b, bias) != 0
        );
        if !dense {
            u = if cfg!(target_pointer_width = "64") {
                skip_flat64(row, u, bias)
            } else {
                skip_flat(row, u, bias)
            };
        }
        if u + 5 > n {
            break;
        }
        // g at u−1..=u+4 (0 outside 1..=n−2), local maxima among u..u+3;
        // g(u..u+3) straight from the two words.
        let (Some(wa), Some(wb)) = (word(row, u - 1), word(row, u + 1)) else {
            break;
        };
        let byte = |w: u32, k: usize| ((w >> (8 * k)) & 0xff) as i32;
        let g = [
            if u >= 2 { grad(row, u - 1) } else { 0 },
            byte(wb, 0) - byte(wa, 0),
            byte(wb, 1) - byte(wa, 1),
            byte(wb, 2) - byte(wa, 2),
            byte(wb, 3) - byte(wa, 3),
            if u + 6 <= n { grad(row, u + 4) } else { 0 },
        ];
        for k in 0..4 {
            let (prev, cur, next) = (g[k], g[k + 1], g[k + 2]);
            if (cur + t - 1) as u32 > span {
                let sign = if cur > 0 { 1 } else { -1 };
                let (ac, al, ar) = (cur * sign, prev * sign, next * sign);
                if ac > al && ac >= ar {
                    push(subpixel(row, u + k, sign, ac, al, ar), &mut len);
                }
            }
        }
        u += 4;
    }
    while u + 1 < n {
        if let (Some(&a), Some(&b)) = (row.get(u - 1), row.get(u + 1)) {
            if passes(a, b, t, span) {
                if let Some(edge) = edge_at(row, u) {
                    push(edge, &mut len);
                }
            }
        }
        u += 1;
    }
    (len, dropped)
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
            let cap = if case % 5 == 0 { 3 } else { out.len() };
            let (len, dropped) = scan_row(row, t, &mut out[..cap]);
            assert_eq!(
                &out[..len],
                &want[..len.min(want.len())],
                "case {case} t {t}"
            );
            assert_eq!(len + dropped as usize, want.len(), "case {case}");
        }
    }

    /// Both skip loops never jump over a column with `|g| >= T_g`.
    #[test]
    fn skip_loops_never_skip_a_hit() {
        let mut rng = SplitMix64::new(78);
        for case in 0..2000usize {
            let n = 3 + (rng.next_u64() % 100) as usize;
            let mut buf = [0u8; 103];
            let row = &mut buf[..n];
            let spread = [2u64, 8, 20, 256][case % 4];
            let base = (rng.next_u64() % 200) as u8;
            for p in row.iter_mut() {
                *p = base.saturating_add((rng.next_u64() % spread) as u8);
            }
            let t = [1u8, 5, 16, 17, 40, 200][case % 6];
            let tt = t as i32;
            let span = (2 * tt - 2) as u32;
            let h = (tt / 2 - 1).max(0) as u8;
            let bias = splat(128 - h.min(127));
            for u in (1..n.saturating_sub(1)).step_by(4) {
                for got in [skip_flat(row, u, bias), skip_flat64(row, u, bias)] {
                    assert!(got >= u && (got - u) % 4 == 0);
                    for c in u..got.min(n - 1) {
                        assert!(
                            !passes(row[c - 1], row[c + 1], tt, span),
                            "case {case} skipped column {c}"
                        );
                    }
                }
            }
        }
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

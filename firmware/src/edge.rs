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

/// Sign of the gradient at an edge point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Polarity {
    /// Dark to bright, left to right (`g > 0`).
    Rising,
    /// Bright to dark, left to right (`g < 0`).
    Falling,
}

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
}

impl EdgePoint {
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
            if ac > al && ac >= ar {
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
                    if k >= 1 && k + 1 < n {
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
                return Some(EdgePoint {
                    u_fx: u as i32 * SUBPIXEL + delta,
                    contrast: ac as u16,
                    polarity: if gc > 0 {
                        Polarity::Rising
                    } else {
                        Polarity::Falling
                    },
                });
            }
        }
    }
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

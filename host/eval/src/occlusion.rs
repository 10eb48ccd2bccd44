//! Occlusion in the right image, from the ground-truth disparity alone: how
//! many segments' true matches the right camera can see at all (the
//! `visible` count and `recall_visible` of `glance eval stereo`).
//!
//! **Rule.** The left pixel `(x, v)` with disparity `d` is seen by the right
//! camera at column `q = x − d` of row `v`. It is **occluded** when a nearer
//! surface of the same row covers `q` in the right image: some left pixel
//! `x' > x` (only a surface to its right can cover it in the right view)
//! with known disparity `d' >= d + `[`NEARER`] (nearer by at least the
//! correctness tolerance) and right-image column `p(x') = x' − d'` such
//! that either
//! - `q − `[`HIT`]` < p(x') <= q` (it lands on the same right pixel, or
//!   crossed over it by less than half a pixel), or
//! - its neighbour `x' + 1` is nearer too, the two are one surface
//!   (`|p(x'+1) − p(x')| <= `[`SPAN`]), and `q` lies between `p(x')` and
//!   `p(x'+1)`: the surface between the two samples covers it (this catches
//!   float-valued and slanted occluders, whose right columns fall between
//!   integers).
//!
//! A surface whose right-image columns keep the order of its left ones (a
//! slant, however steep) never occludes itself under this rule: all its
//! pixels to the right of `x` land to the right of `q`.
//!
//! A segment's row is the point of the ground-truth rule
//! ([`super::truth`]): the rounded line column and the row's ground truth
//! (the nearer surface within ±2 px). A segment with ground truth is
//! **visible** when at least half of its rows with ground truth are not
//! occluded (the same majority as for having ground truth); a segment that
//! is not visible cannot have a right segment at its truth, so a matcher
//! cannot recall it except by accident.

use super::scene::DisparityMap;
use super::truth::SegmentTruth;

/// A covering pixel must be nearer by at least this much, px of disparity.
pub const NEARER: f64 = 1.0;

/// A single covering pixel must land on the right-image column or less
/// than this far left of it, px.
pub const HIT: f64 = 0.5;

/// Two neighbouring covering pixels are one surface when their right-image
/// columns are at most this far apart, px.
pub const SPAN: f64 = 2.0;

/// Whether the left pixel `(x, v)` with disparity `d` is occluded in the
/// right image (module docs). Unknown pixels of the map never occlude;
/// a non-finite `d` is not occluded.
pub fn occluded(gt: &DisparityMap, x: i64, v: i64, d: f64) -> bool {
    if !d.is_finite() || v < 0 || v as usize >= gt.height {
        return false;
    }
    let q = x as f64 - d;
    // Right-image column of a nearer pixel, `None` otherwise.
    let nearer = |xp: i64| {
        gt.get(xp, v)
            .map(f64::from)
            .filter(|&dp| dp >= d + NEARER)
            .map(|dp| xp as f64 - dp)
    };
    let start = x.saturating_add(1).max(0);
    let mut prev: Option<f64> = None;
    for xp in start..gt.width as i64 {
        let p = nearer(xp);
        if let Some(p) = p {
            if p <= q && q - p < HIT {
                return true;
            }
            if let Some(a) = prev {
                if (p - a).abs() <= SPAN && a.min(p) <= q && q <= a.max(p) {
                    return true;
                }
            }
        }
        prev = p;
    }
    false
}

/// Rows of a segment's ground truth that the right camera sees.
pub fn visible_rows(gt: &DisparityMap, truth: &SegmentTruth) -> usize {
    truth
        .rows
        .iter()
        .filter(|r| !occluded(gt, r.u, r.v, r.d))
        .count()
}

/// Whether a segment's truth is visible in the right image: at least half
/// of its rows with ground truth are not occluded (module docs).
pub fn segment_visible(gt: &DisparityMap, truth: &SegmentTruth) -> bool {
    !truth.rows.is_empty() && visible_rows(gt, truth) * 2 >= truth.rows.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::truth::test_maps::{block_map, vertical};
    use crate::truth::{segment_truth, GT_WINDOW};

    /// A block at columns 50..60 with disparity 30 over a background of
    /// 10: in the right view it covers columns 20..29, so the background
    /// pixels 30..=39 left of it (right columns 20..29) are hidden; the
    /// background farther left, right of the block, and the block itself
    /// are seen.
    #[test]
    fn background_left_of_a_nearer_block_is_occluded() {
        let gt = block_map(100, 4, 50, 60, 30.0, 10.0);
        for x in 30..=39 {
            assert!(occluded(&gt, x, 1, 10.0), "x = {x}");
        }
        for x in [0, 20, 29, 40, 45, 49, 60, 70, 99] {
            assert!(!occluded(&gt, x, 1, 10.0), "x = {x}");
        }
        for x in 50..60 {
            assert!(!occluded(&gt, x, 1, 30.0), "x = {x}");
        }
        // Outside the image or with an unknown disparity: not occluded.
        assert!(!occluded(&gt, 35, -1, 10.0));
        assert!(!occluded(&gt, 35, 4, 10.0));
        assert!(!occluded(&gt, 35, 1, f64::NAN));
    }

    /// A steep slanted plane (disparity rising 0.8 px per column) does not
    /// occlude itself; a thin post far to the right hides only the pixels on
    /// its own right-camera ray; unknown pixels hide nothing.
    #[test]
    fn slants_thin_posts_and_holes() {
        let (w, h) = (200usize, 2usize);
        let data = (0..w * h).map(|i| 5.0 + 0.8 * (i % w) as f32).collect();
        let slant = DisparityMap {
            width: w,
            height: h,
            data,
        };
        for x in 0..150 {
            let d = 5.0 + 0.8 * x as f64;
            assert!(!occluded(&slant, x as i64, 0, d), "x = {x}");
        }
        // A post at column 150, disparity 120 (right column 30), over a
        // background of 10: only x − 10 ≈ 30 is hidden.
        let mut post = block_map(200, 1, 150, 151, 120.0, 10.0);
        assert!(occluded(&post, 40, 0, 10.0));
        assert!(!occluded(&post, 38, 0, 10.0));
        assert!(!occluded(&post, 42, 0, 10.0));
        post.data[150] = f32::NAN;
        assert!(!occluded(&post, 40, 0, 10.0));
    }

    /// A segment on the background just left of the block is not visible;
    /// one farther left and one on the block's silhouette are. Half the
    /// rows visible is enough.
    #[test]
    fn segment_visibility_is_a_majority_of_its_rows() {
        let gt = block_map(100, 10, 50, 60, 30.0, 10.0);
        let t = |u: f64| segment_truth(&gt, &vertical(u, 0, 9), GT_WINDOW).unwrap();
        assert!(!segment_visible(&gt, &t(35.0)));
        assert_eq!(visible_rows(&gt, &t(35.0)), 0);
        assert!(segment_visible(&gt, &t(20.0)));
        assert!(segment_visible(&gt, &t(49.5)));
        // The block covers rows 0..=4 only: 5 of 10 rows visible.
        let mut half = block_map(100, 10, 50, 60, 30.0, 10.0);
        for v in 5..10 {
            for u in 50..60 {
                half.data[v * 100 + u] = 10.0;
            }
        }
        let s = segment_truth(&half, &vertical(35.0, 0, 9), GT_WINDOW).unwrap();
        assert_eq!(visible_rows(&half, &s), 5);
        assert!(segment_visible(&half, &s));
        let s = segment_truth(&half, &vertical(35.0, 0, 6), GT_WINDOW).unwrap();
        assert!(!segment_visible(&half, &s));
        let empty = SegmentTruth {
            d: 1.0,
            rows: vec![],
        };
        assert!(!segment_visible(&half, &empty));
    }
}

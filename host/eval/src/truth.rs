//! The ground-truth disparity of a segment.
//!
//! **Rule** (edges at depth discontinuities belong to the nearer surface):
//! for every row `v` of a left segment, take the column `u(v) = a + c (v − v̄)`
//! of the fitted line, round it, and take the **largest** known ground-truth
//! disparity in the window `[round(u) − k, round(u) + k]` of that row (the
//! nearer surface has the larger disparity; `k` = [`GT_WINDOW`] px covers
//! both sides of an edge that lies between two pixels and the one-pixel
//! blur of real edges). The segment's disparity is the **median** of these
//! per-row values. A segment has ground truth when at least half of its rows
//! have a known value in their window; otherwise it is counted in
//! `segments` but not in `with_gt`.
//!
//! Inside one surface the window maximum is biased by at most the disparity
//! slope times `k` (below 0.1 px for the shared scenes' surfaces except
//! steep slants); at an occlusion boundary it picks the occluding surface,
//! whose silhouette the edge is.

use super::scene::DisparityMap;

/// Half width of the per-row window, pixels.
pub const GT_WINDOW: i64 = 2;

/// The image geometry of a segment the rule needs (model.md §2): rows
/// `v_top..=v_bot` (pixels, top down) and the fitted line
/// `u = a + c (v − v̄)` (pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentLine {
    /// First row, pixels.
    pub v_top: u32,
    /// Last row (inclusive), pixels.
    pub v_bot: u32,
    /// Column at the mean row `v̄`, pixels.
    pub a: f64,
    /// Slope `du/dv`.
    pub c: f64,
    /// Mean row of the fit, pixels.
    pub v_mean: f64,
}

impl SegmentLine {
    /// Column of the line at row `v`, pixels.
    pub fn u_at(&self, v: f64) -> f64 {
        self.a + self.c * (v - self.v_mean)
    }
}

/// One row's ground truth under the rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowTruth {
    /// The rounded line column, pixels.
    pub u: i64,
    /// The row, pixels.
    pub v: i64,
    /// The window maximum, pixels of disparity.
    pub d: f64,
}

/// A segment's ground truth under the rule.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentTruth {
    /// Median of the per-row values, pixels.
    pub d: f64,
    /// The rows with a known value.
    pub rows: Vec<RowTruth>,
}

/// Median of a non-empty slice (mean of the two middle values for even
/// length); `None` when empty.
pub fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

/// Apply the rule (module docs) with half window `k` px.
pub fn segment_truth(gt: &DisparityMap, seg: &SegmentLine, k: i64) -> Option<SegmentTruth> {
    if seg.v_bot < seg.v_top {
        return None;
    }
    let total = (seg.v_bot - seg.v_top + 1) as usize;
    let mut rows = Vec::with_capacity(total);
    for v in seg.v_top..=seg.v_bot {
        let u = seg.u_at(f64::from(v));
        if !u.is_finite() {
            continue;
        }
        let uc = u.round() as i64;
        let best = (uc - k..=uc + k)
            .filter_map(|x| gt.get(x, i64::from(v)))
            .fold(None, |m: Option<f32>, d| Some(m.map_or(d, |m| m.max(d))));
        if let Some(d) = best {
            rows.push(RowTruth {
                u: uc,
                v: i64::from(v),
                d: f64::from(d),
            });
        }
    }
    if rows.len() * 2 < total {
        return None;
    }
    let mut ds: Vec<f64> = rows.iter().map(|r| r.d).collect();
    let d = median(&mut ds)?;
    Some(SegmentTruth { d, rows })
}

/// Ground-truth maps and segment lines for the tests of this module and
/// of [`occlusion`](super::occlusion).
#[cfg(test)]
pub(crate) mod test_maps {
    use super::{DisparityMap, SegmentLine};

    /// Every row: background of disparity `far`, a nearer block
    /// `[x0, x1)` of disparity `near`.
    pub(crate) fn block_map(
        w: usize,
        h: usize,
        x0: usize,
        x1: usize,
        near: f32,
        far: f32,
    ) -> DisparityMap {
        let mut data = vec![far; w * h];
        for v in 0..h {
            for u in x0..x1.min(w) {
                data[v * w + u] = near;
            }
        }
        DisparityMap {
            width: w,
            height: h,
            data,
        }
    }

    /// A vertical segment line at column `u`, rows `v_top..=v_bot`.
    pub(crate) fn vertical(u: f64, v_top: u32, v_bot: u32) -> SegmentLine {
        SegmentLine {
            v_top,
            v_bot,
            a: u,
            c: 0.0,
            v_mean: f64::from(v_top + v_bot) / 2.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_maps::{block_map, vertical};
    use super::*;

    /// A map with a vertical depth discontinuity at column `edge`: the left
    /// part (`u < edge`) is the nearer surface (disparity `near`).
    fn step_map(w: usize, h: usize, edge: usize, near: f32, far: f32) -> DisparityMap {
        block_map(w, h, 0, edge, near, far)
    }

    #[test]
    fn edge_at_a_discontinuity_takes_the_nearer_surface() {
        let gt = step_map(20, 10, 10, 30.0, 12.0);
        // The edge lies between pixels 9 and 10; on either side of it by up
        // to k px the nearer surface's disparity wins.
        for u in [8.6, 9.5, 10.4, 11.0] {
            let t = segment_truth(&gt, &vertical(u, 0, 9), GT_WINDOW).unwrap();
            assert_eq!(t.d, 30.0, "u = {u}");
            assert_eq!(t.rows.len(), 10);
        }
        // Far from the edge, the far surface.
        let t = segment_truth(&gt, &vertical(15.0, 0, 9), GT_WINDOW).unwrap();
        assert_eq!(t.d, 12.0);
        // With k = 0 the pixel under the line decides.
        let t = segment_truth(&gt, &vertical(10.4, 0, 9), 0).unwrap();
        assert_eq!(t.d, 12.0);
    }

    #[test]
    fn median_over_rows_ignores_a_minority_of_outlier_rows() {
        let mut gt = step_map(20, 9, 0, 0.0, 20.0);
        // Three of nine rows carry a wrong value near the line.
        for v in [0usize, 4, 8] {
            gt.data[v * 20 + 5] = 50.0;
        }
        let t = segment_truth(&gt, &vertical(5.0, 0, 8), 1).unwrap();
        assert_eq!(t.d, 20.0);
    }

    #[test]
    fn slanted_line_follows_its_columns() {
        // Disparity equals the column index: the per-row maximum is
        // round(u) + k, so the median follows the line's middle.
        let (w, h) = (40usize, 11usize);
        let data = (0..w * h).map(|i| (i % w) as f32).collect();
        let gt = DisparityMap {
            width: w,
            height: h,
            data,
        };
        let seg = SegmentLine {
            v_top: 0,
            v_bot: 10,
            a: 20.0,
            c: 0.5,
            v_mean: 5.0,
        };
        let t = segment_truth(&gt, &seg, 1).unwrap();
        assert_eq!(t.rows.first().map(|r| r.u), Some(18)); // 17.5 rounds away from zero
        assert_eq!(t.rows.last().map(|r| r.u), Some(23)); // 22.5
        assert_eq!(t.d, 21.0);
    }

    #[test]
    fn too_few_known_rows_means_no_ground_truth() {
        let mut gt = step_map(10, 10, 0, 0.0, 7.0);
        for v in 0..6 {
            for u in 0..10 {
                gt.data[v * 10 + u] = f32::NAN;
            }
        }
        // 4 of 10 rows known: below half.
        assert!(segment_truth(&gt, &vertical(5.0, 0, 9), 2).is_none());
        // 4 of 8 rows known (rows 2..=9): exactly half is enough.
        let t = segment_truth(&gt, &vertical(5.0, 2, 9), 2).unwrap();
        assert_eq!(t.d, 7.0);
        assert_eq!(t.rows.len(), 4);
        // Off the image entirely.
        assert!(segment_truth(&gt, &vertical(-50.0, 0, 9), 2).is_none());
        // Inverted rows.
        assert!(segment_truth(&gt, &vertical(5.0, 9, 2), 2).is_none());
    }

    #[test]
    fn median_of_even_and_odd_counts() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
    }
}

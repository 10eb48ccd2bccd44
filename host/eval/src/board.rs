//! A scene at board scale: what a QVGA board (`glance_firmware::Qvga`,
//! 320×240) sees of a real pair, and its ground truth at that scale.
//!
//! * **Images**: left and right area-resampled to [`BOARD_WIDTH`] ×
//!   [`BOARD_HEIGHT`] ([`GreyImage::resample`](crate::image::GreyImage::resample), the conversion the QEMU
//!   tests and `cargo xtask bench firmware` use). Rows stay rows, so the
//!   pair stays rectified and disparities scale by `sx = 320 / W`.
//! * **Ground truth** ([`scale_truth`]): a board pixel's footprint is the
//!   full-resolution area it averages (columns `[x/sx, (x+1)/sx)`, rows
//!   `[y/sy, (y+1)/sy)`); its truth is the **largest** known full-resolution
//!   disparity among the pixels that footprint touches, times `sx` — the
//!   nearer surface, as the per-segment rule of [`super::truth`] takes — or
//!   unknown when none is known.
//! * **Disparity range**: `[1, ceil((ndisp − 1) · sx)]` px (carried as a
//!   rescaled `ndisp` so [`Scene::disparity_range`] applies unchanged).
//! * **Rig**: `f`, `cx` scaled by `sx`, `cy` by `sy` (pixel centres kept);
//!   it only matters for depth, not for the disparity metrics.

use super::scene::{DisparityMap, Scene};

/// Board image width, pixels (`glance_firmware::Qvga`'s row width).
pub const BOARD_WIDTH: usize = 320;
/// Board image height, pixels.
pub const BOARD_HEIGHT: usize = 240;

/// The full-resolution index range `[first, last)` covered by board pixel
/// `x` of `n_out` over `n_in` full-resolution pixels (any overlap counts).
fn footprint(x: usize, n_in: usize, n_out: usize) -> (usize, usize) {
    // Exact integer arithmetic: [x n_in / n_out, (x+1) n_in / n_out).
    let first = x * n_in / n_out;
    let last = ((x + 1) * n_in).div_ceil(n_out).min(n_in);
    (first, last.max(first + 1).min(n_in.max(1)))
}

/// The ground truth at `w × h` (module docs): per output pixel the largest
/// known input disparity in its footprint, times `w / gt.width`; `NaN`
/// where the footprint has no known value.
pub fn scale_truth(gt: &DisparityMap, w: usize, h: usize) -> DisparityMap {
    let sx = w as f32 / gt.width.max(1) as f32;
    let mut data = vec![f32::NAN; w * h];
    if gt.width == 0 || gt.height == 0 {
        return DisparityMap {
            width: w,
            height: h,
            data,
        };
    }
    let cols: Vec<(usize, usize)> = (0..w).map(|x| footprint(x, gt.width, w)).collect();
    for y in 0..h {
        let (r0, r1) = footprint(y, gt.height, h);
        for (x, &(c0, c1)) in cols.iter().enumerate() {
            let best = (r0..r1)
                .flat_map(|v| (c0..c1).filter_map(move |u| gt.get(u as i64, v as i64)))
                .fold(f32::NEG_INFINITY, f32::max);
            if best.is_finite() {
                data[y * w + x] = best * sx;
            }
        }
    }
    DisparityMap {
        width: w,
        height: h,
        data,
    }
}

/// The board's disparity range limit for a full-resolution `ndisp` over a
/// `width`-pixel image: `ceil((ndisp − 1) · 320 / width)` px.
pub fn board_d_max(ndisp: u32, width: usize) -> u32 {
    let d = f64::from(ndisp.saturating_sub(1)) * BOARD_WIDTH as f64 / width.max(1) as f64;
    d.ceil() as u32
}

/// The scene at board scale (module docs).
pub fn board_scene(scene: &Scene) -> Scene {
    let (w, h) = (scene.left.width.max(1), scene.left.height.max(1));
    let sx = BOARD_WIDTH as f64 / w as f64;
    let sy = BOARD_HEIGHT as f64 / h as f64;
    let mut calib = scene.calib.clone();
    calib.width = Some(BOARD_WIDTH);
    calib.height = Some(BOARD_HEIGHT);
    calib.ndisp = scene.calib.ndisp.map(|n| board_d_max(n, w) + 1);
    calib.f = calib.f.map(|f| f * sx);
    calib.cx = calib.cx.map(|c| (c + 0.5) * sx - 0.5);
    calib.cy = calib.cy.map(|c| (c + 0.5) * sy - 0.5);
    calib.doffs = calib.doffs.map(|d| d * sx);
    Scene {
        name: scene.name.clone(),
        dir: scene.dir.clone(),
        left: scene.left.resample(BOARD_WIDTH, BOARD_HEIGHT),
        right: scene.right.resample(BOARD_WIDTH, BOARD_HEIGHT),
        gt: scale_truth(&scene.gt, BOARD_WIDTH, BOARD_HEIGHT),
        calib,
        dmin: scene.dmin.map(|d| d * sx),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4:1 synthetic map: a near square (40 px) on a far background
    /// (10 px) with an unknown block; scaled to a quarter in both axes.
    #[test]
    fn scaled_truth_takes_the_nearest_known_disparity_in_the_footprint() {
        let (w, h) = (16usize, 8usize);
        let mut data = vec![10.0f32; w * h];
        // Near surface: one full-resolution pixel at (5, 1), inside board
        // pixel (1, 0) whose footprint is columns 4..8, rows 0..4.
        data[w + 5] = 40.0;
        // Unknown block: board pixel (3, 1) = columns 12..16, rows 4..8.
        for v in 4..8 {
            for u in 12..16 {
                data[v * w + u] = f32::NAN;
            }
        }
        // Half-unknown footprint: board pixel (2, 1), the known half at 20.
        for v in 4..8 {
            for u in 8..12 {
                data[v * w + u] = if u < 10 { f32::NAN } else { 20.0 };
            }
        }
        let gt = DisparityMap {
            width: w,
            height: h,
            data,
        };
        let s = scale_truth(&gt, 4, 2);
        assert_eq!((s.width, s.height), (4, 2));
        // Values are scaled by 4 / 16.
        assert_eq!(s.get(0, 0), Some(2.5));
        assert_eq!(s.get(1, 0), Some(10.0)); // the nearer 40 px, not the mean
        assert_eq!(s.get(2, 1), Some(5.0)); // known half only
        assert_eq!(s.get(3, 1), None); // nothing known
        assert_eq!(s.get(3, 0), Some(2.5));
        // A non-integer ratio: every output pixel touches its overlapping
        // inputs, so a single near column shows in both pixels it straddles.
        let mut data = vec![3.0f32; 5];
        data[2] = 9.0;
        let gt = DisparityMap {
            width: 5,
            height: 1,
            data,
        };
        let s = scale_truth(&gt, 2, 1);
        assert_eq!(s.get(0, 0), Some(9.0 * 0.4));
        assert_eq!(s.get(1, 0), Some(9.0 * 0.4));
    }

    #[test]
    fn board_range_is_the_scaled_ceiling() {
        // teddy: 450 px, ndisp 64 → ceil(63 · 320 / 450) = ceil(44.8) = 45.
        assert_eq!(board_d_max(64, 450), 45);
        assert_eq!(board_d_max(16, 320), 15);
        assert_eq!(board_d_max(0, 320), 0);
    }
}

//! Fixtures shared by this crate's tests and those of the crates built on
//! it (feature `testkit`).

use crate::image::GreyImage;

/// A synthetic rectified pair `w × h` (`w` ≥ 170): dark bars (grey level
/// 40) over columns 60–71 and 150–169 on a bright background (200) in the
/// left image, the same bars `d` px further left in the right image (`d`
/// ≤ 60), so every bar edge has disparity `d`. `(left, right)`.
pub fn bars_pair(w: usize, h: usize, d: usize) -> (GreyImage, GreyImage) {
    let mut left = vec![200u8; w * h];
    let mut right = vec![200u8; w * h];
    for v in 0..h {
        for (start, len) in [(60usize, 12usize), (150, 20)] {
            for u in start..start + len {
                left[v * w + u] = 40;
                right[v * w + u - d] = 40;
            }
        }
    }
    let image = |data| GreyImage {
        width: w,
        height: h,
        data,
    };
    (image(left), image(right))
}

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

/// [`bars_pair`] as a scene named `bars` with ground truth `d` everywhere
/// and `ndisp` 32.
#[allow(clippy::expect_used)]
pub fn bars_scene(w: usize, h: usize, d: usize) -> crate::scene::Scene {
    let (left, right) = bars_pair(w, h, d);
    let calib = crate::calib::Calib::parse("ndisp=32\ngt_file=x\ngt_encoding=png8_gray\n")
        .expect("a fixed, valid calib.txt");
    crate::scene::Scene {
        name: "bars".into(),
        dir: ".".into(),
        left,
        right,
        gt: crate::scene::DisparityMap {
            width: w,
            height: h,
            data: vec![d as f32; w * h],
        },
        calib,
        dmin: None,
    }
}

//! One evaluation scene: a folder with `left.png`, `right.png`, `calib.txt`,
//! the ground-truth disparity it names, and optionally `dmin.txt` (the layout
//! of `../shared/data/stereo/*`).
//!
//! Disparities are pixels, left `(u, v)` matching right `(u − d, v)`.

use std::path::{Path, PathBuf};

use super::calib::{Calib, GtEncoding, GtInvalid};
use super::image::{read_grey_png, read_pfm, read_png_samples, GreyImage};

/// A dense ground-truth disparity map for the left image; `NaN` = unknown.
#[derive(Clone, Debug, PartialEq)]
pub struct DisparityMap {
    /// Columns, pixels.
    pub width: usize,
    /// Rows, pixels.
    pub height: usize,
    /// Row-major disparities, pixels; `NaN` where unknown.
    pub data: Vec<f32>,
}

impl DisparityMap {
    /// The disparity at `(u, v)`, `None` outside the image or where unknown.
    pub fn get(&self, u: i64, v: i64) -> Option<f32> {
        if u < 0 || v < 0 || u as usize >= self.width || v as usize >= self.height {
            return None;
        }
        let d = self.data[v as usize * self.width + u as usize];
        d.is_finite().then_some(d)
    }

    /// Fraction of pixels with a known disparity.
    pub fn known_fraction(&self) -> f64 {
        let n = self.data.iter().filter(|d| d.is_finite()).count();
        n as f64 / self.data.len().max(1) as f64
    }

    /// Smallest and largest known disparity, pixels.
    pub fn range(&self) -> Option<(f32, f32)> {
        let mut it = self.data.iter().copied().filter(|d| d.is_finite());
        let first = it.next()?;
        Some(it.fold((first, first), |(lo, hi), d| (lo.min(d), hi.max(d))))
    }
}

/// Decode a ground-truth file as `calib` describes it. Stored values equal
/// to `gt_invalid` (before scaling), and non-finite values, become `NaN`;
/// the others are divided by `gt_scale`.
pub fn read_ground_truth(path: &Path, calib: &Calib) -> Result<DisparityMap, String> {
    let show = path.display();
    let (width, height, stored): (usize, usize, Vec<f64>) = match calib.gt_encoding {
        GtEncoding::PngGray | GtEncoding::PngPaletteGray => {
            let s = read_png_samples(path).map_err(|e| e.to_string())?;
            // A palette file is always decoded through its palette (the
            // only sensible reading), whatever the key says.
            let vals = s.to_scalar().map_err(|m| format!("{show}: {m}"))?;
            (s.width, s.height, vals.into_iter().map(f64::from).collect())
        }
        GtEncoding::Pfm => {
            let f = read_pfm(path).map_err(|e| e.to_string())?;
            (
                f.width,
                f.height,
                f.data.into_iter().map(f64::from).collect(),
            )
        }
    };
    let data = stored
        .into_iter()
        .map(|x| {
            let unknown = !x.is_finite()
                || match calib.gt_invalid {
                    GtInvalid::Inf => false,
                    GtInvalid::Value(bad) => x == bad,
                };
            if unknown {
                f32::NAN
            } else {
                (x / calib.gt_scale) as f32
            }
        })
        .collect();
    Ok(DisparityMap {
        width,
        height,
        data,
    })
}

/// A loaded scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The folder's name (e.g. `tsukuba`).
    pub name: String,
    /// The folder.
    pub dir: PathBuf,
    /// Left image, grey.
    pub left: GreyImage,
    /// Right image, grey.
    pub right: GreyImage,
    /// Ground truth for the left image.
    pub gt: DisparityMap,
    /// The calibration file.
    pub calib: Calib,
    /// `dmin.txt` where present: the disparity offset of a cropped pair
    /// (only needed for depth, `Z = b f / (d + dmin)`; image disparities are
    /// the stored ones).
    pub dmin: Option<f64>,
}

/// Where the disparity search range of a scene comes from.
pub const RANGE_RULE: &str =
    "[1, ndisp − 1] px from calib.txt's ndisp (the source's own search range); 1/3 of the width when ndisp is absent";

impl Scene {
    /// Load a scene folder; every error names the file (and key) at fault.
    pub fn load(dir: &Path) -> Result<Scene, String> {
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        let calib = Calib::read(&dir.join("calib.txt")).map_err(|e| e.to_string())?;
        let left = read_grey_png(&dir.join("left.png")).map_err(|e| e.to_string())?;
        let right = read_grey_png(&dir.join("right.png")).map_err(|e| e.to_string())?;
        let gt_path = dir.join(&calib.gt_file);
        let gt = read_ground_truth(&gt_path, &calib)?;
        let dmin_path = dir.join("dmin.txt");
        let dmin =
            if dmin_path.exists() {
                let t = std::fs::read_to_string(&dmin_path)
                    .map_err(|e| format!("{}: cannot read: {e}", dmin_path.display()))?;
                Some(t.trim().parse::<f64>().map_err(|_| {
                    format!("{}: {:?} is not a number", dmin_path.display(), t.trim())
                })?)
            } else {
                None
            };
        let scene = Scene {
            name,
            dir: dir.to_path_buf(),
            left,
            right,
            gt,
            calib,
            dmin,
        };
        scene.check_sizes(&gt_path)?;
        Ok(scene)
    }

    fn check_sizes(&self, gt_path: &Path) -> Result<(), String> {
        let (w, h) = (self.left.width, self.left.height);
        if w < 3 || h < 1 {
            return Err(format!(
                "{}: left.png is {w}x{h}, too small",
                self.dir.display()
            ));
        }
        let size = |p: &str, pw: usize, ph: usize| -> Result<(), String> {
            if (pw, ph) != (w, h) {
                return Err(format!(
                    "{}: {p} is {pw}x{ph} but left.png is {w}x{h}",
                    self.dir.display()
                ));
            }
            Ok(())
        };
        size("right.png", self.right.width, self.right.height)?;
        size(
            &gt_path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            self.gt.width,
            self.gt.height,
        )?;
        let calib_path = self.dir.join("calib.txt");
        if let Some(cw) = self.calib.width.filter(|&cw| cw != w) {
            return Err(format!(
                "{}: key `width` = {cw} but left.png is {w} wide",
                calib_path.display()
            ));
        }
        if let Some(ch) = self.calib.height.filter(|&ch| ch != h) {
            return Err(format!(
                "{}: key `height` = {ch} but left.png is {h} high",
                calib_path.display()
            ));
        }
        Ok(())
    }

    /// The disparity search range `(d_min, d_max)`, pixels (see
    /// [`RANGE_RULE`]).
    pub fn disparity_range(&self) -> (f64, f64) {
        match self.calib.ndisp {
            Some(n) if n >= 3 => (1.0, f64::from(n - 1)),
            _ => (1.0, (self.left.width / 3).max(2) as f64),
        }
    }

    /// Use the rig of `c` (an OpenCV or ROS calibration) in place of
    /// `calib.txt`'s `f`, `cx`, `cy` and baseline; its image size, when
    /// given, must be the scene's.
    pub fn set_calibration(
        &mut self,
        c: &glance_model::calibration::StereoCalibration,
    ) -> Result<(), String> {
        if let Some((w, h)) = c.size {
            if (w as usize, h as usize) != (self.left.width, self.left.height) {
                return Err(format!(
                    "{}: --calib is for {w}×{h} images, the scene's are {}×{}",
                    self.name, self.left.width, self.left.height
                ));
            }
        }
        self.calib.f = Some(c.f);
        self.calib.cx = Some(c.cx);
        self.calib.cy = Some(c.cy);
        self.calib.baseline_mm = Some(c.baseline * 1000.0);
        Ok(())
    }

    /// The rig used to run the core: the scene's calibration where known,
    /// else a nominal one (`f` = width px, `b` = 0.1 m, centred principal
    /// point). Metrics are in disparity, which does not depend on `f b`.
    /// Returns `(f px, cx px, cy px, baseline m, nominal?)`.
    pub fn rig(&self) -> (f64, f64, f64, f64, bool) {
        let w = self.left.width as f64;
        let h = self.left.height as f64;
        match (self.calib.f, self.calib.baseline_mm) {
            (Some(f), Some(b)) => (
                f,
                self.calib.cx.unwrap_or((w - 1.0) / 2.0),
                self.calib.cy.unwrap_or((h - 1.0) / 2.0),
                b / 1000.0,
                false,
            ),
            _ => (w, (w - 1.0) / 2.0, (h - 1.0) / 2.0, 0.1, true),
        }
    }
}

/// The stereo data folder: `GLANCE_STEREO_DATA`, else `../shared/data/stereo`
/// relative to the repository root (`root`).
pub fn data_dir(root: &Path) -> PathBuf {
    std::env::var_os("GLANCE_STEREO_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("..").join("shared").join("data").join("stereo"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("glance-scene-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write_png(
        path: &Path,
        w: u32,
        h: u32,
        color: png::ColorType,
        pal: Option<Vec<u8>>,
        data: &[u8],
    ) {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            enc.set_color(color);
            enc.set_depth(png::BitDepth::Eight);
            if let Some(p) = pal {
                enc.set_palette(p);
            }
            enc.write_header().unwrap().write_image_data(data).unwrap();
        }
        std::fs::write(path, out).unwrap();
    }

    fn calib(enc: &str, scale: &str, invalid: &str, file: &str) -> Calib {
        Calib::parse(&format!(
            "gt_file={file}\ngt_encoding={enc}\ngt_scale={scale}\ngt_invalid={invalid}\n"
        ))
        .unwrap()
    }

    #[test]
    fn palette_gt_is_grey_over_scale_with_zero_unknown() {
        let d = tmp("pal");
        let p = d.join("gt.png");
        // index 0 -> 0 (unknown), 1 -> 224 (14 px), 2 -> 80 (5 px)
        write_png(
            &p,
            3,
            1,
            png::ColorType::Indexed,
            Some(vec![0, 0, 0, 224, 224, 224, 80, 80, 80]),
            &[0, 1, 2],
        );
        let gt = read_ground_truth(&p, &calib("png8_palette_gray", "16", "0", "gt.png")).unwrap();
        assert!(gt.data[0].is_nan());
        assert_eq!(gt.data[1], 14.0);
        assert_eq!(gt.data[2], 5.0);
        assert_eq!(gt.get(1, 0), Some(14.0));
        assert_eq!(gt.get(0, 0), None);
        assert_eq!(gt.get(3, 0), None);
        assert_eq!(gt.get(-1, 0), None);
        assert_eq!(gt.range(), Some((5.0, 14.0)));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn grey_gt_with_divisor() {
        let d = tmp("div");
        let p = d.join("gt.png");
        write_png(&p, 4, 1, png::ColorType::Grayscale, None, &[0, 50, 51, 211]);
        let gt = read_ground_truth(&p, &calib("png8_gray", "4", "0", "gt.png")).unwrap();
        assert!(gt.data[0].is_nan());
        assert_eq!(&gt.data[1..], &[12.5, 12.75, 52.75]);
        assert!((gt.known_fraction() - 0.75).abs() < 1e-12);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn pfm_gt_with_inf_unknown() {
        let d = tmp("pfm");
        let p = d.join("gt.pfm");
        let mut b = b"Pf\n2 1\n-1.0\n".to_vec();
        b.extend_from_slice(&7.19f32.to_le_bytes());
        b.extend_from_slice(&f32::INFINITY.to_le_bytes());
        std::fs::write(&p, b).unwrap();
        let gt = read_ground_truth(&p, &calib("pfm_float32", "1", "inf", "gt.pfm")).unwrap();
        assert_eq!(gt.data[0], 7.19);
        assert!(gt.data[1].is_nan());
        let _ = std::fs::remove_dir_all(&d);
    }

    fn write_scene(d: &Path, calib_text: &str, right_w: u32) {
        write_png(
            &d.join("left.png"),
            4,
            2,
            png::ColorType::Grayscale,
            None,
            &[9; 8],
        );
        let rdata = vec![9u8; (right_w * 2) as usize];
        write_png(
            &d.join("right.png"),
            right_w,
            2,
            png::ColorType::Grayscale,
            None,
            &rdata,
        );
        write_png(
            &d.join("gt.png"),
            4,
            2,
            png::ColorType::Grayscale,
            None,
            &[8; 8],
        );
        std::fs::write(d.join("calib.txt"), calib_text).unwrap();
    }

    #[test]
    fn scene_loads_with_dmin_range_and_nominal_rig() {
        let d = tmp("ok");
        write_scene(
            &d,
            "width=4\nheight=2\nndisp=15\ngt_file=gt.png\ngt_encoding=png8_gray\ngt_scale=2\ngt_invalid=0\n",
            4,
        );
        std::fs::write(d.join("dmin.txt"), "200\n").unwrap();
        let s = Scene::load(&d).unwrap();
        assert_eq!(s.dmin, Some(200.0));
        assert_eq!(s.gt.data, vec![4.0; 8]);
        assert_eq!(s.disparity_range(), (1.0, 14.0));
        let (f, cx, _, b, nominal) = s.rig();
        assert!(nominal);
        assert_eq!((f, cx, b), (4.0, 1.5, 0.1));
        // A calibration (OpenCV's or ROS's) in place of calib.txt's rig.
        let mut s = s;
        let mut c = glance_model::calibration::from_opencv(
            "P1: {rows: 3, cols: 4, data: [500, 0, 1.5, 0, 0, 500, 0.5, 0, 0, 0, 1, 0]}\n\
             P2: {rows: 3, cols: 4, data: [500, 0, 1.5, -60, 0, 500, 0.5, 0, 0, 0, 1, 0]}\n",
        )
        .unwrap();
        s.set_calibration(&c).unwrap();
        assert_eq!(s.rig(), (500.0, 1.5, 0.5, 0.12, false));
        c.size = Some((5, 2));
        let e = s.set_calibration(&c).unwrap_err();
        assert!(e.contains("5×2") && e.contains("4×2"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn bad_scenes_name_the_file_or_key() {
        let base = "gt_file=gt.png\ngt_encoding=png8_gray\ngt_scale=1\ngt_invalid=0\n";
        // Right image of another size.
        let d = tmp("size");
        write_scene(&d, base, 5);
        let e = Scene::load(&d).unwrap_err();
        assert!(e.contains("right.png is 5x2"), "{e}");
        // calib width disagrees.
        let d2 = tmp("width");
        write_scene(&d2, &format!("width=7\n{base}"), 4);
        let e = Scene::load(&d2).unwrap_err();
        assert!(e.contains("`width`") && e.contains("calib.txt"), "{e}");
        // Missing ground truth file.
        let d3 = tmp("nogt");
        write_scene(&d3, &base.replace("gt.png", "missing.png"), 4);
        let e = Scene::load(&d3).unwrap_err();
        assert!(e.contains("missing.png"), "{e}");
        // Bad dmin.
        let d4 = tmp("dmin");
        write_scene(&d4, base, 4);
        std::fs::write(d4.join("dmin.txt"), "two hundred").unwrap();
        let e = Scene::load(&d4).unwrap_err();
        assert!(e.contains("dmin.txt"), "{e}");
        // No calib at all.
        let d5 = tmp("nocalib");
        let e = Scene::load(&d5).unwrap_err();
        assert!(e.contains("calib.txt"), "{e}");
        for x in [d, d2, d3, d4, d5] {
            let _ = std::fs::remove_dir_all(&x);
        }
    }
}

//! A multi-view set on disk: every view as grey, the ground truth of the
//! views that have it, the calibration, and the stereo pairs `(k, k + step)`
//! as [`Scene`]s for the single-pair machinery ([`crate::run::run_core`],
//! [`crate::board::board_scene`], [`crate::report::evaluate`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::calib::ViewSetCalib;
use crate::calib::Calib;
use crate::image::{read_grey_png, GreyImage};
use crate::scene::{read_ground_truth, DisparityMap, Scene};

/// A loaded multi-view set.
#[derive(Clone, Debug)]
pub struct ViewSet {
    /// The folder's name (e.g. `books`).
    pub name: String,
    /// The folder.
    pub dir: PathBuf,
    /// The calibration.
    pub calib: ViewSetCalib,
    /// Every view, grey, index = view number.
    pub views: Vec<GreyImage>,
    /// Ground truth by view (disparities of a pair `step` views apart,
    /// as stored, pixels; `NaN` = unknown).
    pub truth: BTreeMap<usize, DisparityMap>,
}

impl ViewSet {
    /// Load a set folder; every error names the file (and key) at fault:
    /// a missing view, views of different sizes, ground truth of another
    /// size, a calibration without the spacing.
    pub fn load(dir: &Path) -> Result<ViewSet, String> {
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        let calib_path = dir.join("calib.txt");
        let calib = ViewSetCalib::read(&calib_path)?;
        let mut views: Vec<GreyImage> = Vec::with_capacity(calib.views);
        for k in 0..calib.views {
            let path = dir.join(calib.view_name(k));
            if !path.is_file() {
                return Err(format!(
                    "{}: view {k} is missing (calib.txt has views={})",
                    path.display(),
                    calib.views
                ));
            }
            let img = read_grey_png(&path).map_err(|e| e.to_string())?;
            if let Some(first) = views.first() {
                if (img.width, img.height) != (first.width, first.height) {
                    return Err(format!(
                        "{}: {}x{} but {} is {}x{} (every view must have the same size)",
                        path.display(),
                        img.width,
                        img.height,
                        calib.view_name(0),
                        first.width,
                        first.height
                    ));
                }
            }
            views.push(img);
        }
        let (w, h) = views.first().map_or((0, 0), |v| (v.width, v.height));
        if w < 3 || h < 1 {
            return Err(format!(
                "{}: {}x{h}: too small",
                dir.join(calib.view_name(0)).display(),
                w
            ));
        }
        if let Some(cw) = calib.width.filter(|&cw| cw != w) {
            return Err(format!(
                "{}: key `width` = {cw} but the views are {w} wide",
                calib_path.display()
            ));
        }
        if let Some(ch) = calib.height.filter(|&ch| ch != h) {
            return Err(format!(
                "{}: key `height` = {ch} but the views are {h} high",
                calib_path.display()
            ));
        }
        let mut truth = BTreeMap::new();
        for (k, file) in &calib.gt_files {
            let path = dir.join(file);
            let gt = read_ground_truth(&path, &scene_calib(&calib, *k, file, w, h))?;
            if (gt.width, gt.height) != (w, h) {
                return Err(format!(
                    "{}: ground truth of view {k} is {}x{} but the views are {w}x{h}",
                    path.display(),
                    gt.width,
                    gt.height
                ));
            }
            truth.insert(*k, gt);
        }
        Ok(ViewSet {
            name,
            dir: dir.to_path_buf(),
            calib,
            views,
            truth,
        })
    }

    /// The rig positions: the left views `k` of the pairs `(k, k + step)`.
    pub fn positions(&self) -> Vec<usize> {
        let step = self.calib.step();
        (0..self.calib.views.saturating_sub(step)).collect()
    }

    /// The stereo pair `(k, k + step)` as a scene: left = view `k`, right =
    /// view `k + step`; the calibration's focal length, the left view's
    /// principal column ([`principal_column`]), baseline, `doffs` and
    /// `ndisp`; the ground truth of view `k` where it has one, else unknown
    /// everywhere. `None` when `k` is not a position.
    pub fn pair_scene(&self, k: usize) -> Option<Scene> {
        let step = self.calib.step();
        let (left, right) = (self.views.get(k)?, self.views.get(k + step)?);
        let (w, h) = (left.width, left.height);
        let file = self
            .calib
            .gt_files
            .iter()
            .find(|(v, _)| *v == k)
            .map_or(String::new(), |(_, f)| f.clone());
        let gt = self.truth.get(&k).cloned().unwrap_or_else(|| DisparityMap {
            width: w,
            height: h,
            data: vec![f32::NAN; w * h],
        });
        Some(Scene {
            name: format!("{} ({}, {})", self.name, k, k + step),
            dir: self.dir.clone(),
            left: left.clone(),
            right: right.clone(),
            gt,
            calib: scene_calib(&self.calib, k, &file, w, h),
            dmin: Some(self.calib.doffs),
        })
    }
}

/// Principal column of view `k`, pixels: the calibration's `cx` belongs to
/// the reference pair's left view, and the views were cropped so that a
/// pair `n` views apart has the offset `doffs · n / step`; so view `k`'s is
/// `cx + doffs · (k − ref) / step`.
pub fn principal_column(c: &ViewSetCalib, k: usize) -> f64 {
    let steps = k as f64 - c.reference_pair.0 as f64;
    c.cx + c.doffs * steps / c.step() as f64
}

/// The single-pair calibration of the pair whose left view is `k` (a
/// [`Scene`]'s), ground truth `file` (may be empty).
fn scene_calib(c: &ViewSetCalib, k: usize, file: &str, w: usize, h: usize) -> Calib {
    Calib {
        f: Some(c.f),
        cx: Some(principal_column(c, k)),
        cy: Some(c.cy),
        baseline_mm: Some(c.baseline * 1000.0),
        doffs: Some(c.doffs),
        width: Some(w),
        height: Some(h),
        ndisp: c.ndisp,
        gt_file: file.to_string(),
        gt_encoding: c.gt_encoding,
        gt_scale: c.gt_scale,
        gt_invalid: c.gt_invalid,
        raw: BTreeMap::new(),
    }
}

/// The multi-view data folder: `GLANCE_MULTIVIEW_DATA`, else
/// `../shared/data/multiview` relative to the repository root (`root`).
pub fn data_dir(root: &Path) -> PathBuf {
    std::env::var_os("GLANCE_MULTIVIEW_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            root.join("..")
                .join("shared")
                .join("data")
                .join("multiview")
        })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A calibration for `n` synthetic views, `w × h`, reference pair
    /// `(1, 1 + step)`, spacing 40 mm, ground truth for view 1.
    pub(crate) fn calib_text(n: usize, step: usize, w: usize, h: usize) -> String {
        format!(
            "cam=[400 0 {cx}; 0 400 {cy}; 0 0 1]\ndoffs=8\nviews={n}\nview_file=v{{k}}.png\n\
             view_spacing=40\nview_spacing_unit=mm\nreference_pair=1 {r}\nwidth={w}\nheight={h}\n\
             ndisp=48\ngt_views=1\ngt_file_view1=gt1.png\ngt_encoding=png8_gray\ngt_scale=1\ngt_invalid=0\n",
            cx = (w as f64 - 1.0) / 2.0,
            cy = (h as f64 - 1.0) / 2.0,
            r = 1 + step,
        )
    }

    pub(crate) fn write_png(path: &Path, w: usize, h: usize, data: &[u8]) {
        let img = GreyImage {
            width: w,
            height: h,
            data: data.to_vec(),
        };
        std::fs::write(path, img.to_png().unwrap()).unwrap();
    }

    pub(crate) fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("glance-mv-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A set folder of `n` flat views and a flat ground truth.
    fn flat_set(name: &str, n: usize) -> PathBuf {
        let d = tmp(name);
        let (w, h) = (40, 10);
        std::fs::write(d.join("calib.txt"), calib_text(n, 2, w, h)).unwrap();
        for k in 0..n {
            write_png(&d.join(format!("v{k}.png")), w, h, &vec![100; w * h]);
        }
        write_png(&d.join("gt1.png"), w, h, &vec![12; w * h]);
        d
    }

    #[test]
    fn a_set_loads_into_pairs_with_the_cropped_principal_columns() {
        let d = flat_set("ok", 5);
        let s = ViewSet::load(&d).unwrap();
        assert_eq!(s.positions(), vec![0, 1, 2]);
        assert_eq!(s.truth[&1].get(3, 3), Some(12.0));
        let p0 = s.pair_scene(0).unwrap();
        let p1 = s.pair_scene(1).unwrap();
        assert!(s.pair_scene(3).is_none());
        // doffs 8 over a step of 2 views: 4 px per view.
        assert_eq!(p1.calib.cx, Some(19.5));
        assert_eq!(p0.calib.cx, Some(15.5));
        assert_eq!(p1.gt.get(0, 0), Some(12.0));
        assert_eq!(p0.gt.get(0, 0), None);
        assert_eq!((p1.calib.baseline_mm, p1.dmin), (Some(80.0), Some(8.0)));
        assert_eq!(p1.disparity_range(), (1.0, 47.0));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn bad_sets_name_the_file() {
        // A missing view.
        let d = flat_set("missing", 5);
        std::fs::remove_file(d.join("v3.png")).unwrap();
        let e = ViewSet::load(&d).unwrap_err();
        assert!(e.contains("v3.png") && e.contains("missing"), "{e}");
        // A view of another size.
        let d2 = flat_set("size", 5);
        write_png(&d2.join("v2.png"), 30, 10, &[1; 300]);
        let e = ViewSet::load(&d2).unwrap_err();
        assert!(e.contains("v2.png") && e.contains("30x10"), "{e}");
        // Ground truth of another size.
        let d3 = flat_set("gt", 5);
        write_png(&d3.join("gt1.png"), 40, 9, &[1; 360]);
        let e = ViewSet::load(&d3).unwrap_err();
        assert!(e.contains("gt1.png") && e.contains("40x9"), "{e}");
        // A calibration without the spacing.
        let d4 = flat_set("spacing", 5);
        let text = calib_text(5, 2, 40, 10).replace("view_spacing=40\n", "");
        std::fs::write(d4.join("calib.txt"), text).unwrap();
        let e = ViewSet::load(&d4).unwrap_err();
        assert!(e.contains("calib.txt") && e.contains("view_spacing"), "{e}");
        // A calibration whose size disagrees with the views.
        let d5 = flat_set("width", 5);
        let text = calib_text(5, 2, 40, 10).replace("width=40", "width=41");
        std::fs::write(d5.join("calib.txt"), text).unwrap();
        let e = ViewSet::load(&d5).unwrap_err();
        assert!(e.contains("calib.txt") && e.contains("`width`"), "{e}");
        // A missing ground-truth file.
        let d6 = flat_set("nogt", 5);
        std::fs::remove_file(d6.join("gt1.png")).unwrap();
        let e = ViewSet::load(&d6).unwrap_err();
        assert!(e.contains("gt1.png"), "{e}");
        for x in [d, d2, d3, d4, d5, d6] {
            let _ = std::fs::remove_dir_all(&x);
        }
    }
}

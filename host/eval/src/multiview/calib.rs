//! `calib.txt` of a multi-view set (the layout of
//! `../shared/data/multiview/*`, described by that folder's README): one
//! camera matrix for every view, the views' file pattern and spacing, the
//! reference pair and its baseline, and the views that have ground truth.
//!
//! Keys (`key=value`, `#` comments, as [`crate::calib`]):
//!
//! | key | meaning | required |
//! |---|---|---|
//! | `cam` (or `cam0`) | `[f 0 cx; 0 f cy; 0 0 1]`, pixels; `cx` is the principal column of the reference pair's left view | yes |
//! | `doffs` | disparity offset of the reference pair (cropped images), px; views `j < k` have `doffs · (k − j) / step` | no (0) |
//! | `views`, `view_file` | number of views, file pattern (`{k}` = index from 0) | `views` |
//! | `view_spacing`, `view_spacing_unit` | distance between adjacent views, `mm` | yes, in mm |
//! | `reference_pair` | the two views the ground truth's disparities belong to, `step` apart | yes |
//! | `baseline` | the reference pair's baseline, mm (must equal `step × view_spacing`) | no (derived) |
//! | `width`, `height`, `ndisp` | image size (checked), disparity bound of a reference-step pair | no |
//! | `gt_views`, `gt_file_view<k>` | views with ground truth and their files | no |
//! | `gt_encoding`, `gt_scale`, `gt_invalid` | as in [`crate::calib`] | with `gt_views` |

use std::path::Path;

use crate::calib::{
    key_gt_scale, key_matrix, key_number, key_uint, parse_keys, GtEncoding, GtInvalid,
};

/// A parsed multi-view `calib.txt`.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewSetCalib {
    /// Focal length, pixels.
    pub f: f64,
    /// Principal column of the reference pair's left view, pixels.
    pub cx: f64,
    /// Principal row (every view), pixels.
    pub cy: f64,
    /// Disparity offset of a pair `step` views apart, pixels.
    pub doffs: f64,
    /// Number of views.
    pub views: usize,
    /// File name pattern, `{k}` = view index.
    pub view_file: String,
    /// Distance between adjacent views, metres.
    pub spacing: f64,
    /// The reference pair `(left, right)` view indices.
    pub reference_pair: (usize, usize),
    /// Baseline of a pair `step` views apart, metres.
    pub baseline: f64,
    /// Image width, pixels, when given.
    pub width: Option<usize>,
    /// Image height, pixels, when given.
    pub height: Option<usize>,
    /// Disparity levels of a pair `step` views apart, when given.
    pub ndisp: Option<u32>,
    /// Views with ground truth and their files (relative to the folder).
    pub gt_files: Vec<(usize, String)>,
    /// Encoding of the ground-truth files.
    pub gt_encoding: GtEncoding,
    /// Divide the stored ground truth by this to get pixels.
    pub gt_scale: f64,
    /// The stored value that means unknown.
    pub gt_invalid: GtInvalid,
}

impl ViewSetCalib {
    /// Read and parse `path`; every error names the file and the key.
    pub fn read(path: &Path) -> Result<ViewSetCalib, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        ViewSetCalib::parse(&text).map_err(|m| format!("{}: {m}", path.display()))
    }

    /// The number of views between the reference pair's two views.
    pub fn step(&self) -> usize {
        self.reference_pair.1 - self.reference_pair.0
    }

    /// The file name of view `k`.
    pub fn view_name(&self, k: usize) -> String {
        self.view_file.replace("{k}", &k.to_string())
    }

    /// Parse the text of a multi-view calibration file; the error names the
    /// key.
    pub fn parse(text: &str) -> Result<ViewSetCalib, String> {
        let raw = parse_keys(text)?;
        let (cam_key, cam) = match key_matrix(&raw, "cam")? {
            Some(m) => ("cam", m),
            None => (
                "cam0",
                key_matrix(&raw, "cam0")?
                    .ok_or("key `cam` is missing (the camera matrix [f 0 cx; 0 f cy; 0 0 1])")?,
            ),
        };
        if !(cam[0] > 0.0 && cam[0].is_finite()) {
            return Err(format!(
                "key `{cam_key}`: the focal length {} must be positive",
                cam[0]
            ));
        }
        let views = key_uint(&raw, "views")?.ok_or("key `views` is missing")? as usize;
        let view_file = raw
            .get("view_file")
            .cloned()
            .unwrap_or_else(|| "view{k}.png".into());
        if !view_file.contains("{k}") {
            return Err(format!(
                "key `view_file`: {view_file:?} has no `{{k}}` for the view index"
            ));
        }
        let spacing = key_number(&raw, "view_spacing")?.ok_or(
            "key `view_spacing` is missing (the distance between adjacent views, needed to place the rigs)",
        )?;
        match raw.get("view_spacing_unit").map(String::as_str) {
            None | Some("mm") => {}
            Some(u) => {
                return Err(format!(
                "key `view_spacing_unit`: {u:?}: the spacing must be metric (mm) to place the rigs"
            ))
            }
        }
        if spacing.is_nan() || spacing <= 0.0 {
            return Err(format!("key `view_spacing`: {spacing} must be positive"));
        }
        let pair: Vec<usize> = raw
            .get("reference_pair")
            .ok_or("key `reference_pair` is missing")?
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|_| "key `reference_pair`: expected two view indices, e.g. `1 5`")?;
        let reference_pair = match pair[..] {
            [l, r] if l < r && r < views => (l, r),
            _ => {
                return Err(format!(
                    "key `reference_pair`: {pair:?} must be two views l < r below `views` = {views}"
                ))
            }
        };
        let step = reference_pair.1 - reference_pair.0;
        let derived = spacing * step as f64;
        let baseline_mm = match key_number(&raw, "baseline")? {
            Some(b) if (b - derived).abs() > 1e-6 * derived => {
                return Err(format!(
                    "key `baseline`: {b} mm disagrees with {step} × view_spacing = {derived} mm"
                ))
            }
            _ => derived,
        };
        let mut gt_files = Vec::new();
        if let Some(list) = raw.get("gt_views") {
            for t in list.split_whitespace() {
                let k: usize =
                    t.parse().ok().filter(|&k| k < views).ok_or_else(|| {
                        format!("key `gt_views`: {t:?} is not a view below {views}")
                    })?;
                let key = format!("gt_file_view{k}");
                let file = raw
                    .get(&key)
                    .cloned()
                    .ok_or_else(|| format!("key `{key}` is missing (view {k} is in gt_views)"))?;
                gt_files.push((k, file));
            }
        }
        let gt_encoding = if gt_files.is_empty() {
            GtEncoding::PngGray
        } else {
            GtEncoding::from_key("gt_encoding", raw.get("gt_encoding"))?
        };
        let ndisp = key_uint(&raw, "ndisp")?
            .map(|n| u32::try_from(n).map_err(|_| format!("key `ndisp`: {n} is too large")))
            .transpose()?;
        Ok(ViewSetCalib {
            f: cam[0],
            cx: cam[2],
            cy: cam[5],
            doffs: key_number(&raw, "doffs")?.unwrap_or(0.0),
            views,
            view_file,
            spacing: spacing / 1000.0,
            reference_pair,
            baseline: baseline_mm / 1000.0,
            width: key_uint(&raw, "width")?.map(|x| x as usize),
            height: key_uint(&raw, "height")?.map(|x| x as usize),
            ndisp,
            gt_files,
            gt_encoding,
            gt_scale: key_gt_scale(&raw, "gt_scale")?,
            gt_invalid: GtInvalid::from_key("gt_invalid", raw.get("gt_invalid"))?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOOKS: &str = "cam=[3740 0 694.5; 0 3740 554.5; 0 0 1]\ndoffs=200\n\
        views=7\nview_file=view{k}.png\nview_spacing=40\nview_spacing_unit=mm\n\
        reference_pair=1 5\nbaseline=160\nwidth=1390\nheight=1110\nndisp=256\n\
        gt_views=1 5\ngt_file_view1=gt_disp_view1.png\ngt_file_view5=gt_disp_view5.png\n\
        gt_encoding=png8_gray\ngt_scale=1\ngt_invalid=0\n";

    #[test]
    fn parses_the_books_keys() {
        let c = ViewSetCalib::parse(BOOKS).unwrap();
        assert_eq!((c.f, c.cx, c.cy, c.doffs), (3740.0, 694.5, 554.5, 200.0));
        assert_eq!((c.views, c.reference_pair, c.step()), (7, (1, 5), 4));
        assert!((c.spacing - 0.04).abs() < 1e-12 && (c.baseline - 0.16).abs() < 1e-12);
        assert_eq!(c.view_name(3), "view3.png");
        assert_eq!(c.gt_files[1], (5, "gt_disp_view5.png".to_string()));
        assert_eq!(
            (c.width, c.height, c.ndisp),
            (Some(1390), Some(1110), Some(256))
        );
    }

    #[test]
    fn bad_calibrations_name_the_key() {
        let cases = [
            ("view_spacing=40\n", "", "`view_spacing` is missing"),
            ("view_spacing=40\n", "view_spacing=-3\n", "`view_spacing`"),
            (
                "view_spacing_unit=mm\n",
                "view_spacing_unit=view_step\n",
                "metric",
            ),
            ("baseline=160\n", "baseline=150\n", "`baseline`"),
            (
                "reference_pair=1 5\n",
                "reference_pair=5 1\n",
                "`reference_pair`",
            ),
            ("reference_pair=1 5\n", "", "`reference_pair` is missing"),
            (
                "gt_file_view5=gt_disp_view5.png\n",
                "",
                "`gt_file_view5` is missing",
            ),
            ("gt_views=1 5\n", "gt_views=1 9\n", "`gt_views`"),
            (
                "cam=[3740 0 694.5; 0 3740 554.5; 0 0 1]\n",
                "",
                "`cam` is missing",
            ),
            ("views=7\n", "", "`views` is missing"),
            (
                "view_file=view{k}.png\n",
                "view_file=view.png\n",
                "`view_file`",
            ),
        ];
        for (from, to, want) in cases {
            let text = BOOKS.replace(from, to);
            let e = ViewSetCalib::parse(&text).unwrap_err();
            assert!(e.contains(want), "{from:?} → {to:?}: {e}");
        }
        // `baseline` may be absent: it is derived from the spacing.
        let c = ViewSetCalib::parse(&BOOKS.replace("baseline=160\n", "")).unwrap();
        assert!((c.baseline - 0.16).abs() < 1e-12);
        let e = ViewSetCalib::read(Path::new("/nonexistent/calib.txt")).unwrap_err();
        assert!(e.contains("/nonexistent/calib.txt"), "{e}");
    }
}

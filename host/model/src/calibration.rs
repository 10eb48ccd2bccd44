//! The rig from the calibration tools users already have (model.md §1): the
//! YAML of OpenCV's `cv::FileStorage` (the output of `stereoCalibrate`,
//! `K1 D1 K2 D2 R T`, and/or of `stereoRectify`, `R1 R2 P1 P2`) or a ROS
//! `camera_info` pair (left, right). Pure parsing of text; reading the
//! files is the caller's.
//!
//! glance's board does not remap images: the rows the cameras deliver must
//! already be rectified. A calibration is accepted only when it says so
//! within these tolerances, and the message of a refusal names the field
//! and the figure:
//!
//! - rotation: the right camera's rotation `R` (and each rectifying
//!   rotation `R1`, `R2`, ROS `rectification_matrix`) within
//!   [`ROTATION_TOLERANCE`] of the identity;
//! - vertical offset: `|T_y|` and `|T_z|` at most [`OFFSET_TOLERANCE`]
//!   times the baseline, and the principal-point rows within
//!   [`PIXEL_TOLERANCE`];
//! - no disparity offset: principal-point columns within
//!   [`PIXEL_TOLERANCE`] (`stereoRectify`'s `CALIB_ZERO_DISPARITY`);
//! - one focal length: `f_x`, `f_y` of both cameras within
//!   [`FOCAL_TOLERANCE`] (relative);
//! - distortion moving no image corner by more than [`PIXEL_TOLERANCE`].
//!
//! Translations are in metres (OpenCV's are in the calibration pattern's
//! unit: calibrate with the square size in metres); a baseline over
//! [`MAX_BASELINE`] is refused as a unit mistake.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, Matrix3, Vector3};
use serde_yaml_ng::Value;

use crate::rig::Rig;

/// Largest angle (rad) of a rotation that still counts as none (0.057°).
pub const ROTATION_TOLERANCE: f64 = 1e-3;
/// Largest `|T_y|`, `|T_z|` as a fraction of the baseline.
pub const OFFSET_TOLERANCE: f64 = 1e-3;
/// Largest principal-point difference and distortion displacement, px.
pub const PIXEL_TOLERANCE: f64 = 0.5;
/// Largest relative difference between focal lengths.
pub const FOCAL_TOLERANCE: f64 = 1e-3;
/// Largest plausible baseline, metres.
pub const MAX_BASELINE: f64 = 10.0;

/// Which form the calibration came in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CalibrationFormat {
    /// OpenCV `stereoRectify` output: `P1`, `P2`.
    OpenCvRectified,
    /// OpenCV `stereoCalibrate` output: `K1`, `D1`, `K2`, `D2`, `R`, `T`.
    OpenCvExtrinsics,
    /// A ROS `camera_info` pair.
    RosCameraInfo,
}

/// The rectified rig a calibration describes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoCalibration {
    /// Focal length, pixels.
    pub f: f64,
    /// Principal point column, pixels (left camera).
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// Baseline, metres.
    pub baseline: f64,
    /// Image size `(width, height)`, pixels, when the file states it.
    pub size: Option<(u32, u32)>,
    /// The form it came in.
    pub format: CalibrationFormat,
}

impl StereoCalibration {
    /// `rig` with this calibration's `f`, `cx`, `cy`, `b` (and image size,
    /// when known).
    pub fn apply(&self, rig: &Rig) -> Rig {
        let mut r = *rig;
        r.f = self.f;
        r.cx = self.cx;
        r.cy = self.cy;
        r.baseline = self.baseline;
        if let Some((w, h)) = self.size {
            r.width = w;
            r.height = h;
        }
        r
    }
}

/// What is wrong with a calibration: the field and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct CalibrationError {
    /// The key (or file side) at fault.
    pub field: String,
    /// Why.
    pub message: String,
}

fn err(field: &str, message: impl Into<String>) -> CalibrationError {
    CalibrationError {
        field: field.into(),
        message: message.into(),
    }
}

/// A YAML mapping with OpenCV's quirks removed: the `%YAML:1.0` directive
/// (not YAML 1.1/1.2 syntax) and the `!!opencv-matrix` tags.
struct Doc(BTreeMap<String, Value>);

fn untag(v: Value) -> Value {
    match v {
        Value::Tagged(t) => untag(t.value),
        Value::Mapping(m) => Value::Mapping(m.into_iter().map(|(k, v)| (k, untag(v))).collect()),
        Value::Sequence(s) => Value::Sequence(s.into_iter().map(untag).collect()),
        v => v,
    }
}

impl Doc {
    fn parse(text: &str, what: &str) -> Result<Self, CalibrationError> {
        let body: String = text
            .lines()
            .filter(|l| !l.trim_start().starts_with("%YAML"))
            .collect::<Vec<_>>()
            .join("\n");
        let v: Value =
            serde_yaml_ng::from_str(&body).map_err(|e| err(what, format!("not YAML: {e}")))?;
        let Value::Mapping(m) = untag(v) else {
            return Err(err(what, "not a YAML mapping of keys"));
        };
        let mut out = BTreeMap::new();
        for (k, v) in m {
            if let Value::String(k) = k {
                out.insert(k, v);
            }
        }
        Ok(Doc(out))
    }

    fn first<'a>(&'a self, keys: &[&'a str]) -> Option<(&'a str, &'a Value)> {
        keys.iter().find_map(|k| self.0.get(*k).map(|v| (*k, v)))
    }

    /// The matrix under the first of `keys` present (`rows`, `cols`,
    /// `data`), or `None`.
    fn matrix(&self, keys: &[&str]) -> Result<Option<DMatrix<f64>>, CalibrationError> {
        let Some((key, v)) = self.first(keys) else {
            return Ok(None);
        };
        let dim = |name: &str| -> Result<usize, CalibrationError> {
            v.get(name)
                .and_then(Value::as_u64)
                .and_then(|n| usize::try_from(n).ok())
                .filter(|n| (1..=16).contains(n))
                .ok_or_else(|| err(key, format!("`{name}` missing or not a size in 1..=16")))
        };
        let (rows, cols) = (dim("rows")?, dim("cols")?);
        let data = v
            .get("data")
            .and_then(Value::as_sequence)
            .ok_or_else(|| err(key, "`data` missing or not a list"))?;
        if data.len() != rows * cols {
            return Err(err(
                key,
                format!("{} numbers in `data` for {rows}×{cols}", data.len()),
            ));
        }
        let nums: Vec<f64> = data
            .iter()
            .map(|x| x.as_f64().filter(|x| x.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| err(key, "`data` holds something that is not a finite number"))?;
        Ok(Some(DMatrix::from_row_slice(rows, cols, &nums)))
    }

    fn size(&self) -> Result<Option<(u32, u32)>, CalibrationError> {
        let int = |k: &str, v: &Value| {
            v.as_u64()
                .and_then(|n| u32::try_from(n).ok())
                .filter(|n| *n > 0)
                .ok_or_else(|| err(k, "not a positive whole number of pixels"))
        };
        if let (Some((kw, w)), Some((kh, h))) = (
            self.first(&["image_width", "width"]),
            self.first(&["image_height", "height"]),
        ) {
            return Ok(Some((int(kw, w)?, int(kh, h)?)));
        }
        if let Some((k, v)) = self.first(&["image_size", "imageSize"]) {
            let s = v.as_sequence().filter(|s| s.len() == 2);
            let Some(s) = s else {
                return Err(err(k, "not a list [width, height]"));
            };
            return Ok(Some((int(k, &s[0])?, int(k, &s[1])?)));
        }
        Ok(None)
    }
}

fn shaped(
    m: DMatrix<f64>,
    key: &str,
    rows: usize,
    cols: usize,
) -> Result<DMatrix<f64>, CalibrationError> {
    if (m.nrows(), m.ncols()) == (rows, cols) {
        Ok(m)
    } else {
        Err(err(
            key,
            format!("{}×{} matrix, expected {rows}×{cols}", m.nrows(), m.ncols()),
        ))
    }
}

fn mat3(m: DMatrix<f64>, key: &str) -> Result<Matrix3<f64>, CalibrationError> {
    let m = shaped(m, key, 3, 3)?;
    Ok(Matrix3::from_fn(|i, j| m[(i, j)]))
}

/// Check that `r` is a rotation within [`ROTATION_TOLERANCE`] of none.
fn check_rotation(r: &Matrix3<f64>, key: &str) -> Result<(), CalibrationError> {
    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-6 {
        return Err(err(key, "not a rotation matrix (Rᵀ R ≠ I)"));
    }
    let angle = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
    if angle > ROTATION_TOLERANCE {
        return Err(err(
            key,
            format!(
                "the cameras are rotated by {:.4}° (tolerance {:.4}°): not a rectified rig; glance needs cameras whose rows are already rectified",
                angle.to_degrees(),
                ROTATION_TOLERANCE.to_degrees()
            ),
        ));
    }
    Ok(())
}

/// Intrinsics `(fx, fy, cx, cy)` of a 3×3 camera matrix or the left 3×3 of
/// a projection matrix; skew refused.
fn intrinsics(k: &DMatrix<f64>, key: &str) -> Result<[f64; 4], CalibrationError> {
    let [fx, fy] = [k[(0, 0)], k[(1, 1)]];
    if fx.is_nan() || fy.is_nan() || fx <= 0.0 || fy <= 0.0 {
        return Err(err(key, "focal lengths must be positive"));
    }
    if k[(0, 1)].abs() > 1e-9 * fx || k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 {
        return Err(err(
            key,
            "not a pinhole camera matrix (skew or a wrong last row)",
        ));
    }
    if (k[(2, 2)] - 1.0).abs() > 1e-12 {
        return Err(err(key, "the element (3, 3) must be 1"));
    }
    Ok([fx, fy, k[(0, 2)], k[(1, 2)]])
}

/// The rig of two rectified cameras of intrinsics `l`, `r` (`fx fy cx cy`)
/// whose right camera sits at `t` (m) in the left camera's frame.
fn rig_of(
    l: [f64; 4],
    r: [f64; 4],
    t: Vector3<f64>,
    keys: (&str, &str, &str),
) -> Result<(f64, f64, f64, f64), CalibrationError> {
    let (kl, kr, kt) = keys;
    let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs());
    if rel(l[0], l[1]) > FOCAL_TOLERANCE {
        return Err(err(
            kl,
            format!("f_x {} ≠ f_y {} px: glance needs square pixels", l[0], l[1]),
        ));
    }
    if rel(l[0], r[0]) > FOCAL_TOLERANCE || rel(l[1], r[1]) > FOCAL_TOLERANCE {
        return Err(err(
            kr,
            format!("focal length {} px, the left camera's is {} px", r[0], l[0]),
        ));
    }
    if (l[3] - r[3]).abs() > PIXEL_TOLERANCE {
        return Err(err(
            kr,
            format!(
                "principal point row {} px, the left camera's is {} px: a vertical offset of {:.3} px (tolerance {PIXEL_TOLERANCE} px); not a rectified rig",
                r[3],
                l[3],
                (l[3] - r[3]).abs()
            ),
        ));
    }
    if (l[2] - r[2]).abs() > PIXEL_TOLERANCE {
        return Err(err(
            kr,
            format!(
                "principal point column {} px, the left camera's is {} px: a disparity offset of {:.3} px, which glance's matcher does not model (rectify with CALIB_ZERO_DISPARITY)",
                r[2],
                l[2],
                r[2] - l[2]
            ),
        ));
    }
    let b = -t.x;
    if b.is_nan() || b <= 0.0 {
        return Err(err(kt, format!("the right camera is at x = {} m: it must be to the right of the left one (x < 0 in OpenCV's T)", t.x)));
    }
    if b > MAX_BASELINE {
        return Err(err(
            kt,
            format!("a baseline of {b} m: translations must be in metres"),
        ));
    }
    for (axis, v) in [("y (vertical)", t.y), ("z (forward)", t.z)] {
        if v.abs() > OFFSET_TOLERANCE * b {
            return Err(err(
                kt,
                format!(
                    "the right camera is offset {v} m along {axis}, over {OFFSET_TOLERANCE} × the baseline {b} m: not a rectified rig"
                ),
            ));
        }
    }
    Ok((l[0], l[2], l[3], b))
}

/// Refuse distortion `d` (OpenCV's `k1 k2 p1 p2 [k3 [k4 k5 k6]]`) that moves
/// an image corner by more than [`PIXEL_TOLERANCE`].
fn check_distortion(
    d: Option<DMatrix<f64>>,
    k: [f64; 4],
    size: Option<(u32, u32)>,
    key: &str,
) -> Result<(), CalibrationError> {
    let Some(d) = d else { return Ok(()) };
    let c: Vec<f64> = d.iter().copied().collect();
    let g = |i: usize| c.get(i).copied().unwrap_or(0.0);
    let (w, h) = size.map_or((2.0 * k[2] + 1.0, 2.0 * k[3] + 1.0), |(w, h)| {
        (f64::from(w), f64::from(h))
    });
    let mut worst: f64 = 0.0;
    for (u, v) in [
        (0.0, 0.0),
        (w - 1.0, 0.0),
        (0.0, h - 1.0),
        (w - 1.0, h - 1.0),
    ] {
        let (x, y) = ((u - k[2]) / k[0], (v - k[3]) / k[1]);
        let r2 = x * x + y * y;
        let radial = (1.0 + g(0) * r2 + g(1) * r2 * r2 + g(4) * r2 * r2 * r2)
            / (1.0 + g(5) * r2 + g(6) * r2 * r2 + g(7) * r2 * r2 * r2);
        let xd = x * radial + 2.0 * g(2) * x * y + g(3) * (r2 + 2.0 * x * x);
        let yd = y * radial + g(2) * (r2 + 2.0 * y * y) + 2.0 * g(3) * x * y;
        worst = worst.max(((xd - x) * k[0]).hypot((yd - y) * k[1]));
    }
    if !worst.is_finite() || worst > PIXEL_TOLERANCE {
        return Err(err(
            key,
            format!("the lens distortion moves an image corner by {worst:.2} px (tolerance {PIXEL_TOLERANCE} px): the images are not rectified"),
        ));
    }
    Ok(())
}

/// The rig of two projection matrices (`P1`, `P2`; metres in the fourth
/// column over `f`).
fn from_projections(
    p1: DMatrix<f64>,
    p2: DMatrix<f64>,
    keys: (&str, &str),
) -> Result<(f64, f64, f64, f64), CalibrationError> {
    let p1 = shaped(p1, keys.0, 3, 4)?;
    let p2 = shaped(p2, keys.1, 3, 4)?;
    let l = intrinsics(&p1.columns(0, 3).into_owned(), keys.0)?;
    let r = intrinsics(&p2.columns(0, 3).into_owned(), keys.1)?;
    if p1.column(3).abs().max() > 1e-9 * l[0] {
        return Err(err(
            keys.0,
            "the left camera must be the reference (fourth column 0)",
        ));
    }
    // P2 = K [I | t], so t = (P2₀₃ / f_x, P2₁₃ / f_y, P2₂₃).
    let t = Vector3::new(p2[(0, 3)] / r[0], p2[(1, 3)] / r[1], p2[(2, 3)]);
    rig_of(l, r, t, (keys.0, keys.1, keys.1))
}

/// Read OpenCV `cv::FileStorage` YAML (`P1`/`P2`, or `K1`/`D1`/`K2`/`D2`/`R`/`T`;
/// `M1`/`M2` and `cameraMatrix1`/`2` are accepted for `K1`/`K2`).
pub fn from_opencv(text: &str) -> Result<StereoCalibration, CalibrationError> {
    let doc = Doc::parse(text, "OpenCV file")?;
    let size = doc.size()?;
    let k1 = doc.matrix(&["K1", "M1", "cameraMatrix1"])?;
    let k2 = doc.matrix(&["K2", "M2", "cameraMatrix2"])?;
    let d1 = doc.matrix(&["D1", "distCoeffs1"])?;
    let d2 = doc.matrix(&["D2", "distCoeffs2"])?;
    if let Some(r) = doc.matrix(&["R"])? {
        check_rotation(&mat3(r, "R")?, "R")?;
    }
    for key in ["R1", "R2"] {
        if let Some(r) = doc.matrix(&[key])? {
            check_rotation(&mat3(r, key)?, key)?;
        }
    }
    for (d, k, key) in [(d1, &k1, "D1"), (d2, &k2, "D2")] {
        if let Some(k) = k {
            check_distortion(d, intrinsics(k, key)?, size, key)?;
        }
    }
    let (p1, p2) = (doc.matrix(&["P1"])?, doc.matrix(&["P2"])?);
    let ((f, cx, cy, baseline), format) = match (p1, p2, k1, k2) {
        (Some(p1), Some(p2), ..) => (
            from_projections(p1, p2, ("P1", "P2"))?,
            CalibrationFormat::OpenCvRectified,
        ),
        (_, _, Some(k1), Some(k2)) => {
            let t = doc
                .matrix(&["T"])?
                .ok_or_else(|| err("T", "missing (K1 and K2 need R and T)"))?;
            if t.len() != 3 {
                return Err(err("T", format!("{} numbers, expected 3", t.len())));
            }
            if doc.matrix(&["R"])?.is_none() {
                return Err(err("R", "missing (K1 and K2 need R and T)"));
            }
            let l = intrinsics(&shaped(k1, "K1", 3, 3)?, "K1")?;
            let r = intrinsics(&shaped(k2, "K2", 3, 3)?, "K2")?;
            (
                rig_of(l, r, Vector3::new(t[0], t[1], t[2]), ("K1", "K2", "T"))?,
                CalibrationFormat::OpenCvExtrinsics,
            )
        }
        _ => {
            return Err(err(
                "OpenCV file",
                "needs P1 and P2 (stereoRectify), or K1, K2, R and T (stereoCalibrate)",
            ))
        }
    };
    Ok(StereoCalibration {
        f,
        cx,
        cy,
        baseline,
        size,
        format,
    })
}

/// Read a ROS `camera_info` pair (`camera_matrix`, `distortion_coefficients`,
/// `rectification_matrix`, `projection_matrix`, image size): the rig from
/// the two projection matrices, the raw images checked to be rectified.
pub fn from_ros(left: &str, right: &str) -> Result<StereoCalibration, CalibrationError> {
    let side = |text: &str, name: &str| -> Result<_, CalibrationError> {
        let doc = Doc::parse(text, name)?;
        let prefix = |e: CalibrationError| err(&format!("{name} {}", e.field), e.message);
        let need = |key: &str| -> Result<DMatrix<f64>, CalibrationError> {
            doc.matrix(&[key])
                .map_err(prefix)?
                .ok_or_else(|| err(&format!("{name} {key}"), "missing"))
        };
        let size = doc.size().map_err(prefix)?;
        let k = shaped(need("camera_matrix")?, "camera_matrix", 3, 3).map_err(prefix)?;
        let kk = intrinsics(&k, "camera_matrix").map_err(prefix)?;
        let r = mat3(need("rectification_matrix")?, "rectification_matrix").map_err(prefix)?;
        check_rotation(&r, "rectification_matrix").map_err(prefix)?;
        let d = doc.matrix(&["distortion_coefficients"]).map_err(prefix)?;
        check_distortion(d, kk, size, "distortion_coefficients").map_err(prefix)?;
        Ok((need("projection_matrix")?, size))
    };
    let (p1, s1) = side(left, "left")?;
    let (p2, s2) = side(right, "right")?;
    if s1 != s2 {
        return Err(err(
            "right image size",
            format!("{s2:?}, the left's is {s1:?}"),
        ));
    }
    let (f, cx, cy, baseline) = from_projections(
        p1,
        p2,
        ("left projection_matrix", "right projection_matrix"),
    )?;
    Ok(StereoCalibration {
        f,
        cx,
        cy,
        baseline,
        size: s1,
        format: CalibrationFormat::RosCameraInfo,
    })
}

/// One OpenCV file, or a ROS pair (left, right), by count.
pub fn from_texts(texts: &[&str]) -> Result<StereoCalibration, CalibrationError> {
    match texts {
        [one] => from_opencv(one),
        [left, right] => from_ros(left, right),
        _ => Err(err(
            "--calib",
            format!(
                "{} files: give one OpenCV file, or the left and right ROS camera_info files",
                texts.len()
            ),
        )),
    }
}

#[cfg(test)]
mod tests;

//! `calib.txt`: the Middlebury key=value calibration file plus the project's
//! `gt_*` keys (see `../shared/data/stereo/README.md`).
//!
//! Lines are `key=value`; `#` starts a comment line; blank lines are
//! ignored. Camera matrices are written `[f 0 cx; 0 f cy; 0 0 1]` (pixels).
//! Keys whose value is unknown are absent, never empty.

use std::collections::BTreeMap;
use std::path::Path;

/// An error in a calibration file; the message names the file and the key.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {msg}")]
pub struct CalibError {
    /// The calibration file.
    pub path: String,
    /// What is wrong (naming the key or line).
    pub msg: String,
}

/// How the ground-truth disparity file is encoded (`gt_encoding`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GtEncoding {
    /// PNG whose palette entries are grey; disparity = grey value / scale.
    PngPaletteGray,
    /// Grey PNG (8 or 16 bit); disparity = value / scale.
    PngGray,
    /// Float PFM; disparity = value / scale.
    Pfm,
}

/// Which stored ground-truth value means "unknown" (`gt_invalid`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GtInvalid {
    /// This stored value (before scaling) is unknown.
    Value(f64),
    /// `+inf` (and any non-finite value) is unknown.
    Inf,
}

/// A parsed `calib.txt`. Optional fields are absent when the source does not
/// know them (e.g. no focal length for the Middlebury 2001/2003 scenes).
#[derive(Clone, Debug, PartialEq)]
pub struct Calib {
    /// Left camera focal length, pixels (`cam0[0]`).
    pub f: Option<f64>,
    /// Left camera principal point, pixels (`cam0[2]`, `cam0[5]`).
    pub cx: Option<f64>,
    /// Principal point row, pixels.
    pub cy: Option<f64>,
    /// Baseline, millimetres.
    pub baseline_mm: Option<f64>,
    /// Disparity offset, pixels: `Z = b f / (d + doffs)`.
    pub doffs: Option<f64>,
    /// Image width, pixels.
    pub width: Option<usize>,
    /// Image height, pixels.
    pub height: Option<usize>,
    /// Number of disparity levels: disparities lie in `[0, ndisp − 1]` px.
    pub ndisp: Option<u32>,
    /// Ground-truth file name, relative to the scene folder.
    pub gt_file: String,
    /// Its encoding.
    pub gt_encoding: GtEncoding,
    /// Divide the stored value by this to get pixels.
    pub gt_scale: f64,
    /// The stored value that means unknown.
    pub gt_invalid: GtInvalid,
    /// Every key and its raw value.
    pub raw: BTreeMap<String, String>,
}

fn parse_matrix(s: &str) -> Option<[f64; 9]> {
    let inner = s.trim().strip_prefix('[')?.strip_suffix(']')?;
    let nums: Vec<f64> = inner
        .split(|c: char| c == ';' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(str::parse)
        .collect::<Result<_, _>>()
        .ok()?;
    nums.try_into().ok()
}

/// The `key=value` lines of a calibration file (`#` comments and blank
/// lines skipped; keys and values trimmed); the error names the line.
pub fn parse_keys(text: &str) -> Result<BTreeMap<String, String>, String> {
    let mut raw = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (k, v) = line
            .split_once('=')
            .ok_or_else(|| format!("line {}: expected key=value, got {line:?}", i + 1))?;
        raw.insert(k.trim().to_string(), v.trim().to_string());
    }
    Ok(raw)
}

/// A finite number under `key`, `None` when absent; the error names it.
pub fn key_number(raw: &BTreeMap<String, String>, key: &str) -> Result<Option<f64>, String> {
    raw.get(key)
        .map(|v| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("key `{key}`: {v:?} is not a number"))
        })
        .transpose()
}

/// A whole number under `key`, `None` when absent; the error names it.
pub fn key_uint(raw: &BTreeMap<String, String>, key: &str) -> Result<Option<u64>, String> {
    raw.get(key)
        .map(|v| {
            v.parse::<u64>()
                .map_err(|_| format!("key `{key}`: {v:?} is not a whole number"))
        })
        .transpose()
}

/// A camera matrix `[a b c; d e f; g h i]` under `key`, `None` when absent.
pub fn key_matrix(raw: &BTreeMap<String, String>, key: &str) -> Result<Option<[f64; 9]>, String> {
    raw.get(key)
        .map(|v| {
            parse_matrix(v).ok_or_else(|| {
                format!("key `{key}`: {v:?} is not a 3x3 matrix [a b c; d e f; g h i]")
            })
        })
        .transpose()
}

/// The ground-truth divisor under `key` (default 1), positive.
pub fn key_gt_scale(raw: &BTreeMap<String, String>, key: &str) -> Result<f64, String> {
    let s = key_number(raw, key)?.unwrap_or(1.0);
    if s <= 0.0 {
        return Err(format!("key `{key}`: {s} must be positive"));
    }
    Ok(s)
}

impl GtEncoding {
    /// The encoding named by the value of `key` (required).
    pub fn from_key(key: &str, value: Option<&String>) -> Result<GtEncoding, String> {
        match value.map(String::as_str) {
            Some("png8_palette_gray") | Some("png_palette_gray") => Ok(GtEncoding::PngPaletteGray),
            Some("png8_gray") | Some("png16_gray") | Some("png_gray") => Ok(GtEncoding::PngGray),
            Some("pfm_float32") | Some("pfm") => Ok(GtEncoding::Pfm),
            Some(other) => Err(format!(
                "key `{key}`: unknown encoding {other:?} (want png8_palette_gray, png8_gray, png16_gray or pfm_float32)"
            )),
            None => Err(format!("key `{key}` is missing")),
        }
    }
}

impl GtInvalid {
    /// The unknown marker named by the value of `key` (default 0).
    pub fn from_key(key: &str, value: Option<&String>) -> Result<GtInvalid, String> {
        match value.map(String::as_str) {
            Some("inf") | Some("+inf") | Some("Inf") => Ok(GtInvalid::Inf),
            Some(v) => v
                .parse::<f64>()
                .map(GtInvalid::Value)
                .map_err(|_| format!("key `{key}`: {v:?} is neither a number nor inf")),
            None => Ok(GtInvalid::Value(0.0)),
        }
    }
}

impl Calib {
    /// Read and parse a calibration file.
    pub fn read(path: &Path) -> Result<Calib, CalibError> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibError {
            path: path.display().to_string(),
            msg: format!("cannot read: {e}"),
        })?;
        Calib::parse(&text).map_err(|msg| CalibError {
            path: path.display().to_string(),
            msg,
        })
    }

    /// Parse the text of a calibration file; the error names the key.
    pub fn parse(text: &str) -> Result<Calib, String> {
        let raw = parse_keys(text)?;
        let num = |k: &str| key_number(&raw, k);
        let uint = |k: &str| key_uint(&raw, k);
        let cam0 = key_matrix(&raw, "cam0")?;
        let gt_file = raw
            .get("gt_file")
            .cloned()
            .ok_or("key `gt_file` is missing")?;
        let gt_encoding = GtEncoding::from_key("gt_encoding", raw.get("gt_encoding"))?;
        let gt_scale = key_gt_scale(&raw, "gt_scale")?;
        let gt_invalid = GtInvalid::from_key("gt_invalid", raw.get("gt_invalid"))?;
        let ndisp = uint("ndisp")?
            .map(|n| u32::try_from(n).map_err(|_| format!("key `ndisp`: {n} is too large")))
            .transpose()?;
        Ok(Calib {
            f: cam0.map(|m| m[0]),
            cx: cam0.map(|m| m[2]),
            cy: cam0.map(|m| m[5]),
            baseline_mm: num("baseline")?,
            doffs: num("doffs")?,
            width: uint("width")?.map(|x| x as usize),
            height: uint("height")?.map(|x| x as usize),
            ndisp,
            gt_file,
            gt_encoding,
            gt_scale,
            gt_invalid,
            raw,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOOKS: &str = "# comment\ncam0=[3740 0 694.5; 0 3740 554.5; 0 0 1]\n\
        cam1=[3740 0 894.5; 0 3740 554.5; 0 0 1]\ndoffs=200\nbaseline=160\nwidth=1390\n\
        height=1110\nndisp=256\n\ngt_file=gt_disp_left.png\ngt_encoding=png8_gray\n\
        gt_scale=1\ngt_invalid=0\n";

    #[test]
    fn parses_middlebury_keys_and_gt_keys() {
        let c = Calib::parse(BOOKS).unwrap();
        assert_eq!(c.f, Some(3740.0));
        assert_eq!(c.cx, Some(694.5));
        assert_eq!(c.cy, Some(554.5));
        assert_eq!(c.baseline_mm, Some(160.0));
        assert_eq!(c.doffs, Some(200.0));
        assert_eq!(
            (c.width, c.height, c.ndisp),
            (Some(1390), Some(1110), Some(256))
        );
        assert_eq!(c.gt_file, "gt_disp_left.png");
        assert_eq!(c.gt_encoding, GtEncoding::PngGray);
        assert_eq!(c.gt_scale, 1.0);
        assert_eq!(c.gt_invalid, GtInvalid::Value(0.0));
    }

    #[test]
    fn absent_calibration_is_none_and_inf_invalid_parses() {
        let c = Calib::parse(
            "width=741\ngt_file=a.pfm\ngt_encoding=pfm_float32\ngt_scale=4\ngt_invalid=inf\n",
        )
        .unwrap();
        assert_eq!((c.f, c.baseline_mm, c.ndisp), (None, None, None));
        assert_eq!(c.gt_encoding, GtEncoding::Pfm);
        assert_eq!(c.gt_scale, 4.0);
        assert_eq!(c.gt_invalid, GtInvalid::Inf);
    }

    #[test]
    fn bad_values_name_the_key() {
        let cases = [
            ("gt_file=a\ngt_encoding=png8_gray\nndisp=abc\n", "`ndisp`"),
            (
                "gt_file=a\ngt_encoding=png8_gray\nbaseline=1e\n",
                "`baseline`",
            ),
            ("gt_file=a\ngt_encoding=jpeg\n", "`gt_encoding`"),
            ("gt_encoding=png8_gray\n", "`gt_file`"),
            ("gt_file=a\n", "`gt_encoding`"),
            (
                "gt_file=a\ngt_encoding=png8_gray\ngt_scale=0\n",
                "`gt_scale`",
            ),
            (
                "gt_file=a\ngt_encoding=png8_gray\ngt_invalid=none\n",
                "`gt_invalid`",
            ),
            ("gt_file=a\ngt_encoding=png8_gray\ncam0=[1 2 3]\n", "`cam0`"),
            ("gt_file=a\ngt_encoding=png8_gray\njust words\n", "line 3"),
        ];
        for (text, key) in cases {
            let e = Calib::parse(text).unwrap_err();
            assert!(e.contains(key), "{text:?}: {e}");
        }
    }

    #[test]
    fn read_names_the_file() {
        let e = Calib::read(Path::new("/nonexistent/calib.txt")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/calib.txt"));
    }
}

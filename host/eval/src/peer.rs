//! The OpenCV peer (`scripts/opencv_peer.py`): StereoSGBM's bad-1 rate at the
//! segment pixels and FastLineDetector's throughput on the same grey images,
//! run in the same process tree as the Rust evaluation.
//!
//! The request is a JSON file (see the script's docstring) next to the grey
//! images as binary PGM, in a fresh temporary folder; the reply is JSON on
//! the script's stdout.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::image::GreyImage;

use glance_sim::qemu::repo_root;

/// The Python interpreter for the peer: `GLANCE_PYTHON`, else the venv made
/// by `cargo xtask setup` (`.xtask/py`), else `python3` on the `PATH`.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("GLANCE_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = repo_root()
        .join(".xtask")
        .join("py")
        .join("bin")
        .join("python3");
    if venv.is_file() {
        venv
    } else {
        PathBuf::from("python3")
    }
}

/// One scene for the peer.
pub struct PeerScene<'a> {
    /// Scene name.
    pub name: &'a str,
    /// Left grey image (exactly what the core saw).
    pub left: &'a GreyImage,
    /// Right grey image.
    pub right: &'a GreyImage,
    /// Disparity levels for SGBM (`ndisp`).
    pub ndisp: u32,
    /// Ground truth of each segment with ground truth, pixels.
    pub segments_gt: Vec<f64>,
    /// `(segment index into segments_gt, u, v, row ground truth px)`.
    pub pixels: Vec<(usize, i64, i64, f64)>,
}

#[derive(Serialize)]
struct RequestScene<'a> {
    name: &'a str,
    left: String,
    right: String,
    ndisp: u32,
    segments_gt: &'a [f64],
    pixels: Vec<(usize, i64, i64, f64)>,
}

#[derive(Serialize)]
struct Request<'a> {
    threads: u32,
    fld_repeat: u32,
    sgbm: bool,
    scenes: Vec<RequestScene<'a>>,
}

/// The peer's figures for one scene.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct PeerResult {
    /// Scene name.
    pub name: String,
    /// SGBM bad-1 rate at the segment pixels (invalid counts as bad).
    #[serde(default)]
    pub sgbm_bad1: Option<f64>,
    /// Fraction of those pixels SGBM left invalid.
    #[serde(default)]
    pub sgbm_invalid: Option<f64>,
    /// Per segment: median SGBM disparity over its pixels off by > 1 px.
    #[serde(default)]
    pub sgbm_bad1_segment: Option<f64>,
    /// Pixels compared.
    #[serde(default)]
    pub sgbm_pixels: Option<usize>,
    /// StereoBM bad-1 rate at the same pixels (invalid counts as bad).
    #[serde(default)]
    pub bm_bad1: Option<f64>,
    /// Fraction of those pixels StereoBM left invalid.
    #[serde(default)]
    pub bm_invalid: Option<f64>,
    /// SGBM time for the pair, seconds.
    #[serde(default)]
    pub sgbm_seconds: Option<f64>,
    /// FastLineDetector time for left + right, seconds (best run).
    pub fld_seconds: f64,
    /// FastLineDetector throughput, Mpx/s of input (2 W H per pair).
    pub fld_mpx_s: f64,
    /// Lines FLD found in the left image.
    pub fld_lines_left: usize,
}

#[derive(Deserialize)]
struct Reply {
    opencv_version: String,
    scenes: Vec<PeerResult>,
}

/// What the peer reported.
#[derive(Clone, Debug)]
pub struct PeerReport {
    /// `cv2.__version__`.
    pub opencv_version: String,
    /// Per scene, in request order.
    pub scenes: Vec<PeerResult>,
}

/// Run the peer on `scenes`: SGBM when `sgbm`, FLD always (`fld_repeat`
/// timed runs, one OpenCV thread).
pub fn run(scenes: &[PeerScene<'_>], sgbm: bool, fld_repeat: u32) -> Result<PeerReport, String> {
    let dir = std::env::temp_dir().join(format!(
        "glance-peer-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0)
    ));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let result = run_in(&dir, scenes, sgbm, fld_repeat);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn run_in(
    dir: &Path,
    scenes: &[PeerScene<'_>],
    sgbm: bool,
    fld_repeat: u32,
) -> Result<PeerReport, String> {
    let mut req_scenes = Vec::new();
    for (i, s) in scenes.iter().enumerate() {
        let l = dir.join(format!("{i}-left.pgm"));
        let r = dir.join(format!("{i}-right.pgm"));
        std::fs::write(&l, s.left.to_pgm()).map_err(|e| format!("{}: {e}", l.display()))?;
        std::fs::write(&r, s.right.to_pgm()).map_err(|e| format!("{}: {e}", r.display()))?;
        req_scenes.push(RequestScene {
            name: s.name,
            left: l.display().to_string(),
            right: r.display().to_string(),
            ndisp: s.ndisp,
            segments_gt: &s.segments_gt,
            pixels: s.pixels.clone(),
        });
    }
    let req = Request {
        threads: 1,
        fld_repeat,
        sgbm,
        scenes: req_scenes,
    };
    let req_path = dir.join("request.json");
    let body = serde_json::to_vec(&req).map_err(|e| e.to_string())?;
    std::fs::write(&req_path, body).map_err(|e| format!("{}: {e}", req_path.display()))?;
    let script = repo_root().join("scripts").join("opencv_peer.py");
    let py = python();
    let out = Command::new(&py)
        .arg(&script)
        .arg(&req_path)
        .output()
        .map_err(|e| {
            format!(
                "cannot start the OpenCV peer `{} {}`: {e} (run `cargo xtask setup`)",
                py.display(),
                script.display()
            )
        })?;
    if !out.status.success() {
        return Err(format!(
            "the OpenCV peer `{} {}` failed ({}): {} (run `cargo xtask setup` to install opencv-contrib-python-headless)",
            py.display(),
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let reply: Reply = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("the OpenCV peer's reply is not the expected JSON: {e}"))?;
    if reply.scenes.len() != scenes.len() {
        return Err(format!(
            "the OpenCV peer answered for {} scenes, asked for {}",
            reply.scenes.len(),
            scenes.len()
        ));
    }
    Ok(PeerReport {
        opencv_version: reply.opencv_version,
        scenes: reply.scenes,
    })
}

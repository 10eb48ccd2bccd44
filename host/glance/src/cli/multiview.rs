//! `glance eval multiview DIR... [--json] [--svg-dir D] [--board]`: the
//! firmware core on every stereo pair of a multi-view set, the mixtures
//! fused position after position in one world frame, the disambiguation
//! model's predictions and the planner's choice of the next position
//! checked against the real captures (`glance_eval::multiview`).
//!
//! A `DIR` whose `calib.txt` has no `views` key stands for its sub-folders
//! that are sets, so `glance eval multiview ../shared/data/multiview`
//! evaluates every shared set.

use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::Value;

use glance_eval::multiview::{self, report, GapChoice, MultiviewEval, MultiviewOptions};
use glance_eval::preset::Preset;
use glance_eval::run::{parse_setting, CoreOptions};

/// `glance eval multiview`.
#[derive(Debug, Args)]
pub struct MultiviewArgs {
    /// Set folders (or folders of set folders).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// JSON (an array, one object per set) instead of markdown.
    #[arg(long)]
    json: bool,
    /// Write `<set>[-board]-look<N>.svg` here: the fused map from above
    /// after each look.
    #[arg(long)]
    svg_dir: Option<PathBuf>,
    /// At board scale: every view area-resampled to 320×240, the ground
    /// truth scaled, the board's instance and preset.
    #[arg(long)]
    board: bool,
    /// Threshold preset; default real-camera, or real-camera-board with
    /// `--board`.
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Override a firmware threshold, `name=value`, over the preset;
    /// repeatable.
    #[arg(long = "set", value_parser = parse_setting)]
    set: Vec<(String, f64)>,
    /// Per-edge variance floor σ_e², px² (default: the firmware's).
    #[arg(long)]
    sigma_e2: Option<f64>,
    /// Correlated variance of a match, px² (default: the preset's).
    #[arg(long)]
    corr_var: Option<f64>,
    /// Do not run the OpenCV peer (no SGBM bad-1).
    #[arg(long)]
    no_peer: bool,
    /// The reported order of positions (left views of the pairs), e.g.
    /// `1,0,2`; default: the reference pair, then by distance from it.
    #[arg(long, value_delimiter = ',')]
    order: Option<Vec<usize>>,
    /// Plan for the gap between these two features of the first
    /// position's map (ids as in the JSON), e.g. `12,15`.
    #[arg(long, value_parser = parse_pair, conflicts_with = "band")]
    gap: Option<(u32, u32)>,
    /// Plan for every neighbouring pair of features on these rows of the
    /// reference view, e.g. `500,610`; default: the tenth of the image
    /// height around the principal row.
    #[arg(long, value_parser = parse_pair)]
    band: Option<(u32, u32)>,
}

/// Parse `A,B` (two whole numbers).
fn parse_pair(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected two numbers A,B"))?;
    let n = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{s}`: {t:?} is not a whole number"))
    };
    Ok((n(a)?, n(b)?))
}

#[derive(Debug, clap::Parser)]
struct MultiviewOnly {
    #[command(flatten)]
    args: MultiviewArgs,
}

/// What one run produced.
pub struct MultiviewOutput {
    /// Per set.
    pub sets: Vec<MultiviewEval>,
    /// The JSON (array of per-set objects).
    pub json: Value,
    /// The markdown report.
    pub markdown: String,
}

impl MultiviewArgs {
    /// Parse `glance eval multiview`'s arguments (those after
    /// `multiview`), for callers other than the command line (the tests).
    pub fn parse_args(args: &[&str]) -> Result<MultiviewArgs, String> {
        use clap::Parser;
        let argv = std::iter::once("multiview").chain(args.iter().copied());
        MultiviewOnly::try_parse_from(argv)
            .map(|s| s.args)
            .map_err(|e| e.to_string())
    }

    /// The evaluation's options.
    pub fn options(&self) -> MultiviewOptions {
        let preset = self.preset.unwrap_or(if self.board {
            Preset::RealCameraBoard
        } else {
            Preset::RealCamera
        });
        let gaps = self
            .gap
            .map(|(a, b)| GapChoice::Features(a, b))
            .or_else(|| self.band.map(|(a, b)| GapChoice::Band(a.min(b), a.max(b))));
        MultiviewOptions {
            core: CoreOptions {
                preset,
                board: self.board,
                sigma_e2: self.sigma_e2,
                corr_var: self.corr_var,
                thresholds: self.set.clone(),
            },
            peer: !self.no_peer,
            order: self.order.clone(),
            gaps,
            svg_dir: self.svg_dir.clone(),
        }
    }

    /// Run the evaluation (figures written, nothing printed).
    pub fn evaluate(&self) -> Result<MultiviewOutput, String> {
        let opts = self.options();
        let mut sets = Vec::new();
        for d in set_dirs(&self.dirs)? {
            sets.push(multiview::evaluate(&d, &opts)?);
        }
        let json = Value::Array(sets.iter().map(report::json).collect());
        let markdown = sets
            .iter()
            .map(report::markdown)
            .collect::<Vec<_>>()
            .join("\n");
        Ok(MultiviewOutput {
            sets,
            json,
            markdown,
        })
    }
}

fn is_set(d: &Path) -> bool {
    std::fs::read_to_string(d.join("calib.txt"))
        .map(|t| t.lines().any(|l| l.trim_start().starts_with("views=")))
        .unwrap_or(false)
}

/// Expand the command line's folders into set folders.
pub fn set_dirs(dirs: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    for d in dirs {
        if d.join("calib.txt").is_file() {
            out.push(d.clone());
            continue;
        }
        let mut subs: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| format!("{}: {e}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_set(p))
            .collect();
        if subs.is_empty() {
            return Err(format!(
                "{}: not a multi-view set (no calib.txt) and has no set sub-folders",
                d.display()
            ));
        }
        subs.sort();
        out.extend(subs);
    }
    Ok(out)
}

/// Run `glance eval multiview`.
pub fn run(a: MultiviewArgs) -> Result<(), String> {
    let out = a.evaluate()?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&out.json).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", out.markdown);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_follow_the_arguments() {
        let a = MultiviewArgs::parse_args(&["x"]).unwrap();
        let o = a.options();
        assert_eq!(
            (o.core.preset, o.core.board, o.peer),
            (Preset::RealCamera, false, true)
        );
        assert_eq!((o.order, o.gaps), (None, None));
        let a = MultiviewArgs::parse_args(&[
            "x",
            "--board",
            "--no-peer",
            "--order",
            "1,2,0",
            "--band",
            "90,60",
            "--set",
            "rho_min=0.4",
        ])
        .unwrap();
        let o = a.options();
        assert_eq!(
            (o.core.preset, o.core.board, o.peer),
            (Preset::RealCameraBoard, true, false)
        );
        assert_eq!(o.order, Some(vec![1, 2, 0]));
        assert_eq!(o.gaps, Some(GapChoice::Band(60, 90)));
        assert_eq!(o.core.thresholds, vec![("rho_min".to_string(), 0.4)]);
        let a = MultiviewArgs::parse_args(&["x", "--gap", "4,7"]).unwrap();
        assert_eq!(a.options().gaps, Some(GapChoice::Features(4, 7)));
        assert!(MultiviewArgs::parse_args(&["x", "--gap", "4,7", "--band", "1,2"]).is_err());
        assert!(MultiviewArgs::parse_args(&["x", "--set", "nope=1"]).is_err());
    }

    #[test]
    fn folders_without_sets_are_refused_by_name() {
        let root = std::env::temp_dir().join(format!("glance-cli-mv-{}", std::process::id()));
        std::fs::create_dir_all(root.join("stereo-scene")).unwrap();
        // A single-pair scene folder (no `views` key) is not a set.
        std::fs::write(root.join("stereo-scene").join("calib.txt"), "gt_file=a\n").unwrap();
        let e = set_dirs(std::slice::from_ref(&root)).unwrap_err();
        assert!(e.contains("no set sub-folders"), "{e}");
        let e = set_dirs(&[root.join("missing")]).unwrap_err();
        assert!(e.contains("missing"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }
}

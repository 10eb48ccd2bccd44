//! `glance eval ...` (arguments and handlers).
//!
//! * `glance eval stereo DIR... [--json] [--svg-dir DIR]`: the firmware core
//!   on real stereo pairs with ground truth, beside OpenCV's StereoSGBM
//!   (bad-1 at the same segment pixels) and FastLineDetector (throughput),
//!   one row (or JSON object) per scene. `--board` evaluates at the QVGA
//!   board's scale and capacities (`glance_eval::board`), `--preset` picks
//!   the thresholds.
//! * `glance eval bench DIR...`: throughput only, core vs FastLineDetector
//!   (`cargo xtask bench core` runs it).
//! * `glance eval multiview DIR...`: several viewpoints ([`super::multiview`]).
//!
//! A `DIR` without `calib.txt` stands for its sub-folders that have one, so
//! `glance eval stereo ../shared/data/stereo` evaluates every shared scene.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use serde_json::{json, Value};

use glance_eval::board::board_scene;
use glance_eval::overlay as svg;
use glance_eval::peer::{self, PeerReport, PeerScene};
use glance_eval::preset::Preset;
use glance_eval::report::{calibrate_corr_var, mpx_per_s, with_diagnosis, Calibration, SceneEval};
use glance_eval::run::{parse_setting, run_core, CoreOptions, StageTimes};
use glance_eval::scene::{Scene, RANGE_RULE};
use glance_eval::truth::GT_WINDOW;

/// Evaluation subcommands.
#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Evaluate the firmware core on real stereo pairs with ground truth.
    Stereo(StereoArgs),
    /// Throughput of the firmware core vs OpenCV's FastLineDetector.
    Bench(BenchArgs),
    /// Several viewpoints: every pair of a multi-view set fused, false
    /// matches resolved, the planner choosing the next position.
    Multiview(super::multiview::MultiviewArgs),
}

/// Options of the core shared by both subcommands.
#[derive(Debug, Args)]
pub struct CoreArgs {
    /// Per-edge variance floor σ_e², px²; default: the firmware's (the
    /// detector's measured quantization error).
    #[arg(long)]
    pub(crate) sigma_e2: Option<f64>,
    /// Correlated variance of a match (Thresholds::corr_var), px²;
    /// default: calibrated on the `--calibrate-on` scene in this run.
    #[arg(long)]
    pub(crate) corr_var: Option<f64>,
    /// Scene on which corr_var is calibrated (E[z²] = 1); when it is not
    /// among the inputs, the real-camera preset's value is used.
    #[arg(long, default_value = "motorcycle")]
    pub(crate) calibrate_on: String,
    /// Override a firmware threshold, `name=value` (names as the fields of
    /// glance_firmware::Thresholds: t_g, gap, n_min, c_max, r_max, d_min,
    /// d_max, rho_min, dc_max, sigma_c, sigma_k, k, link_tol, rho_shorter,
    /// merge_d, t_g_right, n_min_right, r_max_right, c_max_right,
    /// gap_right, ...) over the `--preset`; repeatable.
    #[arg(long = "set", value_parser = parse_setting)]
    pub(crate) set: Vec<(String, f64)>,
    /// Timed runs of the core per scene (the best is reported).
    #[arg(long, default_value_t = 9)]
    pub(crate) repeat: usize,
    /// Timed runs of FastLineDetector per scene (the best is reported).
    #[arg(long, default_value_t = 9)]
    pub(crate) fld_repeat: u32,
    /// Do not run the OpenCV peer (no SGBM, no FLD figures).
    #[arg(long)]
    pub(crate) no_peer: bool,
    /// Threshold preset the `--set` overrides apply over; default
    /// real-camera, or real-camera-board with `--board`.
    #[arg(long, value_enum)]
    pub(crate) preset: Option<Preset>,
    /// At board scale: both images area-resampled to 320×240, the ground
    /// truth and disparity range scaled, the board's instance
    /// (glance_firmware::Qvga, 128 chains and 256 segments per camera).
    #[arg(long)]
    pub(crate) board: bool,
    /// Rig calibration in place of each scene's calib.txt f, cx, cy and
    /// baseline: one OpenCV cv::FileStorage YAML file, or --calib LEFT
    /// --calib RIGHT for a ROS camera_info pair (its image size must be
    /// the scene's).
    #[arg(long = "calib", value_name = "FILE")]
    pub(crate) calib: Vec<PathBuf>,
}

impl CoreArgs {
    /// The preset in effect (see `--preset`).
    pub(crate) fn preset(&self) -> Preset {
        self.preset.unwrap_or(if self.board {
            Preset::RealCameraBoard
        } else {
            Preset::RealCamera
        })
    }
}

/// `glance eval stereo`.
#[derive(Debug, Args)]
pub struct StereoArgs {
    /// Scene folders (or folders of scene folders).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// JSON (one object per scene) instead of a markdown table.
    #[arg(long)]
    json: bool,
    /// Write `<scene>.svg` overlays here.
    #[arg(long)]
    svg_dir: Option<PathBuf>,
    /// Write `<scene>.csv` here: one line per left segment (rows, column,
    /// ground truth, outcome, hypotheses).
    #[arg(long)]
    csv_dir: Option<PathBuf>,
    /// The tuning protocol instead: the right image's acceptance, corr_var
    /// and the "none of these" model chosen on all scenes (in-sample) and,
    /// for each scene, on the others (leave-one-scene-out); both tables.
    #[arg(long)]
    loo: bool,
    #[command(flatten)]
    core: CoreArgs,
}

#[derive(Debug, clap::Parser)]
struct StereoOnly {
    #[command(flatten)]
    args: StereoArgs,
}

impl StereoArgs {
    /// Parse `glance eval stereo`'s arguments (those after `stereo`), for
    /// callers other than the command line (the end-to-end tests).
    pub fn parse_args(args: &[&str]) -> Result<StereoArgs, String> {
        use clap::Parser;
        let argv = std::iter::once("stereo").chain(args.iter().copied());
        StereoOnly::try_parse_from(argv)
            .map(|s| s.args)
            .map_err(|e| e.to_string())
    }

    /// Run the evaluation these arguments describe (overlays written,
    /// nothing printed).
    pub fn evaluate(&self) -> Result<EvalOutput, String> {
        stereo(&self.dirs, &self.core, self.svg_dir.as_deref(), true)
    }

    /// Run the tuning protocol these arguments describe (`--loo`'s
    /// output, nothing printed).
    pub fn evaluate_loo(&self) -> Result<super::loo::LooOutput, String> {
        super::loo::evaluate(&self.dirs, &self.core)
    }
}

/// Best stage times of a scene's timed runs, seconds: each stage's
/// smallest time (the least disturbed by other load), linking as the
/// best time of all rows pushed minus the best edge scan.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Stages {
    scan: f64,
    link: f64,
    finish: f64,
}

impl Stages {
    fn best(times: &[StageTimes]) -> Option<Stages> {
        let min = |f: fn(&StageTimes) -> f64| times.iter().map(f).min_by(f64::total_cmp);
        let (rows, scan, finish) = (min(|t| t.rows)?, min(|t| t.scan)?, min(|t| t.finish)?);
        Some(Stages {
            scan,
            link: (rows - scan).max(0.0),
            finish,
        })
    }
}

/// `glance eval bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Scene folders (or folders of scene folders).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// JSON instead of a markdown table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    core: CoreArgs,
}

/// Run an evaluation subcommand.
pub fn run(cmd: EvalCommand) -> Result<(), String> {
    match cmd {
        EvalCommand::Stereo(a) if a.loo => {
            let out = super::loo::evaluate(&a.dirs, &a.core)?;
            print_report(a.json, &out.json, &out.markdown)
        }
        EvalCommand::Stereo(a) => {
            let out = stereo(&a.dirs, &a.core, a.svg_dir.as_deref(), true)?;
            if let Some(dir) = &a.csv_dir {
                write_csv(dir, &out.scenes)?;
            }
            print_report(a.json, &out.json, &out.markdown)
        }
        EvalCommand::Multiview(a) => super::multiview::run(a),
        EvalCommand::Bench(a) => {
            let out = stereo(&a.dirs, &a.core, None, false)?;
            print_report(a.json, &out.json, &out.bench_markdown)
        }
    }
}

/// Print `json` (pretty) if `as_json`, else the `markdown` table.
pub(crate) fn print_report(as_json: bool, json: &Value, markdown: &str) -> Result<(), String> {
    if as_json {
        println!(
            "{}",
            serde_json::to_string_pretty(json).map_err(|e| e.to_string())?
        );
    } else {
        print!("{markdown}");
    }
    Ok(())
}

/// Write one CSV per scene: `v_top,v_bot,u,slope,gt,outcome,` then
/// `weight:d:sigma_d` per hypothesis, highest weight first.
fn write_csv(dir: &Path, scenes: &[SceneEval]) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for e in scenes {
        let mut s = String::from("v_top,v_bot,u,slope,gt,outcome,hypotheses\n");
        for d in &e.details {
            let gt = d.gt.map(|g| format!("{g:.3}")).unwrap_or_default();
            let mut hs = d.hypotheses.clone();
            hs.sort_by(|a, b| b.weight.total_cmp(&a.weight));
            let hs: Vec<String> = hs
                .iter()
                .map(|h| format!("{:.3}:{:.3}:{:.4}", h.weight, h.d, h.sigma_d))
                .collect();
            s.push_str(&format!(
                "{},{},{:.3},{:.4},{gt},{:?},{}\n",
                d.line.v_top,
                d.line.v_bot,
                d.line.a,
                d.line.c,
                d.outcome,
                hs.join(" ")
            ));
        }
        let p = dir.join(format!("{}.csv", e.name));
        std::fs::write(&p, s).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}

/// Expand the command line's folders into scene folders.
pub fn scene_dirs(dirs: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    for d in dirs {
        if d.join("calib.txt").is_file() {
            out.push(d.clone());
            continue;
        }
        let mut subs: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| format!("{}: {e}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("calib.txt").is_file())
            .collect();
        if subs.is_empty() {
            return Err(format!(
                "{}: not a scene folder (no calib.txt) and has no scene sub-folders",
                d.display()
            ));
        }
        subs.sort();
        out.extend(subs);
    }
    Ok(out)
}

/// Everything one `eval` run produced.
pub struct EvalOutput {
    /// Per-scene evaluations.
    pub scenes: Vec<SceneEval>,
    /// The σ_e² calibration, when one ran.
    pub calibration: Option<Calibration>,
    /// The JSON (array of per-scene objects).
    pub json: Value,
    /// The markdown report of `eval stereo`.
    pub markdown: String,
    /// The markdown report of `eval bench`.
    pub bench_markdown: String,
}

fn opt(x: Option<f64>) -> Value {
    match x {
        Some(v) if v.is_finite() => json!(v),
        _ => Value::Null,
    }
}

fn fnum(x: f64) -> Value {
    opt(Some(x))
}

fn pct(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{:.1} %", 100.0 * v),
        _ => "–".into(),
    }
}

fn num(x: Option<f64>, digits: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "–".into(),
    }
}

/// The scenes of `dirs` as `args` asks for them: with the `--calib` rig,
/// at board scale with `--board`.
pub fn load_scenes(dirs: &[PathBuf], args: &CoreArgs) -> Result<Vec<Scene>, String> {
    let dirs = scene_dirs(dirs)?;
    let mut scenes: Vec<Scene> = dirs
        .iter()
        .map(|d| Scene::load(d))
        .collect::<Result<_, _>>()?;
    if let Some(c) = super::calib::read(&args.calib)? {
        for s in &mut scenes {
            s.set_calibration(&c)?;
        }
    }
    if args.board {
        scenes = scenes.iter().map(board_scene).collect();
    }
    Ok(scenes)
}

/// Run the evaluation (and, with `quality`, the SGBM comparison) on `dirs`.
pub fn stereo(
    dirs: &[PathBuf],
    args: &CoreArgs,
    svg_dir: Option<&Path>,
    quality: bool,
) -> Result<EvalOutput, String> {
    let scenes = load_scenes(dirs, args)?;
    let preset = args.preset();
    let mut opts = CoreOptions {
        preset,
        board: args.board,
        sigma_e2: args.sigma_e2,
        corr_var: args.corr_var,
        thresholds: args.set.clone(),
    };
    let mut calibration = None;
    let sigma_source;
    if args.corr_var.is_some() {
        sigma_source = "given on the command line".to_string();
    } else if let Some(cal) = scenes.iter().find(|s| s.name == args.calibrate_on) {
        let c = calibrate_corr_var(cal, &opts)?;
        opts.corr_var = Some(c.corr_var);
        sigma_source = format!(
            "calibrated on {} (E[z²] = 1 over {} correct hypotheses)",
            c.scene, c.z_count
        );
        calibration = Some(c);
    } else {
        sigma_source = format!("the {} preset's", preset.name());
    }

    let mut evals = Vec::new();
    let mut core_tp = Vec::new();
    let mut core_stages = Vec::new();
    for s in &scenes {
        let (run, times) = run_core(s, &opts, args.repeat)?;
        let totals: Vec<f64> = times.iter().map(|t| t.total()).collect();
        core_tp.push(mpx_per_s(s.left.width, s.left.height, &totals));
        core_stages.push(Stages::best(&times));
        evals.push(with_diagnosis(s, &run));
    }

    let peer: Option<PeerReport> = if args.no_peer {
        None
    } else {
        let ps: Vec<PeerScene<'_>> = scenes
            .iter()
            .zip(&evals)
            .map(|(s, e)| PeerScene {
                name: &s.name,
                left: &s.left,
                right: &s.right,
                ndisp: s.disparity_range().1 as u32 + 1,
                segments_gt: if quality {
                    e.segments_gt.clone()
                } else {
                    Vec::new()
                },
                pixels: if quality {
                    e.pixels.clone()
                } else {
                    Vec::new()
                },
            })
            .collect();
        Some(peer::run(&ps, quality, args.fld_repeat)?)
    };

    if let Some(dir) = svg_dir {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        for (s, e) in scenes.iter().zip(&evals) {
            let m = &e.metrics;
            let title = format!(
                "{}: {} segments, {} with GT, recall {:.1} %, top-1 error {:.1} %",
                s.name,
                m.segments,
                m.with_gt,
                100.0 * m.recall,
                100.0 * m.top1_error
            );
            let text = svg::render(&title, &s.left, &e.outcomes)?;
            let p = dir.join(format!("{}.svg", s.name));
            std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
        }
    }

    let mut objs = Vec::new();
    let mut md = String::new();
    let mut bench = String::new();
    let sigma = opts
        .sigma_e2
        .unwrap_or(f64::from(glance_firmware::Config::DEFAULT.rig.sigma_e2));
    let corr = opts
        .corr_var
        .unwrap_or(f64::from(preset.config().thresholds.corr_var));
    md.push_str(&format!(
        "Preset {}{}.\n",
        preset.name(),
        if args.board {
            " at board scale: 320×240 area-resampled pairs, ground truth = nearest known disparity in each pixel's footprint × 320/W, the board's instance StereoCore<320, 128, 256>; disparities and the 1 px tolerance in board pixels"
        } else {
            ""
        }
    ));
    md.push_str(&format!(
        "σ_e² = {sigma:.3e} px²; corr_var = {corr:.3e} px² ({sigma_source}); ground truth per segment: max over ±{GT_WINDOW} px per row, median over rows; disparity range {RANGE_RULE}.\n"
    ));
    if let Some(p) = &peer {
        md.push_str(&format!(
            "OpenCV {} (1 thread): StereoSGBM bad-1 at the same segment pixels; FastLineDetector on the same grey images.\n",
            p.opencv_version
        ));
    }
    md.push('\n');
    md.push_str("| scene | size | d range | segments | with_gt | recall | visible | recall (visible) | top-1 error | SGBM bad-1 | BM bad-1 | mean true weight | z_std | \\|z\\| ≤ 2 | core Mpx/s | FLD Mpx/s | right segments | unmatched | segments dropped L/R |\n");
    md.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    bench.push_str(
        "| scene | size | core ms/pair | core Mpx/s | FLD ms/pair | FLD Mpx/s | core / FLD | edge scan ms | linking ms | finish ms |\n",
    );
    bench.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for (i, e) in evals.iter().enumerate() {
        let m = &e.metrics;
        let p = peer.as_ref().and_then(|p| p.scenes.get(i));
        let core = core_tp[i];
        let stages = core_stages.get(i).copied().flatten();
        let fld = p.map(|p| p.fld_mpx_s);
        let ratio = match (core, fld) {
            (Some((c, _)), Some(f)) if f > 0.0 => Some(c / f),
            _ => None,
        };
        let mut obj = json!({
            "scene": e.name,
            "segments": m.segments,
            "with_gt": m.with_gt,
            "recall": fnum(m.recall),
            "top1_error": fnum(m.top1_error),
            "mean_true_weight": fnum(m.mean_true_weight),
            "z_std": fnum(m.z_std),
            "z_within_2": fnum(m.z_within_2),
            "sgbm_bad1": opt(p.and_then(|p| p.sgbm_bad1)),
            "visible": m.visible,
            "recall_visible": fnum(m.recall_visible),
            "width": e.width,
            "height": e.height,
            "d_min": e.d_range.0,
            "d_max": e.d_range.1,
            "segments_right": e.segments_right,
            "missed_no_right_segment": fnum(e.missed_no_right_segment),
            "miss_causes": e.misses.causes,
            "recalled_not_top": e.misses.recalled_not_top,
            "no_right_edge_nearest_2_3_more": e.misses.no_edge_nearest,
            "overflows": e.overflows,
            "z_count": m.z_count,
            "z_mean": fnum(m.z_mean),
            "z2_mean": fnum(m.z2_mean),
            "z_std_gtq": fnum(m.z_std_gtq),
            "sigma_d_mean": fnum(m.sigma_d_mean),
            "residual_rms": fnum(m.residual_rms),
            "sigma_e2": e.sigma_e2,
            "corr_var": e.corr_var,
            "corr_var_source": sigma_source,
            "sgbm_bad1_segment": opt(p.and_then(|p| p.sgbm_bad1_segment)),
            "sgbm_invalid": opt(p.and_then(|p| p.sgbm_invalid)),
            "sgbm_pixels": p.and_then(|p| p.sgbm_pixels),
            "core_seconds": opt(core.map(|c| c.1)),
            "core_mpx_s": opt(core.map(|c| c.0)),
            "fld_seconds": opt(p.map(|p| p.fld_seconds)),
            "fld_mpx_s": opt(fld),
            "core_over_fld": opt(ratio),
            "opencv_version": peer.as_ref().map(|p| p.opencv_version.clone()),
        });
        // Added in a second object (the macro's recursion limit).
        let extra = json!({
            "preset": preset.name(),
            "board": args.board,
            "segments_dropped_left": e.counters.left.segment_overflow,
            "segments_dropped_right": e.counters.right.segment_overflow,
            "chains_dropped_left": e.counters.left.chain_overflow,
            "chains_dropped_right": e.counters.right.chain_overflow,
            "unmatched": e.counters.unmatched,
            "core_scan_seconds": opt(stages.map(|t| t.scan)),
            "core_link_seconds": opt(stages.map(|t| t.link)),
            "core_finish_seconds": opt(stages.map(|t| t.finish)),
            "bm_bad1": opt(p.and_then(|p| p.bm_bad1)),
            "bm_invalid": opt(p.and_then(|p| p.bm_invalid)),
            "recall_ceiling": fnum(glance_eval::loo::recall_ceiling(e)),
        });
        if let (Some(o), Value::Object(x)) = (obj.as_object_mut(), extra) {
            o.extend(x);
        }
        objs.push(obj);
        md.push_str(&format!(
            "| {} | {}×{} | {:.0}–{:.0} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {}/{} |\n",
            e.name,
            e.width,
            e.height,
            e.d_range.0,
            e.d_range.1,
            m.segments,
            m.with_gt,
            pct(Some(m.recall)),
            m.visible,
            pct(Some(m.recall_visible)),
            pct(Some(m.top1_error)),
            pct(p.and_then(|p| p.sgbm_bad1)),
            pct(p.and_then(|p| p.bm_bad1)),
            num(Some(m.mean_true_weight), 3),
            num(Some(m.z_std), 2),
            pct(Some(m.z_within_2)),
            num(core.map(|c| c.0), 1),
            num(fld, 1),
            e.segments_right,
            e.counters.unmatched,
            e.counters.left.segment_overflow,
            e.counters.right.segment_overflow,
        ));
        bench.push_str(&format!(
            "| {} | {}×{} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            e.name,
            e.width,
            e.height,
            num(core.map(|c| c.1 * 1e3), 2),
            num(core.map(|c| c.0), 1),
            num(p.map(|p| p.fld_seconds * 1e3), 2),
            num(fld, 1),
            num(ratio, 1),
            num(stages.map(|t| t.scan * 1e3), 2),
            num(stages.map(|t| t.link * 1e3), 2),
            num(stages.map(|t| t.finish * 1e3), 2),
        ));
    }
    if quality {
        md.push_str("\nMissed segments by cause (host/eval/src/diagnose.rs):\n\n");
        let mut head = String::from("| scene | missed | recalled, not top-1 |");
        let mut rule = String::from("|---|---|---|");
        for k in glance_eval::diagnose::MissCause::KEYS {
            head.push_str(&format!(" {k} |"));
            rule.push_str("---|");
        }
        md.push_str(&head);
        md.push('\n');
        md.push_str(&rule);
        md.push('\n');
        for e in &evals {
            md.push_str(&format!(
                "| {} | {} | {} |",
                e.name, e.misses.missed, e.misses.recalled_not_top
            ));
            for k in glance_eval::diagnose::MissCause::KEYS {
                md.push_str(&format!(
                    " {} |",
                    e.misses.causes.get(k).copied().unwrap_or(0)
                ));
            }
            md.push('\n');
        }
    }
    bench.push_str(&format!(
        "\nMpx/s = 2 × width × height (left and right) / best time of {} runs each; core: all rows pushed + finish, single thread; FLD: detect(left) + detect(right), OpenCV with 1 thread, default parameters. Stages, best of the runs each: edge scan = `scan_row` alone over the same rows (a separate pass), linking = all rows pushed − edge scan, finish = `StereoCore::finish` (the last chains, matching, support, mixtures).\n",
        args.repeat
    ));
    Ok(EvalOutput {
        scenes: evals,
        calibration,
        json: Value::Array(objs),
        markdown: md,
        bench_markdown: bench,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use glance_eval::image::GreyImage;

    fn write_grey_png(path: &Path, img: &GreyImage) {
        std::fs::write(path, img.to_png().unwrap()).unwrap();
    }

    /// A scene folder of dark bars on a bright background, the right image
    /// shifted by 9 px; ground truth 9 px everywhere (stored ×4).
    fn bars_scene(root: &Path) -> PathBuf {
        let dir = root.join("bars");
        std::fs::create_dir_all(&dir).unwrap();
        let (w, h, d) = (300usize, 60usize, 9usize);
        let (left, right) = glance_eval::testkit::bars_pair(w, h, d);
        let gt = GreyImage {
            width: w,
            height: h,
            data: vec![(4 * d) as u8; w * h],
        };
        write_grey_png(&dir.join("left.png"), &left);
        write_grey_png(&dir.join("right.png"), &right);
        write_grey_png(&dir.join("gt.png"), &gt);
        std::fs::write(
            dir.join("calib.txt"),
            "width=300\nheight=60\nndisp=32\ngt_file=gt.png\ngt_encoding=png8_gray\ngt_scale=4\ngt_invalid=0\n",
        )
        .unwrap();
        dir
    }

    fn args() -> CoreArgs {
        CoreArgs {
            sigma_e2: Some(0.01),
            corr_var: Some(0.01),
            calibrate_on: "motorcycle".into(),
            set: vec![],
            repeat: 1,
            fld_repeat: 1,
            no_peer: true,
            preset: None,
            board: false,
            calib: vec![],
        }
    }

    #[test]
    fn stage_times_take_each_stage_s_best_run() {
        let t = |rows, finish, scan| StageTimes { rows, finish, scan };
        let best = Stages::best(&[t(5.0, 2.0, 3.0), t(4.0, 3.0, 3.5), t(6.0, 1.5, 2.5)]);
        assert_eq!(
            best,
            Some(Stages {
                scan: 2.5,
                link: 1.5,
                finish: 1.5
            })
        );
        // A scan pass slower than the rows it is part of: linking is 0,
        // not negative.
        let best = Stages::best(&[t(1.0, 1.0, 1.2)]).unwrap();
        assert_eq!(best.link, 0.0);
        assert_eq!(Stages::best(&[]), None);
    }

    #[test]
    fn stereo_reports_every_key_and_writes_the_overlay() {
        let root = std::env::temp_dir().join(format!("glance-cli-eval-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        bars_scene(&root);
        let svg_dir = root.join("svg");
        // The parent folder stands for its scene sub-folders.
        let out = stereo(std::slice::from_ref(&root), &args(), Some(&svg_dir), true).unwrap();
        let obj = &out.json.as_array().unwrap()[0];
        for key in [
            "scene",
            "segments",
            "with_gt",
            "recall",
            "top1_error",
            "mean_true_weight",
            "z_std",
            "z_within_2",
            "sgbm_bad1",
            "visible",
            "recall_visible",
            "core_mpx_s",
            "fld_mpx_s",
        ] {
            assert!(obj.get(key).is_some(), "missing {key}");
        }
        assert_eq!(obj["scene"], "bars");
        assert_eq!(obj["segments"], 4);
        assert_eq!(obj["with_gt"], 4);
        assert_eq!(obj["recall"], 1.0);
        assert_eq!(obj["top1_error"], 0.0);
        assert!(obj["sgbm_bad1"].is_null()); // no peer asked for
        assert!(obj["core_mpx_s"].as_f64().unwrap() > 0.0);
        assert!(out
            .markdown
            .contains("| bars | 300×60 | 1–31 | 4 | 4 | 100.0 % | 4 | 100.0 % | 0.0 % |"));
        assert!(out.bench_markdown.contains("| bars | 300×60 |"));
        let svg = std::fs::read_to_string(svg_dir.join("bars.svg")).unwrap();
        assert_eq!(svg.matches("<line ").count(), 4);
        assert!(out.calibration.is_none());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn preset_defaults_to_real_camera_and_to_the_board_preset_with_board() {
        let a = StereoArgs::parse_args(&["x"]).unwrap();
        assert_eq!((a.core.preset(), a.core.board), (Preset::RealCamera, false));
        let a = StereoArgs::parse_args(&["x", "--board"]).unwrap();
        assert_eq!(
            (a.core.preset(), a.core.board),
            (Preset::RealCameraBoard, true)
        );
        let a = StereoArgs::parse_args(&["x", "--board", "--preset", "spec"]).unwrap();
        assert_eq!(a.core.preset(), Preset::Spec);
        let a = StereoArgs::parse_args(&["x", "--preset", "real-camera-board"]).unwrap();
        assert_eq!(
            (a.core.preset(), a.core.board),
            (Preset::RealCameraBoard, false)
        );
        assert!(StereoArgs::parse_args(&["x", "--preset", "fast"]).is_err());
        // --set applies over the preset.
        let root = std::env::temp_dir().join(format!("glance-cli-preset-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        bars_scene(&root);
        let mut a = args();
        a.preset = Some(Preset::Spec);
        a.set = vec![("d_min".into(), 2.0)];
        let out = stereo(std::slice::from_ref(&root), &a, None, true).unwrap();
        let obj = &out.json.as_array().unwrap()[0];
        assert_eq!(obj["preset"], "spec");
        assert_eq!(obj["board"], false);
        assert_eq!(obj["d_min"], 2.0);
        assert_eq!(obj["d_max"], 31.0);
        assert_eq!(obj["segments_dropped_left"], 0);
        assert_eq!(obj["unmatched"], 0);
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn folders_without_scenes_are_refused_by_name() {
        let root = std::env::temp_dir().join(format!("glance-cli-empty-{}", std::process::id()));
        std::fs::create_dir_all(&root).unwrap();
        let e = scene_dirs(std::slice::from_ref(&root)).unwrap_err();
        assert!(e.contains("no calib.txt"), "{e}");
        let e = scene_dirs(&[root.join("missing")]).unwrap_err();
        assert!(e.contains("missing"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }
}

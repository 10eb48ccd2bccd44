//! `glance eval stereo --loo`: the tuning protocol of `glance_eval::loo`
//! (every constant chosen from data chosen on some scenes and scored on
//! others), printed as the in-sample and the leave-one-scene-out tables,
//! with OpenCV's StereoSGBM and StereoBM at the same segment pixels.

use std::path::PathBuf;

use serde_json::{json, Map, Value};

use glance_eval::loo::{self, right_acceptance_grid, Scored};
use glance_eval::none::BINS;
use glance_eval::peer::{self, PeerResult, PeerScene};
use glance_eval::run::CoreOptions;
use glance_firmware::matching::NONE_FEATURE_NAMES;

use super::eval::{load_scenes, CoreArgs};

/// The tables and the JSON of one `--loo` run.
pub struct LooOutput {
    /// One object per scene: the in-sample fields and the same with a
    /// `loo_` prefix.
    pub json: Value,
    /// The markdown report.
    pub markdown: String,
}

/// The `z_std` window and the `|z| ≤ 2` share that count as truthful.
pub const Z_STD_WINDOW: (f64, f64) = (0.8, 1.25);
/// See [`Z_STD_WINDOW`].
pub const Z_WITHIN_2_MIN: f64 = 0.9;

/// Run the protocol on the scenes of `dirs`.
pub fn evaluate(dirs: &[PathBuf], args: &CoreArgs) -> Result<LooOutput, String> {
    let scenes = load_scenes(dirs, args)?;
    let base = CoreOptions {
        preset: args.preset(),
        board: args.board,
        sigma_e2: args.sigma_e2,
        corr_var: None,
        thresholds: args.set.clone(),
    };
    let grid = right_acceptance_grid();
    let report = loo::run(&scenes, &base, &grid)?;
    let peer: Option<Vec<PeerResult>> = if args.no_peer {
        None
    } else {
        // In-sample and leave-one-out runs have their own segments: 2 N
        // requests, in that order.
        let mut ps = Vec::new();
        for (s, (a, l)) in scenes.iter().zip(&report.scenes) {
            for e in [&a.eval, &l.eval] {
                ps.push(PeerScene {
                    name: &s.name,
                    left: &s.left,
                    right: &s.right,
                    ndisp: s.disparity_range().1 as u32 + 1,
                    segments_gt: e.segments_gt.clone(),
                    pixels: e.pixels.clone(),
                });
            }
        }
        Some(peer::run(&ps, true, 1)?.scenes)
    };
    let peer_of = |i: usize, loo: bool| {
        peer.as_ref()
            .and_then(|p| p.get(2 * i + usize::from(loo)))
            .cloned()
    };

    let mut objs = Vec::new();
    for (i, (a, l)) in report.scenes.iter().enumerate() {
        let mut o = Map::new();
        o.insert("scene".into(), json!(a.eval.name));
        o.insert("board".into(), json!(args.board));
        o.insert("preset".into(), json!(args.preset().name()));
        for (prefix, s, p) in [("", a, peer_of(i, false)), ("loo_", l, peer_of(i, true))] {
            for (k, v) in fields(s, p.as_ref()) {
                o.insert(format!("{prefix}{k}"), v);
            }
        }
        objs.push(Value::Object(o));
    }

    let mut md = String::new();
    md.push_str(&format!(
        "Preset {}{}; the right image's acceptance from a grid of {} settings, corr_var and \"none of these\" chosen on the training scenes (glance_eval::loo). A scene counts with at least {} segments with ground truth.\n\n",
        args.preset().name(),
        if args.board { " at board scale (320×240)" } else { " at full size" },
        grid.len(),
        loo::COUNTED_MIN,
    ));
    let c = &report.all;
    md.push_str(&format!(
        "Chosen on all scenes: `{}`, corr_var = {:.4} px² × (W / 640 px)^{}, base rate of \"truth missing\" {:.3}, none-of-these weights {}.\n\n",
        c.setting.name,
        c.corr_var,
        c.corr_var_exponent,
        c.base_rate,
        NONE_FEATURE_NAMES
            .iter()
            .zip(c.none.w.iter())
            .map(|(n, w)| format!("{n} {w:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    for (title, loo) in [("In-sample", false), ("Leave-one-scene-out", true)] {
        md.push_str(&format!("{title}:\n\n"));
        md.push_str("| scene | segments | with_gt | recall | recall ceiling | top-1 error | SGBM bad-1 | BM bad-1 | z_std | \\|z\\| ≤ 2 | none Brier | base Brier | setting | corr_var |\n");
        md.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for (i, (a, l)) in report.scenes.iter().enumerate() {
            let s = if loo { l } else { a };
            let p = peer_of(i, loo);
            md.push_str(&row(s, p.as_ref()));
        }
        md.push('\n');
        md.push_str(&targets(&report.scenes, loo, &peer_of, args.board));
        md.push('\n');
    }
    md.push_str(&reliability(&report.scenes));
    Ok(LooOutput {
        json: Value::Array(objs),
        markdown: md,
    })
}

fn fnum(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

fn opt(x: Option<f64>) -> Value {
    x.map_or(Value::Null, fnum)
}

/// The fields of one scored scene.
fn fields(s: &Scored, p: Option<&PeerResult>) -> Vec<(&'static str, Value)> {
    let m = &s.eval.metrics;
    vec![
        ("segments", json!(m.segments)),
        ("with_gt", json!(m.with_gt)),
        ("counted", json!(loo::counted(&s.eval))),
        ("recall", fnum(m.recall)),
        ("recall_ceiling", fnum(s.recall_ceiling())),
        ("top1_error", fnum(m.top1_error)),
        ("sgbm_bad1", opt(p.and_then(|p| p.sgbm_bad1))),
        ("bm_bad1", opt(p.and_then(|p| p.bm_bad1))),
        ("z_std", fnum(m.z_std)),
        ("z_within_2", fnum(m.z_within_2)),
        ("z_count", json!(m.z_count)),
        ("none_brier", fnum(s.none.brier)),
        ("none_base_brier", fnum(s.none.base_brier)),
        ("none_samples", json!(s.none.samples)),
        ("none_missing", json!(s.none.missing)),
        ("none_mean_p", fnum(s.none.mean_p)),
        ("setting", json!(s.choice.setting.name)),
        ("corr_var", fnum(s.eval.corr_var)),
        ("corr_var_kappa", fnum(s.choice.corr_var)),
        ("corr_var_exponent", fnum(s.choice.corr_var_exponent)),
        ("none_weights", json!(s.choice.none.w)),
        (
            "segments_dropped_right",
            json!(s.eval.counters.right.segment_overflow),
        ),
    ]
}

fn pct(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{:.1} %", 100.0 * v),
        _ => "–".into(),
    }
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "–".into()
    }
}

fn row(s: &Scored, p: Option<&PeerResult>) -> String {
    let m = &s.eval.metrics;
    format!(
        "| {}{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | `{}` | {:.4} |\n",
        s.eval.name,
        if loo::counted(&s.eval) {
            ""
        } else {
            " (not counted)"
        },
        m.segments,
        m.with_gt,
        pct(Some(m.recall)),
        pct(Some(s.recall_ceiling())),
        pct(Some(m.top1_error)),
        pct(p.and_then(|p| p.sgbm_bad1)),
        pct(p.and_then(|p| p.bm_bad1)),
        num(m.z_std, 2),
        pct(Some(m.z_within_2)),
        num(s.none.brier, 4),
        num(s.none.base_brier, 4),
        s.choice.setting.name,
        s.eval.corr_var,
    )
}

/// One line per target: met or not, over the counted scenes.
fn targets(
    scenes: &[(Scored, Scored)],
    loo: bool,
    peer_of: &dyn Fn(usize, bool) -> Option<PeerResult>,
    board: bool,
) -> String {
    let pick = |(a, l): &(Scored, Scored)| if loo { l.clone() } else { a.clone() };
    let counted: Vec<(usize, Scored)> = scenes
        .iter()
        .enumerate()
        .map(|(i, p)| (i, pick(p)))
        .filter(|(_, s)| loo::counted(&s.eval))
        .collect();
    let n = counted.len();
    let recall_ok = counted
        .iter()
        .filter(|(_, s)| {
            if board {
                s.eval.metrics.recall >= 0.9
            } else {
                s.eval.metrics.recall >= 0.95 * s.recall_ceiling()
            }
        })
        .count();
    let top1_ok = counted
        .iter()
        .filter(|(i, s)| {
            peer_of(*i, loo)
                .and_then(|p| p.sgbm_bad1)
                .is_some_and(|b| s.eval.metrics.top1_error < b)
        })
        .count();
    let brier_ok = counted
        .iter()
        .filter(|(_, s)| s.none.brier < s.none.base_brier)
        .count();
    let z_ok = counted
        .iter()
        .filter(|(_, s)| {
            let m = &s.eval.metrics;
            (Z_STD_WINDOW.0..=Z_STD_WINDOW.1).contains(&m.z_std) && m.z_within_2 >= Z_WITHIN_2_MIN
        })
        .count();
    let verdict = |ok: bool| if ok { "met" } else { "not met" };
    format!(
        "Targets over the {n} counted scenes: recall {} on {recall_ok} ({}); top-1 error below SGBM's bad-1 on {top1_ok}, all but at most one ({}); none-of-these Brier below the base rate's on {brier_ok} ({}); z_std in [{}, {}] and |z| ≤ 2 for ≥ {:.0} % on {z_ok} ({}).\n",
        if board { "≥ 90 %" } else { "≥ 95 % of the ceiling" },
        verdict(recall_ok == n),
        verdict(n > 0 && top1_ok + 1 >= n),
        verdict(brier_ok == n),
        Z_STD_WINDOW.0,
        Z_STD_WINDOW.1,
        100.0 * Z_WITHIN_2_MIN,
        verdict(z_ok == n),
    )
}

/// The reliability diagram of the leave-one-out predictions, every scene's
/// samples pooled (each predicted by the model fitted without its scene):
/// the per-scene bins summed, their means weighted by their counts.
fn reliability(scenes: &[(Scored, Scored)]) -> String {
    let mut md = String::from(
        "Reliability of \"none of these\", leave-one-scene-out, every scene pooled:\n\n| predicted p_none | segments | mean predicted | observed rate |\n|---|---|---|---|\n",
    );
    let mut bins = vec![(0usize, 0.0f64, 0.0f64); BINS];
    for (_, l) in scenes {
        for (b, (c, mean, rate)) in bins.iter_mut().zip(&l.none.reliability) {
            b.0 += c;
            b.1 += *c as f64 * mean;
            b.2 += *c as f64 * rate;
        }
    }
    for (i, (c, p, y)) in bins.iter().enumerate() {
        let mean = |x: f64| {
            if *c > 0 {
                num(x / *c as f64, 3)
            } else {
                "–".into()
            }
        };
        md.push_str(&format!(
            "| {:.1}–{:.1} | {c} | {} | {} |\n",
            i as f64 / BINS as f64,
            (i + 1) as f64 / BINS as f64,
            mean(*p),
            mean(*y),
        ));
    }
    md
}

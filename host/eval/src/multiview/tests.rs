//! The whole multi-view evaluation on a synthetic set with a known scene:
//! an irregular row of alike dark bars 2 m in front of the rigs (every bar
//! edge also matches its neighbours' twins: ambiguous) and three grey bars on a
//! wall 3 m away, seen by seven views 40 mm apart, the pairs 4 views apart,
//! cropped like the Middlebury views (`doffs`), with ground truth for views
//! 1 and 5.

use std::path::{Path, PathBuf};

use super::set::tests::{tmp, write_png};
use super::*;
use crate::run::CoreOptions;

const F: f64 = 400.0;
const W: usize = 240;
const H: usize = 60;
const DOFFS: f64 = 8.0;
const NEAR: f64 = 2.0;
const FAR: f64 = 3.0;

/// Bars at 2 m, `(centre, half width)` (m): irregular, so that the true
/// match is not hidden by a consistent periodic one, but alike, so that
/// every edge has twins.
const NEAR_BARS: [(f64, f64); 11] = [
    (-0.31, 0.008),
    (-0.25, 0.012),
    (-0.18, 0.007),
    (-0.12, 0.010),
    (-0.04, 0.013),
    (0.02, 0.008),
    (0.07, 0.011),
    (0.14, 0.009),
    (0.21, 0.012),
    (0.26, 0.007),
    (0.33, 0.010),
];

fn near_bar(x: f64) -> bool {
    NEAR_BARS.iter().any(|(c, w)| (x - c).abs() < *w)
}

/// Bars on the wall at 3 m: 40 mm wide at three places.
fn far_bar(x: f64) -> bool {
    [-0.45, -0.12, 0.37].iter().any(|c| (x - c).abs() < 0.02)
}

/// Principal column and optical centre (world x, m) of view `k`.
fn camera(k: usize) -> (f64, f64) {
    let steps = k as f64 - 1.0;
    (
        (W as f64 - 1.0) / 2.0 + DOFFS * steps / 4.0,
        0.04 * steps - 0.08,
    )
}

/// What column `u` of view `k` sees: (grey, depth).
fn sample(k: usize, u: f64) -> (f64, f64) {
    let (c, x0) = camera(k);
    let at = |z: f64| x0 + (u - c) * z / F;
    if near_bar(at(NEAR)) {
        (50.0, NEAR)
    } else if far_bar(at(FAR)) {
        (120.0, FAR)
    } else {
        (200.0, FAR)
    }
}

fn synthetic_set(name: &str) -> PathBuf {
    let d = tmp(name);
    let calib = format!(
        "cam=[{F} 0 {cx}; 0 {F} {cy}; 0 0 1]\ndoffs={DOFFS}\nviews=7\nview_file=view{{k}}.png\n\
         view_spacing=40\nview_spacing_unit=mm\nreference_pair=1 5\nbaseline=160\nwidth={W}\n\
         height={H}\nndisp=48\ngt_views=1 5\ngt_file_view1=gt1.png\ngt_file_view5=gt5.png\n\
         gt_encoding=png8_gray\ngt_scale=4\ngt_invalid=0\n",
        cx = (W as f64 - 1.0) / 2.0,
        cy = (H as f64 - 1.0) / 2.0,
    );
    std::fs::write(d.join("calib.txt"), calib).unwrap();
    for k in 0..7 {
        // 8 samples per pixel: edges at sub-pixel positions.
        let row: Vec<u8> = (0..W)
            .map(|u| {
                let s: f64 = (0..8)
                    .map(|i| sample(k, u as f64 - 0.5 + (i as f64 + 0.5) / 8.0).0)
                    .sum();
                (s / 8.0).round() as u8
            })
            .collect();
        write_png(&d.join(format!("view{k}.png")), W, H, &row.repeat(H));
        if k == 1 || k == 5 {
            let gt: Vec<u8> = (0..W)
                .map(|u| {
                    let z = sample(k, u as f64).1;
                    (4.0 * (F * 0.16 / z - DOFFS)).round() as u8
                })
                .collect();
            write_png(&d.join(format!("gt{k}.png")), W, H, &gt.repeat(H));
        }
    }
    d
}

/// The contract's matcher (`spec`: alike edges are equally good matches,
/// so every bar edge is ambiguous), σ_e² for edges rendered at 1/8 px.
fn core() -> CoreOptions {
    CoreOptions {
        preset: crate::preset::Preset::Spec,
        sigma_e2: Some(0.01),
        ..CoreOptions::default()
    }
}

fn run(d: &Path, svg: Option<PathBuf>) -> MultiviewEval {
    let opts = MultiviewOptions {
        core: core(),
        peer: false,
        order: None,
        gaps: None,
        svg_dir: svg,
    };
    evaluate(d, &opts).unwrap()
}

#[test]
fn synthetic_views_fuse_in_one_world_frame_and_resolve_false_matches() {
    let d = synthetic_set("synthetic");
    let e = run(&d, Some(d.join("svg")));
    assert_eq!(e.order, vec![1, 0, 2]);
    let offsets: Vec<f64> = e.pairs.iter().map(|p| p.offset_mm).collect();
    assert_eq!(offsets, vec![-40.0, 0.0, 40.0]);
    for p in &e.pairs {
        assert!(p.mixtures >= 20, "{p:?}");
    }
    let (first, last) = (&e.steps[0], &e.steps[2]);
    // The periodic bars leave ambiguous features after the first look.
    assert!(first.ambiguous_after >= 5, "{first:?}");
    // The other positions see the same edges at the same world points:
    // most of their mixtures are associated with features of the map.
    for s in &e.steps[1..] {
        assert!(s.associated * 2 >= s.associated + s.created, "{s:?}");
    }
    // Moving sideways refutes false matches and keeps the true ones.
    assert!(last.false_refuted.unwrap() >= 0.3, "{last:?}");
    assert!(last.true_refuted.unwrap() <= 0.05, "{last:?}");
    assert!(
        last.ambiguous_first_look < first.ambiguous_after,
        "{last:?}"
    );
    assert!(
        last.top1_error.unwrap() <= first.top1_error.unwrap(),
        "{e:?}"
    );
    // Where the capture saw a feature again the model's predictions hold.
    let p = &e.prediction;
    assert!(p.reobserved.total() >= 5, "{p:?}");
    assert!(p.reobserved.agreement().unwrap() >= 0.7, "{p:?}");
    assert_eq!(
        p.confusion.total(),
        p.features.len() * 2,
        "every ambiguous feature against both other positions"
    );
    // The planner observes from one of the other positions.
    assert!(e.planning.observe >= 1, "{:?}", e.planning);
    for g in e.planning.gaps.iter().filter(|g| g.chosen.is_some()) {
        assert!(matches!(g.chosen, Some(0) | Some(2)), "{g:?}");
    }
    // One figure per look and the looks side by side, every hypothesis
    // an ellipse.
    assert_eq!(e.figures.len(), 4);
    let svg = std::fs::read_to_string(&e.figures[2]).unwrap();
    assert!(svg.matches("<polygon").count() >= last.features, "{svg}");
    let json = report::json(&e);
    for key in [
        "ambiguous_before",
        "ambiguous_after",
        "false_refuted",
        "true_refuted",
        "top1_error",
        "z_std",
    ] {
        assert!(json["steps"][0].get(key).is_some(), "{key}");
    }
    for key in [
        "predicted_and_resolved",
        "predicted_not_resolved",
        "not_predicted_resolved",
        "neither",
    ] {
        assert!(json["prediction"]["confusion"].get(key).is_some(), "{key}");
    }
    assert!(json.get("single_pair_top1_error").is_some() && json.get("sgbm_bad1").is_some());
    assert!(report::markdown(&e).contains("| 3 | 2 (+40) |"));
    let _ = std::fs::remove_dir_all(&d);
}

/// The true hypotheses of every position land on the bar edges of the
/// scene, in the world frame of the reference rig.
#[test]
fn true_hypotheses_of_every_pair_lie_on_the_scene_edges() {
    use super::geometry::{Geometry, SegmentRows};
    use super::set::ViewSet;
    use crate::run::run_core;
    use glance_model::fusion::Observation;
    let d = synthetic_set("edges");
    let set = ViewSet::load(&d).unwrap();
    let reference = set.pair_scene(1).unwrap();
    let g = Geometry::new(&set.calib, &reference, (1.0, 47.0), 3e-5).unwrap();
    // Edges of the scene (world x at their depth), m.
    let near: Vec<f64> = NEAR_BARS.iter().flat_map(|(c, w)| [c - w, c + w]).collect();
    let far: Vec<f64> = [-0.45, -0.12, 0.37]
        .iter()
        .flat_map(|c| [c - 0.02, c + 0.02])
        .collect();
    for k in set.positions() {
        let s = set.pair_scene(k).unwrap();
        let (run, _) = run_core(&s, &core(), 0).unwrap();
        let mut on_edge = 0;
        for seg in &run.segments {
            let (Some(m), Some(_)) = (
                g.observed_mixture(k, &seg.mixture),
                SegmentRows::of(&seg.mixture),
            ) else {
                continue;
            };
            let obs = Observation::new(g.pose(k), vec![m.clone()]);
            for h in obs.world_hypotheses(&m) {
                let p = h.position.mean;
                let edges = if (p.y - NEAR).abs() < 0.01 {
                    &near
                } else {
                    &far
                };
                let dz = (p.y - NEAR).abs().min((p.y - FAR).abs());
                // Within 1 px (5 mm at 2 m) of an edge of the scene.
                if dz < 0.02 && edges.iter().any(|x| (p.x - x).abs() < 0.005) {
                    on_edge += 1;
                }
            }
        }
        assert!(
            on_edge >= 15,
            "pair {k}: {on_edge} hypotheses on scene edges"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

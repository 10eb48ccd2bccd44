//! One multi-view evaluation, end to end: load the set, run the firmware
//! core on every pair (full size or at board scale), put the mixtures in
//! the world frame, fuse them in every order, predict and check the
//! resolutions, plan, draw.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::figure;
use super::geometry::{Geometry, SegmentRows};
use super::metrics::{self, run_order, Consistency, StepMetrics};
use super::planning::{default_band, plan_gaps, GapChoice, Planning};
use super::predict::{pairwise, predict, Prediction};
use super::sequence::PositionObservation;
use super::set::ViewSet;
use super::truth::Truth;
use crate::board::{board_scene, scale_truth, BOARD_HEIGHT, BOARD_WIDTH};
use crate::metrics::SceneMetrics;
use crate::peer::{self, PeerScene};
use crate::report::{evaluate as evaluate_pair, SceneEval};
use crate::run::{run_core, CoreOptions};
use crate::scene::{DisparityMap, Scene};
use glance_model::fusion::Observation;

/// Largest number of positions whose every order is fused (`n!` orders).
pub const MAX_ORDERED_POSITIONS: usize = 5;

/// What to run.
#[derive(Clone, Debug, Default)]
pub struct MultiviewOptions {
    /// The core's preset, overrides and scale (`board`).
    pub core: CoreOptions,
    /// Run the OpenCV peer (SGBM on the reference pair).
    pub peer: bool,
    /// The order of the reported steps; default: the reference pair, then
    /// the others by distance from it (left first on a tie).
    pub order: Option<Vec<usize>>,
    /// The planner's gaps; default: the row band of [`default_band`].
    pub gaps: Option<GapChoice>,
    /// Write the figures here.
    pub svg_dir: Option<PathBuf>,
}

/// One pair's core run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairRun {
    /// The pair's left view (the position).
    pub position: usize,
    /// Its right view.
    pub right_view: usize,
    /// Its rig's `x` in the world frame, mm.
    pub offset_mm: f64,
    /// Left segments the core reported.
    pub segments: usize,
    /// Mixtures in the world (with at least one hypothesis).
    pub mixtures: usize,
    /// Right segments.
    pub segments_right: usize,
    /// Core overflows (chains, segments, edge buffers).
    pub overflows: u32,
}

/// A whole evaluation of one set.
#[derive(Clone, Debug, Serialize)]
pub struct MultiviewEval {
    /// The set's name.
    pub scene: String,
    /// At board scale.
    pub board: bool,
    /// The preset's name.
    pub preset: &'static str,
    /// Image size the core ran at, px.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The reference pair's left view (the world frame's rig).
    pub reference: usize,
    /// Every pair's run.
    pub pairs: Vec<PairRun>,
    /// The reported order.
    pub order: Vec<usize>,
    /// Metrics after each position of `order`.
    pub steps: Vec<StepMetrics>,
    /// The order with the lowest final top-1 error (then the most false
    /// hypotheses refuted, then the fewest true ones).
    pub best_order: Vec<usize>,
    /// Metrics after each position of `best_order`.
    pub best_steps: Vec<StepMetrics>,
    /// Every order tried and its final metrics.
    pub orders: Vec<(Vec<usize>, StepMetrics)>,
    /// Top-1 error of the reference pair alone under the world rule.
    pub single_pair_top1_error: Option<f64>,
    /// The reference pair as `glance eval stereo` scores it.
    pub stereo: SceneMetrics,
    /// OpenCV SGBM's bad-1 on the reference view at the pixels of the
    /// segments that became features (those with a mixture; `None`
    /// without the peer).
    pub sgbm_bad1: Option<f64>,
    /// SGBM's bad-1 at the pixels of every segment (as `glance eval
    /// stereo` reports it).
    pub sgbm_bad1_segments: Option<f64>,
    /// The OpenCV version of the peer.
    pub opencv_version: Option<String>,
    /// How each other position's capture agrees with the reference's on
    /// the same edges.
    pub consistency: Vec<Consistency>,
    /// The disambiguation model's predictions from the reference position.
    pub prediction: Prediction,
    /// The planner on the real mixtures.
    pub planning: Planning,
    /// Figures written.
    pub figures: Vec<PathBuf>,
}

/// The default order: `reference`, then the other positions by distance
/// from it, the left one first on a tie.
pub fn default_order(positions: &[usize], reference: usize) -> Vec<usize> {
    let mut v = positions.to_vec();
    v.sort_by_key(|&k| (k.abs_diff(reference), k));
    v
}

/// Every permutation of `v` (lexicographic).
fn permutations(v: &[usize]) -> Vec<Vec<usize>> {
    if v.len() <= 1 {
        return vec![v.to_vec()];
    }
    let mut out = Vec::new();
    for i in 0..v.len() {
        let mut rest = v.to_vec();
        let x = rest.remove(i);
        for mut p in permutations(&rest) {
            p.insert(0, x);
            out.push(p);
        }
    }
    out
}

/// Lower is better: final top-1 error, then −false_refuted, then
/// true_refuted.
fn rank(m: &StepMetrics) -> (f64, f64, f64) {
    (
        m.top1_error.unwrap_or(1.0),
        -m.false_refuted.unwrap_or(0.0),
        m.true_refuted.unwrap_or(1.0),
    )
}

/// Evaluate the set in `dir` (module docs).
pub fn evaluate(dir: &Path, opts: &MultiviewOptions) -> Result<MultiviewEval, String> {
    let set = ViewSet::load(dir)?;
    let positions = set.positions();
    let reference = set.calib.reference_pair.0;
    if !positions.contains(&reference) {
        return Err(format!(
            "{}: no stereo pair (k, k + {}) among its {} views",
            dir.join("calib.txt").display(),
            set.calib.step(),
            set.calib.views
        ));
    }
    let board = opts.core.board;
    let mut scenes: Vec<(usize, Scene)> = Vec::new();
    for &k in &positions {
        let Some(s) = set.pair_scene(k) else { continue };
        scenes.push((k, if board { board_scene(&s) } else { s }));
    }
    let mut runs = Vec::new();
    for (_, s) in &scenes {
        runs.push(run_core(s, &opts.core, 0)?.0);
    }
    let (ref_scene, ref_run) = scenes
        .iter()
        .zip(&runs)
        .find(|((k, _), _)| *k == reference)
        .map(|((_, s), r)| (s, r))
        .ok_or_else(|| format!("{}: the reference pair did not load", set.name))?;
    let th = &ref_run.config.thresholds;
    let geometry = Geometry::new(
        &set.calib,
        ref_scene,
        (f64::from(th.d_min), f64::from(th.d_max)),
        f64::from(ref_run.config.rig.sigma_e2),
    )?;
    let truth_maps: Vec<(usize, DisparityMap)> = set
        .truth
        .iter()
        .map(|(k, gt)| {
            let m = if board {
                scale_truth(gt, BOARD_WIDTH, BOARD_HEIGHT)
            } else {
                gt.clone()
            };
            (*k, m)
        })
        .collect();
    let truth = Truth {
        geometry: &geometry,
        views: truth_maps.iter().map(|(k, m)| (*k, m)).collect(),
    };

    let mut observations = Vec::new();
    let mut pairs = Vec::new();
    for ((k, _), run) in scenes.iter().zip(&runs) {
        let mut mixtures = Vec::new();
        let mut rows = Vec::new();
        for seg in &run.segments {
            let (Some(m), Some(r)) = (
                geometry.observed_mixture(*k, &seg.mixture),
                SegmentRows::of(&seg.mixture),
            ) else {
                continue;
            };
            mixtures.push(m);
            rows.push(r);
        }
        pairs.push(PairRun {
            position: *k,
            right_view: k + set.calib.step(),
            offset_mm: 1000.0 * geometry.pose(*k).x,
            segments: run.segments.len(),
            mixtures: mixtures.len(),
            segments_right: usize::from(run.summary.segments_right),
            overflows: run.summary.counters.overflows(),
        });
        observations.push(PositionObservation {
            position: *k,
            observation: Observation::new(geometry.pose(*k), mixtures),
            rows,
            rig: geometry.rig(*k),
        });
    }

    let order = match &opts.order {
        Some(o) => {
            for (i, k) in o.iter().enumerate() {
                if !positions.contains(k) || o[..i].contains(k) {
                    return Err(format!(
                        "--order: {k} is not a position of {} or comes twice (positions: {positions:?})",
                        set.name
                    ));
                }
            }
            o.clone()
        }
        None => default_order(&positions, reference),
    };
    let (_, steps) = run_order(&order, &observations, &geometry, &truth);
    let mut orders = Vec::new();
    if positions.len() <= MAX_ORDERED_POSITIONS {
        for o in permutations(&positions) {
            let (_, s) = run_order(&o, &observations, &geometry, &truth);
            if let Some(last) = s.last() {
                orders.push((o, last.clone()));
            }
        }
    }
    let best_order = orders
        .iter()
        .min_by(|a, b| {
            rank(&a.1)
                .partial_cmp(&rank(&b.1))
                .unwrap_or(std::cmp::Ordering::Equal)
        })
        .map_or(order.clone(), |(o, _)| o.clone());
    let (_, best_steps) = run_order(&best_order, &observations, &geometry, &truth);

    let (first, single) = run_order(&[reference], &observations, &geometry, &truth);
    let observed = pairwise(&first, &observations, &truth);
    let prediction = predict(&first, &observed, &geometry, &truth);
    let consistency = observations
        .iter()
        .filter(|o| o.position != reference)
        .map(|o| metrics::consistency(&first, o, &geometry, &truth))
        .collect();
    let choice = opts.gaps.unwrap_or_else(|| {
        let (v0, v1) = default_band(&geometry);
        GapChoice::Band(v0, v1)
    });
    let planning = plan_gaps(&first, &observed, &geometry, choice)?;

    let stereo = evaluate_pair(ref_scene, ref_run);
    let (sgbm_bad1, sgbm_bad1_segments, opencv_version) = if opts.peer {
        let (segments_gt, pixels) = matched_pixels(&stereo);
        let scene = |segments_gt, pixels| PeerScene {
            name: &ref_scene.name,
            left: &ref_scene.left,
            right: &ref_scene.right,
            ndisp: ref_scene.disparity_range().1 as u32 + 1,
            segments_gt,
            pixels,
        };
        let ps = [
            scene(segments_gt, pixels),
            scene(stereo.segments_gt.clone(), stereo.pixels.clone()),
        ];
        let r = peer::run(&ps, true, 1)?;
        (
            r.scenes.first().and_then(|p| p.sgbm_bad1),
            r.scenes.get(1).and_then(|p| p.sgbm_bad1),
            Some(r.opencv_version),
        )
    } else {
        (None, None, None)
    };

    let figures = match &opts.svg_dir {
        Some(dir) => {
            let title = format!("{}{}", set.name, if board { " at board scale" } else { "" });
            let stem = format!("{}{}", set.name, if board { "-board" } else { "" });
            let looks = figure::Looks {
                observations: &observations,
                order: &order,
                steps: &steps,
                geometry: &geometry,
                truth: &truth,
            };
            looks.write(dir, &stem, &title)?
        }
        None => Vec::new(),
    };

    Ok(MultiviewEval {
        scene: set.name.clone(),
        board,
        preset: opts.core.preset.name(),
        width: geometry.width,
        height: geometry.height,
        reference,
        pairs,
        order,
        steps,
        best_order,
        best_steps,
        orders,
        single_pair_top1_error: single.first().and_then(|s| s.top1_error),
        stereo: stereo.metrics,
        sgbm_bad1,
        sgbm_bad1_segments,
        opencv_version,
        consistency,
        prediction,
        planning,
        figures,
    })
}

/// A pixel for the peer: `(segment index, u, v, row ground truth px)`.
pub type PeerPixel = (usize, i64, i64, f64);

/// The ground truth and pixels (as [`SceneEval::pixels`]) of the segments
/// with ground truth that have at least one hypothesis: the reference
/// pair's segments that become features.
pub fn matched_pixels(e: &SceneEval) -> (Vec<f64>, Vec<PeerPixel>) {
    let mut gts = Vec::new();
    let mut pixels = Vec::new();
    let mut index = 0usize;
    for d in &e.details {
        let Some(gt) = d.gt else { continue };
        if !d.hypotheses.is_empty() {
            let new = gts.len();
            gts.push(gt);
            pixels.extend(
                e.pixels
                    .iter()
                    .filter(|p| p.0 == index)
                    .map(|&(_, u, v, d)| (new, u, v, d)),
            );
        }
        index += 1;
    }
    (gts, pixels)
}

/// A rate as a percentage with one decimal, `–` when absent.
pub fn pct(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{:.1} %", 100.0 * v),
        _ => "–".into(),
    }
}

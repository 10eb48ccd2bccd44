//! A scene's evaluation from one core run: ground truth per segment,
//! scores, metrics, the pixels handed to the SGBM peer, throughput, and the
//! calibration of the quantization model's `σ_e²`.
//!
//! **Error-model calibration** (not tuned per scene): on one calibration
//! scene (by default `motorcycle`, the only shared scene with float,
//! sub-pixel ground truth), find the correlated variance of a match
//! `corr_var` (`glance_firmware::Thresholds::corr_var`, added to every
//! `σ_d²`) for which the correct hypotheses' `E[z²] = 1`, by bisection on
//! `log corr_var` over [`CORR_VAR_RANGE`] (`E[z²]` decreases with it); then
//! run every scene with that one value. The per-edge `σ_e²` stays the
//! detector's measured quantization error unless given.

use serde::Serialize;

use super::diagnose::{diagnose, MissBreakdown};
use super::metrics::{aggregate, gt_step, score, DisparityHypothesis, Outcome, SceneMetrics};
use super::occlusion::segment_visible;
use super::run::{run_core, CoreOptions, CoreRun};
use super::scene::Scene;
use super::truth::{segment_truth, SegmentLine, GT_WINDOW};

/// Bisection bracket of the `corr_var` calibration, px².
pub const CORR_VAR_RANGE: (f64, f64) = (1e-6, 4.0);

/// One left segment, its ground truth, outcome and hypotheses.
#[derive(Clone, Debug)]
pub struct SegmentDetail {
    /// Image geometry.
    pub line: SegmentLine,
    /// Ground truth under the rule, px.
    pub gt: Option<f64>,
    /// Outcome.
    pub outcome: Outcome,
    /// Hypotheses in disparity space.
    pub hypotheses: Vec<DisparityHypothesis>,
}

/// The evaluation of one scene.
#[derive(Clone, Debug)]
pub struct SceneEval {
    /// Scene name.
    pub name: String,
    /// Image size, pixels.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// Disparity search range the core ran with (the scene's, or the
    /// `--set d_min/d_max` overrides), px.
    pub d_range: (f64, f64),
    /// The metrics.
    pub metrics: SceneMetrics,
    /// Every left segment with its outcome (for the SVG).
    pub outcomes: Vec<(SegmentLine, Outcome)>,
    /// Every left segment in full (for the CSV dump).
    pub details: Vec<SegmentDetail>,
    /// Ground truth of each segment with ground truth, px.
    pub segments_gt: Vec<f64>,
    /// `(index into segments_gt, u, v, row ground truth)` for the peer.
    pub pixels: Vec<(usize, i64, i64, f64)>,
    /// Of the missed segments, the fraction for which the right image has
    /// no segment at all (any polarity) sharing a row with the left one and
    /// within 1.5 px of the true match's column at the middle of the shared
    /// rows: the miss is then the extraction's (the edge was not found or
    /// not kept in the right image), not the matcher's gates'.
    pub missed_no_right_segment: f64,
    /// Core overflows in this frame (chains and segments, both cameras).
    pub overflows: u32,
    /// The core's frame counters (segments dropped per camera, unmatched
    /// left segments, ...).
    pub counters: glance_firmware::Counters,
    /// Right segments.
    pub segments_right: usize,
    /// σ_e² used, px².
    pub sigma_e2: f64,
    /// `corr_var` used, px².
    pub corr_var: f64,
    /// Causes of the misses (filled by [`with_diagnosis`]; empty otherwise).
    pub misses: MissBreakdown,
}

/// Evaluate a core run against the scene's ground truth.
pub fn evaluate(scene: &Scene, run: &CoreRun) -> SceneEval {
    let mut outcomes = Vec::with_capacity(run.segments.len());
    let mut scores = Vec::with_capacity(run.segments.len());
    let mut segments_gt = Vec::new();
    let mut pixels = Vec::new();
    let mut details = Vec::with_capacity(run.segments.len());
    let (mut visible, mut recalled_visible) = (0usize, 0usize);
    for seg in &run.segments {
        let truth = segment_truth(&scene.gt, &seg.line, GT_WINDOW);
        let mut seen = false;
        if let Some(t) = &truth {
            let idx = segments_gt.len();
            segments_gt.push(t.d);
            pixels.extend(t.rows.iter().map(|r| (idx, r.u, r.v, r.d)));
            seen = segment_visible(&scene.gt, t);
        }
        let gt = truth.map(|t| t.d);
        let s = score(&seg.hypotheses, gt);
        if seen {
            visible += 1;
            if s.outcome != Outcome::Missed {
                recalled_visible += 1;
            }
        }
        outcomes.push((seg.line, s.outcome));
        details.push(SegmentDetail {
            line: seg.line,
            gt,
            outcome: s.outcome,
            hypotheses: seg.hypotheses.clone(),
        });
        scores.push(s);
    }
    let step = gt_step(scene.gt.data.iter().copied());
    let missed: Vec<&SegmentDetail> = details
        .iter()
        .filter(|d| d.outcome == Outcome::Missed)
        .collect();
    let no_right = missed
        .iter()
        .filter(|d| {
            d.gt.is_some_and(|gt| !has_right_near(&run.right, &d.line, gt))
        })
        .count();
    let missed_no_right_segment = if missed.is_empty() {
        0.0
    } else {
        no_right as f64 / missed.len() as f64
    };
    let mut metrics = aggregate(&scores, step);
    metrics.visible = visible;
    metrics.recall_visible = if visible == 0 {
        0.0
    } else {
        recalled_visible as f64 / visible as f64
    };
    SceneEval {
        name: scene.name.clone(),
        width: scene.left.width,
        height: scene.left.height,
        d_range: (
            f64::from(run.config.thresholds.d_min),
            f64::from(run.config.thresholds.d_max),
        ),
        metrics,
        outcomes,
        details,
        segments_gt,
        pixels,
        missed_no_right_segment,
        overflows: run.summary.counters.overflows(),
        counters: run.summary.counters,
        segments_right: usize::from(run.summary.segments_right),
        sigma_e2: f64::from(run.config.rig.sigma_e2),
        corr_var: f64::from(run.config.thresholds.corr_var),
        misses: MissBreakdown::default(),
    }
}

/// [`evaluate`] and the diagnosis of every miss ([`diagnose`]).
pub fn with_diagnosis(scene: &Scene, run: &CoreRun) -> SceneEval {
    let mut e = evaluate(scene, run);
    e.misses = diagnose(
        &run.config,
        &scene.right,
        &run.left_raw,
        &run.right_raw,
        &e.details,
    );
    e
}

/// Whether some right segment shares a row with `left` and lies within
/// 1.5 px of `u_l − d_gt` at the middle of the shared rows.
pub fn has_right_near(right: &[SegmentLine], left: &SegmentLine, d_gt: f64) -> bool {
    right.iter().any(|r| {
        let v0 = r.v_top.max(left.v_top);
        let v1 = r.v_bot.min(left.v_bot);
        if v0 > v1 {
            return false;
        }
        let vm = 0.5 * (f64::from(v0) + f64::from(v1));
        ((left.u_at(vm) - r.u_at(vm)) - d_gt).abs() <= 1.5
    })
}

/// The result of the `corr_var` calibration.
#[derive(Clone, Debug, Serialize)]
pub struct Calibration {
    /// The scene it was fitted on.
    pub scene: String,
    /// The fitted correlated variance of a match, px².
    pub corr_var: f64,
    /// `E[z²]` at the fitted value (1 unless the bracket's end was hit).
    pub z2_mean: f64,
    /// Correct hypotheses in the sample.
    pub z_count: usize,
}

/// Fit `corr_var` on `scene` (module docs). `opts.corr_var` is ignored.
pub fn calibrate_corr_var(scene: &Scene, opts: &CoreOptions) -> Result<Calibration, String> {
    let z2 = |s: f64| -> Result<(f64, usize), String> {
        let o = CoreOptions {
            corr_var: Some(s),
            ..opts.clone()
        };
        let (run, _) = run_core(scene, &o, 0)?;
        let m = evaluate(scene, &run).metrics;
        Ok((m.z2_mean, m.z_count))
    };
    let (mut lo, mut hi) = (CORR_VAR_RANGE.0.ln(), CORR_VAR_RANGE.1.ln());
    let (z_lo, n) = z2(lo.exp())?;
    if n == 0 {
        return Err(format!(
            "{}: no correct hypothesis to calibrate corr_var on",
            scene.name
        ));
    }
    if z_lo <= 1.0 {
        // Even the smallest term over-predicts: the fit residuals dominate.
        return Ok(Calibration {
            scene: scene.name.clone(),
            corr_var: lo.exp(),
            z2_mean: z_lo,
            z_count: n,
        });
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        let (z, _) = z2(mid.exp())?;
        if z > 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-3 {
            break;
        }
    }
    let s = hi.exp();
    let (z, n) = z2(s)?;
    Ok(Calibration {
        scene: scene.name.clone(),
        corr_var: s,
        z2_mean: z,
        z_count: n,
    })
}

/// Throughput of the core from timed runs, Mpx/s of input: `2 W H` pixels
/// (left and right) per frame over the best (smallest) frame time, the
/// figure least disturbed by other load on a shared machine. Returns
/// `(Mpx/s, seconds)`.
pub fn mpx_per_s(width: usize, height: usize, seconds: &[f64]) -> Option<(f64, f64)> {
    let best = seconds
        .iter()
        .copied()
        .filter(|s| *s > 0.0)
        .min_by(f64::total_cmp)?;
    Some((2.0 * width as f64 * height as f64 / best / 1e6, best))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn right_segment_near_the_true_match_is_found() {
        let line = |v_top, v_bot, a| SegmentLine {
            v_top,
            v_bot,
            a,
            c: 0.0,
            v_mean: f64::from(v_top + v_bot) / 2.0,
        };
        let left = line(10, 30, 100.0);
        let right = [line(0, 12, 80.0), line(40, 60, 90.0)];
        assert!(has_right_near(&right, &left, 20.0)); // shares rows 10..=12
        assert!(has_right_near(&right, &left, 21.4));
        assert!(!has_right_near(&right, &left, 22.0));
        assert!(!has_right_near(&right, &left, 10.0)); // no shared rows
    }

    #[test]
    fn throughput_uses_the_best_run_and_both_images() {
        let (mpx, best) = mpx_per_s(1000, 500, &[0.2, 0.02, 0.04]).unwrap();
        assert_eq!(best, 0.02);
        assert!((mpx - 50.0).abs() < 1e-9);
        assert!(mpx_per_s(10, 10, &[]).is_none());
    }
}

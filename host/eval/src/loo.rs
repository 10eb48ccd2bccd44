//! The tuning protocol: every constant chosen from data is chosen on some
//! scenes and scored on others (docs/evaluation.md, "How each constant is
//! chosen").
//!
//! Three things are chosen from data, in this order, each on a set of
//! *training* scenes:
//!
//! 1. the **right image's acceptance** (a [`Setting`] of a small grid of
//!    threshold overrides): the one with the best mean of recall and top-1
//!    accuracy over the training scenes that count (at least
//!    [`COUNTED_MIN`] segments with ground truth);
//! 2. **`corr_var`**, px², as `κ s^e` with `s` the image's width over
//!    640 px ([`width_scale`]): for each `e` of [`CORR_VAR_EXPONENTS`], `κ`
//!    with `E[z²] = 1` over the pooled correct hypotheses of the training
//!    scenes (the core ran with `corr_var = 0`, so
//!    `z² = r² / (σ₀² + κ s^e)` needs no new run), and the `e` whose
//!    per-scene `z_std` lies closest to 1;
//! 3. the **"none of these" model**: the logistic regression
//!    ([`super::none::fit`]) on the pooled training samples.
//!
//! *In-sample*, the training scenes are all scenes and each is scored with
//! the same choice (what the presets carry). *Leave-one-scene-out*, each
//! scene is scored with the choice made on the others: the figure that
//! predicts a scene the project never saw.

use glance_firmware::matching::NoneModel;

use super::diagnose::MissCause;
use super::metrics::score;
use super::none::{self, NoneSample, NoneScore};
use super::report::{with_diagnosis, SceneEval, CORR_VAR_RANGE};
use super::run::{run_core, CoreOptions};
use super::scene::Scene;

/// A scene counts towards a target (and towards a choice) with at least
/// this many segments with ground truth.
pub const COUNTED_MIN: usize = 20;

/// One candidate of a grid: a name and its threshold overrides.
#[derive(Clone, Debug, PartialEq)]
pub struct Setting {
    /// Short name (the overrides as `name=value`, space-separated).
    pub name: String,
    /// `(threshold, value)` overrides over the preset.
    pub overrides: Vec<(String, f64)>,
}

impl Setting {
    /// A setting from its overrides.
    pub fn new(overrides: &[(&str, f64)]) -> Setting {
        let name = if overrides.is_empty() {
            "preset".to_string()
        } else {
            overrides
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        Setting {
            name,
            overrides: overrides.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        }
    }
}

/// The grid of the right image's acceptance: `n_min_right` × `r_max_right`
/// × `c_max_right` (0: the left image's value), 48 settings.
pub fn right_acceptance_grid() -> Vec<Setting> {
    let mut g = Vec::new();
    for n in [0.0, 8.0, 6.0, 5.0] {
        for r in [0.0, 1.0, 1.5, 2.0] {
            for c in [0.0, 0.2, 0.3] {
                g.push(Setting::new(&[
                    ("n_min_right", n),
                    ("r_max_right", r),
                    ("c_max_right", c),
                ]));
            }
        }
    }
    g
}

/// What one run of a setting on a scene gave (the core with
/// `corr_var = 0` and "none of these" off).
struct Probe {
    recall: f64,
    top1_error: f64,
    with_gt: usize,
    /// `(d − d_gt, σ₀)` of every correct hypothesis, px.
    residuals: Vec<(f64, f64)>,
    /// The scene's [`width_scale`].
    scale: f64,
    samples: Vec<NoneSample>,
}

/// The width at which `corr_var` is stated, px.
pub const CORR_VAR_WIDTH: f64 = 640.0;

/// The scale `s = W / CORR_VAR_WIDTH` of a scene `W` px wide: the
/// correlated error of a match (blur, texture, the two sensors integrating
/// different profiles of one edge) may grow with the image's width in
/// pixels, so a scene's `corr_var` is `κ s^e` with one `κ` (px² at 640 px)
/// and one exponent `e` (of [`CORR_VAR_EXPONENTS`]) for every scene.
pub fn width_scale(scene: &Scene) -> f64 {
    scene.left.width as f64 / CORR_VAR_WIDTH
}

/// The exponents `e` of `corr_var = κ s^e` the protocol chooses from: a
/// correlated error fixed in pixels (0), one whose variance grows with the
/// width (1), or whose standard deviation does (2).
pub const CORR_VAR_EXPONENTS: [f64; 3] = [0.0, 1.0, 2.0];

/// What was chosen on a set of training scenes.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The right image's acceptance (index into the grid and the setting).
    pub setting: Setting,
    /// `κ`, px² at [`CORR_VAR_WIDTH`]: a scene's `corr_var` is
    /// `κ s^e` ([`width_scale`], `e` = [`corr_var_exponent`](Self::corr_var_exponent)).
    pub corr_var: f64,
    /// The exponent `e`.
    pub corr_var_exponent: f64,
    /// The "none of these" model.
    pub none: NoneModel,
    /// The training samples' rate of "truth missing" (the constant the
    /// Brier score is compared with).
    pub base_rate: f64,
}

/// A scene scored with a [`Choice`].
#[derive(Clone, Debug)]
pub struct Scored {
    /// The choice it was scored with.
    pub choice: Choice,
    /// The evaluation (with the miss diagnosis).
    pub eval: SceneEval,
    /// "None of these" against what happened.
    pub none: NoneScore,
}

impl Scored {
    /// The perfect-matcher ceiling of recall: the recalled segments and the
    /// misses a matcher could have avoided (a right segment at the truth
    /// exists: `top_k`, `merged`, `gate_*`), over those with ground truth.
    pub fn recall_ceiling(&self) -> f64 {
        recall_ceiling(&self.eval)
    }
}

/// [`Scored::recall_ceiling`] of an evaluation with its diagnosis.
pub fn recall_ceiling(e: &SceneEval) -> f64 {
    let m = &e.metrics;
    if m.with_gt == 0 {
        return 0.0;
    }
    let avoidable: usize = e
        .misses
        .causes
        .iter()
        .filter(|(k, _)| matcher_fault(k))
        .map(|(_, n)| n)
        .sum();
    m.recall + avoidable as f64 / m.with_gt as f64
}

fn matcher_fault(key: &str) -> bool {
    let extraction = [
        MissCause::NotAccepted.key(),
        MissCause::Linking.key(),
        MissCause::BelowThreshold.key(),
        MissCause::NoRightEdge.key(),
    ];
    !extraction.contains(&key)
}

/// Every scene scored in-sample and leave-one-scene-out.
#[derive(Clone, Debug)]
pub struct LooReport {
    /// The choice on all scenes (what a preset carries).
    pub all: Choice,
    /// Per scene: `(in-sample, leave-one-out)`.
    pub scenes: Vec<(Scored, Scored)>,
}

/// Run the protocol on `scenes` over `base` (its `corr_var` and "none of
/// these" are replaced by the chosen ones) with the acceptance `grid`.
pub fn run(scenes: &[Scene], base: &CoreOptions, grid: &[Setting]) -> Result<LooReport, String> {
    if grid.is_empty() {
        return Err("the leave-one-out grid is empty".into());
    }
    let probes: Vec<Vec<Probe>> = grid
        .iter()
        .map(|g| {
            scenes
                .iter()
                .map(|s| probe(s, &with_setting(base, g, 0.0, None)))
                .collect()
        })
        .collect::<Result<_, _>>()?;
    let all_idx: Vec<usize> = (0..scenes.len()).collect();
    let all = choose(grid, &probes, &all_idx)?;
    let mut out = Vec::with_capacity(scenes.len());
    for (i, s) in scenes.iter().enumerate() {
        let others: Vec<usize> = all_idx.iter().copied().filter(|&j| j != i).collect();
        let loo = choose(grid, &probes, &others)?;
        out.push((score_scene(s, base, &all)?, score_scene(s, base, &loo)?));
    }
    Ok(LooReport { all, scenes: out })
}

fn with_setting(
    base: &CoreOptions,
    g: &Setting,
    corr_var: f64,
    none: Option<&NoneModel>,
) -> CoreOptions {
    let mut o = base.clone();
    o.corr_var = Some(corr_var);
    o.thresholds.extend(g.overrides.iter().cloned());
    if let Some(m) = none {
        for (i, w) in m.w.iter().enumerate() {
            o.thresholds.push((format!("none_w{i}"), f64::from(*w)));
        }
    }
    o
}

fn probe(scene: &Scene, opts: &CoreOptions) -> Result<Probe, String> {
    let (run, _) = run_core(scene, opts, 0)?;
    let e = super::report::evaluate(scene, &run);
    let residuals = e
        .details
        .iter()
        .filter_map(|d| score(&d.hypotheses, d.gt).residual)
        .filter(|&(_, s)| s > 0.0 && s.is_finite())
        .collect();
    Ok(Probe {
        recall: e.metrics.recall,
        top1_error: e.metrics.top1_error,
        with_gt: e.metrics.with_gt,
        residuals,
        scale: width_scale(scene),
        samples: none::samples(&run, &e),
    })
}

/// The choice on the training scenes `train` (indices into each probe row).
fn choose(grid: &[Setting], probes: &[Vec<Probe>], train: &[usize]) -> Result<Choice, String> {
    let objective = |row: &Vec<Probe>| -> f64 {
        let counted: Vec<&Probe> = train
            .iter()
            .filter_map(|&j| row.get(j))
            .filter(|p| p.with_gt >= COUNTED_MIN)
            .collect();
        if counted.is_empty() {
            return f64::NEG_INFINITY;
        }
        counted
            .iter()
            .map(|p| 0.5 * (p.recall + 1.0 - p.top1_error))
            .sum::<f64>()
            / counted.len() as f64
    };
    // The first best (the grid's order breaks ties).
    let mut best = 0usize;
    let mut best_v = f64::NEG_INFINITY;
    for (i, row) in probes.iter().enumerate() {
        let v = objective(row);
        if v > best_v {
            best = i;
            best_v = v;
        }
    }
    let row = &probes[best];
    let training: Vec<&Probe> = train.iter().filter_map(|&j| row.get(j)).collect();
    let (corr_var, corr_var_exponent) = choose_corr_var(&training);
    let samples: Vec<NoneSample> = train
        .iter()
        .filter_map(|&j| row.get(j))
        .flat_map(|p| p.samples.iter().copied())
        .collect();
    let none = none::fit(&samples).ok_or("no segment to fit \"none of these\" on")?;
    Ok(Choice {
        setting: grid[best].clone(),
        corr_var,
        corr_var_exponent,
        none,
        base_rate: none::base_rate(&samples),
    })
}

/// `(κ, e)`: for each exponent `e`, `κ` calibrated on the pooled
/// residuals, each scaled by its scene's `s^(e/2)`; the exponent whose
/// per-scene `z_std` (over the counted training scenes) lies closest to 1
/// in the mean of `(ln z_std)²`.
fn choose_corr_var(training: &[&Probe]) -> (f64, f64) {
    let mut best = (0.0, 0.0, f64::INFINITY);
    for e in CORR_VAR_EXPONENTS {
        let scaled: Vec<(f64, f64)> = training
            .iter()
            .flat_map(|p| {
                let k = p.scale.powf(e / 2.0);
                p.residuals.iter().map(move |&(r, s)| (r / k, s / k))
            })
            .collect();
        let kappa = calibrate(&scaled);
        let counted: Vec<f64> = training
            .iter()
            .filter(|p| p.with_gt >= COUNTED_MIN && p.residuals.len() > 1)
            .map(|p| {
                let c = kappa * p.scale.powf(e);
                let z: Vec<f64> = p
                    .residuals
                    .iter()
                    .map(|&(r, s)| r / (s * s + c).sqrt())
                    .collect();
                let n = z.len() as f64;
                let m = z.iter().sum::<f64>() / n;
                let sd = (z.iter().map(|z| (z - m) * (z - m)).sum::<f64>() / n).sqrt();
                sd.max(1e-9).ln().powi(2)
            })
            .collect();
        let spread = if counted.is_empty() {
            0.0
        } else {
            counted.iter().sum::<f64>() / counted.len() as f64
        };
        // A later exponent must do better by more than rounding: with
        // scenes of one width (board scale) every exponent fits alike and
        // the first is kept.
        if spread < best.2 - 1e-9 {
            best = (kappa, e, spread);
        }
    }
    (best.0, best.1)
}

/// `corr_var` with `mean r² / (σ₀² + corr_var) = 1` (bisection on its
/// logarithm within [`CORR_VAR_RANGE`]; the lower end when even that
/// over-predicts, 0 without residuals).
pub fn calibrate(residuals: &[(f64, f64)]) -> f64 {
    if residuals.is_empty() {
        return 0.0;
    }
    let z2 = |c: f64| {
        residuals
            .iter()
            .map(|&(r, s)| r * r / (s * s + c))
            .sum::<f64>()
            / residuals.len() as f64
    };
    let (mut lo, mut hi) = (CORR_VAR_RANGE.0.ln(), CORR_VAR_RANGE.1.ln());
    if z2(CORR_VAR_RANGE.0) <= 1.0 {
        return CORR_VAR_RANGE.0;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if z2(mid.exp()) > 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi.exp()
}

fn score_scene(scene: &Scene, base: &CoreOptions, c: &Choice) -> Result<Scored, String> {
    let k = width_scale(scene).powf(c.corr_var_exponent);
    let opts = with_setting(base, &c.setting, c.corr_var * k, Some(&c.none));
    let (run, _) = run_core(scene, &opts, 0)?;
    let eval = with_diagnosis(scene, &run);
    let samples = none::samples(&run, &eval);
    let p: Vec<f64> = samples.iter().map(|s| s.p_core).collect();
    Ok(Scored {
        choice: c.clone(),
        eval,
        none: none::score_predictions(&samples, &p, c.base_rate),
    })
}

/// Whether a scene counts (enough segments with ground truth).
pub fn counted(e: &SceneEval) -> bool {
    e.metrics.with_gt >= COUNTED_MIN
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Outcome;

    /// Segments with ground truth whose outcome is not a miss, over those with
    /// ground truth (recall), recomputed from the details (a check of the
    /// metrics).
    fn recall_of(e: &SceneEval) -> f64 {
        let with: Vec<_> = e.details.iter().filter(|d| d.gt.is_some()).collect();
        if with.is_empty() {
            return 0.0;
        }
        with.iter().filter(|d| d.outcome != Outcome::Missed).count() as f64 / with.len() as f64
    }

    #[test]
    fn calibration_solves_unit_mean_z_squared() {
        // r² = 2 with σ₀² = 1: corr_var = 1 gives E[z²] = 1.
        let r = vec![(2f64.sqrt(), 1.0), (-(2f64.sqrt()), 1.0)];
        assert!((calibrate(&r) - 1.0).abs() < 1e-6);
        // Already over-predicted: the bracket's floor.
        assert_eq!(calibrate(&[(0.1, 1.0)]), CORR_VAR_RANGE.0);
        assert_eq!(calibrate(&[]), 0.0);
    }

    #[test]
    fn the_grid_names_its_overrides() {
        let g = right_acceptance_grid();
        assert_eq!(g.len(), 48);
        assert_eq!(g[0].name, "n_min_right=0 r_max_right=0 c_max_right=0");
        assert_eq!(Setting::new(&[]).name, "preset");
        // Every override is a real threshold.
        for s in &g {
            let mut th = glance_firmware::Thresholds::DEFAULT;
            for (k, v) in &s.overrides {
                th.set(k, *v).expect("a real threshold");
            }
        }
    }

    /// On a synthetic pair the protocol runs end to end: every scene gets
    /// an in-sample and a leave-one-out score, and the choice left out of a
    /// scene never saw it.
    #[test]
    fn the_protocol_runs_on_synthetic_scenes() {
        let scenes: Vec<Scene> = [(300, 60, 12), (320, 60, 9), (280, 60, 15)]
            .iter()
            .map(|&(w, h, d)| crate::testkit::bars_scene(w, h, d))
            .collect();
        let base = CoreOptions::default();
        let grid = vec![Setting::new(&[]), Setting::new(&[("n_min_right", 5.0)])];
        let r = run(&scenes, &base, &grid).expect("runs");
        assert_eq!(r.scenes.len(), 3);
        for (a, l) in &r.scenes {
            assert_eq!(a.choice, r.all);
            assert!(a.eval.metrics.with_gt > 0);
            assert!((recall_of(&a.eval) - a.eval.metrics.recall).abs() < 1e-12);
            assert!(a.recall_ceiling() >= a.eval.metrics.recall);
            assert!((0.0..=1.0).contains(&l.none.base_rate));
        }
    }
}

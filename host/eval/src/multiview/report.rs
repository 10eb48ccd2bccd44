//! The report of `glance eval multiview`: JSON (every field of
//! [`MultiviewEval`], plus the targets) and a markdown summary.

use serde_json::{json, Value};

use super::eval::{pct, MultiviewEval};
use super::metrics::StepMetrics;

/// One target of the evaluation: its name, the measured value and whether
/// it is met (`None` when it cannot be measured).
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// What is required.
    pub name: &'static str,
    /// The measured value, as shown.
    pub value: String,
    /// Met?
    pub met: Option<bool>,
}

/// The targets on the final map of the reported order.
pub fn targets(e: &MultiviewEval) -> Vec<Target> {
    let last = e.steps.last();
    let top1 = last.and_then(|s| s.top1_error);
    let z = last.and_then(|s| s.z_std);
    let below = |other: Option<f64>| match (top1, other) {
        (Some(a), Some(b)) => Some(a < b),
        _ => None,
    };
    vec![
        Target {
            name: "true_refuted <= 2 %",
            value: pct(last.and_then(|s| s.true_refuted)),
            met: last.and_then(|s| s.true_refuted).map(|t| t <= 0.02),
        },
        Target {
            name: "false_refuted >= 80 %",
            value: pct(last.and_then(|s| s.false_refuted)),
            met: last.and_then(|s| s.false_refuted).map(|f| f >= 0.8),
        },
        Target {
            name: "fused top1_error < single pair's",
            value: format!("{} vs {}", pct(top1), pct(e.single_pair_top1_error)),
            met: below(e.single_pair_top1_error),
        },
        Target {
            name: "fused top1_error < SGBM bad-1",
            value: format!("{} vs {}", pct(top1), pct(e.sgbm_bad1)),
            met: below(e.sgbm_bad1),
        },
        Target {
            name: "z_std in [0.8, 1.25]",
            value: z.map_or("–".into(), |z| format!("{z:.2}")),
            met: z.map(|z| (0.8..=1.25).contains(&z)),
        },
        Target {
            name: "predictions right >= 90 %",
            value: pct(e.prediction.confusion.agreement()),
            met: e.prediction.confusion.agreement().map(|a| a >= 0.9),
        },
    ]
}

/// The JSON object of one evaluation.
pub fn json(e: &MultiviewEval) -> Value {
    let mut v = serde_json::to_value(e).unwrap_or(Value::Null);
    let t: Vec<Value> = targets(e)
        .into_iter()
        .map(|t| json!({"target": t.name, "value": t.value, "met": t.met}))
        .collect();
    if let Some(o) = v.as_object_mut() {
        o.insert("targets".into(), Value::Array(t));
        o.insert(
            "prediction_agreement".into(),
            json!(e.prediction.confusion.agreement()),
        );
    }
    v
}

fn num(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{v:.2}"))
}

fn steps_table(out: &mut String, steps: &[StepMetrics]) {
    out.push_str("| look | position (x mm) | features | ambiguous before → after (first look's) | false refuted | kept, unassociated | true refuted | top-1 error (first look's features) | no true hypothesis | top-1 error (all) | z_std | z_std (≥ 2 looks) |\n");
    out.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (i, s) in steps.iter().enumerate() {
        out.push_str(&format!(
            "| {} | {} ({:+.0}) | {} | {} → {} ({}) | {} of {} | {} | {} of {} | {} | {} | {} | {} ({}) | {} ({}) |\n",
            i + 1,
            s.position,
            s.offset_mm,
            s.features,
            s.ambiguous_before,
            s.ambiguous_after,
            s.ambiguous_first_look,
            pct(s.false_refuted),
            s.false_hypotheses,
            s.false_kept_unassociated,
            pct(s.true_refuted),
            s.true_hypotheses,
            pct(s.top1_error),
            pct(s.no_true_hypothesis),
            pct(s.top1_error_all),
            num(s.z_std),
            s.z_count,
            num(s.z_std_multi),
            s.z_count_multi,
        ));
    }
}

/// The markdown summary of one evaluation.
pub fn markdown(e: &MultiviewEval) -> String {
    let mut out = format!(
        "## {}{} ({}×{}, preset {})\n\nPairs: {}.\n\nOrder {:?}:\n\n",
        e.scene,
        if e.board { " at board scale" } else { "" },
        e.width,
        e.height,
        e.preset,
        e.pairs
            .iter()
            .map(|p| format!(
                "({}, {}) at x = {:+.0} mm, {} mixtures",
                p.position, p.right_view, p.offset_mm, p.mixtures
            ))
            .collect::<Vec<_>>()
            .join("; "),
        e.order
    );
    steps_table(&mut out, &e.steps);
    if let Some(l) = e.steps.last().filter(|l| l.false_hypotheses > 0) {
        out.push_str(&format!(
            "\nAfter the last look, of the {} false hypotheses entered before it: {} refuted, {} kept in features no later capture was associated with ({} of them in features without a true hypothesis), {} kept in features a later capture was associated with (confirmed; median |d − d_gt| {} px). Of the {} true ones, {} are in features no later capture was associated with.\n",
            l.false_hypotheses,
            l.false_hypotheses - l.false_kept_unassociated - l.false_kept_confirmed,
            l.false_kept_unassociated,
            l.false_kept_unassociated_without_true,
            l.false_kept_confirmed,
            num(l.false_kept_confirmed_error),
            l.true_hypotheses,
            l.true_kept_unassociated,
        ));
    }
    if e.best_order != e.order {
        out.push_str(&format!("\nBest order {:?}:\n\n", e.best_order));
        steps_table(&mut out, &e.best_steps);
    } else {
        out.push_str(&format!(
            "\nThe best of {} orders is this one.\n",
            e.orders.len()
        ));
    }
    out.push_str(&format!(
        "\nReference pair alone: top-1 error {} over its {} features (world rule), {} over its {} segments (`eval stereo` rule, a segment without a mixture counts as an error); SGBM bad-1 at the features' pixels {}, at every segment's pixels {}.\n",
        pct(e.single_pair_top1_error),
        e.steps.first().map_or(0, |s| s.judged),
        pct(Some(e.stereo.top1_error)),
        e.stereo.with_gt,
        pct(e.sgbm_bad1),
        pct(e.sgbm_bad1_segments),
    ));
    let c = &e.prediction.confusion;
    out.push_str(&format!(
        "\nPredictions from position {} (disambiguation model, eq. 4) against the real captures, {} ambiguous features:\n\n\
         | | resolved | not resolved |\n|---|---|---|\n| predicted | {} | {} |\n| not predicted | {} | {} |\n\n\
         Right in {}; resolved cases keeping a true top hypothesis: {} of {}. \
         Not seen again (no mixture of the capture associated): {} cases, {} of them features without a true hypothesis; \
         over the {} cases seen again the predictions are right in {}.\n",
        e.reference,
        e.prediction.features.len(),
        c.predicted_and_resolved,
        c.predicted_not_resolved,
        c.not_predicted_resolved,
        c.neither,
        pct(c.agreement()),
        e.prediction.resolved_to_true,
        e.prediction.resolved_to_true + e.prediction.resolved_to_other,
        e.prediction.not_reobserved,
        e.prediction.not_reobserved_without_true,
        e.prediction.reobserved.total(),
        pct(e.prediction.reobserved.agreement()),
    ));
    let p = &e.planning;
    out.push_str(&format!(
        "\nPlanner: {} gaps{}; {} plans observe, {} confirmed by the real capture; of the {} not confirmed, {} have a predicted feature the capture did not see again.\n",
        p.gaps.len(),
        p.band
            .map_or(String::new(), |(a, b)| format!(" on rows {a}–{b}")),
        p.observe,
        p.confirmed,
        p.observe - p.confirmed,
        p.unconfirmed_not_seen_again,
    ));
    if !e.consistency.is_empty() {
        out.push_str("\nSame edges seen from two positions, median of (d_a − d_b)² / (σ_a² + σ_b²) over its value for independent errors (1):");
        for c in &e.consistency {
            out.push_str(&format!(
                " position {}: {} ({} pairs);",
                c.position,
                num(c.ratio),
                c.pairs
            ));
        }
        out.push('\n');
    }
    out.push_str("\nTargets (final map of the reported order):\n\n| target | measured | met |\n|---|---|---|\n");
    for t in targets(e) {
        out.push_str(&format!(
            "| {} | {} | {} |\n",
            t.name,
            t.value,
            match t.met {
                Some(true) => "yes",
                Some(false) => "no",
                None => "–",
            }
        ));
    }
    out
}

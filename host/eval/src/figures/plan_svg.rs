//! A plan on the top view, as in the paper's Fig. 11(b): obstacles, the
//! features' hypotheses (darker = more probable), the next move as a solid
//! arrow, later possible paths dashed, each labelled with the probability
//! of taking it.

use std::path::Path;

use super::svg::TopView;
use glance_planner::{Plan, PlanNode, PlanningProblem};

/// One drawn path: polyline, probability, whether it is the next move.
struct Path2 {
    pts: Vec<[f64; 2]>,
    prob: f64,
    next: bool,
}

fn collect(node: &PlanNode, from: [f64; 2], prob: f64, first: bool, out: &mut Vec<Path2>) {
    match node {
        PlanNode::GoThrough { path, .. } | PlanNode::Detour { path, .. } => {
            let mut pts = path.clone();
            if pts.first() != Some(&from) {
                pts.insert(0, from);
            }
            push(out, pts, prob, first);
        }
        PlanNode::Observe {
            viewpoint,
            path,
            branches,
            ..
        } => {
            // The collision-free move (around obstacles), as planned.
            let pts = if path.len() >= 2 {
                path.clone()
            } else {
                vec![from, *viewpoint]
            };
            push(out, pts, prob, first);
            for b in branches {
                collect(&b.then, *viewpoint, b.path_probability, false, out);
            }
        }
    }
}

fn push(out: &mut Vec<Path2>, pts: Vec<[f64; 2]>, prob: f64, next: bool) {
    let key = |p: &[[f64; 2]]| -> Vec<(i64, i64)> {
        p.iter()
            .map(|q| ((q[0] * 100.0).round() as i64, (q[1] * 100.0).round() as i64))
            .collect()
    };
    let k = key(&pts);
    if let Some(e) = out.iter_mut().find(|e| e.next == next && key(&e.pts) == k) {
        e.prob += prob;
    } else {
        out.push(Path2 { pts, prob, next });
    }
}

/// Render `plan` over `problem`'s top view as an SVG document.
pub fn render(problem: &PlanningProblem, plan: &Plan) -> String {
    let mut xs: Vec<f64> = vec![problem.pose.x, problem.goal.x];
    let mut ys: Vec<f64> = vec![problem.pose.y, problem.goal.y];
    for f in &problem.features {
        for h in &f.hypotheses {
            xs.push(h.position.mean.x);
            ys.push(h.position.mean.y);
        }
    }
    for g in &problem.gaps {
        for p in &g.route {
            xs.push(p.x);
            ys.push(p.y);
        }
    }
    if let glance_planner::Detour::Route(r) = &problem.detour {
        for p in r {
            xs.push(p.x);
            ys.push(p.y);
        }
    }
    let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (x0, x1, y0, y1) = (
        min(&xs) - 1.0,
        max(&xs) + 1.0,
        min(&ys) - 1.0,
        max(&ys) + 1.0,
    );
    let scale = (900.0 / (x1 - x0))
        .min(700.0 / (y1 - y0))
        .clamp(20.0, 200.0);
    let mut v = TopView::new(x0, x1, y0, y1, scale);
    for o in &problem.obstacles {
        let pts: Vec<[f64; 2]> = o
            .vertices
            .iter()
            .map(|q| [q.x.clamp(x0, x1), q.y.clamp(y0, y1)])
            .collect();
        v.polygon(&pts, "#cccccc", "#777777");
    }
    for f in &problem.features {
        for h in &f.hypotheses {
            let shade = (200.0 * (1.0 - h.weight)) as u8;
            v.dot(
                h.position.mean.x,
                h.position.mean.y,
                4.0,
                &format!("#{shade:02x}{shade:02x}{shade:02x}"),
            );
        }
        if let Some(b) = f.best() {
            v.text(
                b.position.mean.x + 0.05,
                b.position.mean.y - 0.25,
                12.0,
                &format!("f{}", f.id),
            );
        }
    }
    v.dot(problem.pose.x, problem.pose.y, 6.0, "#008800");
    v.text(problem.pose.x + 0.1, problem.pose.y - 0.2, 13.0, "start");
    v.dot(problem.goal.x, problem.goal.y, 6.0, "#aa0000");
    v.text(problem.goal.x + 0.1, problem.goal.y + 0.1, 13.0, "goal");
    let mut paths = Vec::new();
    collect(
        &plan.root,
        [problem.pose.x, problem.pose.y],
        1.0,
        true,
        &mut paths,
    );
    for p in &paths {
        let len: f64 = p
            .pts
            .windows(2)
            .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
            .sum();
        if p.prob < 0.01 || len < 1e-6 {
            continue;
        }
        if p.next {
            v.polyline(&p.pts, "#0044cc", 3.0, "");
        } else {
            v.polyline(&p.pts, "#333333", 1.5, "6,4");
        }
        if let Some(q) = p.pts.get(1) {
            let a = p.pts[0];
            v.text(
                (a[0] + q[0]) / 2.0 + 0.05,
                (a[1] + q[1]) / 2.0,
                12.0,
                &format!("{:.2}", p.prob),
            );
        }
    }
    v.text_px(
        10.0,
        (y1 - y0) * scale + 20.0,
        13.0,
        &format!(
            "plan: expected {:.2} s{}; solid: next move, dashed: possible later paths (probabilities)",
            plan.expected_cost,
            if plan.proven_optimal { " (optimal)" } else { " (not proven optimal)" }
        ),
    );
    v.finish()
}

/// Write `plan` over `problem`'s top view as SVG to `out`.
pub fn write(problem: &PlanningProblem, plan: &Plan, out: &Path) -> Result<(), String> {
    std::fs::write(out, render(problem, plan))
        .map_err(|e| format!("cannot write {}: {e}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glance_planner::scene::Scene;
    use glance_planner::{plan, PlannerOptions};

    #[test]
    fn plan_svg_draws_next_move_solid_and_later_paths_dashed() {
        let p = Scene::from_toml_str(include_str!("../../../scenes/undecided.toml"))
            .unwrap()
            .problem()
            .unwrap();
        let r = plan(&p, &PlannerOptions::default());
        let svg = render(&p, &r);
        assert!(svg.contains("stroke=\"#0044cc\""), "no next move");
        assert!(svg.contains("stroke-dasharray"), "no later paths");
        assert!(
            svg.contains("0.88") || svg.contains("0.87"),
            "no probabilities"
        );
    }
}

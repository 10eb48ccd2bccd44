//! The demo's figures (SVG, top view, world frame, 1 m = 50 px) and the
//! left camera image at the start (PNG):
//!
//! - `camera-left.png`: what the left camera sees at the start;
//! - `mixtures.svg`: the first observation's mixtures, each hypothesis a 2σ
//!   ellipse whose opacity is its weight (a Fig. 5 analogue);
//! - `plan-N.svg`: the map the N-th plan was made from (every hypothesis),
//!   the gaps' routes, and the plan's next move;
//! - `lower-bound.svg`: the lower bound of every candidate viewpoint of the
//!   first plan (best target gap), coloured where it is below the incumbent
//!   (a Fig. 9 analogue; grey: pruned outright);
//! - `path.svg`: the realised path.

use std::fmt::Write as _;
use std::path::Path;

use glance_model::gauss::Gaussian2;
use glance_planner::{first_look_bounds, MinimalObservability, PlanNode};
use glance_sim::demo::{DemoScene, FigureLog};
use glance_sim::StereoCamera;

const SCALE: f64 = 50.0;
const X0: f64 = -4.6;
const X1: f64 = 2.6;
const Y0: f64 = -1.2;
const Y1: f64 = 12.6;

fn px(x: f64, y: f64) -> (f64, f64) {
    ((x - X0) * SCALE, (Y1 - y) * SCALE)
}

/// An SVG `points` list of floor points (m) in figure pixels.
fn points(pts: &[[f64; 2]]) -> String {
    let p: Vec<String> = pts
        .iter()
        .map(|v| {
            let (a, b) = px(v[0], v[1]);
            format!("{a:.1},{b:.1}")
        })
        .collect();
    p.join(" ")
}

struct Svg {
    body: String,
}

impl Svg {
    fn new(scene: &DemoScene, title: &str) -> Self {
        let mut s = Svg {
            body: String::new(),
        };
        for p in &scene.world.prisms {
            let _ = writeln!(
                s.body,
                r##"<polygon points="{}" fill="#bbb" stroke="#555" stroke-width="1"/>"##,
                points(&p.footprint)
            );
        }
        let (gx, gy) = px(scene.goal[0], scene.goal[1]);
        let _ = writeln!(
            s.body,
            r##"<circle cx="{gx:.1}" cy="{gy:.1}" r="6" fill="none" stroke="#080" stroke-width="2"/><text x="{:.1}" y="{:.1}" font-size="12" fill="#080">goal</text>"##,
            gx + 8.0,
            gy + 4.0
        );
        let (sx, sy) = px(scene.robot.start[0], scene.robot.start[1]);
        let _ = writeln!(
            s.body,
            r##"<circle cx="{sx:.1}" cy="{sy:.1}" r="{:.1}" fill="none" stroke="#008" stroke-width="1.5"/>"##,
            scene.robot.width / 2.0 * SCALE
        );
        let _ = writeln!(
            s.body,
            r##"<text x="8" y="18" font-size="14" font-family="sans-serif">{}</text>"##,
            escape(title)
        );
        s
    }

    fn ellipse(&mut self, g: &Gaussian2, opacity: f64, colour: &str) {
        let (a, b, c) = (g.cov[(0, 0)], g.cov[(0, 1)], g.cov[(1, 1)]);
        let mid = (a + c) / 2.0;
        let r = (((a - c) / 2.0).powi(2) + b * b).sqrt();
        let (l1, l2) = ((mid + r).max(0.0), (mid - r).max(0.0));
        let angle = 0.5 * (2.0 * b).atan2(a - c);
        let (cx, cy) = px(g.mean.x, g.mean.y);
        let (rx, ry) = (
            (2.0 * l1.sqrt() * SCALE).max(1.0),
            (2.0 * l2.sqrt() * SCALE).max(1.0),
        );
        if !(cx.is_finite() && cy.is_finite() && rx.is_finite() && ry.is_finite()) {
            return;
        }
        let _ = writeln!(
            self.body,
            r##"<ellipse cx="{cx:.1}" cy="{cy:.1}" rx="{rx:.1}" ry="{ry:.1}" transform="rotate({:.1} {cx:.1} {cy:.1})" fill="{colour}" fill-opacity="{:.2}" stroke="{colour}" stroke-opacity="{:.2}" stroke-width="0.8"/>"##,
            -angle.to_degrees(),
            (0.6 * opacity).clamp(0.05, 0.6),
            opacity.clamp(0.2, 1.0)
        );
    }

    fn polyline(&mut self, pts: &[[f64; 2]], colour: &str, width: f64, dash: bool) {
        let _ = writeln!(
            self.body,
            r##"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="{width}"{}/>"##,
            points(pts),
            if dash {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            }
        );
    }

    fn text(&mut self, x: f64, y: f64, t: &str) {
        let _ = writeln!(
            self.body,
            r##"<text x="{x:.1}" y="{y:.1}" font-size="12" font-family="sans-serif">{}</text>"##,
            escape(t)
        );
    }

    fn save(&self, path: &Path) -> Result<(), String> {
        let (w, h) = ((X1 - X0) * SCALE, (Y1 - Y0) * SCALE);
        let doc = format!(
            r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}"><rect width="100%" height="100%" fill="white"/>
{}</svg>
"##,
            self.body
        );
        std::fs::write(path, doc).map_err(|e| format!("{}: {e}", path.display()))
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Write every figure into `dir` (created if needed).
pub fn write_all(dir: &Path, scene: &DemoScene, log: &FigureLog) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    // A previous run's later plans would read as this run's.
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name();
            let name = name.to_string_lossy();
            let n = name
                .strip_prefix("plan-")
                .and_then(|r| r.strip_suffix(".svg"))
                .and_then(|k| k.parse::<usize>().ok());
            if n.is_some_and(|k| k > log.plans.len()) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    camera_png(dir, scene)?;

    let mut s = Svg::new(scene, "first observation: mixtures (2σ, opacity = weight)");
    for m in &log.first_mixtures {
        for (w, g) in m {
            s.ellipse(g, *w, if m.len() > 1 { "#c30" } else { "#03c" });
        }
    }
    s.save(&dir.join("mixtures.svg"))?;

    for (i, (problem, plan, map)) in log.plans.iter().enumerate() {
        let mut s = Svg::new(
            scene,
            &format!(
                "plan {}: expected {:.1} s ({})",
                i + 1,
                plan.expected_cost,
                action_name(&plan.root)
            ),
        );
        for f in map.features() {
            for h in &f.hypotheses {
                s.ellipse(&h.position, h.weight, "#03c");
            }
        }
        for g in &problem.gaps {
            let mut pts = vec![[problem.pose.x, problem.pose.y]];
            pts.extend(g.route.iter().map(|p| [p.x, p.y]));
            s.polyline(&pts, "#999", 1.0, true);
        }
        match &plan.root {
            PlanNode::GoThrough { path, .. } | PlanNode::Detour { path, .. } => {
                s.polyline(path, "#080", 2.5, false)
            }
            PlanNode::Observe { viewpoint, .. } => {
                s.polyline(
                    &[[problem.pose.x, problem.pose.y], *viewpoint],
                    "#c60",
                    2.5,
                    false,
                );
                let (x, y) = px(viewpoint[0], viewpoint[1]);
                s.text(x + 6.0, y, "observe here");
            }
        }
        s.save(&dir.join(format!("plan-{}.svg", i + 1)))?;
    }

    if let Some((problem, plan, _)) = log.plans.first() {
        lower_bound_map(dir, scene, problem, plan.initial_incumbent)?;
    }

    let mut s = Svg::new(scene, "realised path");
    s.polyline(&log.trail, "#008", 2.5, false);
    s.save(&dir.join("path.svg"))?;
    Ok(())
}

fn action_name(n: &PlanNode) -> String {
    match n {
        PlanNode::GoThrough { name, .. } => format!("go through {name}"),
        PlanNode::Detour { .. } => "detour".into(),
        PlanNode::Observe { name, .. } => format!("observe {name}"),
    }
}

fn lower_bound_map(
    dir: &Path,
    scene: &DemoScene,
    problem: &glance_planner::PlanningProblem,
    incumbent: f64,
) -> Result<(), String> {
    let bounds = first_look_bounds(problem, &MinimalObservability::for_problem(problem));
    let lo = bounds.iter().map(|(_, b)| *b).fold(f64::INFINITY, f64::min);
    let mut s = Svg::new(
        scene,
        &format!(
            "lower bounds of first observation points (incumbent {incumbent:.1} s, best {lo:.1} s)"
        ),
    );
    for (p, b) in &bounds {
        let (x, y) = px(p[0], p[1]);
        let fill = if b.is_finite() && *b < incumbent {
            let t = ((b - lo) / (incumbent - lo).max(1e-9)).clamp(0.0, 1.0);
            let r = (255.0 * t) as u8;
            let g = (255.0 * (1.0 - t)) as u8;
            format!("rgb({r},{g},60)")
        } else {
            "#ddd".into()
        };
        let _ = writeln!(
            s.body,
            r##"<rect x="{:.1}" y="{:.1}" width="8" height="8" fill="{fill}"><title>{b:.2} s</title></rect>"##,
            x - 4.0,
            y - 4.0
        );
    }
    s.save(&dir.join("lower-bound.svg"))
}

fn camera_png(dir: &Path, scene: &DemoScene) -> Result<(), String> {
    let cam = StereoCamera::new(glance_model::rig::Rig::default(), 2.0);
    let frame = cam.render(&scene.world, &scene.start_pose(), 1);
    let path = dir.join("camera-left.png");
    let file = std::fs::File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut enc = png::Encoder::new(
        std::io::BufWriter::new(file),
        frame.width as u32,
        frame.height as u32,
    );
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(|e| e.to_string())?;
    wr.write_image_data(&frame.left).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_previous_runs_later_plans_are_removed() {
        let dir = std::env::temp_dir().join(format!("glance-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("plan-3.svg"), "stale").unwrap();
        std::fs::write(dir.join("notes.txt"), "kept").unwrap();
        let scene = DemoScene::builtin().unwrap();
        write_all(&dir, &scene, &FigureLog::default()).unwrap();
        assert!(!dir.join("plan-3.svg").exists());
        assert!(dir.join("notes.txt").exists());
        assert!(dir.join("camera-left.png").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

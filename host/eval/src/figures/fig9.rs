//! Paper Fig. 9: the lower bound of every candidate observation point that is
//! below the incumbent (the detour's cost), for the robot at (−2.5, 0) and
//! the features at (−0.4, 5.0) and (0.4, 5.0) (scene `host/scenes/fig9.toml`).

use std::path::Path;

use super::svg::{heat, TopView};
use glance_planner::root_lower_bounds;
use glance_planner::scene::Scene;

/// The Fig. 9 scene, embedded.
pub const SCENE: &str = include_str!("../../../scenes/fig9.toml");

/// Render Fig. 9 as an SVG document.
pub fn render() -> Result<String, String> {
    let scene = Scene::from_toml_str(SCENE).map_err(|e| e.to_string())?;
    let problem = scene.problem().map_err(|e| e.to_string())?;
    let (incumbent, bounds) = root_lower_bounds(&problem);
    let below: Vec<f64> = bounds
        .iter()
        .filter_map(|(_, b)| b.filter(|b| *b < incumbent))
        .collect();
    let lo = below.iter().copied().fold(f64::INFINITY, f64::min);
    let mut v = TopView::new(-4.0, 4.0, -0.8, 7.0, 80.0);
    let spacing = scene.viewpoints.spacing;
    for (p, b) in &bounds {
        match b {
            Some(b) if *b < incumbent => {
                let t = if incumbent > lo {
                    (b - lo) / (incumbent - lo)
                } else {
                    0.0
                };
                v.cell(p[0], p[1], spacing, spacing, &heat(t));
            }
            _ => v.cell(p[0], p[1], spacing, spacing, "#eeeeee"),
        }
    }
    for o in &problem.obstacles {
        let pts: Vec<[f64; 2]> = o.vertices.iter().map(|q| [q.x, q.y]).collect();
        v.polygon(&pts, "#999999", "#555555");
    }
    for f in &problem.features {
        for h in &f.hypotheses {
            v.dot(h.position.mean.x, h.position.mean.y, 5.0, "#000000");
        }
    }
    v.dot(problem.pose.x, problem.pose.y, 6.0, "#008800");
    v.text(
        problem.pose.x + 0.1,
        problem.pose.y + 0.1,
        14.0,
        "robot (-2.5, 0)",
    );
    v.text(-1.6, 5.25, 14.0, "(-0.4, 5.0)");
    v.text(0.45, 5.25, 14.0, "(0.4, 5.0)");
    v.text_px(
        10.0,
        7.8 * 80.0 + 20.0,
        14.0,
        &format!(
            "Fig. 9: lower bound of each candidate viewpoint below the incumbent (detour {incumbent:.1} s)"
        ),
    );
    v.text_px(
        10.0,
        7.8 * 80.0 + 38.0,
        14.0,
        &format!(
            "blue {lo:.1} s to red {incumbent:.1} s; grey: pruned ({} of {} below)",
            below.len(),
            bounds.len()
        ),
    );
    Ok(v.finish())
}

/// Write Fig. 9 as SVG to `out`.
pub fn write(out: &Path) -> Result<(), String> {
    super::svg::write_svg(out, &render()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fig9_has_bounds_below_and_above_the_incumbent() {
        let problem = Scene::from_toml_str(SCENE).unwrap().problem().unwrap();
        let (incumbent, bounds) = root_lower_bounds(&problem);
        let below = bounds
            .iter()
            .filter(|(_, b)| b.is_some_and(|b| b < incumbent))
            .count();
        assert!(below > 10, "{below}");
        assert!(below < bounds.len(), "nothing pruned");
        let svg = render().unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("<rect"));
    }
}

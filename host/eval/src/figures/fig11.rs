//! Paper Fig. 11(a): the search area of each ambiguous feature of the
//! fig11 scene (`host/scenes/fig11.toml`) — the candidate viewpoints from
//! which a look resolves its ambiguity (model.md §5), one colour per
//! feature (each viewpoint's cell is split into one stripe per feature),
//! with the obstacles, every hypothesis of every feature and the start.

use std::path::Path;

use super::svg::TopView;
use glance_planner::scene::Scene;
use glance_planner::search_areas;

/// The Fig. 11 scene, embedded.
pub const SCENE: &str = include_str!("../../../scenes/fig11.toml");

/// Stripe colours, one per ambiguous feature.
const COLOURS: [&str; 4] = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd"];

/// Render Fig. 11(a) as an SVG document.
pub fn render() -> Result<String, String> {
    let scene = Scene::from_toml_str(SCENE).map_err(|e| e.to_string())?;
    let problem = scene.problem().map_err(|e| e.to_string())?;
    let areas = search_areas(&problem);
    let mut v = TopView::new(-5.5, 5.0, -0.8, 9.0, 60.0);
    let s = scene.viewpoints.spacing;
    for p in &problem.viewpoints {
        v.cell(p.x, p.y, s, s, "#eeeeee");
    }
    let k = areas.len().max(1) as f64;
    for (i, (_, area)) in areas.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        for p in area {
            // Stripe i of the cell centred on the viewpoint.
            let x = p[0] - s / 2.0 + s * (i as f64 + 0.5) / k;
            v.cell(x, p[1], s / k, s, colour);
        }
    }
    for o in &problem.obstacles {
        let pts: Vec<[f64; 2]> = o.vertices.iter().map(|q| [q.x, q.y]).collect();
        v.polygon(&pts, "#999999", "#555555");
    }
    let names = ["A", "B", "C", "D"];
    for f in &problem.features {
        for h in &f.hypotheses {
            v.dot(h.position.mean.x, h.position.mean.y, 4.0, "#000000");
        }
        let m = f.hypotheses[0].position.mean;
        let name = names.get(f.id as usize - 1).copied().unwrap_or("?");
        v.text(m.x + 0.05, m.y - 0.25, 14.0, name);
    }
    v.dot(problem.pose.x, problem.pose.y, 6.0, "#008800");
    v.text(problem.pose.x + 0.1, problem.pose.y - 0.1, 14.0, "start");
    v.text_px(
        10.0,
        18.0,
        14.0,
        "Fig. 11(a): the search area of each ambiguous feature (where a look resolves it)",
    );
    for (i, (id, area)) in areas.iter().enumerate() {
        let name = names.get(*id as usize - 1).copied().unwrap_or("?");
        let line = format!(
            "{name}: {} ({} of {} viewpoints)",
            ["red", "blue", "green", "purple"][i % 4],
            area.len(),
            problem.viewpoints.len()
        );
        v.text_px(10.0, 36.0 + 18.0 * i as f64, 14.0, &line);
    }
    Ok(v.finish())
}

/// Write Fig. 11(a) as SVG to `out`.
pub fn write(out: &Path) -> Result<(), String> {
    super::svg::write_svg(out, &render()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_ambiguous_feature_has_a_search_area_smaller_than_the_lattice() {
        let problem = Scene::from_toml_str(SCENE).unwrap().problem().unwrap();
        let areas = search_areas(&problem);
        assert_eq!(areas.len(), 3, "A, B and C are ambiguous");
        for (id, area) in &areas {
            assert!(!area.is_empty(), "feature {id}: nowhere resolves it");
            assert!(
                area.len() < problem.viewpoints.len(),
                "feature {id}: every viewpoint resolves it"
            );
        }
        // The areas differ: each feature's false match lies elsewhere.
        assert!(areas[0].1 != areas[2].1);
        let svg = render().unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("#d62728"));
    }
}

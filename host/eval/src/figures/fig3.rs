//! Paper Fig. 3: the variance `σ_d²` of the distance between two features at
//! `(−0.4, 0)` and `(0.4, 0)` (eqs. 2–3), predicted by the quantization model
//! for every viewpoint of a grid in front of them (model.md §7).
//!
//! Each viewpoint looks at the midpoint `(0, 0)` with the default [`Rig`];
//! both features are vertical segments from the floor to [`SEGMENT_TOP`].
//! Viewpoints that do not see both features (field of view, disparity range)
//! are left blank. Colour is `log₁₀ σ_d²` (m²) with iso-lines every half
//! decade: the variance grows with distance and is smallest when the pair is
//! seen face-on, largest when seen along the line joining them.

use std::path::Path;

use nalgebra::Vector2;
use plotters::prelude::*;

use super::raster::{self, contour, fill_cells, viridis, Grid};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::visibility::is_visible;
use glance_model::width::predicted_obs_var;

/// The two features of the figure (world frame, metres).
pub const FEATURES: [(f64, f64); 2] = [(-0.4, 0.0), (0.4, 0.0)];

/// Height of the features' tops above the floor (m); bottoms are at 0.
pub const SEGMENT_TOP: f64 = 1.5;

/// `σ_d²` (m²) of the distance between [`FEATURES`] seen from a viewpoint at
/// `position` (world, m) looking at their midpoint; `None` when the rig does
/// not see both.
pub fn sigma_d2(rig: &Rig, position: &Vector2<f64>) -> Option<f64> {
    let a = Vector2::new(FEATURES[0].0, FEATURES[0].1);
    let b = Vector2::new(FEATURES[1].0, FEATURES[1].1);
    let pose = Pose::looking_at(*position, (a + b) / 2.0);
    if !is_visible(rig, &pose, &a, &[]) || !is_visible(rig, &pose, &b, &[]) {
        return None;
    }
    predicted_obs_var(rig, &pose, &a, &b, 0.0, SEGMENT_TOP)
}

/// Write Fig. 3 as SVG to `out`.
pub fn write(out: &Path) -> Result<(), String> {
    let rig = Rig::default();
    let grid = Grid {
        x0: -4.0,
        y0: -6.0,
        h: 0.05,
        nx: 160,
        ny: 116,
    };
    let vals: Vec<f64> = (0..grid.ny)
        .flat_map(|j| (0..grid.nx).map(move |i| (i, j)))
        .map(|(i, j)| {
            let (x, y) = grid.centre(i, j);
            sigma_d2(&rig, &Vector2::new(x, y))
                .filter(|v| *v > 0.0)
                .map_or(f64::NAN, f64::log10)
        })
        .collect();
    let at = |i: usize, j: usize| vals[j * grid.nx + i];
    let finite = vals.iter().copied().filter(|v| v.is_finite());
    let lo = finite.clone().fold(f64::INFINITY, f64::min).floor();
    let hi = finite.fold(f64::NEG_INFINITY, f64::max).ceil();
    if !hi.is_finite() || !lo.is_finite() || hi <= lo {
        return Err("figure 3: no viewpoint sees both features".into());
    }

    let root = SVGBackend::new(out, (900, 720)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (left, right) = root.split_horizontally(780);
    let x1 = grid.x0 + grid.nx as f64 * grid.h;
    let y1 = grid.y0 + grid.ny as f64 * grid.h + 0.6;
    let mut chart = raster::floor_chart(
        &left,
        "Fig. 3: variance of the distance between features at (-0.4, 0) and (0.4, 0)",
        grid.x0..x1,
        grid.y0..y1,
        ("viewpoint x (m)", "viewpoint y (m)"),
    )?;
    let scale = |v: f64| (v - lo) / (hi - lo);
    fill_cells(&mut chart, &grid, |i, j| {
        let v = at(i, j);
        v.is_finite().then(|| viridis(scale(v), 48))
    })?;
    let mut level = lo + 0.5;
    while level < hi {
        let whole = (level - level.round()).abs() < 1e-9;
        let style = if whole {
            BLACK.stroke_width(2)
        } else {
            BLACK.mix(0.6).stroke_width(1)
        };
        let segs = contour(&grid, &at, level);
        chart
            .draw_series(
                segs.into_iter()
                    .map(|s| PathElement::new(s.to_vec(), style)),
            )
            .map_err(|e| e.to_string())?;
        level += 0.5;
    }
    chart
        .draw_series(FEATURES.iter().map(|&p| Circle::new(p, 5, RED.filled())))
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(FEATURES.iter().map(|&(x, y)| {
            Text::new(
                format!("({x}, {y})"),
                (x - 0.35, y + 0.45),
                ("sans-serif", 13).into_font(),
            )
        }))
        .map_err(|e| e.to_string())?;

    // Colour bar: log10 σ_d² in m².
    let mut bar = ChartBuilder::on(&right)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(10)
        .y_label_area_size(50)
        .caption("log10 σ_d² (m²)", ("sans-serif", 12))
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(|e| e.to_string())?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(((hi - lo) as usize + 1).min(12))
        .draw()
        .map_err(|e| e.to_string())?;
    let n = 96;
    bar.draw_series((0..n).map(|k| {
        let a = lo + (hi - lo) * k as f64 / n as f64;
        // Overlap the next band (drawn after) so no seam shows.
        let b = lo + (hi - lo) * (k as f64 + 1.5).min(n as f64) / n as f64;
        Rectangle::new([(0.0, a), (1.0, b)], viridis(scale(a), 48).filled())
    }))
    .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variance_grows_with_range() {
        let rig = Rig::default();
        let mut last = 0.0;
        for r in [1.5, 2.0, 3.0, 4.0, 6.0, 9.0] {
            let v = sigma_d2(&rig, &Vector2::new(0.0, -r)).unwrap();
            assert!(v > last, "range {r}: {v} <= {last}");
            last = v;
        }
        // Oblique too.
        let a = sigma_d2(&rig, &Vector2::new(-2.0, -2.0)).unwrap();
        let b = sigma_d2(&rig, &Vector2::new(-3.0, -3.0)).unwrap();
        assert!(b > a);
    }

    #[test]
    fn variance_depends_on_viewing_direction() {
        // At the same range from the midpoint, face-on < 45° < 70° off the
        // normal: seen obliquely the distance is measured more along depth.
        let rig = Rig::default();
        let at = |deg: f64| {
            let a = deg.to_radians();
            sigma_d2(&rig, &Vector2::new(-3.0 * a.sin(), -3.0 * a.cos())).unwrap()
        };
        let (v0, v45, v70) = (at(0.0), at(45.0), at(70.0));
        assert!(v0 < v45 && v45 < v70, "{v0} {v45} {v70}");
        assert!(v70 > 5.0 * v0);
        // Mirror symmetry about x = 0.
        assert!((at(30.0) - at(-30.0)).abs() <= 1e-9 * at(30.0));
    }

    #[test]
    fn unseen_viewpoints_are_blank() {
        let rig = Rig::default();
        // Too close to see both (outside the field of view), too far for the
        // disparity range.
        assert!(sigma_d2(&rig, &Vector2::new(0.0, -0.3)).is_none());
        assert!(sigma_d2(&rig, &Vector2::new(0.0, -1.2 * rig.max_range())).is_none());
    }

    #[test]
    fn writes_an_svg() {
        let dir = std::env::temp_dir().join(format!("glance-fig3-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("fig3.svg");
        write(&out).unwrap();
        let s = std::fs::read_to_string(&out).unwrap();
        assert!(s.starts_with("<svg"));
        assert!(
            s.contains("<polyline") || s.contains("<path"),
            "iso-lines drawn"
        );
        assert!(s.len() < 3_000_000, "{} bytes", s.len());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

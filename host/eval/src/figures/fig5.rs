//! Paper Fig. 5: the mixtures of three ambiguous vertical segments, drawn as
//! probability density on the floor (darker = more probable) (model.md §7).
//!
//! The scene stands in for the paper's bookshelf (its Fig. 4): the rig at the
//! origin looks along `+y` at three segments `A`, `B`, `C` about 3 m away,
//! each 0.3 m long (rows 0.6–0.9 m above the floor). Each left segment has
//! its true match and one or two false matches with other right segments;
//! every hypothesis's covariance comes from the quantization model
//! ([`DisambiguationModel::true_match`] / [`DisambiguationModel::false_match`]),
//! so false matches lie on the ray from the left or right optical centre
//! through the true position, nearer (larger disparity) or farther.
//!
//! The density is shown convolved with an isotropic Gaussian of half a cell
//! (2.5 mm) so that the thin ellipses survive rasterisation, and mapped as
//! `(p / p_max)^0.3` to grey so that the broad false hypotheses stay visible
//! next to the sharp true ones.

use std::path::Path;

use nalgebra::{Matrix2, Vector2};
use plotters::prelude::*;

use super::raster::{self, fill_cells, grey, Grid};
use glance_model::disambiguation::DisambiguationModel;
use glance_model::gauss::{Feature, Gaussian2, Hypothesis};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::visibility::optical_centres;

/// The viewpoint of the figure: the origin, looking along `+y`.
pub fn viewpoint() -> Pose {
    Pose::new(0.0, 0.0, core::f64::consts::FRAC_PI_2)
}

/// One segment of the figure: name, true position (m), its false matches
/// `(on the left ray?, disparity offset px, weight)`, the true weight.
type Spec<'a> = (&'a str, (f64, f64), &'a [(bool, f64, f64)], f64);

/// The three ambiguous features of the figure, world frame, each with its
/// hypotheses' labels (`A`, `A'`, …). The first hypothesis of each is the
/// true one.
pub fn features() -> Vec<(Feature, Vec<String>)> {
    let mut model = DisambiguationModel::new(Rig::default());
    model.z_bottom = 0.6;
    model.z_top = 0.9;
    let pose = viewpoint();
    // (name, true position, [(left ray?, disparity offset px, weight)], true weight)
    let spec: [Spec; 3] = [
        ("A", (-0.55, 2.6), &[(true, 6.0, 0.35)], 0.65),
        (
            "B",
            (0.05, 3.1),
            &[(false, -2.5, 0.3), (true, 9.0, 0.15)],
            0.55,
        ),
        ("C", (0.6, 2.8), &[(false, 5.0, 0.45)], 0.55),
    ];
    let mut out = Vec::new();
    for (id, (name, t, falses, wt)) in spec.into_iter().enumerate() {
        let t = Vector2::new(t.0, t.1);
        let Some(tg) = model.true_match(&pose, &t) else {
            continue;
        };
        let Some((ul, ur)) = model.rig.project(&pose.world_to_camera(&t)) else {
            continue;
        };
        let mut hs = vec![Hypothesis {
            weight: wt,
            position: tg,
        }];
        let mut labels = vec![name.to_string()];
        for (k, &(left, dd, w)) in falses.iter().enumerate() {
            if let Some(g) = model.false_match(&pose, &t, left, ul - ur + dd) {
                hs.push(Hypothesis {
                    weight: w,
                    position: g,
                });
                labels.push(format!("{name}{}", "'".repeat(k + 1)));
            }
        }
        let mut f = Feature {
            id: id as u32,
            hypotheses: hs,
            p_none: 0.0,
        };
        f.normalize();
        out.push((f, labels));
    }
    out
}

/// Points of the `k`-sigma ellipse of `g` (world, m), closed.
pub fn ellipse(g: &Gaussian2, k: f64, n: usize) -> Vec<(f64, f64)> {
    let e = nalgebra::SymmetricEigen::new(g.cov);
    let (a, b) = (
        e.eigenvalues[0].max(0.0).sqrt(),
        e.eigenvalues[1].max(0.0).sqrt(),
    );
    let (u, v) = (e.eigenvectors.column(0), e.eigenvectors.column(1));
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64 * core::f64::consts::TAU;
            let p = g.mean + u * (k * a * t.cos()) + v * (k * b * t.sin());
            (p.x, p.y)
        })
        .collect()
}

/// Write Fig. 5 as SVG to `out`.
pub fn write(out: &Path) -> Result<(), String> {
    let feats = features();
    let grid = Grid {
        x0: -1.0,
        y0: 1.6,
        h: 0.004,
        nx: 500,
        ny: 600,
    };
    // Display blur: half a cell.
    let blur = Matrix2::identity() * (grid.h * 0.5).powi(2);
    let blurred: Vec<(f64, Gaussian2)> = feats
        .iter()
        .flat_map(|(f, _)| f.hypotheses.iter())
        .map(|h| {
            (
                h.weight,
                Gaussian2::new(h.position.mean, h.position.cov + blur),
            )
        })
        .collect();
    let dens: Vec<f64> = (0..grid.ny)
        .flat_map(|j| (0..grid.nx).map(move |i| (i, j)))
        .map(|(i, j)| {
            let (x, y) = grid.centre(i, j);
            let p = Vector2::new(x, y);
            blurred.iter().map(|(w, g)| w * g.pdf(&p)).sum()
        })
        .collect();
    let pmax = dens.iter().copied().fold(0.0, f64::max);
    if pmax.is_nan() || pmax <= 0.0 {
        return Err("figure 5: empty density".into());
    }

    let root = SVGBackend::new(out, (640, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let x1 = grid.x0 + grid.nx as f64 * grid.h;
    let y1 = grid.y0 + grid.ny as f64 * grid.h;
    let mut chart = raster::floor_chart(
        &root,
        "Fig. 5: three ambiguous vertical segments (rig at the origin, looking +y)",
        grid.x0..x1,
        grid.y0..y1,
        ("x (m)", "y (m)"),
    )?;

    // Sight rays from the optical centres through the true positions.
    let rig = Rig::default();
    let (l, r) = optical_centres(&rig, &viewpoint());
    let ray_style = BLUE.mix(0.25).stroke_width(1);
    for (f, _) in &feats {
        let t = f.hypotheses[0].position.mean;
        for c in [l, r] {
            // Clip the ray to the plotted band of y ourselves (plotters
            // clamps coordinates instead of clipping lines).
            let at_y = |y: f64| c + (t - c) * ((y - c.y) / (t.y - c.y));
            let (near, far) = (at_y(grid.y0), at_y(grid.y0 + grid.ny as f64 * grid.h));
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(near.x, near.y), (far.x, far.y)],
                    ray_style,
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    fill_cells(&mut chart, &grid, |i, j| {
        let t = (dens[j * grid.nx + i] / pmax).powf(0.3);
        (t > 0.03).then(|| grey(t, 24))
    })?;
    // 3σ ellipses of every hypothesis.
    for (f, _) in &feats {
        for h in &f.hypotheses {
            let pts = ellipse(&h.position, 3.0, 72);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    pts,
                    RED.mix(0.7).stroke_width(1),
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    for (f, labels) in &feats {
        for (h, name) in f.hypotheses.iter().zip(labels) {
            let m = h.position.mean;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{name} {:.2}", h.weight),
                    (m.x + 0.04, m.y + 0.03),
                    ("sans-serif", 13).into_font().color(&RED),
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_ambiguous_features_on_their_rays() {
        let feats = features();
        assert_eq!(feats.len(), 3);
        let (l, r) = optical_centres(&Rig::default(), &viewpoint());
        for (f, labels) in &feats {
            assert!(f.is_ambiguous());
            assert_eq!(labels.len(), f.hypotheses.len());
            let s: f64 = f.hypotheses.iter().map(|h| h.weight).sum();
            assert!((s - 1.0).abs() < 1e-12);
            let t = f.hypotheses[0].position.mean;
            for h in &f.hypotheses[1..] {
                let p = h.position.mean;
                let on = |c: Vector2<f64>| {
                    let (a, b) = (t - c, p - c);
                    (a.x * b.y - a.y * b.x).abs() < 1e-9
                };
                assert!(on(l) || on(r), "false match on a sight ray");
                assert!((p - t).norm() > 0.1);
                assert!(h.position.is_spd());
                // A false match is less certain in depth the farther it is.
                let depth = |g: &Gaussian2| g.cov.trace();
                if p.y > t.y {
                    assert!(depth(&h.position) > depth(&f.hypotheses[0].position));
                }
            }
        }
    }

    #[test]
    fn ellipse_is_at_k_sigma() {
        let g = Gaussian2::new(Vector2::new(1.0, 2.0), Matrix2::new(0.04, 0.01, 0.01, 0.02));
        let inv = g.cov.try_inverse().unwrap();
        for (x, y) in ellipse(&g, 3.0, 16) {
            let d = Vector2::new(x, y) - g.mean;
            assert!(((d.transpose() * inv * d)[(0, 0)] - 9.0).abs() < 1e-9);
        }
    }

    #[test]
    fn writes_an_svg() {
        let dir = std::env::temp_dir().join(format!("glance-fig5-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("fig5.svg");
        write(&out).unwrap();
        let s = std::fs::read_to_string(&out).unwrap();
        assert!(s.starts_with("<svg"));
        assert!(s.contains("B&apos;&apos;"), "labels drawn");
        assert!(s.len() < 5_000_000, "{} bytes", s.len());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

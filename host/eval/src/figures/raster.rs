//! Helpers for raster-like figures drawn as SVG: grids of coloured cells
//! (runs of equal colour merged into one rectangle, so files stay small),
//! colour maps, and iso-lines by marching squares.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// A chart in world metres.
pub type Chart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A regular grid of cell centres: `x0 + (i + ½) h`, `y0 + (j + ½) h`.
#[derive(Clone, Copy, Debug)]
pub struct Grid {
    /// Left edge, metres.
    pub x0: f64,
    /// Bottom edge, metres.
    pub y0: f64,
    /// Cell size, metres.
    pub h: f64,
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
}

impl Grid {
    /// The centre of cell `(i, j)`.
    pub fn centre(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.x0 + (i as f64 + 0.5) * self.h,
            self.y0 + (j as f64 + 0.5) * self.h,
        )
    }
}

/// A top-view chart in world metres on `area`: caption, axis labels, no
/// mesh. The common frame of the floor figures (Fig. 3, Fig. 5).
pub fn floor_chart<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    (x_desc, y_desc): (&str, &str),
) -> Result<Chart<'a, 'b>, String> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 17))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// Fill the cells of `grid` with `color(i, j)` (`None` leaves the cell
/// blank), merging horizontal runs of equal colour.
pub fn fill_cells(
    chart: &mut Chart<'_, '_>,
    grid: &Grid,
    color: impl Fn(usize, usize) -> Option<RGBColor>,
) -> Result<(), String> {
    for j in 0..grid.ny {
        let mut i = 0;
        while i < grid.nx {
            let c = color(i, j);
            let mut k = i + 1;
            while k < grid.nx && color(k, j) == c {
                k += 1;
            }
            if let Some(c) = c {
                let x0 = grid.x0 + i as f64 * grid.h;
                // Runs overlap the next run (drawn after) by half a cell too.
                let x1 = grid.x0 + (k as f64 + if k < grid.nx { 0.5 } else { 0.0 }) * grid.h;
                let y0 = grid.y0 + j as f64 * grid.h;
                // plotters rounds to whole pixels: overlap the next row by
                // half a cell (it is drawn over this one) so no seam shows.
                let y1 = y0 + grid.h * if j + 1 < grid.ny { 1.5 } else { 1.0 };
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x0, y0), (x1, y1)],
                        c.filled(),
                    )))
                    .map_err(|e| e.to_string())?;
            }
            i = k;
        }
    }
    Ok(())
}

/// A perceptual-ish blue → green → yellow map of `t ∈ [0, 1]`, quantised to
/// `levels` steps so runs merge.
pub fn viridis(t: f64, levels: u32) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = quantise(t, levels);
    let x = t * (STOPS.len() - 1) as f64;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * f).round().clamp(0.0, 255.0) as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A grey of darkness `t ∈ [0, 1]` (0 white, 1 black), quantised.
pub fn grey(t: f64, levels: u32) -> RGBColor {
    let v = (255.0 * (1.0 - quantise(t, levels)))
        .round()
        .clamp(0.0, 255.0) as u8;
    RGBColor(v, v, v)
}

fn quantise(t: f64, levels: u32) -> f64 {
    let l = levels.max(2) as f64 - 1.0;
    (t.clamp(0.0, 1.0) * l).round() / l
}

/// Iso-line segments of `value(i, j)` (cell centres of `grid`) at `level`,
/// by marching squares with linear interpolation; cells touching a
/// non-finite value are skipped.
pub fn contour(
    grid: &Grid,
    value: &dyn Fn(usize, usize) -> f64,
    level: f64,
) -> Vec<[(f64, f64); 2]> {
    let mut out = Vec::new();
    if grid.nx < 2 || grid.ny < 2 {
        return out;
    }
    for j in 0..grid.ny - 1 {
        for i in 0..grid.nx - 1 {
            // Corners counter-clockwise from bottom-left.
            let c = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let v = c.map(|(a, b)| value(a, b));
            if v.iter().any(|x| !x.is_finite()) {
                continue;
            }
            let p = c.map(|(a, b)| grid.centre(a, b));
            let mut pts = Vec::with_capacity(4);
            for e in 0..4 {
                let (a, b) = (e, (e + 1) % 4);
                if (v[a] < level) != (v[b] < level) {
                    let t = (level - v[a]) / (v[b] - v[a]);
                    pts.push((
                        p[a].0 + t * (p[b].0 - p[a].0),
                        p[a].1 + t * (p[b].1 - p[a].1),
                    ));
                }
            }
            match pts.len() {
                2 => out.push([pts[0], pts[1]]),
                4 => {
                    out.push([pts[0], pts[1]]);
                    out.push([pts[2], pts[3]]);
                }
                _ => {}
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contour_of_a_plane_is_a_straight_line() {
        let g = Grid {
            x0: 0.0,
            y0: 0.0,
            h: 1.0,
            nx: 5,
            ny: 4,
        };
        let segs = contour(&g, &|i, _| i as f64, 2.25);
        assert_eq!(segs.len(), 3);
        for s in segs {
            for (x, _) in s {
                assert!((x - 2.75).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn colour_maps_are_monotone_in_brightness() {
        let lum = |c: RGBColor| 0.3 * c.0 as f64 + 0.59 * c.1 as f64 + 0.11 * c.2 as f64;
        let mut last = -1.0;
        for k in 0..=10 {
            let l = lum(viridis(k as f64 / 10.0, 64));
            assert!(l > last);
            last = l;
        }
        assert!(lum(grey(0.0, 16)) > lum(grey(1.0, 16)));
    }
}

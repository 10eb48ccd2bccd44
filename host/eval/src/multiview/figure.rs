//! The fused map from above (`x` right, depth `y` up) after each look:
//! every hypothesis as its 2σ ellipse, green when true by the ground
//! truth, red when false, grey without ground truth, its opacity its
//! weight; the rig positions fused so far as dots at their `x` (drawn
//! below the depth range shown, not at their depth), the newest one
//! ringed. One SVG per look ([`render`]) and the looks side by side
//! ([`side_by_side`]).

use std::path::{Path, PathBuf};

use super::eval::pct;
use super::geometry::Geometry;
use super::metrics::StepMetrics;
use super::sequence::{FusedMap, PositionObservation};
use super::truth::{Truth, Verdict};
use crate::figures::fig5::ellipse;
use crate::figures::svg::TopView;

/// Colour of a verdict.
fn colour(v: Verdict) -> &'static str {
    match v {
        Verdict::True => "#1a8f2e",
        Verdict::False => "#d62728",
        Verdict::Unknown => "#888888",
    }
}

/// The world box `(x0, x1, y0, y1)` (m) the figures of a run share: the
/// heaviest hypotheses' 2nd–98th percentiles, widened by 5 %.
pub fn extent(maps: &[&FusedMap]) -> (f64, f64, f64, f64) {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for m in maps {
        for f in &m.map.features {
            for h in &f.feature.hypotheses {
                xs.push(h.position.mean.x);
                ys.push(h.position.mean.y);
            }
        }
    }
    let q = |v: &mut Vec<f64>, lo: f64, hi: f64, fallback: (f64, f64)| {
        v.retain(|x| x.is_finite());
        if v.is_empty() {
            return fallback;
        }
        v.sort_by(f64::total_cmp);
        let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        let (a, b) = (at(lo), at(hi));
        let pad = 0.05 * (b - a).max(1e-3);
        (a - pad, b + pad)
    };
    let (x0, x1) = q(&mut xs, 0.02, 0.98, (-1.0, 1.0));
    let (y0, y1) = q(&mut ys, 0.02, 0.98, (0.5, 3.0));
    (x0, x1, y0, y1)
}

/// The legend line of the figures.
pub const LEGEND: &str = "2σ ellipses: green true, red false, grey no ground truth (opacity = weight); blue dots: rig positions fused (ringed: this look)";

/// The SVG of `map` after its last position (module docs) over `bounds`
/// ([`extent`]), `width` pixels wide, with `lines` of text at the top.
pub fn render(
    map: &FusedMap,
    geometry: &Geometry,
    truth: &Truth<'_>,
    bounds: (f64, f64, f64, f64),
    width: f64,
    lines: &[String],
) -> String {
    let (x0, x1, y0, y1) = bounds;
    let scale = width / (x1 - x0).max(1e-6);
    // Room below the depth range for the rigs and the caption.
    let foot = 60.0 / scale;
    let mut view = TopView::new(x0, x1, y0 - foot, y1, scale);
    for mf in &map.map.features {
        let Some(track) = map.tracks.get(&mf.feature.id) else {
            continue;
        };
        for h in &mf.feature.hypotheses {
            let p = h.position.mean;
            if !(p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1) {
                continue;
            }
            let c = colour(truth.judge(&track.rows, &p).verdict);
            let pts: Vec<String> = ellipse(&h.position, 2.0, 24)
                .into_iter()
                .map(|(x, y)| {
                    let (px, py) = view.px(x, y);
                    format!("{px:.2},{py:.2}")
                })
                .collect();
            view.raw(&format!(
                "<polygon points=\"{}\" fill=\"{c}\" fill-opacity=\"{:.2}\" stroke=\"{c}\" stroke-opacity=\"{:.2}\" stroke-width=\"0.6\"/>",
                pts.join(" "),
                (0.5 * h.weight).clamp(0.05, 0.5),
                h.weight.clamp(0.25, 1.0)
            ));
        }
    }
    let base = y0 - 0.5 * foot;
    for (i, &k) in map.positions.iter().enumerate() {
        let x = geometry.pose(k).x;
        view.dot(x, base, 3.0, "#1f3fbf");
        if i + 1 == map.positions.len() {
            let (px, py) = view.px(x, base);
            view.raw(&format!(
                "<circle cx=\"{px:.2}\" cy=\"{py:.2}\" r=\"6\" fill=\"none\" stroke=\"#1f3fbf\" stroke-width=\"1.5\"/>"
            ));
        }
    }
    for (i, line) in lines.iter().enumerate() {
        view.text_px(
            8.0,
            16.0 + 15.0 * i as f64,
            if i == 0 { 13.0 } else { 11.0 },
            line,
        );
    }
    view.finish()
}

/// Complete SVG documents (as [`render`] writes them, each `width` px
/// wide) side by side in one document, under a line of text.
pub fn side_by_side(panels: &[String], width: f64, caption: &str) -> String {
    let height = panels
        .iter()
        .filter_map(|p| {
            let at = p.find("height=\"")? + 8;
            p[at..].split('"').next()?.parse::<f64>().ok()
        })
        .fold(0.0, f64::max);
    let mut body = String::new();
    for (i, p) in panels.iter().enumerate() {
        body.push_str(&format!(
            "<g transform=\"translate({:.0},24)\">\n{p}</g>\n",
            i as f64 * width
        ));
    }
    let caption = caption
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"8\" y=\"16\" font-family=\"sans-serif\" font-size=\"12\">{caption}</text>\n{body}</svg>\n",
        w = width * panels.len() as f64,
        h = height + 24.0,
    )
}

/// What the figures of one run draw: the captures fused in `order`, with
/// the metrics after each.
pub struct Looks<'a> {
    /// Every position's capture.
    pub observations: &'a [PositionObservation],
    /// The order of the looks.
    pub order: &'a [usize],
    /// The metrics after each look (same order).
    pub steps: &'a [StepMetrics],
    /// The rigs.
    pub geometry: &'a Geometry,
    /// The ground truth.
    pub truth: &'a Truth<'a>,
}

impl Looks<'_> {
    /// Write `<stem>-look<N>.svg` for every look and `<stem>-looks.svg`
    /// (all side by side) into `dir`, titled `title`; returns the paths.
    pub fn write(&self, dir: &Path, stem: &str, title: &str) -> Result<Vec<PathBuf>, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let mut maps = Vec::new();
        let mut m = FusedMap::new();
        for &k in self.order {
            if let Some(o) = self.observations.iter().find(|o| o.position == k) {
                m.add(o, self.truth);
                maps.push(m.clone());
            }
        }
        let bounds = extent(&maps.iter().collect::<Vec<_>>());
        let (g, t) = (self.geometry, self.truth);
        let mut paths = Vec::new();
        let mut panels = Vec::new();
        for (i, (m, s)) in maps.iter().zip(self.steps).enumerate() {
            let rates = format!(
                "top-1 error {} (first look's features), false refuted {}, true refuted {}",
                pct(s.top1_error),
                pct(s.false_refuted),
                pct(s.true_refuted)
            );
            let lines = [
                format!(
                    "{title}: after look {} (positions {:?})",
                    i + 1,
                    m.positions
                ),
                rates.clone(),
                LEGEND.to_string(),
            ];
            let svg = render(m, g, t, bounds, 1200.0, &lines);
            paths.push(write(dir, &format!("{stem}-look{}.svg", i + 1), &svg)?);
            let short = [
                format!("look {}: positions {:?}", i + 1, m.positions),
                rates,
            ];
            panels.push(render(m, g, t, bounds, 520.0, &short));
        }
        let caption =
            format!("{title}, the fused map from above before and after each look. {LEGEND}");
        let all = side_by_side(&panels, 520.0, &caption);
        paths.push(write(dir, &format!("{stem}-looks.svg"), &all)?);
        Ok(paths)
    }
}

/// Write `text` to `dir/name`; the error names the file.
fn write(dir: &Path, name: &str, text: &str) -> Result<PathBuf, String> {
    let p = dir.join(name);
    std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    Ok(p)
}

//! What `--out DIR` writes: `rows.csv` (one row per world and policy),
//! `report.json` (the report with its rows, what `glance bench merge`
//! reads), and three SVG plots: `cost.svg` (cost distribution per policy),
//! `calibration.svg` (glance's predicted vs realised cost per world) and
//! `reliability.svg` (predicted P(passable) against outcomes).

use std::fmt::Write as _;
use std::path::Path;

use super::BenchReport;

/// Write the rows, the report and the plots into `dir` (created).
pub fn write(report: &BenchReport, dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let put = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("cannot write {}: {e}", p.display()))
    };
    put("rows.csv", csv(report))?;
    put(
        "report.json",
        serde_json::to_string(report).map_err(|e| e.to_string())?,
    )?;
    put("cost.svg", cost_plot(report))?;
    put("calibration.svg", calibration_plot(report))?;
    put("reliability.svg", reliability_plot(report))?;
    Ok(())
}

/// Read a `report.json` written by [`write()`] (a directory or the file).
pub fn read(path: &Path) -> Result<BenchReport, String> {
    let file = if path.is_dir() {
        path.join("report.json")
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&file)
        .map_err(|e| format!("cannot read {}: {e}", file.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", file.display()))
}

fn csv(r: &BenchReport) -> String {
    let mut s = String::from("world,seed,policy,cost,oracle_cost,detour_cost,expected_at_start,observations,reached,refused_legs,impassable_gap,go_through,plans,plan_ms,plan_ms_max,walls,bars,gaps,detour_extra\n");
    for w in &r.rows {
        let _ = writeln!(
            s,
            "{},{},{},{:.4},{:.4},{:.4},{},{},{},{},{},{},{},{:.3},{:.3},{},{},{},{:.3}",
            w.world,
            w.seed,
            w.policy,
            w.cost,
            w.oracle_cost,
            w.detour_cost,
            w.expected_at_start
                .map_or(String::new(), |e| format!("{e:.4}")),
            w.observations,
            w.reached,
            w.refused_legs,
            w.impassable_gap,
            w.go_through,
            w.plans,
            w.plan_ms,
            w.plan_ms_max,
            w.walls,
            w.bars,
            w.gaps,
            w.detour_extra
        );
    }
    s
}

/// A plot area: data `(x0..x1, y0..y1)` onto a 560×380 SVG with margins.
struct Plot {
    s: String,
    x: (f64, f64),
    y: (f64, f64),
}

const W: f64 = 560.0;
const H: f64 = 380.0;
const M: f64 = 50.0;

impl Plot {
    fn new(title: &str, x: (f64, f64), y: (f64, f64), xl: &str, yl: &str) -> Self {
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"{W}\" height=\"{H}\" fill=\"white\"/>\n<text x=\"{}\" y=\"18\" text-anchor=\"middle\" font-size=\"13\">{title}</text>\n",
            W / 2.0
        );
        let _ = writeln!(
            s,
            "<rect x=\"{M}\" y=\"{M}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#444\"/>",
            W - 2.0 * M,
            H - 2.0 * M
        );
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{xl}</text>",
            W / 2.0,
            H - 12.0
        );
        let _ = writeln!(
            s,
            "<text x=\"14\" y=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 14 {})\">{yl}</text>",
            H / 2.0,
            H / 2.0
        );
        let mut p = Self { s, x, y };
        for i in 0..=4 {
            let t = i as f64 / 4.0;
            let (vx, vy) = (x.0 + t * (x.1 - x.0), y.0 + t * (y.1 - y.0));
            let (px, _) = p.at(vx, y.0);
            let (_, py) = p.at(x.0, vy);
            let _ = writeln!(
                p.s,
                "<text x=\"{px:.1}\" y=\"{}\" text-anchor=\"middle\">{vx:.3}</text>",
                H - M + 14.0
            );
            let _ = writeln!(
                p.s,
                "<text x=\"{}\" y=\"{py:.1}\" text-anchor=\"end\">{vy:.3}</text>",
                M - 4.0
            );
        }
        p
    }

    fn at(&self, x: f64, y: f64) -> (f64, f64) {
        let fx = (x - self.x.0) / (self.x.1 - self.x.0).max(1e-12);
        let fy = (y - self.y.0) / (self.y.1 - self.y.0).max(1e-12);
        (M + fx * (W - 2.0 * M), H - M - fy * (H - 2.0 * M))
    }

    fn dot(&mut self, x: f64, y: f64, r: f64, fill: &str) {
        let (px, py) = self.at(x, y);
        let _ = writeln!(self.s, "<circle cx=\"{px:.1}\" cy=\"{py:.1}\" r=\"{r}\" fill=\"{fill}\" fill-opacity=\"0.6\"/>");
    }

    fn line(&mut self, a: (f64, f64), b: (f64, f64), stroke: &str) {
        let (ax, ay) = self.at(a.0, a.1);
        let (bx, by) = self.at(b.0, b.1);
        let _ = writeln!(self.s, "<line x1=\"{ax:.1}\" y1=\"{ay:.1}\" x2=\"{bx:.1}\" y2=\"{by:.1}\" stroke=\"{stroke}\"/>");
    }

    fn label(&mut self, x: f64, y: f64, text: &str) {
        let (px, py) = self.at(x, y);
        let _ = writeln!(self.s, "<text x=\"{px:.1}\" y=\"{py:.1}\">{text}</text>");
    }

    fn finish(mut self) -> String {
        self.s.push_str("</svg>\n");
        self.s
    }
}

const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
];

fn cost_plot(r: &BenchReport) -> String {
    let hi = r.rows.iter().map(|w| w.cost).fold(1.0, f64::max) * 1.05;
    let n = r.policies.len().max(1) as f64;
    let mut p = Plot::new(
        "cost per world, by policy (dots; bar: mean)",
        (0.0, hi),
        (0.0, n),
        "cost (s)",
        "policy",
    );
    for (k, pol) in r.policies.iter().enumerate() {
        let y = n - k as f64 - 0.5;
        let c = COLOURS[k % COLOURS.len()];
        for (i, w) in r.rows.iter().filter(|w| w.policy == pol.name).enumerate() {
            let jitter = ((i * 37) % 17) as f64 / 17.0 * 0.5 - 0.25;
            p.dot(w.cost, y + jitter, 2.0, c);
        }
        p.line((pol.mean_cost, y - 0.4), (pol.mean_cost, y + 0.4), "black");
        p.label(hi * 0.82, y + 0.3, &pol.name);
    }
    p.finish()
}

fn calibration_plot(r: &BenchReport) -> String {
    let pts: Vec<(f64, f64)> = r
        .rows
        .iter()
        .filter(|w| w.policy == "glance")
        .filter_map(|w| w.expected_at_start.map(|e| (e, w.cost)))
        .collect();
    let hi = pts.iter().map(|(a, b)| a.max(*b)).fold(1.0, f64::max) * 1.05;
    let mut p = Plot::new(
        "glance: expected cost at start vs realised, per world",
        (0.0, hi),
        (0.0, hi),
        "expected at start (s)",
        "realised (s)",
    );
    p.line((0.0, 0.0), (hi, hi), "#888");
    for (e, c) in pts {
        p.dot(e, c, 2.5, COLOURS[0]);
    }
    p.finish()
}

fn reliability_plot(r: &BenchReport) -> String {
    let mut bins = [(0.0f64, 0.0f64, 0usize); 10];
    for (pp, t) in r
        .rows
        .iter()
        .filter(|w| w.policy == "glance")
        .flat_map(|w| w.predictions.iter())
    {
        let b = ((pp * 10.0) as usize).min(9);
        bins[b].0 += pp;
        bins[b].1 += if *t { 1.0 } else { 0.0 };
        bins[b].2 += 1;
    }
    let mut p = Plot::new(
        "glance: predicted P(passable) at the first plan vs outcome (10 bins)",
        (0.0, 1.0),
        (0.0, 1.0),
        "predicted P(passable)",
        "fraction passable",
    );
    p.line((0.0, 0.0), (1.0, 1.0), "#888");
    for (sp, st, n) in bins.iter().filter(|b| b.2 > 0) {
        let (x, y) = (sp / *n as f64, st / *n as f64);
        p.dot(x, y, 3.0 + (*n as f64).sqrt().min(8.0), COLOURS[0]);
        p.label(x + 0.015, y, &format!("{n}"));
    }
    p.finish()
}

//! A tiny SVG writer for top views (world metres → pixels, y up).

use std::fmt::Write;

/// A top-view canvas over a world-frame box.
pub struct TopView {
    x0: f64,
    y0: f64,
    scale: f64,
    width: f64,
    height: f64,
    body: String,
}

impl TopView {
    /// A canvas showing `[x0, x1] × [y0, y1]` metres at `scale` px/m.
    pub fn new(x0: f64, x1: f64, y0: f64, y1: f64, scale: f64) -> Self {
        Self {
            x0,
            y0: y1,
            scale,
            width: (x1 - x0) * scale,
            height: (y1 - y0) * scale,
            body: String::new(),
        }
    }

    /// Pixel coordinates of a world point.
    pub fn px(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.x0) * self.scale, (self.y0 - y) * self.scale)
    }

    /// The `points` attribute of world points `pts`: pixel pairs `x,y`
    /// (two decimals), separated by spaces.
    fn points(&self, pts: &[[f64; 2]]) -> String {
        let p: Vec<String> = pts
            .iter()
            .map(|q| {
                let (x, y) = self.px(q[0], q[1]);
                format!("{x:.2},{y:.2}")
            })
            .collect();
        p.join(" ")
    }

    /// Append raw SVG.
    pub fn raw(&mut self, s: &str) {
        self.body.push_str(s);
        self.body.push('\n');
    }

    /// A filled rectangle centred at `(x, y)`, `w × h` metres.
    pub fn cell(&mut self, x: f64, y: f64, w: f64, h: f64, fill: &str) {
        let (px, py) = self.px(x - w / 2.0, y + h / 2.0);
        let _ = writeln!(
            self.body,
            "<rect x=\"{px:.2}\" y=\"{py:.2}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"{fill}\"/>",
            w * self.scale,
            h * self.scale
        );
    }

    /// A closed polygon.
    pub fn polygon(&mut self, pts: &[[f64; 2]], fill: &str, stroke: &str) {
        let p = self.points(pts);
        let _ = writeln!(
            self.body,
            "<polygon points=\"{p}\" fill=\"{fill}\" stroke=\"{stroke}\"/>"
        );
    }

    /// A polyline; `dash` like `"6,4"` or empty for solid.
    pub fn polyline(&mut self, pts: &[[f64; 2]], stroke: &str, width: f64, dash: &str) {
        let p = self.points(pts);
        let dash = if dash.is_empty() {
            String::new()
        } else {
            format!(" stroke-dasharray=\"{dash}\"")
        };
        let _ = writeln!(
            self.body,
            "<polyline points=\"{p}\" fill=\"none\" stroke=\"{stroke}\" stroke-width=\"{width}\"{dash} marker-end=\"url(#arrow)\"/>"
        );
    }

    /// A dot of radius `r` pixels.
    pub fn dot(&mut self, x: f64, y: f64, r: f64, fill: &str) {
        let (px, py) = self.px(x, y);
        let _ = writeln!(
            self.body,
            "<circle cx=\"{px:.2}\" cy=\"{py:.2}\" r=\"{r:.2}\" fill=\"{fill}\"/>"
        );
    }

    /// Text at a world point.
    pub fn text(&mut self, x: f64, y: f64, size: f64, s: &str) {
        let (px, py) = self.px(x, y);
        self.text_px(px, py, size, s);
    }

    /// Text at pixel coordinates.
    pub fn text_px(&mut self, px: f64, py: f64, size: f64, s: &str) {
        let s = s
            .replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;");
        let _ = writeln!(
            self.body,
            "<text x=\"{px:.2}\" y=\"{py:.2}\" font-family=\"sans-serif\" font-size=\"{size}\">{s}</text>"
        );
    }

    /// The finished document.
    pub fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.2} {h:.2}\">\n\
             <defs><marker id=\"arrow\" viewBox=\"0 0 10 10\" refX=\"9\" refY=\"5\" markerWidth=\"6\" markerHeight=\"6\" orient=\"auto\"><path d=\"M0,0 L10,5 L0,10 z\" fill=\"#333\"/></marker></defs>\n\
             <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height + 48.0,
        )
    }
}

/// Write an SVG document `svg` to `out`.
pub fn write_svg(out: &std::path::Path, svg: &str) -> Result<(), String> {
    std::fs::write(out, svg).map_err(|e| format!("cannot write {}: {e}", out.display()))
}

/// A blue→red colour for `t` in `[0, 1]`.
pub fn heat(t: f64) -> String {
    let t = t.clamp(0.0, 1.0);
    let r = (255.0 * t) as u8;
    let b = (255.0 * (1.0 - t)) as u8;
    let g = (255.0 * (1.0 - (2.0 * t - 1.0).abs()) * 0.8) as u8;
    format!("#{r:02x}{g:02x}{b:02x}")
}

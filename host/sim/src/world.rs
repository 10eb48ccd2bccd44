//! The simulated world: a floor with obstacles that are vertical prisms
//! (a polygonal footprint extruded from the floor to a height), each face
//! carrying a texture that varies only along the face, so every texture edge
//! and every corner is a vertical 3-D line (model.md §1, §7).
//!
//! Frames and units: world frame (top view, `x` right, `y` forward), metres;
//! grey levels are 0–255.
//!
//! The world is deserialised from the `[world]` section of a scene file
//! (`host/scenes/demo.toml`):
//!
//! ```toml
//! [world]
//! floor = 70.0          # grey level of the floor
//! background = 200.0    # grey level of whatever is beyond every prism
//!
//! [[world.prisms]]
//! name = "left block"
//! footprint = [[-2.0, 5.0], [-0.5, 5.0], [-0.5, 5.6], [-2.0, 5.6]]
//! height = 1.2
//! texture = { kind = "plain", level = 150.0 }
//! ```

use glance_model::visibility::point_segment_distance;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// A texture on a face: grey level as a function of the distance `s`
/// (metres) along the face from its first vertex. Constant along the height,
/// so its edges are vertical lines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Texture {
    /// One grey level over the whole face.
    Plain {
        /// Grey level, 0–255.
        level: f64,
    },
    /// Bands of the given widths (metres) and levels, repeated along the
    /// face. Irregular widths give distinctive, unambiguous edges.
    Stripes {
        /// Band widths, metres, each `> 0`.
        widths: Vec<f64>,
        /// Band grey levels, 0–255, one per width.
        levels: Vec<f64>,
    },
    /// Evenly spaced vertical bars: the repetitive pattern that makes stereo
    /// matches ambiguous (a false match one period off looks as good as the
    /// true one).
    Bars {
        /// Distance between bar starts, metres.
        period: f64,
        /// Width of one bar, metres (`< period`).
        bar_width: f64,
        /// Offset of the first bar start from the face start, metres.
        #[serde(default)]
        offset: f64,
        /// Grey level between bars.
        background: f64,
        /// Grey level of a bar.
        bar: f64,
    },
}

impl Texture {
    /// Grey level at distance `s` (metres) along the face.
    pub fn level(&self, s: f64) -> f64 {
        match self {
            Texture::Plain { level } => *level,
            Texture::Stripes { widths, levels } => {
                let total: f64 = widths.iter().sum();
                if widths.is_empty() || total <= 0.0 {
                    return levels.first().copied().unwrap_or(128.0);
                }
                let mut r = s.rem_euclid(total);
                for (w, l) in widths.iter().zip(levels) {
                    if r < *w {
                        return *l;
                    }
                    r -= w;
                }
                levels.last().copied().unwrap_or(128.0)
            }
            Texture::Bars {
                period,
                bar_width,
                offset,
                background,
                bar,
            } => {
                if *period <= 0.0 {
                    return *background;
                }
                if (s - offset).rem_euclid(*period) < *bar_width {
                    *bar
                } else {
                    *background
                }
            }
        }
    }

    /// Distances (metres) along a face of length `len` where the level
    /// changes: the vertical texture edges of that face.
    pub fn edges(&self, len: f64) -> Vec<f64> {
        let mut out = Vec::new();
        match self {
            Texture::Plain { .. } => {}
            Texture::Stripes { widths, levels } => {
                let total: f64 = widths.iter().sum();
                if total > 0.0 && widths.len() == levels.len() && widths.iter().all(|w| *w > 0.0) {
                    let mut s = 0.0;
                    'outer: loop {
                        for (i, w) in widths.iter().enumerate() {
                            s += w;
                            if s >= len {
                                break 'outer;
                            }
                            let next = levels[(i + 1) % levels.len()];
                            if next != levels[i] {
                                out.push(s);
                            }
                        }
                    }
                }
            }
            Texture::Bars {
                period,
                bar_width,
                offset,
                background,
                bar,
            } => {
                if *period > 0.0 && bar != background {
                    let mut k = ((0.0 - offset) / period).floor();
                    loop {
                        let start = offset + k * period;
                        if start >= len {
                            break;
                        }
                        for e in [start, start + bar_width] {
                            if e > 0.0 && e < len {
                                out.push(e);
                            }
                        }
                        k += 1.0;
                    }
                }
            }
        }
        out
    }

    fn validate(&self, at: &str) -> Result<(), String> {
        let level_ok = |l: f64| (0.0..=255.0).contains(&l);
        match self {
            Texture::Plain { level } => {
                if !level_ok(*level) {
                    return Err(format!(
                        "{at}.level: {level} is not a grey level in 0..=255"
                    ));
                }
            }
            Texture::Stripes { widths, levels } => {
                if widths.is_empty() || widths.len() != levels.len() {
                    return Err(format!(
                        "{at}.widths/levels: need as many levels as widths, at least one (got {} and {})",
                        widths.len(),
                        levels.len()
                    ));
                }
                if let Some(w) = widths.iter().find(|w| w.is_nan() || **w <= 0.0) {
                    return Err(format!("{at}.widths: band width {w} must be > 0"));
                }
                if let Some(l) = levels.iter().find(|l| !level_ok(**l)) {
                    return Err(format!("{at}.levels: {l} is not a grey level in 0..=255"));
                }
            }
            Texture::Bars {
                period,
                bar_width,
                offset,
                background,
                bar,
            } => {
                if period.is_nan() || *period <= 0.0 {
                    return Err(format!("{at}.period: {period} must be > 0"));
                }
                if bar_width.is_nan() || *bar_width <= 0.0 || bar_width >= period {
                    return Err(format!(
                        "{at}.bar_width: {bar_width} must be in (0, period = {period})"
                    ));
                }
                if !offset.is_finite() {
                    return Err(format!("{at}.offset: must be finite"));
                }
                for (name, l) in [("background", background), ("bar", bar)] {
                    if !level_ok(*l) {
                        return Err(format!("{at}.{name}: {l} is not a grey level in 0..=255"));
                    }
                }
            }
        }
        Ok(())
    }
}

/// An obstacle: a polygonal footprint on the floor extruded to `height`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prism {
    /// A name for logs and figures.
    #[serde(default)]
    pub name: String,
    /// Footprint vertices `[x, y]` (metres, world frame), in either winding;
    /// [`World::validate`] makes it counter-clockwise.
    pub footprint: Vec<[f64; 2]>,
    /// Height above the floor, metres.
    pub height: f64,
    /// Texture of every face, unless `faces` overrides it.
    pub texture: Texture,
    /// Optional per-face textures; face `i` runs from vertex `i` to `i + 1`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faces: Vec<Texture>,
}

impl Prism {
    /// An axis-aligned box from corner `(x0, y0)` to `(x1, y1)` (metres).
    pub fn rect(
        name: &str,
        x0: f64,
        y0: f64,
        x1: f64,
        y1: f64,
        height: f64,
        texture: Texture,
    ) -> Self {
        let (xa, xb) = (x0.min(x1), x0.max(x1));
        let (ya, yb) = (y0.min(y1), y0.max(y1));
        Self {
            name: name.into(),
            footprint: vec![[xa, ya], [xb, ya], [xb, yb], [xa, yb]],
            height,
            texture,
            faces: Vec::new(),
        }
    }

    /// Texture of face `i`.
    pub fn face_texture(&self, i: usize) -> &Texture {
        self.faces.get(i).unwrap_or(&self.texture)
    }

    /// Vertex `i` (wrapping) as a vector.
    pub fn vertex(&self, i: usize) -> Vector2<f64> {
        let n = self.footprint.len().max(1);
        let p = self.footprint.get(i % n).copied().unwrap_or([0.0, 0.0]);
        Vector2::new(p[0], p[1])
    }

    /// Faces as `(start, end)` vertex pairs; the outward normal of a face is
    /// its direction rotated by −90° (footprint counter-clockwise).
    pub fn face_segments(&self) -> impl Iterator<Item = (Vector2<f64>, Vector2<f64>)> + '_ {
        (0..self.footprint.len()).map(|i| (self.vertex(i), self.vertex(i + 1)))
    }

    /// True when the point (metres) lies inside the footprint.
    pub fn contains(&self, p: &Vector2<f64>) -> bool {
        let mut inside = false;
        for (a, b) in self.face_segments() {
            if (a.y > p.y) != (b.y > p.y) {
                let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
                if p.x < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Distance (metres) from a point to the footprint (0 inside).
    pub fn distance_to_point(&self, p: &Vector2<f64>) -> f64 {
        if self.contains(p) {
            return 0.0;
        }
        self.face_segments()
            .map(|(a, b)| point_segment_distance(p, &a, &b))
            .fold(f64::INFINITY, f64::min)
    }

    /// Distance (metres) from the segment `p→q` to the footprint (0 if they
    /// touch or the segment enters it).
    pub fn distance_to_segment(&self, p: &Vector2<f64>, q: &Vector2<f64>) -> f64 {
        if self.contains(p) || self.contains(q) {
            return 0.0;
        }
        self.face_segments()
            .map(|(a, b)| segment_segment_distance(p, q, &a, &b))
            .fold(f64::INFINITY, f64::min)
    }

    fn signed_area(&self) -> f64 {
        self.face_segments()
            .map(|(a, b)| a.x * b.y - b.x * a.y)
            .sum::<f64>()
            / 2.0
    }
}

/// A vertical 3-D line of the world (a corner or a texture edge): the ground
/// truth that segment extraction should find.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerticalEdge {
    /// Floor position, metres, world frame.
    pub position: Vector2<f64>,
    /// Height of the line's top above the floor, metres (its bottom is 0).
    pub height: f64,
    /// Index of the prism it belongs to.
    pub prism: usize,
}

/// The world: a floor, a background, and obstacles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// Grey level of the floor.
    #[serde(default = "default_floor")]
    pub floor: f64,
    /// Grey level of everything beyond the prisms (far walls, sky).
    #[serde(default = "default_background")]
    pub background: f64,
    /// Direction of the light in the top view (unit after validation);
    /// faces are shaded `0.55 + 0.45 · max(0, n · light)` so a prism's
    /// corners are visible edges even on plain faces.
    #[serde(default = "default_light")]
    pub light: [f64; 2],
    /// The obstacles.
    #[serde(default)]
    pub prisms: Vec<Prism>,
}

fn default_floor() -> f64 {
    70.0
}
fn default_background() -> f64 {
    200.0
}
fn default_light() -> [f64; 2] {
    [-0.6, -0.8]
}

impl Default for World {
    fn default() -> Self {
        Self {
            floor: default_floor(),
            background: default_background(),
            light: default_light(),
            prisms: Vec::new(),
        }
    }
}

impl World {
    /// Check every field and normalise: footprints counter-clockwise, the
    /// light direction unit. Errors name the offending field.
    pub fn validate(&mut self) -> Result<(), String> {
        for (name, l) in [
            ("world.floor", self.floor),
            ("world.background", self.background),
        ] {
            if !(0.0..=255.0).contains(&l) {
                return Err(format!("{name}: {l} is not a grey level in 0..=255"));
            }
        }
        let n = (self.light[0].powi(2) + self.light[1].powi(2)).sqrt();
        if !n.is_finite() || n <= 0.0 {
            return Err("world.light: must be a non-zero direction".into());
        }
        self.light = [self.light[0] / n, self.light[1] / n];
        for (i, p) in self.prisms.iter_mut().enumerate() {
            let at = format!("world.prisms[{i}]");
            if p.footprint.len() < 3 {
                return Err(format!(
                    "{at}.footprint: needs at least 3 vertices, got {}",
                    p.footprint.len()
                ));
            }
            if p.footprint.iter().flatten().any(|c| !c.is_finite()) {
                return Err(format!("{at}.footprint: coordinates must be finite"));
            }
            if !p.height.is_finite() || p.height <= 0.0 {
                return Err(format!("{at}.height: {} must be > 0", p.height));
            }
            let area = p.signed_area();
            if area.abs() < 1e-9 {
                return Err(format!("{at}.footprint: the polygon has no area"));
            }
            if area < 0.0 {
                p.footprint.reverse();
                // Keep per-face textures on the same physical faces: face i
                // (v_i → v_{i+1}) becomes face n-2-i after reversal.
                if !p.faces.is_empty() {
                    let nf = p.footprint.len();
                    let mut faces = p.faces.clone();
                    faces.resize(nf, p.texture.clone());
                    p.faces = (0..nf)
                        .map(|j| faces[(2 * nf - 2 - j) % nf].clone())
                        .collect();
                }
            }
            if p.faces.len() > p.footprint.len() {
                return Err(format!(
                    "{at}.faces: {} textures for {} faces",
                    p.faces.len(),
                    p.footprint.len()
                ));
            }
            p.texture.validate(&format!("{at}.texture"))?;
            for (j, t) in p.faces.iter().enumerate() {
                t.validate(&format!("{at}.faces[{j}]"))?;
            }
        }
        Ok(())
    }

    /// Shading factor of a face with outward normal `n` (unit).
    pub fn shade(&self, n: &Vector2<f64>) -> f64 {
        0.55 + 0.45 * (n.x * self.light[0] + n.y * self.light[1]).max(0.0)
    }

    /// Smallest distance (metres) from the straight path `p→q` to any prism.
    pub fn clearance(&self, p: &Vector2<f64>, q: &Vector2<f64>) -> f64 {
        self.prisms
            .iter()
            .map(|pr| pr.distance_to_segment(p, q))
            .fold(f64::INFINITY, f64::min)
    }

    /// Smallest distance (metres) from a point to any prism.
    pub fn clearance_at(&self, p: &Vector2<f64>) -> f64 {
        self.prisms
            .iter()
            .map(|pr| pr.distance_to_point(p))
            .fold(f64::INFINITY, f64::min)
    }

    /// Every vertical 3-D line of the world: corners whose adjacent faces
    /// look different, and texture edges. Ground truth for tests.
    pub fn vertical_edges(&self) -> Vec<VerticalEdge> {
        let mut out = Vec::new();
        for (k, p) in self.prisms.iter().enumerate() {
            for (i, (a, b)) in p.face_segments().enumerate() {
                out.push(VerticalEdge {
                    position: a,
                    height: p.height,
                    prism: k,
                });
                let len = (b - a).norm();
                if len <= 0.0 {
                    continue;
                }
                for s in p.face_texture(i).edges(len) {
                    out.push(VerticalEdge {
                        position: a + (b - a) * (s / len),
                        height: p.height,
                        prism: k,
                    });
                }
            }
        }
        out
    }
}

fn cross(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Distance between segments `p→q` and `a→b` (metres; 0 if they cross).
pub fn segment_segment_distance(
    p: &Vector2<f64>,
    q: &Vector2<f64>,
    a: &Vector2<f64>,
    b: &Vector2<f64>,
) -> f64 {
    let r = q - p;
    let s = b - a;
    let den = cross(&r, &s);
    if den.abs() > 1e-15 {
        let t = cross(&(a - p), &s) / den;
        let u = cross(&(a - p), &r) / den;
        if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
            return 0.0;
        }
    }
    point_segment_distance(p, a, b)
        .min(point_segment_distance(q, a, b))
        .min(point_segment_distance(a, p, q))
        .min(point_segment_distance(b, p, q))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plain(level: f64) -> Texture {
        Texture::Plain { level }
    }

    #[test]
    fn bars_are_periodic() {
        let t = Texture::Bars {
            period: 0.1,
            bar_width: 0.03,
            offset: 0.0,
            background: 200.0,
            bar: 40.0,
        };
        assert_eq!(t.level(0.01), 40.0);
        assert_eq!(t.level(0.05), 200.0);
        assert_eq!(t.level(0.31), 40.0);
        let e = t.edges(0.35);
        // Bar starts at 0.1, 0.2, 0.3 and ends at 0.03, 0.13, 0.23, 0.33.
        assert_eq!(e.len(), 7, "{e:?}");
        assert!(e.iter().all(|s| *s > 0.0 && *s < 0.35));
    }

    #[test]
    fn stripes_cycle_through_bands() {
        let t = Texture::Stripes {
            widths: vec![0.1, 0.3],
            levels: vec![10.0, 90.0],
        };
        assert_eq!(t.level(0.05), 10.0);
        assert_eq!(t.level(0.2), 90.0);
        assert_eq!(t.level(0.45), 10.0);
        assert_eq!(t.edges(0.5), vec![0.1, 0.4]);
    }

    #[test]
    fn validate_orients_footprints_and_names_bad_fields() {
        let mut w = World::default();
        let mut p = Prism::rect("a", 0.0, 0.0, 1.0, 1.0, 1.0, plain(100.0));
        p.footprint.reverse();
        w.prisms.push(p);
        w.validate().unwrap();
        assert!(w.prisms[0].signed_area() > 0.0);

        w.prisms[0].height = -1.0;
        let e = w.validate().unwrap_err();
        assert!(e.contains("world.prisms[0].height"), "{e}");

        w.prisms[0].height = 1.0;
        w.prisms[0].texture = plain(300.0);
        let e = w.validate().unwrap_err();
        assert!(e.contains("world.prisms[0].texture.level"), "{e}");
    }

    #[test]
    fn clearance_of_paths() {
        let mut w = World::default();
        w.prisms
            .push(Prism::rect("a", 0.0, 0.0, 1.0, 1.0, 1.0, plain(100.0)));
        w.validate().unwrap();
        // A path passing 0.5 m to the left of the box.
        let c = w.clearance(&Vector2::new(-0.5, -2.0), &Vector2::new(-0.5, 3.0));
        assert!((c - 0.5).abs() < 1e-12, "{c}");
        // A path through the box.
        let c = w.clearance(&Vector2::new(0.5, -2.0), &Vector2::new(0.5, 3.0));
        assert_eq!(c, 0.0);
        assert_eq!(w.clearance_at(&Vector2::new(0.5, 0.5)), 0.0);
    }

    #[test]
    fn vertical_edges_include_corners_and_texture_edges() {
        let mut w = World::default();
        w.prisms.push(Prism::rect(
            "shelf",
            0.0,
            0.0,
            1.0,
            0.2,
            1.0,
            Texture::Bars {
                period: 0.25,
                bar_width: 0.05,
                offset: 0.1,
                background: 200.0,
                bar: 30.0,
            },
        ));
        w.validate().unwrap();
        let e = w.vertical_edges();
        // Four corners; on the 1 m faces bars at 0.1, 0.35, 0.6, 0.85 give 8
        // edges each; the 0.2 m faces a bar at 0.1..0.15 gives 2 each.
        assert_eq!(e.len(), 4 + 2 * 8 + 2 * 2, "{}", e.len());
    }
}

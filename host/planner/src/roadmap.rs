//! Collision-free motion: shortest paths among the obstacles inflated by
//! the robot's radius plus a safety margin (model.md §6.2).
//!
//! The robot is a disc of radius `r = W/2 + margin`. Its centre must stay
//! out of the Minkowski sum of every obstacle with that disc. The sum is
//! covered, conservatively, by convex pieces: per edge a rectangle
//! reaching `r` on both sides of it, per vertex a regular
//! [`CORNER_SIDES`]-gon of inradius `r` (it contains the vertex's disc).
//! A point is free when it lies in no piece's interior and in no closed
//! polygon; a segment is free when it enters no piece's interior. Every
//! free path therefore keeps at least `r` from every obstacle, and the
//! rounded corners are replaced by polygons slightly outside them, so path
//! lengths are at most a factor `1/cos(π/16)` (2 %) longer around a
//! corner than the exact ones.
//!
//! Shortest paths among polygonal obstacles bend only at the obstacles'
//! convex vertices, so the roadmap is the visibility graph of the pieces'
//! vertices that are free, with all-pairs shortest distances precomputed
//! (Floyd–Warshall). A query `a → b` is the straight segment when it is
//! free, else the best `a → node ⇝ node → b` over the nodes `a` and `b`
//! see. Distances are those of the shortest path in the free space of the
//! pieces, so they satisfy the triangle inequality (the planner's lower
//! bounds rely on it). All coordinates are world-frame metres.

use nalgebra::Vector2;

use glance_model::visibility::Obstacle;

/// Sides of the polygon that replaces each vertex's disc.
pub const CORNER_SIDES: usize = 16;

/// Interior tolerance (m): a point this close to a piece's boundary is on
/// it, not inside.
const EPS: f64 = 1e-9;

type V2 = Vector2<f64>;

/// A convex piece of the inflated obstacles: counter-clockwise vertices,
/// inward edge normals with offsets (`n·x > c` inside), bounding box.
#[derive(Clone, Debug)]
struct Piece {
    vertices: Vec<V2>,
    halfplanes: Vec<(V2, f64)>,
    lo: V2,
    hi: V2,
}

impl Piece {
    fn convex(mut vertices: Vec<V2>) -> Option<Piece> {
        let n = vertices.len();
        if n < 3 {
            return None;
        }
        let area: f64 = (0..n)
            .map(|i| {
                let (a, b) = (vertices[i], vertices[(i + 1) % n]);
                a.x * b.y - a.y * b.x
            })
            .sum();
        if area.abs() < 1e-18 {
            return None;
        }
        if area < 0.0 {
            vertices.reverse();
        }
        let mut halfplanes = Vec::with_capacity(n);
        for i in 0..n {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            let d = b - a;
            let len = d.norm();
            if len < 1e-15 {
                continue;
            }
            let nrm = V2::new(-d.y, d.x) / len;
            halfplanes.push((nrm, nrm.dot(&a)));
        }
        let (mut lo, mut hi) = (vertices[0], vertices[0]);
        for v in &vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        Some(Piece {
            vertices,
            halfplanes,
            lo,
            hi,
        })
    }

    fn contains_strict(&self, p: &V2) -> bool {
        p.x > self.lo.x
            && p.x < self.hi.x
            && p.y > self.lo.y
            && p.y < self.hi.y
            && self.halfplanes.iter().all(|(n, c)| n.dot(p) > c + EPS)
    }

    /// Whether the segment `a → b` runs through the interior (more than a
    /// nanometre of it inside).
    fn blocks(&self, a: &V2, b: &V2) -> bool {
        if a.x.max(b.x) <= self.lo.x
            || a.x.min(b.x) >= self.hi.x
            || a.y.max(b.y) <= self.lo.y
            || a.y.min(b.y) >= self.hi.y
        {
            return false;
        }
        let d = b - a;
        let len = d.norm();
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (n, c) in &self.halfplanes {
            // Inside this half-plane where num + t·den > 0.
            let num = n.dot(a) - c - EPS;
            let den = n.dot(&d);
            if den.abs() < 1e-300 {
                if num <= 0.0 {
                    return false;
                }
            } else {
                let t = -num / den;
                if den > 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
            if t1 <= t0 {
                return false;
            }
        }
        (t1 - t0) * len > 1e-9
    }
}

/// The inflated obstacles and their visibility graph.
#[derive(Clone, Debug)]
pub struct Roadmap {
    /// Inflation radius `W/2 + margin` (m).
    pub radius: f64,
    pieces: Vec<Piece>,
    polygons: Vec<Obstacle>,
    /// Graph nodes: free vertices of the pieces (m).
    nodes: Vec<V2>,
    /// All-pairs shortest distances between nodes (m; `∞` when apart).
    dist: Vec<f64>,
    /// Next node on the shortest path from `i` to `j` (`u32::MAX`: none).
    next: Vec<u32>,
}

/// A query point with the graph nodes it sees and their distances (m).
#[derive(Clone, Debug)]
pub struct Anchor {
    /// The point (m).
    pub p: V2,
    vis: Vec<(u32, f64)>,
}

impl Roadmap {
    /// The roadmap of `obstacles` inflated by `radius` metres.
    pub fn new(obstacles: &[Obstacle], radius: f64) -> Roadmap {
        let r = radius.max(0.0);
        let mut pieces = Vec::new();
        if r > 0.0 {
            // A micrometre more, so rounding never brings a path inside `r`.
            let r = r + 1e-6;
            let rc = r / (core::f64::consts::PI / CORNER_SIDES as f64).cos();
            for o in obstacles {
                for (a, b) in o.edges() {
                    let d = b - a;
                    let len = d.norm();
                    if len < 1e-12 {
                        continue;
                    }
                    let n = V2::new(-d.y, d.x) / len * r;
                    pieces.extend(Piece::convex(vec![a + n, b + n, b - n, a - n]));
                }
                for v in &o.vertices {
                    let corner = (0..CORNER_SIDES)
                        .map(|j| {
                            let th =
                                (j as f64 + 0.5) * core::f64::consts::TAU / CORNER_SIDES as f64;
                            v + V2::new(th.cos(), th.sin()) * rc
                        })
                        .collect();
                    pieces.extend(Piece::convex(corner));
                }
            }
        } else {
            for o in obstacles.iter().filter(|o| o.closed) {
                // No inflation: the polygons' own edges block; a polygon is
                // a piece only when convex, else its edges are thin pieces.
                for (a, b) in o.edges() {
                    let d = b - a;
                    let len = d.norm();
                    if len < 1e-12 {
                        continue;
                    }
                    let n = V2::new(-d.y, d.x) / len * 1e-6;
                    pieces.extend(Piece::convex(vec![a + n, b + n, b - n, a - n]));
                }
            }
        }
        let polygons: Vec<Obstacle> = obstacles
            .iter()
            .filter(|o| o.closed && o.vertices.len() >= 3)
            .cloned()
            .collect();
        let mut map = Roadmap {
            radius: r,
            pieces,
            polygons,
            nodes: Vec::new(),
            dist: Vec::new(),
            next: Vec::new(),
        };
        let mut nodes: Vec<V2> = Vec::new();
        for pc in &map.pieces {
            for v in &pc.vertices {
                if map.free_point(v) && !nodes.iter().any(|q| (q - v).norm() < 1e-9) {
                    nodes.push(*v);
                }
            }
        }
        let n = nodes.len();
        let mut dist = vec![f64::INFINITY; n * n];
        let mut next = vec![u32::MAX; n * n];
        for i in 0..n {
            dist[i * n + i] = 0.0;
            next[i * n + i] = i as u32;
            for j in i + 1..n {
                if map.free_segment(&nodes[i], &nodes[j]) {
                    let d = (nodes[i] - nodes[j]).norm();
                    dist[i * n + j] = d;
                    dist[j * n + i] = d;
                    next[i * n + j] = j as u32;
                    next[j * n + i] = i as u32;
                }
            }
        }
        for k in 0..n {
            for i in 0..n {
                let dik = dist[i * n + k];
                if !dik.is_finite() {
                    continue;
                }
                for j in 0..n {
                    let c = dik + dist[k * n + j];
                    if c < dist[i * n + j] {
                        dist[i * n + j] = c;
                        next[i * n + j] = next[i * n + k];
                    }
                }
            }
        }
        map.nodes = nodes;
        map.dist = dist;
        map.next = next;
        map
    }

    /// Whether the map has nothing to avoid.
    pub fn is_empty(&self) -> bool {
        self.pieces.is_empty() && self.polygons.is_empty()
    }

    /// Whether the robot's centre may be at `p`: outside every closed
    /// polygon and at least the inflation radius from every obstacle.
    pub fn free_point(&self, p: &V2) -> bool {
        !self.pieces.iter().any(|pc| pc.contains_strict(p))
            && !self.polygons.iter().any(|o| o.contains(p))
    }

    /// Whether the straight segment `a → b` keeps the inflation radius from
    /// every obstacle (its end points assumed free).
    pub fn free_segment(&self, a: &V2, b: &V2) -> bool {
        !self.pieces.iter().any(|pc| pc.blocks(a, b))
    }

    /// Whether a piece's bounding box meets the box `[lo, hi]` (a segment
    /// between two points of the box may then be blocked).
    pub fn touches_box(&self, lo: &V2, hi: &V2) -> bool {
        self.pieces
            .iter()
            .any(|pc| pc.lo.x < hi.x && pc.hi.x > lo.x && pc.lo.y < hi.y && pc.hi.y > lo.y)
    }

    /// The query point `p` with the nodes it sees.
    pub fn anchor(&self, p: V2) -> Anchor {
        let vis = self
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, q)| self.free_segment(&p, q))
            .map(|(i, q)| (i as u32, (q - p).norm()))
            .collect();
        Anchor { p, vis }
    }

    /// Length (m) of the shortest free path `a → b` (`∞` when none).
    pub fn distance(&self, a: &Anchor, b: &Anchor) -> f64 {
        self.best(a, b).0
    }

    fn best(&self, a: &Anchor, b: &Anchor) -> (f64, Option<(u32, u32)>) {
        if self.free_segment(&a.p, &b.p) {
            return ((b.p - a.p).norm(), None);
        }
        let n = self.nodes.len();
        let mut best = (f64::INFINITY, None);
        for &(i, da) in &a.vis {
            for &(j, db) in &b.vis {
                let c = da + self.dist[i as usize * n + j as usize] + db;
                if c < best.0 {
                    best = (c, Some((i, j)));
                }
            }
        }
        best
    }

    /// Distances (m) from every node to `target` (`∞` when apart): with
    /// [`Self::distance_to`] a one-to-many query.
    pub fn to_target(&self, target: &Anchor) -> Vec<f64> {
        let n = self.nodes.len();
        (0..n)
            .map(|i| {
                target
                    .vis
                    .iter()
                    .map(|&(j, d)| self.dist[i * n + j as usize] + d)
                    .fold(f64::INFINITY, f64::min)
            })
            .collect()
    }

    /// Length (m) of the shortest free path from `p` to the target of
    /// `node_dist` ([`Self::to_target`]); `anchor` gives `p`'s visible
    /// nodes when the straight segment is blocked.
    pub fn distance_to(
        &self,
        p: &V2,
        target: &V2,
        node_dist: &[f64],
        anchor: impl FnOnce() -> Anchor,
    ) -> f64 {
        if self.free_segment(p, target) {
            return (target - p).norm();
        }
        anchor()
            .vis
            .iter()
            .map(|&(i, d)| d + node_dist[i as usize])
            .fold(f64::INFINITY, f64::min)
    }

    /// The shortest free path `a → b` as a polyline from `a` to `b` (m),
    /// with its length; `None` when there is none.
    pub fn path(&self, a: &Anchor, b: &Anchor) -> Option<(f64, Vec<V2>)> {
        let (d, via) = self.best(a, b);
        if !d.is_finite() {
            return None;
        }
        let mut out = vec![a.p];
        if let Some((i, j)) = via {
            let n = self.nodes.len();
            let mut k = i;
            out.push(self.nodes[k as usize]);
            while k != j {
                k = self.next[k as usize * n + j as usize];
                if k == u32::MAX {
                    return None;
                }
                out.push(self.nodes[k as usize]);
            }
        }
        out.push(b.p);
        Some((d, out))
    }

    /// Shortest free path between two points (m): length and polyline.
    pub fn shortest_path(&self, a: V2, b: V2) -> Option<(f64, Vec<V2>)> {
        if !(self.free_point(&a) && self.free_point(&b)) {
            return None;
        }
        self.path(&self.anchor(a), &self.anchor(b))
    }
}

/// Where a polygon crosses itself: the first pair of non-adjacent edges
/// `(i, j)` that intersect (edge `i` runs from vertex `i` to `i + 1`).
pub fn self_intersection(o: &Obstacle) -> Option<(usize, usize)> {
    let edges: Vec<(V2, V2)> = o.edges().collect();
    let n = edges.len();
    let closed = o.closed && o.vertices.len() >= 3;
    for i in 0..n {
        for j in i + 1..n {
            let adjacent = j == i + 1 || (closed && i == 0 && j == n - 1);
            if adjacent {
                continue;
            }
            if segments_intersect(&edges[i].0, &edges[i].1, &edges[j].0, &edges[j].1) {
                return Some((i, j));
            }
        }
    }
    None
}

fn orient(a: &V2, b: &V2, c: &V2) -> f64 {
    (b - a).perp(&(c - a))
}

fn segments_intersect(a: &V2, b: &V2, c: &V2, d: &V2) -> bool {
    let (d1, d2) = (orient(c, d, a), orient(c, d, b));
    let (d3, d4) = (orient(a, b, c), orient(a, b, d));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |p: &V2, q: &V2, x: &V2| {
        x.x >= p.x.min(q.x) && x.x <= p.x.max(q.x) && x.y >= p.y.min(q.y) && x.y <= p.y.max(q.y)
    };
    (d1 == 0.0 && on(c, d, a))
        || (d2 == 0.0 && on(c, d, b))
        || (d3 == 0.0 && on(a, b, c))
        || (d4 == 0.0 && on(a, b, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_is_walked_around() {
        let wall = Obstacle::segment(V2::new(-1.0, 1.0), V2::new(1.0, 1.0));
        let m = Roadmap::new(&[wall], 0.3);
        let (d, path) = m
            .shortest_path(V2::new(0.0, 0.0), V2::new(0.0, 2.0))
            .unwrap();
        // Around an end: longer than the corner-to-corner polyline through
        // the wall's end, shorter than one through a point 0.45 m beyond it.
        assert!(d > 2.0 * 2.0f64.sqrt(), "{d}");
        assert!(d < 2.0 * (1.45f64 * 1.45 + 1.0).sqrt(), "{d}");
        assert!(path.len() >= 3);
        for w in path.windows(2) {
            for k in 0..=100 {
                let q = w[0] + (w[1] - w[0]) * (k as f64 / 100.0);
                let c = glance_model::visibility::point_segment_distance(
                    &q,
                    &V2::new(-1.0, 1.0),
                    &V2::new(1.0, 1.0),
                );
                assert!(c >= 0.3 - 1e-9, "{c}");
            }
        }
        // Straight when nothing is in the way.
        let (d, p) = m
            .shortest_path(V2::new(0.0, 0.0), V2::new(1.0, 0.0))
            .unwrap();
        assert!((d - 1.0).abs() < 1e-12 && p.len() == 2);
    }

    #[test]
    fn an_enclosed_point_is_unreachable() {
        let room = Obstacle::segment(V2::new(-1.0, -1.0), V2::new(1.0, -1.0));
        let box_ = Obstacle {
            vertices: vec![
                V2::new(-1.0, -1.0),
                V2::new(1.0, -1.0),
                V2::new(1.0, 1.0),
                V2::new(-1.0, 1.0),
                V2::new(-1.0, -1.0),
            ],
            closed: false,
        };
        let m = Roadmap::new(&[room, box_], 0.2);
        assert!(m
            .shortest_path(V2::new(0.0, 0.0), V2::new(3.0, 0.0))
            .is_none());
        assert!(m
            .shortest_path(V2::new(0.0, 0.0), V2::new(0.3, 0.2))
            .is_some());
    }

    #[test]
    fn a_bow_tie_crosses_itself() {
        let bow = Obstacle::polygon(vec![
            V2::new(0.0, 0.0),
            V2::new(1.0, 1.0),
            V2::new(1.0, 0.0),
            V2::new(0.0, 1.0),
        ]);
        assert_eq!(self_intersection(&bow), Some((0, 2)));
        let sq = Obstacle::rectangle(0.0, 0.0, 1.0, 1.0);
        assert_eq!(self_intersection(&sq), None);
    }
}

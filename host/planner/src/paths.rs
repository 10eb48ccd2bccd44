//! The motion part of the planner's tables: collision-free path lengths
//! between the search's positions, to the gaps' routes and along the
//! detour, and their polylines for the plan ([`crate::roadmap`]).
//!
//! Precomputed per problem: the roadmap, which positions are reachable
//! from the start, per gap whether its route is clear and the distance
//! from every position to its first waypoint, the detour from every
//! position. Moves between positions are straight segments when no
//! inflated obstacle comes near the positions' bounding box (a flag read
//! once); otherwise each move is the roadmap's query, with every
//! position's visible nodes computed once on first use. All lengths are
//! metres, world frame.

use std::sync::OnceLock;

use nalgebra::Vector2;

use crate::problem::{Detour, PlanningProblem};
use crate::roadmap::{Anchor, Roadmap};

type V2 = Vector2<f64>;

/// The smallest rotation (rad, in `[0, π]`) from heading `a` to heading `b`.
pub fn turn(a: f64, b: f64) -> f64 {
    let d = (b - a).rem_euclid(core::f64::consts::TAU);
    d.min(core::f64::consts::TAU - d)
}

/// Collision-free path lengths and polylines for one problem.
pub struct Paths {
    /// The inflated obstacles and their visibility graph.
    pub roadmap: Roadmap,
    /// Positions (m): viewpoints then the start.
    pos: Vec<V2>,
    /// No inflated obstacle near the positions: every move between two
    /// positions is its straight segment.
    straight: bool,
    anchors: Vec<OnceLock<Anchor>>,
    /// Per position: reachable from the start.
    pub reachable: Vec<bool>,
    /// Per gap: its route is clear (its waypoints free, its legs straight
    /// free segments) and its first waypoint reachable.
    pub gap_clear: Vec<bool>,
    /// `approach[p * n_g + g]`: path length (m) from position `p` to the
    /// first waypoint of gap `g`'s route (`∞` when blocked).
    pub approach: Vec<f64>,
    /// `detour[p]`: path length (m) of the detour from position `p` (for a
    /// fixed-cost detour: back to the start).
    pub detour: Vec<f64>,
    /// Length (m) of the detour's own legs (0 for a fixed-cost detour).
    pub detour_legs: f64,
}

impl Paths {
    /// Build for `problem` with positions `pos` (viewpoints, then the
    /// start), the path lengths to the routes computed on up to `threads`
    /// threads.
    pub fn build(problem: &PlanningProblem, pos: &[V2], threads: usize) -> Paths {
        let roadmap = problem.roadmap();
        let n_p = pos.len();
        let n_g = problem.gaps.len();
        let (mut lo, mut hi) = (pos[0], pos[0]);
        for p in pos {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let mut paths = Paths {
            straight: !roadmap.touches_box(&lo, &hi),
            roadmap,
            pos: pos.to_vec(),
            anchors: (0..n_p).map(|_| OnceLock::new()).collect(),
            reachable: vec![true; n_p],
            gap_clear: vec![true; n_g],
            approach: vec![f64::INFINITY; n_p * n_g],
            detour: vec![f64::INFINITY; n_p],
            detour_legs: 0.0,
        };
        let start = n_p - 1;
        let start_ok = paths.roadmap.free_point(&pos[start]);
        let from_start = paths.one_to_many(threads, pos[start]);
        for (r, d) in paths.reachable.iter_mut().zip(&from_start) {
            *r = start_ok && d.is_finite();
        }
        for (g, gap) in problem.gaps.iter().enumerate() {
            let r = &gap.route;
            let clear = r.iter().all(|q| paths.roadmap.free_point(q))
                && r.windows(2)
                    .all(|w| paths.roadmap.free_segment(&w[0], &w[1]));
            let to_first = match r.first() {
                Some(first) if clear => paths.one_to_many(threads, *first),
                _ => vec![f64::INFINITY; n_p],
            };
            paths.gap_clear[g] = clear && to_first[start].is_finite();
            for (p, d) in to_first.iter().enumerate() {
                if paths.gap_clear[g] && paths.reachable[p] {
                    paths.approach[p * n_g + g] = *d;
                }
            }
        }
        match &problem.detour {
            Detour::Route(r) => {
                let mut legs = 0.0;
                for w in r.windows(2) {
                    legs += paths
                        .roadmap
                        .distance(&paths.roadmap.anchor(w[0]), &paths.roadmap.anchor(w[1]));
                }
                paths.detour_legs = legs;
                let to_first = match r.first() {
                    Some(first) => paths.one_to_many(threads, *first),
                    None => vec![f64::INFINITY; n_p],
                };
                for (d, to) in paths.detour.iter_mut().zip(&to_first) {
                    *d = to + legs;
                }
            }
            Detour::Cost(_) => paths.detour = from_start,
        }
        paths
    }

    fn anchor(&self, p: usize) -> &Anchor {
        self.anchors[p].get_or_init(|| self.roadmap.anchor(self.pos[p]))
    }

    /// Path lengths (m) from every position to `target`.
    fn one_to_many(&self, threads: usize, target: V2) -> Vec<f64> {
        if !self.roadmap.free_point(&target) {
            return vec![f64::INFINITY; self.pos.len()];
        }
        let node_dist = self.roadmap.to_target(&self.roadmap.anchor(target));
        crate::par::map(self.pos.len(), threads, |p| {
            self.roadmap
                .distance_to(&self.pos[p], &target, &node_dist, || self.anchor(p).clone())
        })
    }

    /// Path length (m) of the move between positions `a` and `b`.
    #[inline]
    pub fn length(&self, a: usize, b: usize) -> f64 {
        let d = (self.pos[a] - self.pos[b]).norm();
        if self.straight || self.roadmap.free_segment(&self.pos[a], &self.pos[b]) {
            d
        } else {
            self.roadmap.distance(self.anchor(a), self.anchor(b))
        }
    }

    /// Total rotation (rad) of the move between positions `a` and `b`
    /// starting with heading `from` and ending with heading `to`: the robot
    /// turns on the spot to face each leg of the path in turn, then to
    /// `to`; with no move, from `from` to `to`.
    pub fn rotation(&self, a: usize, b: usize, from: f64, to: f64) -> f64 {
        let d = self.pos[b] - self.pos[a];
        if d.norm() < 1e-9 {
            return turn(from, to);
        }
        if self.straight || self.roadmap.free_segment(&self.pos[a], &self.pos[b]) {
            let h = d.y.atan2(d.x);
            return turn(from, h) + turn(h, to);
        }
        let path = self.polyline(a, b);
        let mut total = 0.0;
        let mut h = from;
        for w in path.windows(2) {
            let e = w[1] - w[0];
            if e.norm() > 1e-12 {
                let next = e.y.atan2(e.x);
                total += turn(h, next);
                h = next;
            }
        }
        total + turn(h, to)
    }

    /// The move between positions `a` and `b` as a polyline (m), from `a`
    /// to `b` (the straight segment when there is no path: never asked by
    /// a plan, which moves only between reachable positions).
    pub fn polyline(&self, a: usize, b: usize) -> Vec<V2> {
        if self.straight {
            return vec![self.pos[a], self.pos[b]];
        }
        self.roadmap
            .path(self.anchor(a), self.anchor(b))
            .map(|(_, p)| p)
            .unwrap_or_else(|| vec![self.pos[a], self.pos[b]])
    }

    /// The path from position `a` to the point `q` (m), from `a` to `q`.
    pub fn polyline_to(&self, a: usize, q: V2) -> Vec<V2> {
        self.roadmap
            .path(self.anchor(a), &self.roadmap.anchor(q))
            .map(|(_, p)| p)
            .unwrap_or_else(|| vec![self.pos[a], q])
    }

    /// The path through the waypoints `route` in turn (m), each leg the
    /// shortest free path, without the first waypoint's repetition.
    pub fn polyline_along(&self, route: &[V2]) -> Vec<V2> {
        let mut out: Vec<V2> = route.first().copied().into_iter().collect();
        for w in route.windows(2) {
            let leg = self
                .roadmap
                .shortest_path(w[0], w[1])
                .map(|(_, p)| p)
                .unwrap_or_else(|| vec![w[0], w[1]]);
            out.extend(leg.into_iter().skip(1));
        }
        out
    }
}

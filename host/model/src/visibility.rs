//! Visibility of floor points from a viewpoint (model.md §4–§5): field of view,
//! disparity range, and occlusion by the obstacles of the scene.
//!
//! This module owns the top-view [`Obstacle`] type (a polyline or polygon in
//! the world frame, metres) that the scene files, the planner, the daemon's
//! prior map and the fusion share, and the single question "can the rig at this pose see a vertical
//! segment standing at this floor point?" ([`visibility`]).
//!
//! A vertical segment at world point `p` is *visible* from a pose when
//! 1. it projects into **both** images: `0 ≤ u_r` and `u_l ≤ width − 1`
//!    (columns of the rectified pair, [`Rig::project`]), in front of the rig;
//! 2. its disparity `d = f b / Z` lies in the matcher's range
//!    `[d_min, d_max]`, i.e. `Z ∈ [min_range, max_range]`;
//! 3. the sight lines from **both** optical centres to `p` cross no obstacle
//!    edge. Crossings within [`OCCLUSION_TOLERANCE`] of `p` are ignored, so a
//!    feature on an obstacle's corner or face is seen, while one behind it is
//!    not.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::rig::Rig;

/// Crossings of a sight line with an obstacle edge closer than this to the
/// target point (metres) do not occlude it: the target may be a vertex or lie
/// on an edge of the obstacle it belongs to.
pub const OCCLUSION_TOLERANCE: f64 = 1e-3;

/// A top-view obstacle in the world frame: a chain of vertices (metres),
/// closed into a polygon when `closed` is true. Two vertices with
/// `closed = false` make a wall segment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// Vertices in order, world frame, metres.
    pub vertices: Vec<Vector2<f64>>,
    /// Whether the last vertex joins the first.
    #[serde(default)]
    pub closed: bool,
}

impl Obstacle {
    /// A wall segment from `a` to `b` (world frame, metres).
    pub fn segment(a: Vector2<f64>, b: Vector2<f64>) -> Self {
        Self {
            vertices: vec![a, b],
            closed: false,
        }
    }

    /// An axis-aligned rectangle `[x0, x1] × [y0, y1]` (world frame, metres).
    pub fn rectangle(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Self {
            vertices: vec![
                Vector2::new(x0, y0),
                Vector2::new(x1, y0),
                Vector2::new(x1, y1),
                Vector2::new(x0, y1),
            ],
            closed: true,
        }
    }

    /// The edges of the obstacle as vertex pairs.
    pub fn edges(&self) -> impl Iterator<Item = (Vector2<f64>, Vector2<f64>)> + '_ {
        let n = self.vertices.len();
        let count = if self.closed && n >= 3 {
            n
        } else {
            n.saturating_sub(1)
        };
        (0..count).map(move |i| (self.vertices[i], self.vertices[(i + 1) % n]))
    }

    /// A closed polygon through `vertices` (world frame, metres).
    pub fn polygon(vertices: Vec<Vector2<f64>>) -> Self {
        Self {
            vertices,
            closed: true,
        }
    }

    /// Whether the segment `a → b` crosses an edge of this obstacle anywhere
    /// farther than [`OCCLUSION_TOLERANCE`] from `b`.
    pub fn blocks(&self, a: &Vector2<f64>, b: &Vector2<f64>) -> bool {
        self.blocks_within(a, b, OCCLUSION_TOLERANCE)
    }

    /// Whether the segment `a → b` crosses an edge of this obstacle anywhere
    /// farther than `tolerance` metres from `b` (a feature on the
    /// obstacle's own corner is not occluded by it).
    pub fn blocks_within(&self, a: &Vector2<f64>, b: &Vector2<f64>, tolerance: f64) -> bool {
        let len = (b - a).norm();
        if len <= tolerance {
            return false;
        }
        let t_max = 1.0 - tolerance / len;
        self.edges()
            .any(|(p, q)| matches!(segment_crossing(a, b, &p, &q), Some(t) if t < t_max))
    }

    /// True when `p` is inside the polygon (even-odd rule; an open chain
    /// is taken as closed).
    pub fn contains(&self, p: &Vector2<f64>) -> bool {
        let n = self.vertices.len();
        let mut inside = false;
        for i in 0..n {
            let a = self.vertices[i];
            let b = self.vertices[(i + 1) % n];
            if (a.y > p.y) != (b.y > p.y) {
                let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
                if p.x < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Distance (m) from `p` to the nearest edge.
    pub fn boundary_distance(&self, p: &Vector2<f64>) -> f64 {
        self.edges()
            .map(|(a, b)| point_segment_distance(p, &a, &b))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Distance (m) from `p` to the segment `a → b`.
pub fn point_segment_distance(p: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Parameter `t ∈ [0, 1]` along `a → b` where it meets segment `p → q`, if the
/// two segments intersect (parallel segments never count).
pub fn segment_crossing(
    a: &Vector2<f64>,
    b: &Vector2<f64>,
    p: &Vector2<f64>,
    q: &Vector2<f64>,
) -> Option<f64> {
    let r = b - a;
    let s = q - p;
    let denom = r.x * s.y - r.y * s.x;
    if denom.abs() < 1e-15 {
        return None;
    }
    let ap = p - a;
    let t = (ap.x * s.y - ap.y * s.x) / denom;
    let u = (ap.x * r.y - ap.y * r.x) / denom;
    const E: f64 = 1e-12;
    ((-E..=1.0 + E).contains(&t) && (-E..=1.0 + E).contains(&u)).then_some(t)
}

/// Why a point is or is not seen (see the module docs for the tests, in order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Visibility {
    /// Seen by both cameras, in range, not occluded.
    Visible,
    /// Behind the rig or outside either image.
    OutOfView,
    /// Disparity outside `[d_min, d_max]`: too far or too close.
    OutOfRange,
    /// A sight line from an optical centre crosses an obstacle.
    Occluded,
}

impl Visibility {
    /// True for [`Visibility::Visible`].
    pub fn is_visible(self) -> bool {
        self == Visibility::Visible
    }
}

/// World positions of the left and right optical centres of the rig at
/// `pose` (metres): camera-frame `(∓b/2, 0)`.
pub fn optical_centres(rig: &Rig, pose: &Pose) -> (Vector2<f64>, Vector2<f64>) {
    let h = rig.baseline / 2.0;
    (
        pose.camera_to_world(&Vector2::new(-h, 0.0)),
        pose.camera_to_world(&Vector2::new(h, 0.0)),
    )
}

/// Whether a vertical segment at camera-frame point `p = (X, Z)` (metres)
/// projects into both images.
pub fn in_field_of_view_camera(rig: &Rig, p: &Vector2<f64>) -> bool {
    match rig.project(p) {
        Some((ul, ur)) => ur >= 0.0 && ul <= rig.width as f64 - 1.0,
        None => false,
    }
}

/// Whether the camera-frame depth `Z` (metres) gives a disparity in
/// `[d_min, d_max]`.
pub fn in_range_camera(rig: &Rig, z: f64) -> bool {
    if z <= 0.0 {
        return false;
    }
    let d = rig.f * rig.baseline / z;
    d >= rig.d_min && d <= rig.d_max
}

/// Whether an obstacle blocks either sight line from the optical centres of
/// the rig at `pose` to the world point `p`.
pub fn occluded(rig: &Rig, pose: &Pose, p: &Vector2<f64>, obstacles: &[Obstacle]) -> bool {
    let (l, r) = optical_centres(rig, pose);
    obstacles.iter().any(|o| o.blocks(&l, p) || o.blocks(&r, p))
}

/// Visibility of a vertical segment standing at world point `p` from the rig
/// at `pose`, among `obstacles` (all world frame, metres).
pub fn visibility(rig: &Rig, pose: &Pose, p: &Vector2<f64>, obstacles: &[Obstacle]) -> Visibility {
    let c = pose.world_to_camera(p);
    if !in_field_of_view_camera(rig, &c) {
        Visibility::OutOfView
    } else if !in_range_camera(rig, c.y) {
        Visibility::OutOfRange
    } else if occluded(rig, pose, p, obstacles) {
        Visibility::Occluded
    } else {
        Visibility::Visible
    }
}

/// Shorthand for `visibility(..).is_visible()`.
pub fn is_visible(rig: &Rig, pose: &Pose, p: &Vector2<f64>, obstacles: &[Obstacle]) -> bool {
    visibility(rig, pose, p, obstacles).is_visible()
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    fn forward() -> Pose {
        Pose::new(0.0, 0.0, FRAC_PI_2)
    }

    #[test]
    fn field_of_view_edges() {
        let rig = Rig::default();
        let pose = forward();
        assert_eq!(
            visibility(&rig, &pose, &Vector2::new(0.0, 3.0), &[]),
            Visibility::Visible
        );
        // Behind the rig.
        assert_eq!(
            visibility(&rig, &pose, &Vector2::new(0.0, -3.0), &[]),
            Visibility::OutOfView
        );
        // Half FOV is atan(159.5/320) ≈ 26.5°: 30° off axis is out, 20° in.
        let at = |deg: f64| {
            let a = deg.to_radians();
            Vector2::new(3.0 * a.sin(), 3.0 * a.cos())
        };
        assert_eq!(
            visibility(&rig, &pose, &at(30.0), &[]),
            Visibility::OutOfView
        );
        assert_eq!(
            visibility(&rig, &pose, &at(-30.0), &[]),
            Visibility::OutOfView
        );
        assert!(is_visible(&rig, &pose, &at(20.0), &[]));
        assert!(is_visible(&rig, &pose, &at(-20.0), &[]));
        // Rotating the robot brings the point back into view.
        let turned = Pose::new(0.0, 0.0, FRAC_PI_2 - 30f64.to_radians());
        assert!(is_visible(&rig, &turned, &at(30.0), &[]));
    }

    #[test]
    fn disparity_range_bounds_distance() {
        let rig = Rig::default();
        let pose = forward();
        let max = rig.max_range();
        let min = rig.min_range();
        assert!(is_visible(&rig, &pose, &Vector2::new(0.0, max * 0.99), &[]));
        assert_eq!(
            visibility(&rig, &pose, &Vector2::new(0.0, max * 1.01), &[]),
            Visibility::OutOfRange
        );
        assert!(is_visible(&rig, &pose, &Vector2::new(0.0, min * 1.01), &[]));
        assert_eq!(
            visibility(&rig, &pose, &Vector2::new(0.0, min * 0.99), &[]),
            Visibility::OutOfRange
        );
    }

    #[test]
    fn occlusion_by_wall_and_box() {
        let rig = Rig::default();
        let pose = forward();
        let wall = Obstacle::segment(Vector2::new(-0.5, 2.0), Vector2::new(0.5, 2.0));
        let p = Vector2::new(0.0, 4.0);
        assert_eq!(
            visibility(&rig, &pose, &p, std::slice::from_ref(&wall)),
            Visibility::Occluded
        );
        // A point in front of the wall is seen.
        assert!(is_visible(
            &rig,
            &pose,
            &Vector2::new(0.0, 1.5),
            std::slice::from_ref(&wall)
        ));
        // Only one camera's sight line blocked is still occluded for stereo:
        // a thin post exactly on the left camera's line of sight.
        let (l, _) = optical_centres(&rig, &pose);
        let mid = (l + p) / 2.0;
        let post = Obstacle::segment(mid - Vector2::new(0.01, 0.0), mid + Vector2::new(0.01, 0.0));
        assert!(occluded(&rig, &pose, &p, &[post]));
        // The corners of a box facing the rig are seen, its far corners are not.
        let bx = Obstacle::rectangle(-0.3, 3.0, 0.3, 3.5);
        assert!(is_visible(
            &rig,
            &pose,
            &Vector2::new(-0.3, 3.0),
            std::slice::from_ref(&bx)
        ));
        assert!(is_visible(
            &rig,
            &pose,
            &Vector2::new(0.3, 3.0),
            std::slice::from_ref(&bx)
        ));
        assert_eq!(
            visibility(
                &rig,
                &pose,
                &Vector2::new(0.3, 3.5),
                std::slice::from_ref(&bx)
            ),
            Visibility::Occluded
        );
        // Beside the box is seen.
        assert!(is_visible(&rig, &pose, &Vector2::new(0.8, 4.0), &[bx]));
    }

    #[test]
    fn open_and_closed_edges() {
        let tri = Obstacle {
            vertices: vec![
                Vector2::new(0.0, 0.0),
                Vector2::new(1.0, 0.0),
                Vector2::new(0.0, 1.0),
            ],
            closed: true,
        };
        assert_eq!(tri.edges().count(), 3);
        let open = Obstacle {
            closed: false,
            ..tri.clone()
        };
        assert_eq!(open.edges().count(), 2);
        // The hypotenuse only exists when closed.
        let a = Vector2::new(0.0, 0.0);
        let b = Vector2::new(1.0, 1.0);
        assert!(tri.blocks(&a, &b));
        // The open chain still has its second side x + y = 1.
        assert!(open.blocks(&Vector2::new(2.0, 2.0), &Vector2::new(0.0, 0.0)));
        assert!(!open.blocks(&Vector2::new(2.0, 2.0), &Vector2::new(1.0, 1.0)));
        assert!(Obstacle {
            vertices: vec![],
            closed: true
        }
        .edges()
        .next()
        .is_none());
    }
}

//! What glance knows, as Foxglove's well-known messages: hypotheses as 2σ
//! ellipses (flat elliptic cylinders, one primitive each) and plans as lines
//! in a scene update, the robot pose and the
//! rig as frame transforms, camera images as `mono8` raw images.
//!
//! Frames (Foxglove's 3D panel, z up): `world` is the model's world frame
//! (x, y on the floor, metres; model.md §1) with z up; `base_link` is the
//! robot at its pose (x forward along the heading, y left); `rig` is the
//! stereo rig's optical frame (z forward, x right, y down) at the mount
//! height, so a camera-frame point `(X, Z)` of the model is `(X, ·, Z)` in
//! `rig`.

use foxglove::messages::{
    line_primitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms, KeyValuePair,
    LinePrimitive, Point3, Pose as FoxglovePose, Quaternion, RawImage, SceneEntity,
    SceneEntityDeletion, SceneUpdate, Timestamp, Vector3,
};
use glance_model::gauss::Gaussian2;
use glance_model::geometry::Pose;
use glance_planner::{Plan, PlanNode};

/// The world frame's id.
pub const WORLD_FRAME: &str = "world";
/// The robot's frame id.
pub const ROBOT_FRAME: &str = "base_link";
/// The rig's (optical) frame id.
pub const RIG_FRAME: &str = "rig";

/// Height of an ellipse's disc, metres.
const ELLIPSE_HEIGHT: f64 = 0.01;

/// A foxglove timestamp of Unix nanoseconds.
pub fn timestamp(nanos: u64) -> Timestamp {
    let sec = (nanos / 1_000_000_000).min(u32::MAX as u64) as u32;
    Timestamp::new(sec, (nanos % 1_000_000_000) as u32)
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn point(x: f64, y: f64) -> Point3 {
    Point3 { x, y, z: 0.0 }
}

/// The 2σ ellipse of a Gaussian on the floor (world frame): its semi-axes
/// `(2√λ₁, 2√λ₂)` (m, `λ₁ ≥ λ₂` the eigenvalues of `Σ`) and the angle (rad,
/// from +x) of the first. `None` when the covariance is not SPD or not
/// finite.
pub fn ellipse_2sigma(g: &Gaussian2) -> Option<(f64, f64, f64)> {
    let (a, b, c) = (g.cov[(0, 0)], g.cov[(0, 1)], g.cov[(1, 1)]);
    if ![a, b, c, g.mean.x, g.mean.y].iter().all(|x| x.is_finite()) || !g.is_spd() {
        return None;
    }
    let mid = 0.5 * (a + c);
    let r = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let (l1, l2) = (mid + r, (mid - r).max(0.0));
    let angle = 0.5 * (2.0 * b).atan2(a - c);
    Some((2.0 * l1.sqrt(), 2.0 * l2.sqrt(), angle))
}

/// A Gaussian's 2σ ellipse as a flat cylinder on the floor.
fn ellipse_disc(g: &Gaussian2, color: Color) -> Option<CylinderPrimitive> {
    let (a, b, angle) = ellipse_2sigma(g)?;
    Some(CylinderPrimitive {
        pose: Some(FoxglovePose {
            position: Some(Vector3 {
                x: g.mean.x,
                y: g.mean.y,
                z: 0.5 * ELLIPSE_HEIGHT,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: (0.5 * angle).sin(),
                w: (0.5 * angle).cos(),
            }),
        }),
        size: Some(Vector3 {
            x: 2.0 * a,
            y: 2.0 * b,
            z: ELLIPSE_HEIGHT,
        }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    })
}

/// One entity per mixture `(id, p_none, hypotheses)`: its hypotheses' 2σ
/// ellipses, more opaque the more probable (weight × (1 − `p_none`)), and
/// `p_none` (model.md §3.10) as the entity's metadata. Replaces every
/// entity of the previous update (`deletions`: all).
pub fn mixtures_update<'a>(
    nanos: u64,
    prefix: &str,
    rgb: (f64, f64, f64),
    mixtures: impl Iterator<Item = (u32, f64, Vec<(f64, &'a Gaussian2)>)>,
) -> SceneUpdate {
    let ts = timestamp(nanos);
    let entities = mixtures
        .map(|(id, p_none, hyps)| {
            let known = (1.0 - p_none).clamp(0.0, 1.0);
            SceneEntity {
                timestamp: Some(ts),
                frame_id: WORLD_FRAME.into(),
                id: format!("{prefix}{id}"),
                metadata: vec![KeyValuePair {
                    key: "p_none".into(),
                    value: format!("{p_none:.4}"),
                }],
                cylinders: hyps
                    .into_iter()
                    .filter_map(|(w, g)| {
                        let a = 0.2 + 0.7 * (w * known).clamp(0.0, 1.0);
                        ellipse_disc(g, rgba(rgb.0, rgb.1, rgb.2, a))
                    })
                    .collect(),
                ..Default::default()
            }
        })
        .collect();
    SceneUpdate {
        deletions: vec![SceneEntityDeletion {
            timestamp: Some(ts),
            r#type: foxglove::messages::scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }],
        entities,
    }
}

/// The plan as lines: the next move bold (green), every contingent branch's
/// moves thin (grey), starting at the robot's position.
pub fn plan_update(nanos: u64, pose: &Pose, plan: &Plan) -> SceneUpdate {
    let ts = timestamp(nanos);
    let mut lines = Vec::new();
    let start = [pose.x, pose.y];
    collect_moves(&plan.root, start, true, &mut lines);
    SceneUpdate {
        deletions: vec![SceneEntityDeletion {
            timestamp: Some(ts),
            r#type: foxglove::messages::scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }],
        entities: vec![SceneEntity {
            timestamp: Some(ts),
            frame_id: WORLD_FRAME.into(),
            id: "plan".into(),
            lines,
            ..Default::default()
        }],
    }
}

/// The lines of `node`'s moves from `from` (and, recursively, its
/// branches'); the first is the next move.
fn collect_moves(node: &PlanNode, from: [f64; 2], next: bool, out: &mut Vec<LinePrimitive>) {
    let line = |pts: Vec<[f64; 2]>| LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        thickness: if next { 5.0 } else { 2.0 },
        scale_invariant: true,
        points: pts.iter().map(|p| point(p[0], p[1])).collect(),
        color: Some(if next {
            rgba(0.1, 0.8, 0.2, 1.0)
        } else {
            rgba(0.6, 0.6, 0.6, 0.8)
        }),
        ..Default::default()
    };
    match node {
        PlanNode::GoThrough { path, .. } | PlanNode::Detour { path, .. } => {
            let mut pts = vec![from];
            pts.extend(path.iter().copied());
            out.push(line(pts));
        }
        PlanNode::Observe {
            viewpoint,
            branches,
            ..
        } => {
            out.push(line(vec![from, *viewpoint]));
            for b in branches {
                collect_moves(&b.then, *viewpoint, false, out);
            }
        }
    }
}

/// `world → base_link` at the robot pose and `base_link → rig` at the
/// mount height (m), optical axes.
pub fn transforms(nanos: u64, pose: &Pose, mount_height: f64) -> FrameTransforms {
    let ts = timestamp(nanos);
    let half = 0.5 * pose.theta;
    FrameTransforms {
        transforms: vec![
            FrameTransform {
                timestamp: Some(ts),
                parent_frame_id: WORLD_FRAME.into(),
                child_frame_id: ROBOT_FRAME.into(),
                translation: Some(Vector3 {
                    x: pose.x,
                    y: pose.y,
                    z: 0.0,
                }),
                rotation: Some(Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: half.sin(),
                    w: half.cos(),
                }),
            },
            FrameTransform {
                timestamp: Some(ts),
                parent_frame_id: ROBOT_FRAME.into(),
                child_frame_id: RIG_FRAME.into(),
                translation: Some(Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: mount_height,
                }),
                // Optical axes: z forward (base x), x right (base −y),
                // y down (base −z).
                rotation: Some(Quaternion {
                    x: -0.5,
                    y: 0.5,
                    z: -0.5,
                    w: 0.5,
                }),
            },
        ],
    }
}

/// A `mono8` image in the rig frame.
pub fn mono8(nanos: u64, width: u32, height: u32, pixels: &[u8]) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(nanos)),
        frame_id: RIG_FRAME.into(),
        width,
        height,
        encoding: "mono8".into(),
        step: width,
        data: foxglove::bytes::Bytes::copy_from_slice(pixels),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    /// A feature's `p_none` is its entity's metadata and fades its
    /// ellipses: the same weight with `p_none` 0.5 is drawn fainter.
    #[test]
    fn p_none_is_metadata_and_fades_the_ellipses() {
        let g = Gaussian2::new(Vector2::new(1.0, 2.0), Matrix2::new(0.04, 0.0, 0.0, 0.01));
        let u = mixtures_update(
            7,
            "feature ",
            (0.2, 0.5, 1.0),
            [(1, 0.0, vec![(1.0, &g)]), (2, 0.5, vec![(1.0, &g)])].into_iter(),
        );
        assert_eq!(u.entities.len(), 2);
        let alpha = |i: usize| u.entities[i].cylinders[0].color.as_ref().unwrap().a;
        assert!((alpha(0) - 0.9).abs() < 1e-9 && (alpha(1) - 0.55).abs() < 1e-9);
        assert_eq!(u.entities[1].metadata[0].key, "p_none");
        assert_eq!(u.entities[1].metadata[0].value, "0.5000");
        assert_eq!(u.entities[0].metadata[0].value, "0.0000");
    }

    #[test]
    fn the_ellipse_is_at_two_sigma() {
        let g = Gaussian2::new(Vector2::new(1.0, 2.0), Matrix2::new(0.04, 0.0, 0.0, 0.01));
        let (a, b, angle) = ellipse_2sigma(&g).unwrap();
        assert!((a - 0.4).abs() < 1e-12 && (b - 0.2).abs() < 1e-12 && angle.abs() < 1e-12);
        // Rotated by 30°: the same axes, the angle of the long one.
        let t = 30f64.to_radians();
        let r = Matrix2::new(t.cos(), -t.sin(), t.sin(), t.cos());
        let g = Gaussian2::new(Vector2::new(0.0, 0.0), r * g.cov * r.transpose());
        let (a, b, angle) = ellipse_2sigma(&g).unwrap();
        assert!((a - 0.4).abs() < 1e-12 && (b - 0.2).abs() < 1e-12);
        assert!((angle - t).abs() < 1e-12, "{angle}");
        // The disc spans the 2σ ellipse: its size is the two diameters.
        let d = ellipse_disc(&g, rgba(1.0, 1.0, 1.0, 1.0)).unwrap();
        let size = d.size.unwrap();
        assert!((size.x - 0.8).abs() < 1e-12 && (size.y - 0.4).abs() < 1e-12);
        let bad = Gaussian2::new(Vector2::new(0.0, 0.0), Matrix2::new(1.0, 2.0, 2.0, 1.0));
        assert!(ellipse_2sigma(&bad).is_none());
    }

    #[test]
    fn the_rig_frame_looks_along_the_heading() {
        // Heading +y: base x is world y; the rig's z (optical axis) is
        // base x.
        let t = transforms(0, &Pose::new(1.0, 2.0, std::f64::consts::FRAC_PI_2), 0.5);
        let q = t.transforms[0].rotation.unwrap();
        let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w, q.x, q.y, q.z,
        ));
        let fwd = r * nalgebra::Vector3::x();
        assert!((fwd - nalgebra::Vector3::y()).norm() < 1e-12);
        let q = t.transforms[1].rotation.unwrap();
        let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w, q.x, q.y, q.z,
        ));
        assert!((r * nalgebra::Vector3::z() - nalgebra::Vector3::x()).norm() < 1e-12);
        assert!((r * nalgebra::Vector3::x() + nalgebra::Vector3::y()).norm() < 1e-12);
        assert!((r * nalgebra::Vector3::y() + nalgebra::Vector3::z()).norm() < 1e-12);
    }
}

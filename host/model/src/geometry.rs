//! Frames and poses (model.md §1).
//!
//! * World frame (top view): `x` right, `y` forward, angles counter-clockwise
//!   from `+x`, metres and radians.
//! * Camera frame of the rig: `X` right, `Z` forward along the optical axes,
//!   origin midway between the optical centres.
//!
//! A robot [`Pose`] `(x, y, θ)` places the rig at `(x, y)` looking along `θ`,
//! so the camera's `+Z` is `(cos θ, sin θ)` in the world and its `+X` is
//! `(sin θ, −cos θ)`.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// A robot (and rig) pose in the world frame: position in metres, heading in
/// radians counter-clockwise from `+x`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// World `x`, metres.
    pub x: f64,
    /// World `y`, metres.
    pub y: f64,
    /// Heading, radians counter-clockwise from `+x`.
    pub theta: f64,
}

impl Pose {
    /// A pose from its parts (metres, metres, radians).
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// The position as a vector (metres, world frame).
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// Rotation taking camera-frame `(X, Z)` to world-frame `(x, y)`
    /// directions: its columns are the camera's `+X` and `+Z` in the world.
    pub fn rotation(&self) -> Matrix2<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix2::new(s, c, -c, s)
    }

    /// Camera-frame point `(X, Z)` (metres) to the world frame.
    pub fn camera_to_world(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.rotation() * p + self.position()
    }

    /// World-frame point to the camera frame `(X, Z)` (metres).
    pub fn world_to_camera(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.rotation().transpose() * (p - self.position())
    }

    /// A camera-frame covariance (m²) rotated into the world frame:
    /// `R Σ Rᵀ`.
    pub fn covariance_to_world(&self, cov: &Matrix2<f64>) -> Matrix2<f64> {
        let r = self.rotation();
        r * cov * r.transpose()
    }

    /// A pose at `position` looking at `target` (both world frame, metres).
    pub fn looking_at(position: Vector2<f64>, target: Vector2<f64>) -> Self {
        let d = target - position;
        Self::new(position.x, position.y, d.y.atan2(d.x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_axes_in_world() {
        // Looking along +y, the camera's +X is world +x.
        let p = Pose::new(1.0, 2.0, core::f64::consts::FRAC_PI_2);
        let w = p.camera_to_world(&Vector2::new(1.0, 0.0));
        assert!((w - Vector2::new(2.0, 2.0)).norm() < 1e-12);
        let w = p.camera_to_world(&Vector2::new(0.0, 3.0));
        assert!((w - Vector2::new(1.0, 5.0)).norm() < 1e-12);
    }

    #[test]
    fn round_trip() {
        let p = Pose::new(-0.3, 4.0, 0.7);
        let q = Vector2::new(0.25, 1.5);
        let back = p.world_to_camera(&p.camera_to_world(&q));
        assert!((back - q).norm() < 1e-12);
    }
}

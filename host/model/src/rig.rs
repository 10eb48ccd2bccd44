//! The stereo rig on the host side (f64) and the quantization-error model used
//! to *predict* what an observation from a viewpoint will tell (model.md §1–§3).
//!
//! The firmware computes the same model in `f32` from the measured segments;
//! this module computes it from geometry alone, for viewpoints not yet
//! visited, so the planner can weigh the value of looking.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::gauss::Gaussian2;
use crate::geometry::Pose;

/// Parameters of a rectified, parallel stereo rig (model.md §1 defaults).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rig {
    /// Focal length, pixels.
    pub f: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// Baseline, metres.
    pub baseline: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Height of the optical centres above the floor, metres.
    pub mount_height: f64,
    /// Variance of one edge point's horizontal position, px².
    pub sigma_e2: f64,
    /// Smallest disparity the matcher accepts, pixels (sets the maximum range).
    pub d_min: f64,
    /// Largest disparity the matcher accepts, pixels (sets the minimum range).
    pub d_max: f64,
}

impl Default for Rig {
    fn default() -> Self {
        Self {
            f: 320.0,
            cx: 159.5,
            cy: 119.5,
            baseline: 0.15,
            width: 320,
            height: 240,
            mount_height: 0.5,
            sigma_e2: 1.0 / 12.0,
            d_min: 4.0,
            d_max: 96.0,
        }
    }
}

impl Rig {
    /// Horizontal half field of view, radians.
    pub fn half_fov(&self) -> f64 {
        // The outermost usable column of the left image is 0, of the right
        // width-1; use the narrower of the two half-angles about cx.
        let half = self.cx.min(self.width as f64 - 1.0 - self.cx);
        (half / self.f).atan()
    }

    /// Largest range (m) at which a point still has at least `d_min` disparity.
    pub fn max_range(&self) -> f64 {
        self.f * self.baseline / self.d_min
    }

    /// Smallest range (m), at `d_max` disparity.
    pub fn min_range(&self) -> f64 {
        self.f * self.baseline / self.d_max
    }

    /// Image columns `(u_l, u_r)` of a camera-frame point `(X, Z)`, `Z > 0`.
    pub fn project(&self, p: &Vector2<f64>) -> Option<(f64, f64)> {
        if p.y <= 0.0 {
            return None;
        }
        let ul = self.cx + self.f * (p.x + self.baseline / 2.0) / p.y;
        let ur = self.cx + self.f * (p.x - self.baseline / 2.0) / p.y;
        Some((ul, ur))
    }

    /// Camera-frame point `(X, Z)` from image columns (model.md §3):
    /// `Z = f b / d`, `X = b s / (2 d)`, with `d = u_l − u_r`,
    /// `s = u_l + u_r − 2 cx`.
    pub fn triangulate(&self, ul: f64, ur: f64) -> Option<Vector2<f64>> {
        let d = ul - ur;
        if d <= 0.0 {
            return None;
        }
        let s = ul + ur - 2.0 * self.cx;
        Some(Vector2::new(
            self.baseline * s / (2.0 * d),
            self.f * self.baseline / d,
        ))
    }

    /// Jacobian `∂(X, Z)/∂(u_l, u_r)` at image columns (model.md §3).
    pub fn jacobian(&self, ul: f64, ur: f64) -> Matrix2<f64> {
        let d = ul - ur;
        let s = ul + ur - 2.0 * self.cx;
        let b = self.baseline;
        let d2 = d * d;
        Matrix2::new(
            b * (d - s) / (2.0 * d2),
            b * (d + s) / (2.0 * d2),
            -self.f * b / d2,
            self.f * b / d2,
        )
    }

    /// Camera-frame covariance (m²) of a triangulated point from the
    /// variances of its two image columns (px²): `J diag(σ_l², σ_r²) Jᵀ`.
    pub fn covariance(&self, ul: f64, ur: f64, var_l: f64, var_r: f64) -> Matrix2<f64> {
        let j = self.jacobian(ul, ur);
        j * Matrix2::new(var_l, 0.0, 0.0, var_r) * j.transpose()
    }

    /// Number of image rows a vertical segment spanning heights
    /// `[z_bottom, z_top]` (metres above the floor) covers at range `z`
    /// (metres), clipped to the image.
    pub fn expected_rows(&self, z: f64, z_bottom: f64, z_top: f64) -> f64 {
        if z <= 0.0 {
            return 0.0;
        }
        let v_top = self.cy - self.f * (z_top - self.mount_height) / z;
        let v_bot = self.cy - self.f * (z_bottom - self.mount_height) / z;
        let top = v_top.max(0.0);
        let bot = v_bot.min(self.height as f64 - 1.0);
        (bot - top + 1.0).max(0.0)
    }

    /// Predicted camera-frame position and covariance of a vertical segment
    /// at camera-frame point `p`, spanning `rows` image rows in both images:
    /// each column is a least-squares fit over `rows` edge points evaluated at
    /// their centre, so its variance is `σ_e² / rows` (model.md §2.4).
    pub fn predict_camera(&self, p: &Vector2<f64>, rows: f64) -> Option<Gaussian2> {
        let (ul, ur) = self.project(p)?;
        if rows < 1.0 {
            return None;
        }
        let var = self.sigma_e2 / rows;
        Some(Gaussian2::new(*p, self.covariance(ul, ur, var, var)))
    }

    /// Predicted world-frame observation of a world point seen from `pose`,
    /// for a segment spanning `[z_bottom, z_top]` metres above the floor.
    /// `None` when the point is behind the rig or covers no rows.
    pub fn predict_world(
        &self,
        pose: &Pose,
        world: &Vector2<f64>,
        z_bottom: f64,
        z_top: f64,
    ) -> Option<Gaussian2> {
        let p = pose.world_to_camera(world);
        let rows = self.expected_rows(p.y, z_bottom, z_top);
        let g = self.predict_camera(&p, rows)?;
        Some(Gaussian2::new(*world, pose.covariance_to_world(&g.cov)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangulation_inverts_projection() {
        let rig = Rig::default();
        let p = Vector2::new(0.4, 3.0);
        let (ul, ur) = rig.project(&p).unwrap();
        let q = rig.triangulate(ul, ur).unwrap();
        assert!((p - q).norm() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let rig = Rig::default();
        let (ul, ur) = rig.project(&Vector2::new(-0.7, 2.2)).unwrap();
        let j = rig.jacobian(ul, ur);
        let h = 1e-6;
        let dl = (rig.triangulate(ul + h, ur).unwrap() - rig.triangulate(ul - h, ur).unwrap())
            / (2.0 * h);
        let dr = (rig.triangulate(ul, ur + h).unwrap() - rig.triangulate(ul, ur - h).unwrap())
            / (2.0 * h);
        assert!((j.column(0) - dl).norm() < 1e-6);
        assert!((j.column(1) - dr).norm() < 1e-6);
    }

    #[test]
    fn depth_variance_grows_with_range() {
        let rig = Rig::default();
        let near = rig.predict_camera(&Vector2::new(0.0, 2.0), 100.0).unwrap();
        let far = rig.predict_camera(&Vector2::new(0.0, 4.0), 100.0).unwrap();
        assert!(far.cov[(1, 1)] > 3.9 * near.cov[(1, 1)]);
    }

    #[test]
    fn expected_rows_clip_to_image() {
        let rig = Rig::default();
        // A tall segment close by fills the image.
        assert_eq!(rig.expected_rows(0.5, 0.0, 2.0), 240.0);
        // A 1 m segment from the floor at 5 m: f*1/5 = 64 rows (+1).
        assert!((rig.expected_rows(5.0, 0.0, 1.0) - 65.0).abs() < 1e-9);
    }
}

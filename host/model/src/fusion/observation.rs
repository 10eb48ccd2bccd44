//! What one capture tells: the mixtures of its left segments in the camera
//! frame, and the robot pose at capture (model.md §3–§4).

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2};
use serde::{Deserialize, Serialize};

use crate::gauss::{Gaussian2, Hypothesis};
use crate::geometry::Pose;
use crate::rig::Rig;

/// One hypothesis of an observed mixture: a weight and a **camera-frame**
/// Gaussian `(X, Z)` (metres, m²).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservedHypothesis {
    /// Probability that this match is the true one, in `[0, 1]`.
    pub weight: f64,
    /// Camera-frame position and covariance.
    pub position: Gaussian2,
}

/// Image geometry of the left segment behind an observed mixture (pixels;
/// `v` down). The wire carries it as `glance_protocol::SegmentGeometry`;
/// the link converts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservedSegment {
    /// Top row of the segment.
    pub v_top: f64,
    /// Bottom row of the segment.
    pub v_bottom: f64,
    /// Column at the segment's mid row.
    pub column: f64,
    /// Slope `du/dv`.
    pub slope: f64,
    /// Mean contrast `|g|` (grey levels).
    pub contrast: f64,
}

impl ObservedSegment {
    /// The heights above the floor `(z_bottom, z_top)` (metres) that this
    /// segment spans at camera depth `z` (metres) on `rig`:
    /// `h = mount_height − (v − cy) z / f`.
    pub fn heights(&self, rig: &Rig, z: f64) -> (f64, f64) {
        let h = |v: f64| rig.mount_height - (v - rig.cy) * z / rig.f;
        (h(self.v_bottom).max(0.0), h(self.v_top).max(0.0))
    }
}

/// The mixture of one left segment: its hypotheses (weights summing to 1) and,
/// when known, its image geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservedMixture {
    /// Camera-frame hypotheses.
    pub hypotheses: Vec<ObservedHypothesis>,
    /// Image geometry of the left segment, if reported.
    pub segment: Option<ObservedSegment>,
    /// The probability that none of the hypotheses is the true match
    /// (model.md §3.10; 0 when the source does not estimate it). The
    /// hypotheses' weights are conditional on one of them being true.
    #[serde(default)]
    pub p_none: f64,
}

impl ObservedMixture {
    /// A mixture from `(weight, camera-frame Gaussian)` pairs.
    pub fn new(hypotheses: impl IntoIterator<Item = (f64, Gaussian2)>) -> Self {
        Self {
            hypotheses: hypotheses
                .into_iter()
                .map(|(weight, position)| ObservedHypothesis { weight, position })
                .collect(),
            segment: None,
            p_none: 0.0,
        }
    }

    /// A mixture from decoded wire hypotheses `(weight, [X, Z], covariance
    /// [[σ_XX, σ_XZ], [σ_XZ, σ_ZZ]])` in `f32`, camera frame, metres.
    /// Non-finite values, non-positive weights and covariances that are not
    /// symmetric positive definite are dropped, so bad data cannot poison
    /// the map; the rest are renormalised. `None` when nothing remains.
    pub fn from_decoded(
        decoded: impl IntoIterator<Item = (f32, [f32; 2], [[f32; 2]; 2])>,
    ) -> Option<Self> {
        let mut m = Self {
            hypotheses: Vec::new(),
            segment: None,
            p_none: 0.0,
        };
        for (w, mean, cov) in decoded {
            let w = w as f64;
            let mean = Vector2::new(mean[0] as f64, mean[1] as f64);
            let sxz = 0.5 * (cov[0][1] as f64 + cov[1][0] as f64);
            let cov = Matrix2::new(cov[0][0] as f64, sxz, sxz, cov[1][1] as f64);
            let g = Gaussian2::new(mean, cov);
            let finite = w.is_finite() && mean.iter().all(|x| x.is_finite());
            if finite && w > 0.0 && g.is_spd() {
                m.hypotheses.push(ObservedHypothesis {
                    weight: w,
                    position: g,
                });
            }
        }
        let s: f64 = m.hypotheses.iter().map(|h| h.weight).sum();
        if m.hypotheses.is_empty() || !s.is_finite() || s <= 0.0 {
            return None;
        }
        for h in &mut m.hypotheses {
            h.weight /= s;
        }
        Some(m)
    }
}

/// The world-frame covariance (m²) that a pose covariance `pc` (m², m·rad,
/// rad²) of `pose` adds to a point at camera-frame `camera_mean` (m):
/// `J_p Σ_p J_pᵀ` with `J_p = ∂μ_w/∂(x, y, θ) = [I | ∂R/∂θ μ]` (model.md §4).
pub fn pose_term(pose: &Pose, pc: &Matrix3<f64>, camera_mean: &Vector2<f64>) -> Matrix2<f64> {
    let (s, c) = pose.theta.sin_cos();
    // R = [[s, c], [-c, s]] ⇒ ∂R/∂θ = [[c, -s], [s, c]].
    let dr = Matrix2::new(c, -s, s, c) * camera_mean;
    let jp = Matrix2x3::new(1.0, 0.0, dr.x, 0.0, 1.0, dr.y);
    jp * pc * jp.transpose()
}

/// One capture: the robot pose at capture and the mixtures of its segments.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Robot (rig) pose at capture, world frame.
    pub pose: Pose,
    /// Covariance of the pose `(x, y, θ)` (m², m·rad, rad²) when motion
    /// uncertainty is modelled; `None` for a known pose.
    pub pose_cov: Option<Matrix3<f64>>,
    /// The mixtures, one per left segment, camera frame.
    pub mixtures: Vec<ObservedMixture>,
}

impl Observation {
    /// An observation from a known pose.
    pub fn new(pose: Pose, mixtures: Vec<ObservedMixture>) -> Self {
        Self {
            pose,
            pose_cov: None,
            mixtures,
        }
    }

    /// A camera-frame Gaussian in the world frame (model.md §4):
    /// `μ_w = R μ + t`, `Σ_w = R Σ Rᵀ + J_p Σ_p J_pᵀ` where
    /// `J_p = ∂μ_w/∂(x, y, θ) = [I | ∂R/∂θ μ]` and `Σ_p` the pose covariance.
    pub fn to_world(&self, g: &Gaussian2) -> Gaussian2 {
        let mean = self.pose.camera_to_world(&g.mean);
        let mut cov = self.pose.covariance_to_world(&g.cov);
        if let Some(pc) = &self.pose_cov {
            cov += pose_term(&self.pose, pc, &g.mean);
        }
        cov = (cov + cov.transpose()) * 0.5;
        Gaussian2::new(mean, cov)
    }

    /// The hypotheses of mixture `m` in the world frame.
    pub fn world_hypotheses(&self, m: &ObservedMixture) -> Vec<Hypothesis> {
        m.hypotheses
            .iter()
            .map(|h| Hypothesis {
                weight: h.weight,
                position: self.to_world(&h.position),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    #[test]
    fn to_world_rotates_mean_and_covariance() {
        // Looking along -x: camera +Z is world -x, camera +X is world +y.
        let obs = Observation::new(Pose::new(1.0, 2.0, core::f64::consts::PI), vec![]);
        let g = Gaussian2::new(Vector2::new(0.5, 3.0), Matrix2::new(0.01, 0.0, 0.0, 0.09));
        let w = obs.to_world(&g);
        assert!((w.mean - Vector2::new(-2.0, 2.5)).norm() < 1e-12);
        assert!((w.cov - Matrix2::new(0.09, 0.0, 0.0, 0.01)).norm() < 1e-12);
    }

    #[test]
    fn pose_uncertainty_adds_covariance() {
        let mut obs = Observation::new(Pose::new(0.0, 0.0, FRAC_PI_2), vec![]);
        let g = Gaussian2::new(Vector2::new(0.0, 2.0), Matrix2::identity() * 1e-4);
        let base = obs.to_world(&g);
        // Heading variance only: a point 2 m ahead moves sideways, 2 m per rad.
        obs.pose_cov = Some(Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01));
        let w = obs.to_world(&g);
        assert!((w.cov[(0, 0)] - base.cov[(0, 0)] - 4.0 * 0.01).abs() < 1e-12);
        assert!((w.cov[(1, 1)] - base.cov[(1, 1)]).abs() < 1e-12);
        assert!(w.is_spd());
    }

    #[test]
    fn decoded_mixture_drops_garbage_and_renormalises() {
        let good = [[1e-4f32, 0.0], [0.0, 1e-2]];
        let m = ObservedMixture::from_decoded([
            (0.3f32, [0.1f32, 2.0], good),
            (0.3, [f32::NAN, 2.0], good),
            (0.1, [0.1, 3.0], [[1e-4, 0.0], [0.0, -1e-2]]),
            (-0.2, [0.1, 3.0], good),
            (0.1, [0.2, 2.5], good),
        ])
        .unwrap();
        assert_eq!(m.hypotheses.len(), 2);
        assert!((m.hypotheses[0].weight - 0.75).abs() < 1e-6);
        assert!((m.hypotheses[1].weight - 0.25).abs() < 1e-6);
        assert!(
            ObservedMixture::from_decoded([(1.0f32, [0.0f32, 1.0], [[0.0f32; 2]; 2])]).is_none()
        );
    }

    #[test]
    fn segment_heights_from_rows() {
        let rig = Rig::default();
        // At 3.2 m, 1 px is 1 cm: the principal row is the mount height.
        let s = ObservedSegment {
            v_top: rig.cy - 50.0,
            v_bottom: rig.cy + 20.0,
            column: 100.0,
            slope: 0.0,
            contrast: 40.0,
        };
        let (b, t) = s.heights(&rig, 3.2);
        assert!((t - 1.0).abs() < 1e-12);
        assert!((b - 0.3).abs() < 1e-12);
    }
}

//! Gaussians, hypotheses and features: the paper's uncertainty vocabulary on
//! the floor plane (model.md §3–§4). Positions in metres, covariances in m².

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// χ²(2 dof) quantile at 0.99: the Mahalanobis gate (model.md §4).
pub const CHI2_2_99: f64 = 9.21;

/// A 2-D Gaussian on the floor: mean (m) and covariance (m²), world or camera
/// frame as the owner says.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gaussian2 {
    /// Mean, metres.
    pub mean: Vector2<f64>,
    /// Covariance, m²; symmetric positive definite.
    pub cov: Matrix2<f64>,
}

impl Gaussian2 {
    /// A Gaussian from mean and covariance.
    pub fn new(mean: Vector2<f64>, cov: Matrix2<f64>) -> Self {
        Self { mean, cov }
    }

    /// An isotropic Gaussian with standard deviation `sigma` (m).
    pub fn isotropic(mean: Vector2<f64>, sigma: f64) -> Self {
        Self::new(mean, Matrix2::identity() * sigma * sigma)
    }

    /// Squared Mahalanobis distance between two Gaussians,
    /// `(μ₁ − μ₂)ᵀ (Σ₁ + Σ₂)⁻¹ (μ₁ − μ₂)` (paper eq. 4). Infinite when the
    /// summed covariance is singular.
    pub fn mahalanobis2(&self, other: &Gaussian2) -> f64 {
        let d = self.mean - other.mean;
        match (self.cov + other.cov).try_inverse() {
            Some(inv) => (d.transpose() * inv * d)[(0, 0)],
            None => f64::INFINITY,
        }
    }

    /// Density at `p` (1/m²).
    pub fn pdf(&self, p: &Vector2<f64>) -> f64 {
        let det = self.cov.determinant();
        if det <= 0.0 {
            return 0.0;
        }
        let inv = match self.cov.try_inverse() {
            Some(i) => i,
            None => return 0.0,
        };
        let d = p - self.mean;
        let m = (d.transpose() * inv * d)[(0, 0)];
        (-0.5 * m).exp() / (2.0 * core::f64::consts::PI * det.sqrt())
    }

    /// True when the covariance is symmetric (to 1e-12 relative) and positive
    /// definite.
    pub fn is_spd(&self) -> bool {
        let c = &self.cov;
        let scale = c[(0, 0)].abs().max(c[(1, 1)].abs()).max(1e-300);
        (c[(0, 1)] - c[(1, 0)]).abs() <= 1e-12 * scale && c[(0, 0)] > 0.0 && c.determinant() > 0.0
    }
}

/// One hypothesis of a feature: "the feature is here", with a probability.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hypothesis {
    /// Probability that this hypothesis is the true position, in `[0, 1]`.
    pub weight: f64,
    /// Where the feature is if this hypothesis is true.
    pub position: Gaussian2,
}

/// A feature: an uncertain vertical segment on the floor plan, kept as a
/// mixture of hypotheses whose weights sum to 1 (model.md §4), and the
/// probability that its true position is none of them (§4.10).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    /// Stable identifier within a map or scene.
    pub id: u32,
    /// The mixture; weights sum to 1, conditional on one of them being the
    /// true position.
    pub hypotheses: Vec<Hypothesis>,
    /// The probability, in `[0, 1]`, that the true position is none of the
    /// hypotheses (unknown; model.md §4.10). 0 for data without it.
    #[serde(default)]
    pub p_none: f64,
}

impl Feature {
    /// A feature with a single, certain hypothesis.
    pub fn unambiguous(id: u32, position: Gaussian2) -> Self {
        Self {
            id,
            hypotheses: vec![Hypothesis {
                weight: 1.0,
                position,
            }],
            p_none: 0.0,
        }
    }

    /// True when more than one hypothesis remains.
    pub fn is_ambiguous(&self) -> bool {
        self.hypotheses.len() > 1
    }

    /// The most probable hypothesis, if any.
    pub fn best(&self) -> Option<&Hypothesis> {
        self.hypotheses
            .iter()
            .max_by(|a, b| a.weight.total_cmp(&b.weight))
    }

    /// Mixture density at `p` (1/m²).
    pub fn pdf(&self, p: &Vector2<f64>) -> f64 {
        self.hypotheses
            .iter()
            .map(|h| h.weight * h.position.pdf(p))
            .sum()
    }

    /// Rescale weights to sum to 1 (no-op on an empty or zero-weight feature).
    pub fn normalize(&mut self) {
        let s: f64 = self.hypotheses.iter().map(|h| h.weight).sum();
        if s > 0.0 {
            for h in &mut self.hypotheses {
                h.weight /= s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mahalanobis_of_identical_means_is_zero() {
        let g = Gaussian2::isotropic(Vector2::new(1.0, 2.0), 0.1);
        assert_eq!(g.mahalanobis2(&g), 0.0);
    }

    #[test]
    fn mahalanobis_closed_form() {
        let a = Gaussian2::isotropic(Vector2::new(0.0, 0.0), 1.0);
        let b = Gaussian2::isotropic(Vector2::new(2.0, 0.0), 1.0);
        // d = 2, Σ = 2 I → 4 / 2.
        assert!((a.mahalanobis2(&b) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn pdf_integrates_to_one() {
        let g = Gaussian2::new(
            Vector2::new(0.3, -0.2),
            Matrix2::new(0.04, 0.01, 0.01, 0.02),
        );
        let h = 0.005;
        let mut s = 0.0;
        for i in -200..200 {
            for j in -200..200 {
                s += g.pdf(&Vector2::new(0.3 + i as f64 * h, -0.2 + j as f64 * h)) * h * h;
            }
        }
        assert!((s - 1.0).abs() < 1e-3, "{s}");
    }
}

//! Distances and widths between features (model.md §4, §6; paper eqs. 2, 3, 5).
//!
//! All lengths in metres, variances in m².

use nalgebra::{Matrix2, Vector2};

use crate::gauss::Gaussian2;

/// Distance between two uncertain points (paper eqs. 2–3): mean
/// `μ_d = ‖μ₁ − μ₂‖` and variance `σ_d² = J Σ₁ Jᵀ + J Σ₂ Jᵀ` with
/// `J = (μ₁ − μ₂)ᵀ / ‖μ₁ − μ₂‖`. Returns `(μ_d, σ_d²)`; coincident means
/// give `(0, 0)`.
pub fn distance(a: &Gaussian2, b: &Gaussian2) -> (f64, f64) {
    distance_parts(&a.mean, &a.cov, &b.mean, &b.cov)
}

/// [`distance`] on raw means and covariances.
pub fn distance_parts(
    m1: &Vector2<f64>,
    c1: &Matrix2<f64>,
    m2: &Vector2<f64>,
    c2: &Matrix2<f64>,
) -> (f64, f64) {
    let d = m1 - m2;
    let n = d.norm();
    if n <= 0.0 {
        return (0.0, 0.0);
    }
    let j = d / n;
    let var = (j.transpose() * (c1 + c2) * j)[(0, 0)];
    (n, var.max(0.0))
}

/// A 1-D Gaussian estimate of a width: mean (m) and variance (m²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Width {
    /// Mean, metres.
    pub mean: f64,
    /// Variance, m².
    pub var: f64,
}

/// The result of planning one observation of a width (model.md §4, paper §4.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PredictedFusion {
    /// Posterior variance after the observation, `σ₁² = σ₀² σ_obs² / (σ₀² + σ_obs²)`.
    pub posterior_var: f64,
    /// Variance of the posterior mean before observing,
    /// `σ_w1² = σ₀⁴ / (σ₀² + σ_obs²)`; the posterior mean is `N(w₀, σ_w1²)`.
    pub mean_spread_var: f64,
}

impl Width {
    /// Fuse an observation `z` with variance `obs_var` (1-D Bayes).
    pub fn fuse(&self, z: f64, obs_var: f64) -> Width {
        let s = self.var + obs_var;
        if s <= 0.0 {
            return *self;
        }
        Width {
            mean: (self.mean * obs_var + z * self.var) / s,
            var: self.var * obs_var / s,
        }
    }

    /// Before observing with variance `obs_var`: the posterior variance and
    /// the spread of the posterior mean.
    pub fn predict(&self, obs_var: f64) -> PredictedFusion {
        let s = self.var + obs_var;
        if s <= 0.0 {
            return PredictedFusion {
                posterior_var: 0.0,
                mean_spread_var: 0.0,
            };
        }
        PredictedFusion {
            posterior_var: self.var * obs_var / s,
            mean_spread_var: self.var * self.var / s,
        }
    }
}

/// Standard normal cumulative distribution function.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / core::f64::consts::SQRT_2)
}

/// Outcome probabilities of observing a width (paper eq. 5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// `P(w₁ > W + 3σ₁)`: the gap will be known passable.
    pub passable: f64,
    /// `P(w₁ < W − 3σ₁)`: the gap will be known impassable.
    pub impassable: f64,
    /// The rest: still undecided after the observation.
    pub undecided: f64,
    /// Lower end of the undecided band of the posterior mean, `W − 3σ₁`.
    pub band_low: f64,
    /// Upper end of the undecided band, `W + 3σ₁`.
    pub band_high: f64,
    /// The posterior standard deviation `σ₁`.
    pub posterior_sigma: f64,
    /// The spread `σ_w1` of the posterior mean.
    pub mean_sigma: f64,
}

/// Eq. 5: with prior `width` and observation variance `obs_var`, robot
/// width `robot_width` (m), the probabilities that after the observation the
/// gap is known passable, known impassable, or still undecided.
pub fn outcome(width: &Width, obs_var: f64, robot_width: f64) -> Outcome {
    let p = width.predict(obs_var);
    let s1 = p.posterior_var.max(0.0).sqrt();
    let sw = p.mean_spread_var.max(0.0).sqrt();
    let lo = robot_width - 3.0 * s1;
    let hi = robot_width + 3.0 * s1;
    let (passable, impassable) = if sw > 0.0 {
        (
            1.0 - normal_cdf((hi - width.mean) / sw),
            normal_cdf((lo - width.mean) / sw),
        )
    } else if width.mean > hi {
        (1.0, 0.0)
    } else if width.mean < lo {
        (0.0, 1.0)
    } else {
        (0.0, 0.0)
    };
    let undecided = (1.0 - passable - impassable).max(0.0);
    Outcome {
        passable,
        impassable,
        undecided,
        band_low: lo,
        band_high: hi,
        posterior_sigma: s1,
        mean_sigma: sw,
    }
}

/// Whether a width is already decided without observing: passable when
/// `w > W + 3σ`, impassable when `w < W − 3σ`.
pub fn decided(width: &Width, robot_width: f64) -> Option<bool> {
    let s = width.var.max(0.0).sqrt();
    if width.mean > robot_width + 3.0 * s {
        Some(true)
    } else if width.mean < robot_width - 3.0 * s {
        Some(false)
    } else {
        None
    }
}

/// Predicted observation variance `σ_obs²` (m²) of the width between two
/// world points seen from `pose`, from the quantization model of `rig`
/// (model.md §2.4, §4): each point's covariance is predicted for a vertical
/// segment spanning `[z_bottom, z_top]` metres above the floor, and combined
/// by eq. 3. `None` when either point cannot be predicted (behind the rig or
/// spanning no image rows); visibility is the caller's concern.
pub fn predicted_obs_var(
    rig: &crate::rig::Rig,
    pose: &crate::geometry::Pose,
    p1: &Vector2<f64>,
    p2: &Vector2<f64>,
    z_bottom: f64,
    z_top: f64,
) -> Option<f64> {
    let g1 = rig.predict_world(pose, p1, z_bottom, z_top)?;
    let g2 = rig.predict_world(pose, p2, z_bottom, z_top)?;
    Some(distance(&g1, &g2).1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_closed_form() {
        let a = Gaussian2::new(Vector2::new(-0.4, 0.0), Matrix2::new(0.01, 0.0, 0.0, 0.04));
        let b = Gaussian2::new(Vector2::new(0.4, 0.0), Matrix2::new(0.02, 0.0, 0.0, 0.09));
        let (m, v) = distance(&a, &b);
        assert!((m - 0.8).abs() < 1e-12);
        // J = (±1, 0): only the x variances count.
        assert!((v - 0.03).abs() < 1e-12);
    }

    #[test]
    fn fusion_formulas() {
        let w = Width {
            mean: 0.6,
            var: 0.04,
        };
        let p = w.predict(0.01);
        assert!((p.posterior_var - 0.04 * 0.01 / 0.05).abs() < 1e-15);
        assert!((p.mean_spread_var - 0.04 * 0.04 / 0.05).abs() < 1e-15);
        // Law of total variance: prior = posterior + spread of the mean.
        assert!((p.posterior_var + p.mean_spread_var - w.var).abs() < 1e-15);
        let f = w.fuse(0.7, 0.01);
        assert!((f.mean - (0.6 * 0.01 + 0.7 * 0.04) / 0.05).abs() < 1e-15);
        assert!((f.var - p.posterior_var).abs() < 1e-15);
    }

    #[test]
    fn outcome_sums_to_one_and_matches_integration() {
        for &(mean, var, obs, robot) in &[
            (0.6, 0.01, 0.002, 0.55),
            (0.5, 0.04, 0.01, 0.55),
            (0.9, 0.0025, 0.0004, 0.55),
        ] {
            let w = Width { mean, var };
            let o = outcome(&w, obs, robot);
            assert!((o.passable + o.impassable + o.undecided - 1.0).abs() < 1e-12);
            // Composite Simpson integration of N(w0, σ_w1²) over each region.
            let sw = o.mean_sigma;
            let dens = |x: f64| {
                let z = (x - mean) / sw;
                (-0.5 * z * z).exp() / (sw * (2.0 * core::f64::consts::PI).sqrt())
            };
            let simpson = |a: f64, b: f64| {
                if b <= a {
                    return 0.0;
                }
                let n = 20_000;
                let h = (b - a) / n as f64;
                let mut s = dens(a) + dens(b);
                for i in 1..n {
                    s += dens(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
                }
                s * h / 3.0
            };
            let pp = simpson(o.band_high, mean + 12.0 * sw);
            let pi = simpson(mean - 12.0 * sw, o.band_low);
            assert!((pp - o.passable).abs() < 1e-6, "{pp} vs {}", o.passable);
            assert!((pi - o.impassable).abs() < 1e-6, "{pi} vs {}", o.impassable);
        }
    }

    #[test]
    fn perfect_sensor_leaves_nothing_undecided() {
        let w = Width {
            mean: 0.58,
            var: 0.01,
        };
        let o = outcome(&w, 0.0, 0.55);
        assert_eq!(o.undecided, 0.0);
        assert!((o.passable - (1.0 - normal_cdf((0.55 - 0.58) / 0.1))).abs() < 1e-12);
    }

    #[test]
    fn decided_uses_three_sigma() {
        assert_eq!(
            decided(
                &Width {
                    mean: 1.0,
                    var: 0.01
                },
                0.55
            ),
            Some(true)
        );
        assert_eq!(
            decided(
                &Width {
                    mean: 0.2,
                    var: 0.01
                },
                0.55
            ),
            Some(false)
        );
        assert_eq!(
            decided(
                &Width {
                    mean: 0.6,
                    var: 0.01
                },
                0.55
            ),
            None
        );
    }
}

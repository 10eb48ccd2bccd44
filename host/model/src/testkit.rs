//! Fixtures shared by the tests of this crate and of the crates built on it
//! (feature `testkit`): one first observation with a false match.

use core::f64::consts::FRAC_PI_2;

use nalgebra::Vector2;

use crate::disambiguation::{DisambiguationModel, Lattice};
use crate::gauss::{Feature, Gaussian2, Hypothesis};
use crate::geometry::Pose;
use crate::visibility::optical_centres;

/// The first observation of the tests: rig at the origin looking along +y,
/// a real segment at T = (0.3, 3.0), and a false match of T's left segment
/// with a wrong right segment 4 px further right (so F lies on the ray
/// L1→T, in front of T).
pub struct Scene {
    /// The check.
    pub model: DisambiguationModel,
    /// The first viewpoint.
    pub first: Pose,
    /// The true position (world, m).
    pub t: Vector2<f64>,
    /// The true match seen from `first`.
    pub true_obs: Gaussian2,
    /// The false match seen from `first`.
    pub false_obs: Gaussian2,
}

/// The scene of the struct docs.
// T = (0.3, 3) m lies 3 m ahead of the rig, inside its field of view and
// disparity range, so every prediction below exists.
#[allow(clippy::unwrap_used)]
pub fn scene() -> Scene {
    let model = DisambiguationModel::default();
    let first = Pose::new(0.0, 0.0, FRAC_PI_2);
    let t = Vector2::new(0.3, 3.0);
    let tc = first.world_to_camera(&t);
    let (ul, ur) = model.rig.project(&tc).unwrap();
    let true_obs = model.true_match(&first, &t).unwrap();
    let false_obs = model.false_match(&first, &t, true, ul - ur + 4.0).unwrap();
    Scene {
        model,
        first,
        t,
        true_obs,
        false_obs,
    }
}

impl Scene {
    /// The feature: the true match (0.6) and the false one (0.4).
    pub fn feature(&self) -> Feature {
        Feature {
            id: 0,
            hypotheses: vec![
                Hypothesis {
                    weight: 0.6,
                    position: self.true_obs,
                },
                Hypothesis {
                    weight: 0.4,
                    position: self.false_obs,
                },
            ],
            p_none: 0.0,
        }
    }

    /// A viewpoint whose left optical centre lies on the line L1→T, a
    /// fraction `s` of the way from L1 to T, heading along that line.
    pub fn on_first_left_ray(&self, s: f64) -> Pose {
        let (l1, _) = optical_centres(&self.model.rig, &self.first);
        let l2 = l1 + (self.t - l1) * s;
        let dir = self.t - l1;
        let theta = dir.y.atan2(dir.x);
        let probe = Pose::new(0.0, 0.0, theta);
        // Centre = left centre + (b/2) camera +X.
        let c = l2 + probe.rotation().column(0) * (self.model.rig.baseline / 2.0);
        Pose::new(c.x, c.y, theta)
    }

    /// A viewpoint off to the side, looking at T.
    pub fn lateral(&self) -> Pose {
        Pose::looking_at(Vector2::new(1.8, 0.8), self.t)
    }

    /// The viewpoint lattice around the first viewpoint: `x` in
    /// `[-2, 2]` m, `y` in `[-1, 2]` m, every 0.25 m (17 × 13 points).
    pub fn lattice(&self) -> Lattice {
        Lattice {
            x0: -2.0,
            x1: 2.0,
            y0: -1.0,
            y1: 2.0,
            step: 0.25,
        }
    }
}

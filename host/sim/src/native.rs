//! The firmware's no_std stereo core (`glance_firmware::Qvga`, 320-pixel
//! rows) run natively on one rendered frame, in this process, with the
//! firmware's own wire conversions (`glance_firmware::wire`, the rules the
//! boards' frame sink follows): a mixture with no hypothesis is not sent,
//! hypotheses that cannot be encoded are dropped and counted. What the
//! simulated board ([`crate::board`]) sends for the same frame, computed
//! without the link, for tests and tools that compare the two.

use glance_firmware::{Config, Mixture as CoreMixture, Qvga};
use glance_protocol::{Counters, Mixture};

use crate::camera::StereoFrame;

/// Image width of the firmware core the simulated board runs, pixels.
pub const WIDTH: usize = 320;

/// Per-edge variance floor `σ_e²` of the simulated board, px²: the value
/// `glance eval stereo` calibrates once on the real `motorcycle` pair
/// (docs/evaluation.md), not the firmware default
/// ([`glance_firmware::SIGMA_E2`], the error of noise-free ideal edges).
/// Measured on the simulator (`nees_measured_on_the_demo_world`,
/// docs/demo.md): with it 157 of 166 matched best hypotheses (94.6 %) fall
/// inside the χ²(2) 95 % region, against 32 of 166 with the default.
pub const SIM_SIGMA_E2: f32 = 0.963;

/// The configuration of the simulated board: [`Config::DEFAULT`] with
/// `rig.sigma_e2 =` [`SIM_SIGMA_E2`].
pub const SIM_CONFIG: Config = {
    let mut c = Config::DEFAULT;
    c.rig.sigma_e2 = SIM_SIGMA_E2;
    c
};

/// The firmware core, run natively.
pub struct FirmwareCore {
    core: Box<Qvga>,
}

impl FirmwareCore {
    /// The core with the firmware's default configuration (model.md §1 rig).
    pub fn new() -> Self {
        Self::with_config(Config::DEFAULT)
    }

    /// The core the simulated board runs in the demo: [`SIM_CONFIG`].
    pub fn simulated() -> Self {
        Self::with_config(SIM_CONFIG)
    }

    /// The core with a given configuration.
    pub fn with_config(config: Config) -> Self {
        Self {
            core: Box::new(Qvga::new(config)),
        }
    }

    /// Run one frame in-process (what the board does on `Capture`): the
    /// wire mixtures in segment order and the `ObservationEnd` counters.
    pub fn run(&mut self, frame_id: u32, frame: &StereoFrame) -> (Vec<Mixture>, Counters) {
        self.core.begin(frame_id);
        for (l, r) in frame.rows() {
            // A wrong length is counted by the core (rows_bad_length).
            let _ = self.core.push_rows(l, r);
        }
        // The rules of `glance_firmware::wire::FrameSink`, collecting
        // instead of writing frames.
        let mut out = Vec::new();
        let mut unencodable = 0u32;
        let mut unsent = 0u32;
        let mut sink = glance_firmware::FnSink(|m: &CoreMixture| -> Result<(), ()> {
            if m.hypotheses.is_empty() {
                return Ok(());
            }
            let (wm, bad) = m.to_wire();
            unencodable = unencodable.saturating_add(bad);
            if wm.hypotheses.is_empty() {
                unsent = unsent.saturating_add(1);
            } else {
                out.push(wm);
            }
            Ok(())
        });
        let summary = self.core.finish(&mut sink);
        (out, summary.wire_counters(unencodable, unsent))
    }
}

impl Default for FirmwareCore {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::StereoCamera;
    use crate::demo::DemoScene;
    use glance_link::wire::world_hypotheses;
    use glance_model::rig::Rig;

    #[test]
    fn the_demo_world_gives_mixtures_near_true_corners() {
        let scene = DemoScene::builtin().unwrap();
        let pose = scene.start_pose();
        let cam = StereoCamera::new(Rig::default(), 2.0);
        let frame = cam.render(&scene.world, &pose, 5);
        let mut core = FirmwareCore::new();
        let (mixtures, counters) = core.run(0, &frame);
        assert_eq!(counters.rows, 240);
        assert!(
            mixtures.len() >= 5,
            "{} mixtures, {counters:?}",
            mixtures.len()
        );
        // Most mixtures have a hypothesis near a true vertical edge of the
        // world: within 0.1 m + 6 % of its range (a fraction of a pixel of
        // disparity at these ranges).
        let edges = scene.world.vertical_edges();
        let near = mixtures
            .iter()
            .filter(|m| {
                world_hypotheses(&pose, m).iter().any(|(_, g)| {
                    let range = (g.mean - pose.position()).norm();
                    edges
                        .iter()
                        .any(|e| (e.position - g.mean).norm() < 0.1 + 0.06 * range)
                })
            })
            .count();
        assert!(
            near * 4 >= mixtures.len() * 3,
            "{near} of {}",
            mixtures.len()
        );
    }

    /// NEES of the best hypothesis of each mixture against the nearest true
    /// vertical edge of the demo world, from a fixed set of poses (seeded
    /// camera noise, 2 grey levels as on the simulated board). A mixture
    /// counts when its best hypothesis is within 0.1 m + 6 % of range of a
    /// true edge (the match gate; wrong matches are not position errors)
    /// and no other true edge is within 2 px of that edge in the left image
    /// (blended edges, such as a thin panel's two corners, have no truth).
    /// Returns `(mean NEES, median NEES, count, count inside the χ²(2)
    /// 95 % region)`.
    fn nees_on_demo_world(config: Config) -> (f64, f64, usize, usize) {
        use glance_model::gauss::Gaussian2;
        use glance_model::geometry::Pose;
        let scene = DemoScene::builtin().unwrap();
        let cam = StereoCamera::new(Rig::default(), 2.0);
        let edges = scene.world.vertical_edges();
        let half_pi = std::f64::consts::FRAC_PI_2;
        let poses = [
            Pose::new(0.3, 0.0, half_pi),
            Pose::new(0.3, 1.5, half_pi),
            Pose::new(0.3, 3.0, half_pi),
            Pose::new(-1.0, 2.0, half_pi + 0.1),
            Pose::new(1.2, 2.5, half_pi - 0.15),
            Pose::new(0.0, 3.8, half_pi),
        ];
        let mut nees = Vec::new();
        for (i, pose) in poses.iter().enumerate() {
            for seed in 0..3u64 {
                let frame = cam.render(&scene.world, pose, 100 * i as u64 + seed);
                let mut core = FirmwareCore::with_config(config);
                let (mixtures, _) = core.run(0, &frame);
                for m in &mixtures {
                    let hyps = world_hypotheses(pose, m);
                    let Some((_, g)) = hyps.iter().max_by(|a, b| a.0.total_cmp(&b.0)) else {
                        continue;
                    };
                    let range = (g.mean - pose.position()).norm();
                    let Some(e) = edges.iter().min_by(|a, b| {
                        (a.position - g.mean)
                            .norm()
                            .total_cmp(&(b.position - g.mean).norm())
                    }) else {
                        continue;
                    };
                    // Another true edge within 2 px of it in the left
                    // image (a thin panel's front and back corners) blends
                    // with it: the segment is neither, so no truth.
                    let column = |p: &nalgebra::Vector2<f64>| {
                        Rig::default()
                            .project(&pose.world_to_camera(p))
                            .map(|(ul, _)| ul)
                    };
                    let blended = column(&e.position).is_some_and(|u| {
                        edges.iter().any(|o| {
                            (o.position - e.position).norm() > 1e-9
                                && column(&o.position).is_some_and(|v| (u - v).abs() < 2.0)
                        })
                    });
                    if !blended && (e.position - g.mean).norm() < 0.1 + 0.06 * range {
                        let truth = Gaussian2::new(e.position, nalgebra::Matrix2::zeros());
                        nees.push(g.mahalanobis2(&truth));
                    }
                }
            }
        }
        nees.sort_by(f64::total_cmp);
        let n = nees.len();
        let mean = nees.iter().sum::<f64>() / n.max(1) as f64;
        let median = nees.get(n / 2).copied().unwrap_or(f64::NAN);
        let inside = nees.iter().filter(|&&z| z < CHI2_2_95).count();
        (mean, median, n, inside)
    }

    /// χ²(2) 95 % quantile.
    const CHI2_2_95: f64 = 5.991;

    #[test]
    fn nees_measured_on_the_demo_world() {
        // The firmware default (noise-free detector error) is far too
        // confident on the simulator's noisy, area-sampled edges; the
        // real-camera calibration (SIM_SIGMA_E2) covers them at about the
        // nominal 95 %. A few gross outliers (wrong matches that land near
        // another true edge) dominate the mean at any σ_e², so the
        // coverage and the median are the figures asserted.
        let (mean0, med0, n0, in0) = nees_on_demo_world(Config::DEFAULT);
        let (mean1, med1, n1, in1) = nees_on_demo_world(SIM_CONFIG);
        println!(
            "Config::DEFAULT: NEES mean {mean0:.1} median {med0:.2}, {in0}/{n0} inside chi2(2) 95 %"
        );
        println!(
            "SIM_CONFIG (sigma_e2 {SIM_SIGMA_E2}): NEES mean {mean1:.1} median {med1:.2}, {in1}/{n1} inside chi2(2) 95 %"
        );
        assert!(n0 >= 100 && n1 >= 100, "{n0} {n1}");
        let cov0 = in0 as f64 / n0 as f64;
        let cov1 = in1 as f64 / n1 as f64;
        assert!(cov0 < 0.5, "default coverage {cov0}");
        assert!((0.9..=0.99).contains(&cov1), "calibrated coverage {cov1}");
        assert!(med0 > 10.0, "{med0}");
        assert!(med1 < 2.0 * std::f64::consts::LN_2, "{med1}");
    }
}

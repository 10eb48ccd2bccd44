//! The production [`BoardCore`]: the firmware's no_std stereo core
//! (`glance_firmware::Qvga`, 320-pixel rows) running natively, with the
//! firmware's own wire conversions (`glance_firmware::wire`, the same code
//! the boards run): a mixture with no hypothesis is not sent, hypotheses
//! that cannot be encoded are dropped and counted, `Configure` is applied
//! all-or-nothing and refused with the index of the first bad field.

use glance_firmware::{Config, Mixture as CoreMixture, Qvga};
use glance_protocol::{Capacities, Counters, Mixture, RigParams, Thresholds};

use super::BoardCore;
use crate::sim::StereoFrame;

/// Image width of the firmware core the simulated board runs, pixels.
pub const WIDTH: usize = 320;

/// The firmware core behind the simulated board.
pub struct FirmwareCore {
    core: Box<Qvga>,
    default: Config,
}

impl FirmwareCore {
    /// The core with the firmware's default configuration (SPEC §1 rig).
    pub fn new() -> Self {
        Self::with_config(Config::DEFAULT)
    }

    /// The core with a given configuration.
    pub fn with_config(config: Config) -> Self {
        Self {
            core: Box::new(Qvga::new(config)),
            default: config,
        }
    }

    /// Run one frame in-process (what the board does on `Capture`): the
    /// wire mixtures in segment order and the `ObservationEnd` counters.
    pub fn run(&mut self, frame_id: u32, frame: &StereoFrame) -> (Vec<Mixture>, Counters) {
        let mut out = Vec::new();
        let c = self.observe(frame_id, frame, &mut out);
        (out, c)
    }
}

impl Default for FirmwareCore {
    fn default() -> Self {
        Self::new()
    }
}

impl BoardCore for FirmwareCore {
    fn rig(&self) -> RigParams {
        self.core.config().rig_params(WIDTH as u16)
    }

    fn capacities(&self) -> Capacities {
        self.core.capacities()
    }

    fn configure(&mut self, thresholds: &Thresholds) -> Result<(), u32> {
        let mut c = *self.core.config();
        c.apply(thresholds).map_err(|e| e.field)?;
        self.core.set_config(c);
        Ok(())
    }

    fn reset_config(&mut self) {
        self.core.set_config(self.default);
    }

    fn observe(&mut self, frame_id: u32, frame: &StereoFrame, out: &mut Vec<Mixture>) -> Counters {
        self.core.begin(frame_id);
        for (l, r) in frame.rows() {
            // A wrong length is counted by the core (rows_bad_length).
            let _ = self.core.push_rows(l, r);
        }
        // The rules of `glance_firmware::wire::FrameSink`, collecting
        // instead of writing frames.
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
        summary.wire_counters(unencodable, unsent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::DemoScene;
    use crate::rig::Rig;
    use crate::sim::StereoCamera;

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
                crate::daemon::world_hypotheses(&pose, m)
                    .iter()
                    .any(|(_, g)| {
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

    #[test]
    fn configure_is_range_checked_and_reset_restores_defaults() {
        let mut core = FirmwareCore::new();
        let mut t = core.core.config().thresholds.to_wire();
        t.k = 2;
        assert!(core.configure(&t).is_ok());
        assert_eq!(core.core.config().thresholds.k, 2);
        t.rho_min = 1.5;
        assert_eq!(core.configure(&t), Err(7));
        assert_eq!(
            core.core.config().thresholds.k,
            2,
            "a refused Configure changes nothing"
        );
        core.reset_config();
        assert_eq!(core.core.config().thresholds, Config::DEFAULT.thresholds);
    }
}

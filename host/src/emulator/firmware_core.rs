//! The production [`BoardCore`]: the firmware's no_std stereo core
//! (`glance_firmware::Qvga`, 320-pixel rows) running natively, with the
//! firmware-to-wire conversions a board applies before sending.
//!
//! Conversions (the same rules as the boards' link loop):
//! - a firmware mixture becomes a wire [`Mixture`]: segment geometry in
//!   fixed point ([`SegmentGeometry::new`]), every hypothesis through
//!   [`WireHypothesis::encode`]; a hypothesis that cannot be encoded is
//!   dropped and counted (`hypotheses_unencodable`); a left segment without
//!   any hypothesis is not sent and counted (`unmatched`);
//! - wire [`Thresholds`] become firmware thresholds after a range check,
//!   refused with the index of the first bad field.

use glance_firmware::{
    Config, Mixture as CoreMixture, Qvga, Summary, Thresholds as CoreThresholds,
};
use glance_protocol::{
    Capacities, Counters, Mixture, Polarity, RigParams, SegmentGeometry, Thresholds, WireHypothesis,
};

use super::BoardCore;
use crate::sim::StereoFrame;

/// Image width of the firmware core the simulated board runs, pixels.
pub const WIDTH: usize = 320;

/// The firmware core behind the simulated board.
pub struct FirmwareCore {
    core: Box<Qvga>,
    default: Config,
    mount_height: f32,
    height: u16,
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
            mount_height: 0.5,
            height: 240,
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

/// The wire form of a firmware mixture and the number of hypotheses that
/// could not be encoded; `None` when no hypothesis is left.
pub fn mixture_to_wire(m: &CoreMixture) -> (Option<Mixture>, u32) {
    let g = &m.geometry;
    let segment = SegmentGeometry::new(
        g.v_top,
        g.v_bot,
        g.n,
        g.v_mean,
        g.u,
        g.slope,
        g.contrast,
        match g.polarity {
            glance_firmware::Polarity::Rising => Polarity::Rising,
            glance_firmware::Polarity::Falling => Polarity::Falling,
        },
    );
    let mut out = Mixture {
        segment_index: m.index,
        segment,
        hypotheses: heapless::Vec::new(),
    };
    let mut bad = 0u32;
    for h in &m.hypotheses {
        match WireHypothesis::encode(h.weight, h.mean, h.cov) {
            Ok(w) => {
                if out.hypotheses.push(w).is_err() {
                    bad = bad.saturating_add(1);
                }
            }
            Err(_) => bad = bad.saturating_add(1),
        }
    }
    if out.hypotheses.is_empty() {
        (None, bad)
    } else {
        (Some(out), bad)
    }
}

/// Wire thresholds to firmware thresholds, or the index of the first field
/// out of range (declaration order of [`Thresholds`]).
pub fn thresholds_from_wire(t: &Thresholds) -> Result<CoreThresholds, u32> {
    let finite_pos = |x: f32| x.is_finite() && x > 0.0;
    let checks = [
        t.t_g >= 1 && t.t_g <= 255,
        t.g <= 255,
        t.n_min >= 2,
        finite_pos(t.c_max),
        finite_pos(t.r_max),
        finite_pos(t.d_min),
        finite_pos(t.d_max) && t.d_max > t.d_min,
        t.rho_min.is_finite() && (0.0..=1.0).contains(&t.rho_min),
        finite_pos(t.dc_max),
        finite_pos(t.sigma_c),
        finite_pos(t.sigma_k),
        t.k >= 1 && usize::from(t.k) <= glance_firmware::MAX_HYPOTHESES,
    ];
    if let Some(bad) = checks.iter().position(|ok| !ok) {
        return Err(bad as u32);
    }
    Ok(CoreThresholds {
        t_g: t.t_g as u8,
        gap: t.g as u8,
        n_min: t.n_min,
        c_max: t.c_max,
        r_max: t.r_max,
        d_min: t.d_min,
        d_max: t.d_max,
        rho_min: t.rho_min,
        dc_max: t.dc_max,
        sigma_c: t.sigma_c,
        sigma_k: t.sigma_k,
        k: t.k,
        ..CoreThresholds::DEFAULT
    })
}

fn counters(s: &Summary, unmatched: u32, unencodable: u32) -> Counters {
    let c = &s.counters;
    Counters {
        rows: c.rows,
        rows_bad_length: c.rows_bad_length,
        edge_points_dropped: 0,
        chains_dropped: c.left.chain_overflow.saturating_add(c.right.chain_overflow),
        segments_dropped: c
            .left
            .segment_overflow
            .saturating_add(c.right.segment_overflow),
        rejected_short: 0,
        rejected_slanted: 0,
        rejected_residual: 0,
        segments_left: u32::from(s.segments_left),
        segments_right: u32::from(s.segments_right),
        unmatched,
        candidates_clipped: c.candidates_dropped,
        hypotheses_unencodable: unencodable,
        mixtures_unsent: c.sink_errors,
    }
}

impl BoardCore for FirmwareCore {
    fn rig(&self) -> RigParams {
        let r = &self.core.config().rig;
        let t = &self.core.config().thresholds;
        RigParams {
            f: r.f,
            cx: r.cx,
            cy: r.cy,
            baseline: r.baseline,
            width: WIDTH as u16,
            height: self.height,
            mount_height: self.mount_height,
            sigma_e2: r.sigma_e2,
            d_min: t.d_min,
            d_max: t.d_max,
        }
    }

    fn capacities(&self) -> Capacities {
        Capacities {
            max_width: WIDTH as u16,
            max_edges_per_row: WIDTH as u16,
            max_chains: glance_firmware::QVGA_CHAINS as u16,
            max_segments: glance_firmware::QVGA_SEGMENTS as u16,
            max_hypotheses: glance_firmware::MAX_HYPOTHESES as u8,
        }
    }

    fn configure(&mut self, thresholds: &Thresholds) -> Result<(), u32> {
        let t = thresholds_from_wire(thresholds)?;
        self.core.set_thresholds(t);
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
        let mut unmatched = 0u32;
        let mut unencodable = 0u32;
        let mut sink = glance_firmware::FnSink(|m: &CoreMixture| -> Result<(), ()> {
            let (wire, bad) = mixture_to_wire(m);
            unencodable = unencodable.saturating_add(bad);
            match wire {
                Some(w) => out.push(w),
                None => unmatched = unmatched.saturating_add(1),
            }
            Ok(())
        });
        let summary = self.core.finish(&mut sink);
        counters(&summary, unmatched, unencodable)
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
    fn thresholds_are_range_checked() {
        let mut t = Thresholds {
            t_g: 20,
            g: 2,
            n_min: 10,
            c_max: 0.2,
            r_max: 0.5,
            d_min: 4.0,
            d_max: 96.0,
            rho_min: 0.5,
            dc_max: 0.1,
            sigma_c: 0.05,
            sigma_k: 0.3,
            k: 4,
        };
        assert!(thresholds_from_wire(&t).is_ok());
        t.rho_min = 1.5;
        assert_eq!(thresholds_from_wire(&t), Err(7));
    }
}

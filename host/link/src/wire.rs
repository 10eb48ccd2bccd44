//! The crate boundary between the wire (`glance_protocol`, `f32`, compact)
//! and the model (`glance_model`, `f64`): the board's rig, its mixtures and
//! their segment geometry converted one way or the other. Garbage on the
//! wire (non-finite values, covariances that are not symmetric positive
//! definite) is dropped here, so it cannot reach the map.

use glance_model::fusion::{Observation, ObservedMixture, ObservedSegment};
use glance_model::gauss::Gaussian2;
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_protocol::{Mixture, RigParams, SegmentGeometry};
use nalgebra::{Matrix2, Vector2};

use crate::link::WireObservation;

/// Why the rig of a board's `Hello` cannot be used, naming the first bad
/// field (`rig.f`, …), or `None` when it can: every value finite, `f`,
/// `baseline`, `sigma_e2`, `d_min`, the width and the height positive,
/// `mount_height` not negative, `d_max > d_min`. A `Hello` with such a rig
/// is refused at the link (counted in `LinkStats::frames_refused`), so
/// NaN or infinity from the wire never reaches the map or the planner.
pub fn rig_params_problem(p: &RigParams) -> Option<String> {
    let fields = [
        ("f", p.f, p.f > 0.0),
        ("cx", p.cx, true),
        ("cy", p.cy, true),
        ("baseline", p.baseline, p.baseline > 0.0),
        ("mount_height", p.mount_height, p.mount_height >= 0.0),
        ("sigma_e2", p.sigma_e2, p.sigma_e2 > 0.0),
        ("d_min", p.d_min, p.d_min > 0.0),
        ("d_max", p.d_max, p.d_max > p.d_min),
    ];
    for (name, v, ok) in fields {
        if !v.is_finite() {
            return Some(format!("rig.{name} is {v}, not a finite number"));
        }
        if !ok {
            return Some(format!("rig.{name} = {v} is out of range"));
        }
    }
    if p.width == 0 || p.height == 0 {
        return Some(format!("rig size {}×{} px is empty", p.width, p.height));
    }
    None
}

/// The host rig model of wire rig parameters.
pub fn rig_from_params(p: &RigParams) -> Rig {
    Rig {
        f: p.f as f64,
        cx: p.cx as f64,
        cy: p.cy as f64,
        baseline: p.baseline as f64,
        width: p.width as u32,
        height: p.height as u32,
        mount_height: p.mount_height as f64,
        sigma_e2: p.sigma_e2 as f64,
        d_min: p.d_min as f64,
        d_max: p.d_max as f64,
    }
}

/// Wire rig parameters of a host rig model (rounded to `f32`; sizes
/// saturate at `u16::MAX`).
pub fn params_from_rig(r: &Rig) -> RigParams {
    RigParams {
        f: r.f as f32,
        cx: r.cx as f32,
        cy: r.cy as f32,
        baseline: r.baseline as f32,
        width: r.width.min(u16::MAX as u32) as u16,
        height: r.height.min(u16::MAX as u32) as u16,
        mount_height: r.mount_height as f32,
        sigma_e2: r.sigma_e2 as f32,
        d_min: r.d_min as f32,
        d_max: r.d_max as f32,
    }
}

/// The model's image geometry of a wire segment, pixels (the column at its
/// mid row).
pub fn observed_segment(s: &SegmentGeometry) -> ObservedSegment {
    let mid = 0.5 * (s.v_top as f32 + s.v_bot as f32);
    ObservedSegment {
        v_top: s.v_top as f64,
        v_bottom: s.v_bot as f64,
        column: s.column_at(mid) as f64,
        slope: s.c() as f64,
        contrast: s.contrast() as f64,
    }
}

/// A mixture received from the board as the model's camera-frame mixture:
/// its hypotheses through [`ObservedMixture::from_decoded`] (garbage
/// dropped, renormalised), its segment geometry and its `p_none`
/// ([`observed_p_none`]). `None` when no usable hypothesis remains.
pub fn observed_mixture(m: &Mixture) -> Option<ObservedMixture> {
    let mut out = ObservedMixture::from_decoded(m.hypotheses.iter().map(|h| h.decode()))?;
    out.segment = Some(observed_segment(&m.segment));
    out.p_none = observed_p_none(m);
    Some(out)
}

/// The model's `p_none` of a wire mixture: `none_q16 / 65535` in `f64`,
/// in `[0, 1]` by construction (code 0, the firmware's default model, is
/// exactly 0; 65535 exactly 1).
pub fn observed_p_none(m: &Mixture) -> f64 {
    (f64::from(m.none_q16) / f64::from(u16::MAX)).clamp(0.0, 1.0)
}

/// The model's observation of what the link received, captured at `pose`:
/// every usable mixture, camera frame.
pub fn observation(pose: Pose, obs: &WireObservation) -> Observation {
    Observation::new(
        pose,
        obs.mixtures.iter().filter_map(observed_mixture).collect(),
    )
}

/// The hypotheses of a wire mixture in the world frame, seen from `pose`:
/// `μ_w = R μ + t`, `Σ_w = R Σ Rᵀ` (model.md §4). Non-finite or non-SPD ones are
/// dropped; the weights are as sent (not renormalised).
pub fn world_hypotheses(pose: &Pose, m: &Mixture) -> Vec<(f64, Gaussian2)> {
    m.hypotheses
        .iter()
        .filter_map(|h| {
            let (w, mean, cov) = h.decode();
            let mean = Vector2::new(mean[0] as f64, mean[1] as f64);
            let xz = 0.5 * (cov[0][1] as f64 + cov[1][0] as f64);
            let cov = Matrix2::new(cov[0][0] as f64, xz, xz, cov[1][1] as f64);
            let g = Gaussian2::new(pose.camera_to_world(&mean), pose.covariance_to_world(&cov));
            (w.is_finite() && g.mean.iter().all(|x| x.is_finite()) && g.is_spd())
                .then_some((w as f64, g))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glance_protocol::{Polarity, WireHypothesis};

    #[test]
    fn rig_round_trips_through_the_wire() {
        let rig = Rig::default();
        let back = rig_from_params(&params_from_rig(&rig));
        assert_eq!((back.width, back.height), (rig.width, rig.height));
        assert!((back.sigma_e2 - rig.sigma_e2).abs() < 1e-7);
        assert!((back.f - rig.f).abs() < 1e-4);
    }

    #[test]
    fn world_hypotheses_rotate_with_the_pose() {
        let mut m = Mixture::default();
        let h = WireHypothesis::encode(1.0, [0.5, 2.0], [[1e-4, 0.0], [0.0, 4e-3]]).unwrap();
        m.hypotheses.push(h).unwrap();
        // Looking along +y from (1, 1): camera X is world x, Z is world y.
        let pose = Pose::new(1.0, 1.0, std::f64::consts::FRAC_PI_2);
        let w = world_hypotheses(&pose, &m);
        assert_eq!(w.len(), 1);
        let (_, g) = w[0];
        assert!(
            (g.mean - Vector2::new(1.5, 3.0)).norm() < 1e-3,
            "{:?}",
            g.mean
        );
        // Depth variance lies along world y.
        assert!(g.cov[(1, 1)] > 10.0 * g.cov[(0, 0)]);
    }

    #[test]
    fn wire_mixture_converts() {
        let mut m = Mixture {
            segment_index: 3,
            segment: SegmentGeometry::new(
                40,
                160,
                121,
                100.0,
                150.25,
                0.01,
                35.0,
                Polarity::Rising,
            ),
            ..Default::default()
        };
        let cov = [[4e-6f32, 1e-6], [1e-6, 9e-4]];
        for (w, x, z) in [(0.7f32, 0.1f32, 2.0f32), (0.3, 0.05, 1.6)] {
            let h = WireHypothesis::encode(w, [x, z], cov).unwrap();
            m.hypotheses.push(h).unwrap();
        }
        let o = observed_mixture(&m).unwrap();
        assert_eq!(o.hypotheses.len(), 2);
        let s: f64 = o.hypotheses.iter().map(|h| h.weight).sum();
        assert!((s - 1.0).abs() < 1e-9);
        for (h, (w, x, z)) in o.hypotheses.iter().zip([(0.7, 0.1, 2.0), (0.3, 0.05, 1.6)]) {
            assert!((h.weight - w).abs() < 1e-3);
            assert!((h.position.mean - Vector2::new(x, z)).norm() < 2e-3);
            assert!(h.position.is_spd());
            assert!((h.position.cov[(1, 1)] - 9e-4).abs() < 1e-4);
        }
        let seg = o.segment.unwrap();
        assert_eq!((seg.v_top, seg.v_bottom), (40.0, 160.0));
        assert!((seg.column - 150.25).abs() < 0.05);
        // `p_none`: 0 unless the board estimates it; its code read in f64.
        assert_eq!(o.p_none, 0.0);
        for (q, p) in [(0u16, 0.0), (32768, 32768.0 / 65535.0), (u16::MAX, 1.0)] {
            m.none_q16 = q;
            assert_eq!(observed_mixture(&m).unwrap().p_none, p);
        }
        m.set_p_none(0.3);
        let p = observed_mixture(&m).unwrap().p_none;
        assert!((p - 0.3).abs() <= 0.5 / 65535.0, "{p}");
        // The hypotheses do not depend on it.
        assert_eq!(observed_mixture(&m).unwrap().hypotheses, o.hypotheses);
        // A mixture with no hypotheses is refused.
        m.hypotheses.clear();
        assert!(observed_mixture(&m).is_none());
    }
}

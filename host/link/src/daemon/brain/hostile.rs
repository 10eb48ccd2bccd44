//! Fusion and planning on hostile maps: hypotheses from the wire at the
//! ends of every code's range (weights 0 and 1, σ at 2⁻²⁴ m and at 2²⁰
//! m, correlations at ±tanh 6, means at the range's ends), fused again
//! and again; and gap edges with near-singular covariances and weights at
//! the ends of `(0, 1]` handed to the planner. Nothing panics, the map
//! keeps proper mixtures (finite means, symmetric positive-definite
//! covariances, weights in `(0, 1]` summing to 1), and every plan has a
//! finite expected cost no worse than its first incumbent.

use glance_link_test_prelude::*;
use proptest::prelude::*;

mod glance_link_test_prelude {
    pub use crate::link::WireObservation;
    pub use crate::wire::observation;
    pub use glance_model::fusion::{MapFeature, WorldMap};
    pub use glance_model::gauss::{Feature, Gaussian2, Hypothesis};
    pub use glance_model::geometry::Pose;
    pub use glance_protocol::{Counters, Mixture, Polarity, SegmentGeometry, WireHypothesis};
    pub use nalgebra::{Matrix2, Vector2};
}

use super::{Brain, GapPrior, PriorMap, ViewpointLattice};
use glance_planner::{PlannerOptions, RobotModel};

/// A value at or near the ends of a range, or anywhere in it.
fn edgy(lo: f32, hi: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(lo),
        Just(hi),
        Just(lo + (hi - lo) * 1e-6),
        Just(hi - (hi - lo) * 1e-6),
        lo..hi,
    ]
}

/// A hypothesis as the board would encode it, from hostile values:
/// weight in `[0, 1]`, `X` within ±2·10⁶ m, `Z` in `[0, 2·10⁶]` m, σ from
/// 10⁻⁹ m (below the code's floor) to 10⁶ m, `ρ` up to ±0.999999 (beyond
/// the code's tanh 6).
fn wire_hypothesis() -> impl Strategy<Value = Option<WireHypothesis>> {
    (
        edgy(0.0, 1.0),
        edgy(-2.0e6, 2.0e6),
        edgy(0.0, 2.0e6),
        edgy(1e-9, 1e6),
        edgy(1e-9, 1e6),
        edgy(-0.999_999, 0.999_999),
    )
        .prop_map(|(w, x, z, sx, sz, rho)| {
            let c = rho * sx * sz;
            WireHypothesis::encode(w, [x, z], [[sx * sx, c], [c, sz * sz]]).ok()
        })
}

fn wire_mixture(index: u16) -> impl Strategy<Value = Mixture> {
    (
        proptest::collection::vec(wire_hypothesis(), 1..=4),
        0u16..240,
        0f32..320.0,
        // `none_q16` (protocol version 4): "one of these" (0, the
        // firmware's default), "none of these" (65535), or anything.
        prop_oneof![
            Just(0u16),
            Just(1),
            Just(u16::MAX - 1),
            Just(u16::MAX),
            any::<u16>()
        ],
    )
        .prop_map(move |(hs, top, col, none_q16)| {
            let mut m = Mixture {
                segment_index: index,
                segment: SegmentGeometry::new(
                    top,
                    top.saturating_add(20),
                    21,
                    top as f32 + 10.0,
                    col,
                    0.0,
                    40.0,
                    Polarity::Rising,
                ),
                none_q16,
                ..Default::default()
            };
            for h in hs.into_iter().flatten() {
                let _ = m.hypotheses.push(h);
            }
            m
        })
}

fn observation_of(mixtures: Vec<Mixture>) -> WireObservation {
    WireObservation {
        seq: 0,
        frame_id: 0,
        mixtures,
        counters: Counters::default(),
        missing: 0,
        attempts: 1,
    }
}

/// The demo-like prior: two obstacles, one gap between them at y = 5 m.
fn prior() -> PriorMap {
    use glance_model::visibility::Obstacle;
    let square = |x0: f64, x1: f64| {
        Obstacle::polygon(vec![
            Vector2::new(x0, 5.0),
            Vector2::new(x1, 5.0),
            Vector2::new(x1, 6.0),
            Vector2::new(x0, 6.0),
        ])
    };
    PriorMap {
        obstacles: vec![square(-3.0, -0.4), square(0.4, 3.0)],
        gaps: vec![GapPrior {
            name: "gap".into(),
            edges: [[-0.4, 5.0], [0.4, 5.0]],
            route: vec![[0.0, 5.0], [0.0, 10.0]],
        }],
        detour: vec![
            Vector2::new(-3.5, 4.5),
            Vector2::new(-3.5, 6.5),
            Vector2::new(0.0, 10.0),
        ],
        goal: Vector2::new(0.0, 10.0),
        viewpoints: ViewpointLattice {
            x: [-1.0, 1.0],
            y: [0.0, 4.0],
            spacing: 0.5,
        },
        max_observations: 1,
        robot: RobotModel::default(),
    }
}

fn brain() -> Brain {
    let mut b = Brain::new(prior(), glance_model::rig::Rig::default());
    b.options = PlannerOptions::default();
    b
}

/// The map's mixtures are proper ones.
fn check_map(map: &WorldMap) -> Result<(), TestCaseError> {
    for f in &map.features {
        let hs = &f.feature.hypotheses;
        prop_assert!(!hs.is_empty(), "an empty feature {}", f.feature.id);
        let sum: f64 = hs.iter().map(|h| h.weight).sum();
        prop_assert!((sum - 1.0).abs() < 1e-9, "weights sum to {sum}: {f:?}");
        for h in hs {
            prop_assert!(h.weight > 0.0 && h.weight <= 1.0 + 1e-12, "weight {h:?}");
            prop_assert!(h.position.mean.iter().all(|x| x.is_finite()), "mean {h:?}");
            prop_assert!(h.position.cov.iter().all(|x| x.is_finite()), "cov {h:?}");
            prop_assert!(h.position.is_spd(), "not SPD: {h:?}");
        }
    }
    Ok(())
}

fn check_plan(b: &Brain, pose: &Pose) -> Result<(), TestCaseError> {
    if let Ok((_, plan, _)) = b.plan(pose) {
        prop_assert!(plan.expected_cost.is_finite(), "{plan:?}");
        prop_assert!(
            plan.expected_cost <= plan.initial_incumbent + 1e-9,
            "{plan:?}"
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Hypotheses at the ends of the wire's ranges, fused observation
    /// after observation from nearby poses.
    #[test]
    fn hostile_wire_mixtures_fuse_into_a_proper_map(
        observations in proptest::collection::vec(
            (proptest::collection::vec((0u16..4).prop_flat_map(wire_mixture), 1..6), -0.2f64..0.2, -5f64..5.0),
            1..4,
        ),
    ) {
        let mut b = brain();
        for (mixtures, dx, dtheta) in observations {
            let mut mixtures = mixtures;
            mixtures.sort_by_key(|m| m.segment_index);
            mixtures.dedup_by_key(|m| m.segment_index);
            let pose = Pose::new(dx, 0.0, (90.0 + dtheta).to_radians());
            let obs = observation(pose, &observation_of(mixtures));
            for m in &obs.mixtures {
                prop_assert!((0.0..=1.0).contains(&m.p_none), "p_none {}", m.p_none);
            }
            b.fuse(&obs);
            check_map(&b.map)?;
            check_plan(&b, &pose)?;
        }
    }

    /// Gap edges that are nearly points (σ down to 10⁻⁷ m), nearly lines
    /// (correlation up to 1 − 10⁻⁹), with weights at the ends of `(0, 1]`,
    /// and a far, broad second hypothesis: the planner gives a finite
    /// plan no worse than its first incumbent.
    #[test]
    fn the_planner_copes_with_near_singular_gap_edges(
        sigma in prop_oneof![Just(1e-7f64), Just(1e-4), Just(0.05), 1e-7f64..0.2],
        rho in prop_oneof![Just(0.0f64), Just(0.999_999_999), Just(-0.999_999_999), -0.999f64..0.999],
        w in prop_oneof![Just(1.0f64), Just(1.0 - 1e-12), Just(1e-12), 1e-12f64..1.0],
        dx in -0.05f64..0.05,
    ) {
        let mut b = brain();
        for (id, x) in [(1u32, -0.4 + dx), (2, 0.4 - dx)] {
            let c = rho * sigma * sigma;
            let near = Gaussian2::new(Vector2::new(x, 5.0), Matrix2::new(sigma * sigma, c, c, sigma * sigma));
            let far = Gaussian2::new(Vector2::new(x * 3.0, 2.0), Matrix2::new(1.0, 0.0, 0.0, 4.0));
            let mut hypotheses = vec![Hypothesis { weight: w, position: near }];
            if w < 1.0 {
                hypotheses.push(Hypothesis { weight: 1.0 - w, position: far });
            }
            prop_assume!(hypotheses.iter().all(|h| h.position.is_spd()));
            b.map.features.push(MapFeature {
                feature: Feature {
                    id,
                    hypotheses,
                    p_none: 0.0,
                },
                heights: Some((0.0, 1.0)),
                observations: 1,
                relative_cov: Vec::new(),
                anchor: None,
            });
        }
        let pose = Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        if w >= super::EDGE_MIN_WEIGHT {
            // Both edges are in the map: a plan is made (and checked).
            prop_assert!(b.plan(&pose).is_ok(), "{:?}", b.plan(&pose).err());
        }
        check_plan(&b, &pose)?;
    }
}

//! "None of these" in the update (model.md §4.10).

use super::update::{fuse_relative, relative_at, update_feature, UpdateContext};
use super::*;
use crate::geometry::Pose;
use core::f64::consts::FRAC_PI_2;
use nalgebra::Matrix3;
use proptest::prelude::*;

/// The update without "none of these", as it was before `p_none`: the
/// reference the update must reproduce bit for bit when every `p_none` is 0.
fn reference_update(
    mf: &mut MapFeature,
    observed: &[Tracked],
    capture: &Capture,
    rig: &Rig,
    obstacles: &[Obstacle],
    cfg: &FusionConfig,
) {
    let feature = &mf.feature;
    let relative = |i: usize| relative_at(mf, capture, i);
    let seen: Vec<Hypothesis> = observed.iter().map(|(h, _)| *h).collect();
    let gated: Vec<_> = pairs(&feature.hypotheses, &seen, cfg.gate).collect();
    let mut confirmed = vec![false; feature.hypotheses.len()];
    for &(i, _, _, _) in &gated {
        confirmed[i] = true;
    }
    let mut unseen: Vec<Tracked> = Vec::new();
    for (i, h) in feature.hypotheses.iter().enumerate() {
        if confirmed[i] {
            continue;
        }
        if !is_visible(rig, &capture.pose, &h.position.mean, obstacles) {
            unseen.push((*h, relative(i)));
        }
    }
    let unseen_mass: f64 = unseen.iter().map(|(h, _)| h.weight).sum();
    let confirmed_mass = (1.0 - unseen_mass).max(0.0);
    let total: f64 = gated.iter().map(|p| p.3).sum();
    let mut next: Vec<Tracked> = gated
        .iter()
        .map(|&(i, j, position, l)| {
            let h = Hypothesis {
                weight: if total > 0.0 {
                    confirmed_mass * l / total
                } else {
                    0.0
                },
                position,
            };
            (h, fuse_relative(&relative(i), &observed[j].1))
        })
        .collect();
    next.extend(unseen);
    prune(&mut next, cfg);
    let (hypotheses, relative_cov) = next.into_iter().unzip();
    mf.feature.hypotheses = hypotheses;
    mf.relative_cov = relative_cov;
    if mf.anchor.is_some() {
        mf.anchor = Some(*capture);
    }
}

fn iso(x: f64, y: f64, s: f64) -> Gaussian2 {
    Gaussian2::isotropic(Vector2::new(x, y), s)
}

fn tracked(hs: &[(f64, Gaussian2)]) -> Vec<Tracked> {
    hs.iter()
        .map(|&(weight, position)| (Hypothesis { weight, position }, position.cov))
        .collect()
}

/// A feature of two hypotheses 1 m apart in front of the rig at the origin
/// (looking along +y), both visible, with "none of these" `p`.
fn two_hypotheses(p: f64) -> MapFeature {
    let hs = tracked(&[(0.6, iso(0.0, 3.0, 0.02)), (0.4, iso(0.1, 2.0, 0.02))]);
    let (hypotheses, relative_cov) = hs.into_iter().unzip();
    MapFeature {
        feature: Feature {
            id: 0,
            hypotheses,
            p_none: p,
        },
        heights: None,
        observations: 1,
        relative_cov,
        anchor: None,
    }
}

fn capture() -> Capture {
    Capture {
        index: 1,
        pose: Pose::new(0.0, 0.0, FRAC_PI_2),
        pose_cov: Matrix3::zeros(),
    }
}

fn update(mf: &mut MapFeature, observed: &[Tracked], q: f64) -> FusionReport {
    let rig = Rig::default();
    let cfg = FusionConfig::default();
    let cap = capture();
    let ctx = UpdateContext {
        capture: &cap,
        rig: &rig,
        obstacles: &[],
        cfg: &cfg,
    };
    let mut report = FusionReport::default();
    update_feature(mf, observed, q, &ctx, &mut report);
    report
}

fn weight_sum(f: &Feature) -> f64 {
    f.hypotheses.iter().map(|h| h.weight).sum()
}

#[test]
fn the_none_density_is_one_over_the_visible_area() {
    let rig = Rig::default();
    let a = visible_area(&rig);
    assert!(a > 1.0 && a.is_finite(), "{a}");
    assert_eq!(none_density(&rig), 1.0 / a);
    assert_eq!(sanitize_probability(f64::NAN), 0.0);
    assert_eq!(sanitize_probability(-0.5), 0.0);
    assert_eq!(sanitize_probability(1.5), 1.0);
}

#[test]
fn a_feature_whose_every_hypothesis_is_refuted_moves_to_none() {
    // Observed far from both hypotheses (no gated pair), both visible.
    let far = tracked(&[(0.7, iso(1.5, 4.0, 0.02)), (0.3, iso(-1.0, 5.0, 0.02))]);
    for q in [0.0, 0.3] {
        let mut mf = two_hypotheses(0.3);
        let r = update(&mut mf, &far, q);
        assert_eq!(r.refuted, 2);
        let f = &mf.feature;
        // p / (p + (1 − p) q): 1 for q = 0, 0.3 / 0.51 for q = 0.3.
        let want = 0.3 / (0.3 + 0.7 * q);
        assert!((f.p_none - want).abs() < 1e-12, "q {q}: {}", f.p_none);
        assert!(f.p_none > 0.3);
        // Nothing confirmed: the two keep their conditional weights.
        assert_eq!(f.hypotheses.len(), 2);
        assert!((f.hypotheses[0].weight - 0.6).abs() < 1e-12);
        assert!((f.hypotheses[1].weight - 0.4).abs() < 1e-12);
        assert!((weight_sum(f) - 1.0).abs() < 1e-12);
    }
}

#[test]
fn a_partly_refuted_feature_does_not_confirm_the_rest_blindly() {
    // Only the lighter hypothesis is confirmed; the heavier one is seen and
    // refuted. With p = 0 the survivor would hold all the mass for certain;
    // with "none" the refutation also says the feature may be none of them.
    let near_b = tracked(&[(1.0, iso(0.1, 2.0, 0.02))]);
    let mut mf = two_hypotheses(0.3);
    update(&mut mf, &near_b, 0.0);
    let f = &mf.feature;
    assert_eq!(f.hypotheses.len(), 1);
    assert!(f.p_none > 0.0 && f.p_none < 0.3, "{}", f.p_none);
    let mut old = two_hypotheses(0.0);
    update(&mut old, &near_b, 0.0);
    assert_eq!(old.feature.p_none, 0.0);
}

#[test]
fn a_consistent_observation_lowers_none() {
    let near_a = tracked(&[(0.9, iso(0.0, 3.0, 0.02)), (0.1, iso(0.5, 3.5, 0.02))]);
    for q in [0.0, 0.2] {
        let mut mf = two_hypotheses(0.3);
        update(&mut mf, &near_a, q);
        let f = &mf.feature;
        assert!(f.p_none < 0.3 * 1e-2, "q {q}: {}", f.p_none);
        assert!((weight_sum(f) - 1.0).abs() < 1e-12);
        let best = f.best().unwrap();
        assert!((best.position.mean - Vector2::new(0.0, 3.0)).norm() < 1e-3);
    }
}

#[test]
fn an_observation_that_certainly_missed_changes_nothing() {
    let far = tracked(&[(1.0, iso(1.5, 4.0, 0.02))]);
    let mut mf = two_hypotheses(0.3);
    let before = mf.feature.clone();
    update(&mut mf, &far, 1.0);
    assert!((mf.feature.p_none - 0.3).abs() < 1e-12);
    for (a, b) in mf.feature.hypotheses.iter().zip(&before.hypotheses) {
        assert!((a.weight - b.weight).abs() < 1e-12);
        assert_eq!(a.position, b.position);
    }
}

#[test]
fn a_new_feature_takes_the_observation_s_none() {
    let rig = Rig::default();
    let pose = Pose::new(0.0, 0.0, FRAC_PI_2);
    let mut m = ObservedMixture::new([(1.0, iso(0.0, 3.0, 0.02))]);
    m.p_none = 0.25;
    let mut bad = ObservedMixture::new([(1.0, iso(2.0, 6.0, 0.02))]);
    bad.p_none = f64::NAN;
    let mut map = WorldMap::new();
    map.fuse(&Observation::new(pose, vec![m, bad]), &rig, &[]);
    assert_eq!(map.features[0].p_none(), 0.25);
    assert_eq!(map.features[1].p_none(), 0.0);
}

#[test]
fn old_data_reads_as_none_zero() {
    let f = Feature::unambiguous(4, iso(0.0, 1.0, 0.1));
    let mut v = serde_json::to_value(&f).unwrap();
    assert!(v.as_object_mut().unwrap().remove("p_none").is_some());
    let back: Feature = serde_json::from_value(v).unwrap();
    assert_eq!(back, f);
    let mut g = f.clone();
    g.p_none = 0.125;
    let s = serde_json::to_string(&g).unwrap();
    assert_eq!(serde_json::from_str::<Feature>(&s).unwrap(), g);
}

/// An observed hypothesis around the point: weight, offset (m), σ (m).
type Offset = (f64, f64, f64, f64);

/// One step of a sequence: pose index, hypotheses, the mixture's p_none.
type Step = (usize, Vec<Offset>, f64);

/// A random sequence of observations of one or two points, from a few poses,
/// with hypotheses near or far from the points.
fn arb_sequence() -> impl Strategy<Value = Vec<Step>> {
    let hyp = (0.05f64..1.0, -0.3f64..0.3, -0.6f64..0.6, 0.005f64..0.05);
    let step = (0usize..3, prop::collection::vec(hyp, 1..4), 0.0f64..1.0);
    prop::collection::vec(step, 1..8)
}

fn poses() -> [Pose; 3] {
    [
        Pose::new(0.0, 0.0, FRAC_PI_2),
        Pose::new(0.8, 0.2, 1.9),
        Pose::new(-0.6, 0.3, 1.3),
    ]
}

fn observation(pose: &Pose, hs: &[Offset], q: f64) -> Observation {
    let r = pose.rotation();
    let mut m = ObservedMixture::new(hs.iter().map(|&(w, dx, dy, s)| {
        let g = iso(0.1 + dx, 3.0 + dy, s);
        (
            w,
            Gaussian2::new(pose.world_to_camera(&g.mean), r.transpose() * g.cov * r),
        )
    }));
    let s: f64 = m.hypotheses.iter().map(|h| h.weight).sum();
    m.hypotheses.iter_mut().for_each(|h| h.weight /= s);
    m.p_none = q;
    Observation::new(*pose, vec![m])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Weights and p_none stay a probability over any sequence.
    #[test]
    fn weights_and_none_stay_a_probability(seq in arb_sequence()) {
        let rig = Rig::default();
        let ps = poses();
        let mut map = WorldMap::new();
        for (k, hs, q) in &seq {
            map.fuse(&observation(&ps[*k], hs, *q), &rig, &[]);
            for f in &map.features {
                let p = f.p_none();
                prop_assert!((0.0..=1.0).contains(&p), "p_none {p}");
                prop_assert!(!f.feature.hypotheses.is_empty());
                let s = weight_sum(&f.feature);
                prop_assert!((s - 1.0).abs() < 1e-9, "weights sum to {s}");
                prop_assert!(f.feature.hypotheses.iter().all(|h| h.weight >= 0.0));
            }
        }
    }

    /// With p_none = 0 everywhere the update is the one without "none",
    /// bit for bit.
    #[test]
    fn none_zero_is_the_update_without_none(seq in arb_sequence()) {
        let rig = Rig::default();
        let cfg = FusionConfig::default();
        let ps = poses();
        let mut mf: Option<MapFeature> = None;
        for (k, hs, _) in &seq {
            let obs = observation(&ps[*k], hs, 0.0);
            let observed: Vec<Tracked> = obs
                .world_hypotheses(&obs.mixtures[0])
                .into_iter()
                .map(|h| {
                    let r = obs.pose.covariance_to_world(&h.position.cov);
                    (h, r)
                })
                .collect();
            let cap = Capture { index: 0, pose: obs.pose, pose_cov: Matrix3::zeros() };
            match &mut mf {
                None => {
                    let mut map = WorldMap::new();
                    map.fuse(&obs, &rig, &[]);
                    mf = map.features.first().cloned();
                }
                Some(f) => {
                    let mut want = f.clone();
                    reference_update(&mut want, &observed, &cap, &rig, &[], &cfg);
                    let ctx = UpdateContext { capture: &cap, rig: &rig, obstacles: &[], cfg: &cfg };
                    update_feature(f, &observed, 0.0, &ctx, &mut FusionReport::default());
                    prop_assert_eq!(&*f, &want);
                    prop_assert_eq!(f.feature.p_none, 0.0);
                    if f.feature.hypotheses.is_empty() {
                        break;
                    }
                }
            }
        }
    }
}

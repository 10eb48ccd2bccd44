use super::*;
use crate::disambiguation::DisambiguationModel;
use crate::geometry::Pose;
use crate::rng::SeededRng;
use crate::visibility::optical_centres;
use core::f64::consts::FRAC_PI_2;
use nalgebra::{Matrix2, Matrix3};

/// A random symmetric positive definite covariance of about `scale`² m².
fn spd(rng: &mut SeededRng, scale: f64) -> Matrix2<f64> {
    let a = Matrix2::new(
        rng.next_f64_rounded(),
        rng.next_f64_rounded(),
        rng.next_f64_rounded(),
        rng.next_f64_rounded(),
    ) * scale;
    a * a.transpose() + Matrix2::identity() * scale * scale * 0.01
}

/// A world-frame Gaussian as the camera-frame one seen from `pose`.
fn to_camera(pose: &Pose, g: &Gaussian2) -> Gaussian2 {
    let r = pose.rotation();
    Gaussian2::new(pose.world_to_camera(&g.mean), r.transpose() * g.cov * r)
}

fn mixture(pose: &Pose, hs: &[(f64, Gaussian2)]) -> ObservedMixture {
    ObservedMixture::new(hs.iter().map(|(w, g)| (*w, to_camera(pose, g))))
}

fn weight_near(map: &WorldMap, p: &Vector2<f64>, tol: f64) -> f64 {
    map.features()
        .flat_map(|f| f.hypotheses.iter())
        .filter(|h| (h.position.mean - p).norm() < tol)
        .map(|h| h.weight)
        .sum()
}

#[test]
fn information_form_closed_form() {
    let a = Gaussian2::new(Vector2::new(0.0, 0.0), Matrix2::new(1.0, 0.0, 0.0, 4.0));
    let b = Gaussian2::new(Vector2::new(1.0, 1.0), Matrix2::new(4.0, 0.0, 0.0, 1.0));
    let f = fuse_gaussians(&a, &b).unwrap();
    // Σ = (diag(1, 1/4) + diag(1/4, 1))⁻¹ = 0.8 I; μ = 0.8 (1/4, 1).
    assert!((f.cov - Matrix2::identity() * 0.8).norm() < 1e-12);
    assert!((f.mean - Vector2::new(0.2, 0.8)).norm() < 1e-12);
    // Correlated case against the covariance (Kalman) form.
    let a = Gaussian2::new(Vector2::new(0.1, 2.0), Matrix2::new(0.02, 0.01, 0.01, 0.09));
    let b = Gaussian2::new(
        Vector2::new(0.15, 1.9),
        Matrix2::new(0.05, -0.02, -0.02, 0.03),
    );
    let f = fuse_gaussians(&a, &b).unwrap();
    let k = a.cov * (a.cov + b.cov).try_inverse().unwrap();
    let mean = a.mean + k * (b.mean - a.mean);
    let cov = (Matrix2::identity() - k) * a.cov;
    assert!((f.mean - mean).norm() < 1e-12);
    assert!((f.cov - cov).norm() < 1e-12);
    // Singular input is refused rather than producing garbage.
    let z = Gaussian2::new(Vector2::zeros(), Matrix2::zeros());
    assert!(fuse_gaussians(&a, &z).is_none());
}

#[test]
fn map_update_matches_closed_form() {
    let rig = Rig::default();
    let p1 = Pose::new(0.0, 0.0, FRAC_PI_2);
    let p2 = Pose::new(1.0, 0.5, 2.0);
    let pt = Vector2::new(0.4, 3.0);
    let m = DisambiguationModel::new(rig);
    let g1 = m.true_match(&p1, &pt).unwrap();
    let g2 = m
        .true_match(&p2, &(pt + Vector2::new(0.002, -0.004)))
        .unwrap();
    let mut map = WorldMap::new();
    let r = map.fuse(
        &Observation::new(p1, vec![mixture(&p1, &[(1.0, g1)])]),
        &rig,
        &[],
    );
    assert_eq!(r.created, vec![0]);
    let r = map.fuse(
        &Observation::new(p2, vec![mixture(&p2, &[(1.0, g2)])]),
        &rig,
        &[],
    );
    assert_eq!(r.associated, vec![(0, 0)]);
    assert!(r.created.is_empty());
    let f = &map.features[0];
    assert_eq!(f.observations, 2);
    assert_eq!(f.feature.hypotheses.len(), 1);
    let want = fuse_gaussians(&g1, &g2).unwrap();
    let got = f.feature.hypotheses[0];
    assert!((got.weight - 1.0).abs() < 1e-12);
    assert!((got.position.mean - want.mean).norm() < 1e-9);
    assert!((got.position.cov - want.cov).norm() < 1e-9 * want.cov.norm());
    // The weights of two hand-made two-hypothesis mixtures: only (a1, b1) and
    // (a2, b2) gate; posterior ∝ w v N(0; 0, Σa + Σb).
    let a1 = Gaussian2::isotropic(Vector2::new(0.0, 3.0), 0.05);
    let a2 = Gaussian2::isotropic(Vector2::new(0.0, 2.0), 0.05);
    let b1 = Gaussian2::isotropic(Vector2::new(0.0, 3.0), 0.05);
    let b2 = Gaussian2::isotropic(Vector2::new(0.0, 2.0), 0.10);
    let mut map = WorldMap::new();
    let _ = map.insert(
        vec![
            Hypothesis {
                weight: 0.5,
                position: a1,
            },
            Hypothesis {
                weight: 0.5,
                position: a2,
            },
        ],
        None,
    );
    map.fuse(
        &Observation::new(p1, vec![mixture(&p1, &[(0.7, b1), (0.3, b2)])]),
        &rig,
        &[],
    );
    let l1 = 0.5 * 0.7 / (2.0 * core::f64::consts::PI * 0.005);
    let l2 = 0.5 * 0.3 / (2.0 * core::f64::consts::PI * 0.0125);
    let w1 = weight_near(&map, &Vector2::new(0.0, 3.0), 1e-9);
    assert!((w1 - l1 / (l1 + l2)).abs() < 1e-12, "{w1}");
}

#[test]
fn fusing_in_either_order_gives_the_same_map() {
    let rig = Rig::default();
    let m = DisambiguationModel::new(rig);
    let pa = Pose::new(-0.5, 0.0, 1.4);
    let pb = Pose::new(0.7, 0.4, 1.9);
    let t1 = Vector2::new(0.2, 3.0);
    let t2 = Vector2::new(-0.6, 3.5);
    let obs = |p: &Pose| {
        let tc = p.world_to_camera(&t1);
        let (ul, ur) = rig.project(&tc).unwrap();
        // A near miss of the truth (not identical means) and a false match.
        let near = m.true_match(p, &(t1 + Vector2::new(0.003, 0.01))).unwrap();
        let fals = m.false_match(p, &t1, false, ul - ur - 3.0).unwrap();
        Observation::new(
            *p,
            vec![
                mixture(p, &[(0.55, near), (0.45, fals)]),
                mixture(p, &[(1.0, m.true_match(p, &t2).unwrap())]),
            ],
        )
    };
    let (oa, ob) = (obs(&pa), obs(&pb));
    let mut ab = WorldMap::new();
    ab.fuse(&oa, &rig, &[]);
    ab.fuse(&ob, &rig, &[]);
    let mut ba = WorldMap::new();
    ba.fuse(&ob, &rig, &[]);
    ba.fuse(&oa, &rig, &[]);
    let flat = |map: &WorldMap| {
        let mut v: Vec<Hypothesis> = map.features().flat_map(|f| f.hypotheses.clone()).collect();
        v.sort_by(|a, b| {
            a.position
                .mean
                .x
                .total_cmp(&b.position.mean.x)
                .then(a.position.mean.y.total_cmp(&b.position.mean.y))
        });
        v
    };
    let (x, y) = (flat(&ab), flat(&ba));
    assert_eq!(ab.features.len(), 2);
    assert_eq!(x.len(), y.len());
    assert!(!x.is_empty());
    for (h, k) in x.iter().zip(&y) {
        assert!((h.weight - k.weight).abs() < 1e-12);
        assert!((h.position.mean - k.position.mean).norm() < 1e-12);
        assert!((h.position.cov - k.position.cov).norm() < 1e-15);
    }
}

#[test]
fn covariance_stays_spd_over_many_fusions() {
    let rig = Rig::default();
    let pose = Pose::new(0.0, 0.0, FRAC_PI_2);
    let mut rng = SeededRng::new(7);
    let mut map = WorldMap::new();
    let centre = Vector2::new(0.1, 2.5);
    let mut last_det = f64::INFINITY;
    for k in 0..200 {
        // Ill-conditioned covariances at random orientations, scale 1–30 mm.
        let scale = 0.001 + 0.03 * rng.next_f64_rounded();
        let g = Gaussian2::new(centre, spd(&mut rng, scale));
        map.fuse(
            &Observation::new(pose, vec![mixture(&pose, &[(1.0, g)])]),
            &rig,
            &[],
        );
        assert_eq!(map.features.len(), 1, "step {k}");
        let h = map.features[0].feature.hypotheses[0];
        assert!(h.position.is_spd(), "step {k}: {:?}", h.position.cov);
        let det = h.position.cov.determinant();
        assert!(det <= last_det * (1.0 + 1e-9), "information only grows");
        last_det = det;
    }
}

/// The false-match scene of `disambiguation::tests`: rig at the origin
/// looking along +y, T = (0.3, 3), F on the ray L1→T 4 px nearer.
fn first_map() -> (
    WorldMap,
    DisambiguationModel,
    Pose,
    Vector2<f64>,
    Gaussian2,
    Gaussian2,
) {
    let model = DisambiguationModel::default();
    let first = Pose::new(0.0, 0.0, FRAC_PI_2);
    let t = Vector2::new(0.3, 3.0);
    let (ul, ur) = model.rig.project(&first.world_to_camera(&t)).unwrap();
    let tg = model.true_match(&first, &t).unwrap();
    let fg = model.false_match(&first, &t, true, ul - ur + 4.0).unwrap();
    let mut map = WorldMap::new();
    map.fuse(
        &Observation::new(first, vec![mixture(&first, &[(0.6, tg), (0.4, fg)])]),
        &model.rig,
        &[],
    );
    assert_eq!(map.features[0].feature.hypotheses.len(), 2);
    (map, model, first, t, tg, fg)
}

/// The second observation from `v`: the truth `truth` and the worst false
/// match the geometry allows (the minimum over the four cases of distance
/// to `other`), with weights 0.6 / 0.4.
fn second_observation(
    model: &DisambiguationModel,
    v: &Pose,
    truth: &Vector2<f64>,
    other: &Gaussian2,
) -> Observation {
    let minima = model.case_minima(v, truth, other).unwrap();
    let worst = minima
        .iter()
        .min_by(|a, b| a.distance2.total_cmp(&b.distance2))
        .and_then(|m| m.position)
        .unwrap();
    let tg = model.true_match(v, truth).unwrap();
    Observation::new(*v, vec![mixture(v, &[(0.6, tg), (0.4, worst)])])
}

#[test]
fn viewpoint_in_search_area_refutes_the_false_match() {
    let (mut map, model, _, t, tg, fg) = first_map();
    let v = Pose::looking_at(Vector2::new(1.8, 0.8), t);
    assert!(
        model.resolves(&v, &map.features[0].feature, &[]),
        "v is in the search area"
    );
    let r = map.fuse(&second_observation(&model, &v, &t, &fg), &model.rig, &[]);
    assert_eq!(r.associated, vec![(0, 0)]);
    assert_eq!(r.refuted, 1);
    assert!(weight_near(&map, &fg.mean, 0.05) < PRUNE_EPSILON);
    assert!(weight_near(&map, &t, 0.01) > 1.0 - PRUNE_EPSILON);
    assert!(!map.features[0].feature.is_ambiguous());
    let _ = tg;

    // The other way round: F is the real segment. Seen from the same
    // viewpoint, T is refuted and F holds the weight.
    let (mut map, model, _, _, tg, fg) = first_map();
    map.fuse(
        &second_observation(&model, &v, &fg.mean, &tg),
        &model.rig,
        &[],
    );
    assert!(weight_near(&map, &t, 0.01) < PRUNE_EPSILON);
    assert!(weight_near(&map, &fg.mean, 0.01) > 1.0 - PRUNE_EPSILON);
}

#[test]
fn viewpoint_outside_search_area_may_leave_the_ambiguity() {
    // The second rig's left centre on the line L1→T: a repeated false match
    // of T's left segment lands on F, which it therefore confirms. The
    // ambiguity remains (both hypotheses keep weight above ε).
    let (mut map, model, first, t, _, fg) = first_map();
    let (l1, _) = optical_centres(&model.rig, &first);
    let dir = t - l1;
    let theta = dir.y.atan2(dir.x);
    let l2 = l1 + dir * 0.4;
    let c = l2 + Pose::new(0.0, 0.0, theta).rotation().column(0) * (model.rig.baseline / 2.0);
    let v = Pose::new(c.x, c.y, theta);
    assert!(
        !model.resolves(&v, &map.features[0].feature, &[]),
        "v is outside the search area"
    );
    let r = map.fuse(&second_observation(&model, &v, &t, &fg), &model.rig, &[]);
    assert_eq!(r.refuted, 0);
    let wf = weight_near(&map, &fg.mean, 0.05);
    let wt = weight_near(&map, &t, 0.01);
    assert!(wf > PRUNE_EPSILON, "F survives: {wf}");
    assert!(wt > PRUNE_EPSILON, "T survives: {wt}");
    assert!(map.features[0].feature.is_ambiguous());
    // The same viewpoint with an unambiguous second observation (no false
    // match this time) does refute F: the rule refutes what a seeing
    // viewpoint failed to confirm.
    let (mut map, model, _, t, _, _) = first_map();
    let tg = model.true_match(&v, &t).unwrap();
    map.fuse(
        &Observation::new(v, vec![mixture(&v, &[(1.0, tg)])]),
        &model.rig,
        &[],
    );
    assert!(!map.features[0].feature.is_ambiguous());
}

#[test]
fn unseen_hypotheses_are_left_as_they_were() {
    let (map0, model, _, t, _, fg) = first_map();
    let v = Pose::looking_at(Vector2::new(1.8, 0.8), t);
    // A short wall hides F, not T, from v.
    let dir = (fg.mean - Vector2::new(1.8, 0.8)).normalize();
    let mid = Vector2::new(1.8, 0.8) + dir * 0.8;
    let n = Vector2::new(-dir.y, dir.x) * 0.07;
    let wall = Obstacle::segment(mid - n, mid + n);
    assert!(!is_visible(
        &model.rig,
        &v,
        &fg.mean,
        std::slice::from_ref(&wall)
    ));
    assert!(is_visible(&model.rig, &v, &t, std::slice::from_ref(&wall)));
    let mut map = map0.clone();
    let tg = model.true_match(&v, &t).unwrap();
    let r = map.fuse(
        &Observation::new(v, vec![mixture(&v, &[(1.0, tg)])]),
        &model.rig,
        &[wall],
    );
    assert_eq!((r.refuted, r.kept_unseen), (0, 1));
    let before = map0.features[0].feature.hypotheses[1];
    let kept = map.features[0]
        .feature
        .hypotheses
        .iter()
        .find(|h| (h.position.mean - fg.mean).norm() < 1e-12)
        .copied()
        .unwrap();
    assert_eq!(kept, before);
    assert!((weight_near(&map, &t, 0.01) - 0.6).abs() < 1e-12);

    // A feature out of view is untouched, and a mixture elsewhere is new.
    let mut map = map0.clone();
    let away = Pose::new(0.0, 0.0, -FRAC_PI_2);
    let other = model.true_match(&away, &Vector2::new(0.0, -2.0)).unwrap();
    let r = map.fuse(
        &Observation::new(away, vec![mixture(&away, &[(1.0, other)])]),
        &model.rig,
        &[],
    );
    assert_eq!(r.created, vec![1]);
    assert!(r.associated.is_empty());
    assert_eq!(map.features[0], map0.features[0]);
    assert_eq!(map.features.len(), 2);
}

#[test]
fn fused_uncertainty_is_truthful() {
    // Pixel noise drawn from the quantization model, two views, fused: the
    // normalised estimation error squared of the result follows χ²(2).
    let rig = Rig::default();
    let mut rng = SeededRng::new(42);
    let mut gauss = || {
        let (u1, u2) = (rng.next_f64_rounded().max(1e-300), rng.next_f64_rounded());
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    };
    let t = Vector2::new(0.2, 3.0);
    let poses = [
        Pose::new(0.0, 0.0, FRAC_PI_2),
        Pose::looking_at(Vector2::new(1.5, 0.5), t),
    ];
    let trials = 400;
    let mut nees = 0.0;
    let mut missed = 0;
    for _ in 0..trials {
        let mut map = WorldMap::new();
        for p in &poses {
            let tc = p.world_to_camera(&t);
            let (ul, ur) = rig.project(&tc).unwrap();
            let var = rig.sigma_e2 / rig.expected_rows(tc.y, 0.0, 0.3);
            let (nl, nr) = (ul + gauss() * var.sqrt(), ur + gauss() * var.sqrt());
            let g = Gaussian2::new(
                rig.triangulate(nl, nr).unwrap(),
                rig.covariance(nl, nr, var, var),
            );
            map.fuse(
                &Observation::new(*p, vec![ObservedMixture::new([(1.0, g)])]),
                &rig,
                &[],
            );
        }
        // The 0.99 gate rejects about 1 % of true pairs.
        if map.features.len() != 1 {
            missed += 1;
            continue;
        }
        let h = map.features[0].feature.hypotheses[0].position;
        let e = h.mean - t;
        nees += (e.transpose() * h.cov.try_inverse().unwrap() * e)[(0, 0)];
    }
    assert!(
        missed <= trials / 30,
        "{missed} of {trials} true pairs gated out"
    );
    let trials = trials - missed;
    let mean = nees / trials as f64;
    assert!((1.7..2.3).contains(&mean), "mean NEES {mean}");
}

#[test]
fn garbage_mixtures_create_nothing_and_touch_nothing() {
    let (map0, model, first, _, _, _) = first_map();
    let mut map = map0.clone();
    let nan = Gaussian2::new(Vector2::new(f64::NAN, 2.0), Matrix2::identity() * 1e-4);
    let neg = Gaussian2::new(Vector2::new(0.3, 3.0), Matrix2::new(1e-4, 0.0, 0.0, -1e-4));
    let inf = Gaussian2::new(Vector2::new(0.3, f64::INFINITY), Matrix2::identity() * 1e-4);
    let obs = Observation::new(
        first,
        vec![
            ObservedMixture::new([(1.0, nan)]),
            ObservedMixture::new([(1.0, neg)]),
            ObservedMixture::new([(0.5, inf), (f64::NAN, nan)]),
            ObservedMixture::new([]),
        ],
    );
    let r = map.fuse(&obs, &model.rig, &[]);
    assert!(r.created.is_empty() && r.associated.is_empty(), "{r:?}");
    assert_eq!(map, map0);
    assert_eq!(map.insert(vec![], None), None);
}

#[test]
fn prediction_for_the_planner() {
    let (map, model, first, t, tg, fg) = first_map();
    let f = &map.features[0];
    assert_eq!(f.heights_or_default(), DEFAULT_HEIGHTS);
    let v = Pose::looking_at(Vector2::new(1.8, 0.8), t);
    let p = f.predict(&model.rig, &v, &[]);
    assert_eq!(p.len(), 2);
    // The heaviest hypothesis first (T), predicted at its mean with the
    // quantization model at v.
    let want = model.rig.predict_world(&v, &tg.mean, 0.0, 1.5).unwrap();
    assert_eq!(p[0], Some(want));
    assert!(p[1].is_some_and(|g| (g.mean - fg.mean).norm() < 1e-12));
    // Looking away: nothing is predicted.
    let away = Pose::new(first.x, first.y, -FRAC_PI_2);
    assert!(f
        .predict(&model.rig, &away, &[])
        .iter()
        .all(Option::is_none));
    // Segment geometry reported: its heights are stored and used.
    let mut map = WorldMap::new();
    let mut m = mixture(&first, &[(1.0, tg)]);
    let z = first.world_to_camera(&t).y;
    let rig = model.rig;
    m.segment = Some(ObservedSegment {
        v_top: rig.cy - rig.f * (1.0 - rig.mount_height) / z,
        v_bottom: rig.cy + rig.f * rig.mount_height / z,
        column: 100.0,
        slope: 0.0,
        contrast: 30.0,
    });
    map.fuse(&Observation::new(first, vec![m]), &rig, &[]);
    let (zb, zt) = map.features[0].heights_or_default();
    assert!(zb.abs() < 1e-9 && (zt - 1.0).abs() < 1e-9, "{zb} {zt}");
}

/// The relative covariance is the fusion of the same pairs without the pose
/// term: with an uncertain capture pose the world covariances grow, the
/// relative ones equal those of a known pose; the distance between two
/// features of one capture keeps the sensor's precision.
#[test]
fn relative_covariance_leaves_the_pose_out() {
    let rig = Rig::default();
    let p1 = Pose::new(0.0, 0.0, FRAC_PI_2);
    let p2 = Pose::new(0.5, 1.0, 1.7);
    let m = DisambiguationModel::new(rig);
    let pts = [Vector2::new(-0.3, 3.0), Vector2::new(0.3, 3.1)];
    let capture = |pose: &Pose| -> Vec<ObservedMixture> {
        pts.iter()
            .map(|p| mixture(pose, &[(1.0, m.true_match(pose, p).unwrap())]))
            .collect()
    };
    // Translation σ 5 cm, heading σ 2°.
    let pose_cov = Matrix3::new(
        0.0025,
        0.0,
        0.0,
        0.0,
        0.0025,
        0.0,
        0.0,
        0.0,
        2f64.to_radians().powi(2),
    );
    let mut known = WorldMap::new();
    let mut uncertain = WorldMap::new();
    for pose in [p1, p2] {
        known.fuse(&Observation::new(pose, capture(&pose)), &rig, &[]);
        let mut obs = Observation::new(pose, capture(&pose));
        obs.pose_cov = Some(pose_cov);
        uncertain.fuse(&obs, &rig, &[]);
    }
    assert_eq!(known.features.len(), 2);
    assert_eq!(uncertain.features.len(), 2);
    for (k, u) in known.features.iter().zip(&uncertain.features) {
        let (hk, hu) = (&k.feature.hypotheses[0], &u.feature.hypotheses[0]);
        assert_eq!(u.relative_cov.len(), 1);
        // Known pose: relative and world covariances are one and the same.
        assert!((k.relative_cov[0] - hk.position.cov).norm() < 1e-15);
        // Uncertain pose: the relative one is the known-pose fusion.
        assert!((u.relative_cov[0] - hk.position.cov).norm() < 1e-9 * hk.position.cov.norm());
        assert!(hu.position.cov.trace() > 10.0 * u.relative_cov[0].trace());
        // `relative()` puts it in place of the world covariance.
        assert_eq!(u.relative().hypotheses[0].position.cov, u.relative_cov[0]);
        assert_eq!(u.relative().hypotheses[0].position.mean, hu.position.mean);
    }
}

/// The odometry increment between captures: re-observing a feature after
/// the pose grew uncertain moves what it knew to the new capture with the
/// increment; two features last seen by different captures are compared
/// with the increment between them.
#[test]
fn relative_covariance_carries_the_increment_between_captures() {
    let rig = Rig::default();
    let m = DisambiguationModel::new(rig);
    let p1 = Pose::new(0.0, 0.0, FRAC_PI_2);
    let p2 = Pose::new(0.3, 1.0, FRAC_PI_2);
    let a = Vector2::new(-0.3, 3.0);
    let b = Vector2::new(0.3, 3.0);
    let p2_cov = Matrix3::from_diagonal(&nalgebra::Vector3::new(0.0025, 0.0025, 0.0012));
    let obs = |pose: Pose, pts: &[Vector2<f64>], cov: Option<Matrix3<f64>>| {
        let mut o = Observation::new(
            pose,
            pts.iter()
                .map(|p| mixture(&pose, &[(1.0, m.true_match(&pose, p).unwrap())]))
                .collect(),
        );
        o.pose_cov = cov;
        o
    };
    // Capture 0 (known pose) sees a; capture 1 (uncertain pose) sees a and b.
    let mut map = WorldMap::new();
    map.fuse(&obs(p1, &[a], None), &rig, &[]);
    map.fuse(&obs(p2, &[a, b], Some(p2_cov)), &rig, &[]);
    assert_eq!(map.features.len(), 2);
    let (fa, fb) = (&map.features[0], &map.features[1]);
    assert_eq!(fa.anchor.map(|c| c.index), Some(1));
    assert_eq!(fb.anchor.map(|c| c.index), Some(1));
    // a's relative covariance: capture 0's, moved by the increment, fused
    // with capture 1's sensor covariance.
    let g0 = m.true_match(&p1, &a).unwrap();
    let g1 = m.true_match(&p2, &a).unwrap();
    let moved = g0.cov + pose_term(&p2, &p2_cov, &p2.world_to_camera(&g0.mean));
    let want = fuse_gaussians(
        &Gaussian2::new(Vector2::zeros(), moved),
        &Gaussian2::new(Vector2::zeros(), g1.cov),
    )
    .unwrap()
    .cov;
    assert!((fa.relative_cov[0] - want).norm() < 1e-6 * want.norm());
    // One anchor: no cross term.
    assert_eq!(fb.relative_to(fa), fb.relative());
    // A third feature seen only at the known pose: compared with b across
    // anchors, b gets the increment.
    let mut map2 = map.clone();
    map2.fuse(&obs(p1, &[Vector2::new(1.5, 3.0)], None), &rig, &[]);
    let fc = map2.features.last().unwrap();
    assert_eq!(fc.anchor.map(|c| c.index), Some(2));
    let across = fb.relative_to(fc).hypotheses[0].position.cov;
    assert!(across.trace() > 10.0 * fb.relative_cov[0].trace());
    // pose_increment: a grown track gives the difference, others the sum.
    assert_eq!(pose_increment(&Matrix3::zeros(), &p2_cov), p2_cov);
    assert_eq!(pose_increment(&p2_cov, &Matrix3::zeros()), p2_cov);
}

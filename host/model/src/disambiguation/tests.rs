use super::*;
use crate::gauss::Hypothesis;
use crate::rng::SeededRng;
use crate::testkit::scene;
use crate::visibility::optical_centres;
use core::f64::consts::FRAC_PI_2;

#[test]
fn false_match_lies_on_the_left_ray_in_front() {
    let s = scene();
    let (l1, _) = optical_centres(&s.model.rig, &s.first);
    let a = s.t - l1;
    let b = s.false_obs.mean - l1;
    assert!((a.x * b.y - a.y * b.x).abs() < 1e-9, "F on L1→T");
    assert!(b.norm() < a.norm() - 0.3, "F in front of T");
}

#[test]
fn viewpoint_on_the_line_through_first_centre_and_t_does_not_resolve() {
    let s = scene();
    for frac in [0.3, 0.5, -0.3] {
        let v = s.on_first_left_ray(frac);
        let minima = s.model.case_minima(&v, &s.t, &s.false_obs).unwrap();
        let best = minima
            .iter()
            .min_by(|a, b| a.distance2.total_cmp(&b.distance2))
            .unwrap();
        // A repeated false match can fall right onto F.
        assert!(best.distance2 < 1e-3, "{frac}: {}", best.distance2);
        assert!(matches!(best.case, Case::LeftFront | Case::LeftBehind));
        assert!(!s.model.resolves_pair(&v, &s.t, &s.false_obs, &[]));
        assert!(!s.model.resolves(&v, &s.feature(), &[]));
    }
}

#[test]
fn lateral_viewpoint_resolves_both_orderings() {
    let s = scene();
    let v = s.lateral();
    let d = s.model.min_distance2(&v, &s.t, &s.false_obs).unwrap();
    assert!(d > 10.0 * CHI2_2_99, "{d}");
    let d = s
        .model
        .min_distance2(&v, &s.false_obs.mean, &s.true_obs)
        .unwrap();
    assert!(d > 10.0 * CHI2_2_99, "{d}");
    assert!(s.model.resolves(&v, &s.feature(), &[]));
}

#[test]
fn case_minima_lie_on_their_half_lines() {
    let s = scene();
    let v = s.lateral();
    let (l2, r2) = optical_centres(&s.model.rig, &v);
    let minima = s.model.case_minima(&v, &s.t, &s.false_obs).unwrap();
    assert_eq!(minima.map(|m| m.case), Case::ALL);
    for m in minima {
        let p = m.position.unwrap().mean;
        let c = match m.case {
            Case::LeftFront | Case::LeftBehind => l2,
            _ => r2,
        };
        let a = s.t - c;
        let b = p - c;
        assert!(
            (a.x * b.y - a.y * b.x).abs() < 1e-9 * a.norm() * b.norm().max(1.0),
            "{:?} off its ray",
            m.case
        );
        assert!(a.dot(&b) > 0.0);
        match m.case {
            Case::LeftFront | Case::RightFront => assert!(b.norm() <= a.norm() + 1e-9),
            _ => assert!(b.norm() >= a.norm() - 1e-9),
        }
        assert!(m.position.unwrap().is_spd());
    }
}

#[test]
fn minimum_matches_a_dense_scan() {
    let s = scene();
    let rig = &s.model.rig;
    for v in [
        s.lateral(),
        Pose::looking_at(Vector2::new(-1.0, 1.0), s.t),
        s.on_first_left_ray(0.5),
    ] {
        let tc = v.world_to_camera(&s.t);
        let (ul, ur) = rig.project(&tc).unwrap();
        let dt = ul - ur;
        let minima = s.model.case_minima(&v, &s.t, &s.false_obs).unwrap();
        for (m, left) in [
            (minima[0], true),
            (minima[1], true),
            (minima[2], false),
            (minima[3], false),
        ] {
            let front = matches!(m.case, Case::LeftFront | Case::RightFront);
            let (lo, hi) = if front {
                (dt, rig.d_max)
            } else {
                (rig.d_min, dt)
            };
            let mut brute = f64::INFINITY;
            let n = 20_000;
            for i in 0..=n {
                let d = lo + (hi - lo) * i as f64 / n as f64;
                if let Some(g) = s.model.false_match(&v, &s.t, left, d) {
                    // Stay in the image, as the check does.
                    let ok = if left {
                        ul - d >= 0.0
                    } else {
                        ur + d <= rig.width as f64 - 1.0
                    };
                    if ok {
                        brute = brute.min(g.mahalanobis2(&s.false_obs));
                    }
                }
            }
            assert!(
                m.distance2 <= brute * (1.0 + 1e-4) + 1e-9,
                "{:?}: {} vs brute {}",
                m.case,
                m.distance2,
                brute
            );
            // The minimum is a value of the function, at the reported F'
            // (the dense scan may miss the narrow valley near F and be higher).
            let at = m.position.unwrap().mahalanobis2(&s.false_obs);
            assert!((at - m.distance2).abs() <= 1e-9 * at.max(1.0));
        }
    }
}

#[test]
fn unseen_features_are_not_resolved() {
    let s = scene();
    let v = s.lateral();
    // A wall between the viewpoint and T.
    let wall = Obstacle::segment(Vector2::new(0.8, 1.0), Vector2::new(1.6, 2.6));
    assert!(!s.model.resolves(&v, &s.feature(), &[wall]));
    // Looking away.
    let away = Pose::new(v.x, v.y, v.theta + FRAC_PI_2);
    assert!(!s.model.resolves(&away, &s.feature(), &[]));
    // Beyond the maximum range.
    let far = Pose::looking_at(Vector2::new(0.3, 3.0 - 1.1 * s.model.rig.max_range()), s.t);
    assert!(!s.model.resolves(&far, &s.feature(), &[]));
}

#[test]
fn search_area_over_a_lattice() {
    let s = scene();
    let feature = s.feature();
    let lattice = s.lattice();
    let (nx, ny) = lattice.dims();
    assert_eq!((nx, ny), (17, 13));
    let poses = lattice.poses_looking_at(&aim_point(&feature));
    let area = s.model.search_area(&poses, &feature, &[]);
    assert_eq!(area.len(), nx * ny);
    let inside = area.iter().filter(|&&b| b).count();
    // Most of the lattice resolves a 4 px false match, not all of it.
    assert!(inside > area.len() / 2, "{inside}");
    // Not all of it: the first viewpoint itself (which saw the ambiguity)
    // is outside, and so are lattice points from which F or T leave the
    // field of view.
    assert!(inside < area.len());
    let origin = poses
        .iter()
        .position(|p| p.x.abs() < 1e-9 && p.y.abs() < 1e-9)
        .unwrap();
    assert!(!area[origin]);
    for (p, &ok) in poses.iter().zip(&area) {
        assert_eq!(ok, s.model.resolves(p, &feature, &[]));
    }
    assert!(s.model.resolves(&s.lateral(), &feature, &[]));
}

#[test]
fn three_hypotheses_need_every_ordering() {
    let s = scene();
    let mut f = s.feature();
    // A second false match, on the right ray behind T.
    let (ul, ur) = s.model.rig.project(&s.first.world_to_camera(&s.t)).unwrap();
    let far = s
        .model
        .false_match(&s.first, &s.t, false, ul - ur - 3.0)
        .unwrap();
    f.hypotheses.push(Hypothesis {
        weight: 0.1,
        position: far,
    });
    let v = s.lateral();
    let all_pairs = (0..3).all(|i| {
        (0..3).all(|j| {
            i == j
                || s.model.resolves_pair(
                    &v,
                    &f.hypotheses[i].position.mean,
                    &f.hypotheses[j].position,
                    &[],
                )
        })
    });
    assert_eq!(s.model.resolves(&v, &f, &[]), all_pairs);
    assert!(all_pairs);
    // The viewpoint with its right centre on R1→T cannot refute the new one.
    let (_, r1) = optical_centres(&s.model.rig, &s.first);
    let dir = s.t - r1;
    let theta = dir.y.atan2(dir.x);
    let r2 = r1 + dir * 0.4;
    let c = r2 - Pose::new(0.0, 0.0, theta).rotation().column(0) * (s.model.rig.baseline / 2.0);
    let v = Pose::new(c.x, c.y, theta);
    assert!(!s.model.resolves_pair(&v, &s.t, &far, &[]));
    assert!(!s.model.resolves(&v, &f, &[]));
}

/// The check as it was before the fast path: every case's minimum from
/// [`DisambiguationModel::case_minima`] (the full seed search), then the
/// threshold, pair by pair with each pair's own visibility tests.
fn resolves_pair_reference(
    model: &DisambiguationModel,
    viewpoint: &Pose,
    t: &Vector2<f64>,
    f: &Gaussian2,
    obstacles: &[Obstacle],
) -> bool {
    is_visible(&model.rig, viewpoint, t, obstacles)
        && is_visible(&model.rig, viewpoint, &f.mean, obstacles)
        && model
            .min_distance2(viewpoint, t, f)
            .is_some_and(|d| d > model.threshold)
}

fn resolves_reference(
    model: &DisambiguationModel,
    viewpoint: &Pose,
    feature: &Feature,
    obstacles: &[Obstacle],
) -> bool {
    let hs = &feature.hypotheses;
    if hs.len() == 1 {
        return is_visible(&model.rig, viewpoint, &hs[0].position.mean, obstacles);
    }
    hs.iter().enumerate().all(|(i, t)| {
        hs.iter().enumerate().all(|(j, f)| {
            i == j
                || resolves_pair_reference(
                    model,
                    viewpoint,
                    &t.position.mean,
                    &f.position,
                    obstacles,
                )
        })
    }) && !hs.is_empty()
}

/// A random first observation: a true position `t`, a false hypothesis on
/// one of its first-view rays (or, one time in four, a random Gaussian near
/// it), and a second viewpoint around `t` looking near it.
fn random_pair(
    rng: &mut SeededRng,
    model: &DisambiguationModel,
) -> Option<(Pose, Vector2<f64>, Gaussian2)> {
    let first = Pose::new(
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
        FRAC_PI_2 + rng.uniform(-0.3, 0.3),
    );
    let range = rng.uniform(1.0, 8.0);
    let bearing = first.theta + rng.uniform(-0.4, 0.4);
    let t = first.position() + Vector2::new(bearing.cos(), bearing.sin()) * range;
    let f = if rng.next_f64() < 0.25 {
        let s = rng.uniform(0.005, 0.1);
        let c = rng.uniform(-0.5, 0.5) * s * s;
        Gaussian2::new(
            t + Vector2::new(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6)),
            Matrix2::new(s * s, c, c, s * s * rng.uniform(0.5, 4.0)),
        )
    } else {
        let tc = first.world_to_camera(&t);
        let (ul, ur) = model.rig.project(&tc)?;
        let d = (ul - ur) + rng.uniform(-0.6, 0.6) * (ul - ur).max(4.0);
        model.false_match(&first, &t, rng.next_f64() < 0.5, d)?
    };
    let r = rng.uniform(0.8, 7.0);
    let around = rng.uniform(-2.5, 2.5) + first.theta + core::f64::consts::PI;
    let p = t + Vector2::new(around.cos(), around.sin()) * r;
    let aim = t + Vector2::new(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5));
    Some((Pose::looking_at(p, aim), t, f))
}

fn random_model(rng: &mut SeededRng) -> DisambiguationModel {
    let rig = Rig {
        sigma_e2: if rng.next_f64() < 0.5 {
            1.0 / 12.0
        } else {
            rng.uniform(0.1, 6.0)
        },
        ..Rig::default()
    };
    let bottom = rng.uniform(0.0, 0.4);
    DisambiguationModel {
        seed_step: [4.0, 2.0, 7.5][(rng.next_f64() * 3.0) as usize],
        ..DisambiguationModel::with_heights(rig, (bottom, bottom + rng.uniform(0.2, 1.6)))
    }
}

#[test]
fn fast_pair_check_matches_the_reference_on_random_inputs() {
    let mut rng = SeededRng::new(0x5EED_0005);
    let (mut yes, mut no, mut edge) = (0, 0, 0);
    for _ in 0..6000 {
        let model = random_model(&mut rng);
        let Some((v, t, f)) = random_pair(&mut rng, &model) else {
            continue;
        };
        let want = resolves_pair_reference(&model, &v, &t, &f, &[]);
        assert_eq!(
            model.resolves_pair(&v, &t, &f, &[]),
            want,
            "{v:?} {t:?} {f:?}"
        );
        if want {
            yes += 1;
        } else {
            no += 1;
        }
        // At the threshold itself: a threshold equal to the minimum found
        // (not resolved) and just below it (resolved).
        if let Some(m) = model.min_distance2(&v, &t, &f).filter(|m| m.is_finite()) {
            for thr in [m, m * (1.0 - 1e-12), m * (1.0 + 1e-12)] {
                let at = DisambiguationModel {
                    threshold: thr,
                    ..model
                };
                let fast = View::new(&at, &v).exceeds_threshold(&t, &f);
                assert_eq!(
                    fast,
                    m > thr,
                    "threshold {thr} minimum {m} {v:?} {t:?} {f:?}"
                );
                edge += 1;
            }
        }
    }
    assert!(yes > 500 && no > 500, "{yes} resolved, {no} not");
    assert!(edge > 3000, "{edge} threshold probes");
}

#[test]
fn fast_feature_check_matches_the_reference_with_occluders() {
    let mut rng = SeededRng::new(0x5EED_0007);
    let (mut yes, mut no) = (0, 0);
    for _ in 0..1500 {
        let model = random_model(&mut rng);
        let Some((v, t, f)) = random_pair(&mut rng, &model) else {
            continue;
        };
        let Some(true_obs) = model.true_match(&Pose::looking_at(Vector2::zeros(), t), &t) else {
            continue;
        };
        let mut hypotheses = vec![
            Hypothesis {
                weight: 0.6,
                position: true_obs,
            },
            Hypothesis {
                weight: 0.4,
                position: f,
            },
        ];
        if rng.next_f64() < 0.3 {
            hypotheses.push(Hypothesis {
                weight: 0.2,
                position: Gaussian2::new(
                    t + Vector2::new(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)),
                    f.cov,
                ),
            });
        }
        let feature = Feature {
            id: 3,
            hypotheses,
            p_none: 0.0,
        };
        // A box somewhere between the viewpoint and the feature, half the time.
        let obstacles: Vec<Obstacle> = if rng.next_f64() < 0.5 {
            let c = v.position()
                + (t - v.position()) * rng.uniform(0.2, 0.8)
                + Vector2::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
            let h = rng.uniform(0.05, 0.4);
            vec![Obstacle {
                vertices: vec![
                    c + Vector2::new(-h, -h),
                    c + Vector2::new(h, -h),
                    c + Vector2::new(h, h),
                    c + Vector2::new(-h, h),
                ],
                closed: true,
            }]
        } else {
            Vec::new()
        };
        let want = resolves_reference(&model, &v, &feature, &obstacles);
        assert_eq!(
            model.resolves(&v, &feature, &obstacles),
            want,
            "{v:?} {feature:?}"
        );
        if want {
            yes += 1;
        } else {
            no += 1;
        }
    }
    assert!(yes > 100 && no > 100, "{yes} resolved, {no} not");
}

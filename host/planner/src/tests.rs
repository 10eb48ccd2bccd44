//! Planner tests: optimality against exhaustive search, admissibility of
//! every lower bound, and known answers.

use nalgebra::{Matrix2, Vector2};

use super::*;
use crate::scene::Scene;
use glance_model::disambiguation::aim_point;
use glance_model::gauss::{Feature, Gaussian2, Hypothesis};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_model::rng::SeededRng;
use glance_model::visibility::Obstacle;

fn feature(rng: &mut SeededRng, id: u32, at: Vector2<f64>) -> Feature {
    let sx = rng.uniform(0.01, 0.06);
    let sy = rng.uniform(0.02, 0.1);
    let cov = Matrix2::new(sx * sx, 0.0, 0.0, sy * sy);
    let mut hyps = vec![Hypothesis {
        weight: 1.0,
        position: Gaussian2::new(at, cov),
    }];
    if rng.uniform(0.0, 1.0) < 0.5 {
        // A false match nearer or farther along the sight line.
        let w = rng.uniform(0.2, 0.5);
        hyps[0].weight = 1.0 - w;
        let k = rng.uniform(0.8, 1.2);
        let dx = rng.uniform(-0.2, 0.2);
        hyps.push(Hypothesis {
            weight: w,
            position: Gaussian2::new(Vector2::new(at.x * k + dx, at.y * k), cov),
        });
    }
    Feature {
        id,
        hypotheses: hyps,
        p_none: 0.0,
    }
}

/// A small random problem: one or two gaps, features possibly ambiguous,
/// a 35-point lattice.
pub(crate) fn random_problem(seed: u64) -> PlanningProblem {
    let mut rng = SeededRng::new(seed);
    let two = rng.uniform(0.0, 1.0) < 0.5;
    let y = rng.uniform(3.0, 4.5);
    let robot = RobotModel {
        width: 0.55,
        speed: 0.4,
        observation_time: rng.uniform(0.5, 5.0),
        ..RobotModel::default()
    };
    let w1 = rng.uniform(0.35, 0.9);
    let x0 = rng.uniform(-1.0, 0.0);
    let mut features = vec![
        feature(&mut rng, 1, Vector2::new(x0, y)),
        feature(&mut rng, 2, Vector2::new(x0 + w1, y)),
    ];
    let goal = Vector2::new(0.0, y + 3.0);
    let mut gaps = vec![Gap {
        name: "g1".into(),
        features: [1, 2],
        route: vec![Vector2::new(x0 + w1 / 2.0, y), goal],
    }];
    if two {
        let w2 = rng.uniform(0.35, 0.9);
        features.push(feature(&mut rng, 3, Vector2::new(x0 + w1 + w2, y)));
        gaps.push(Gap {
            name: "g2".into(),
            features: [2, 3],
            route: vec![Vector2::new(x0 + w1 + w2 / 2.0, y), goal],
        });
    }
    let viewpoints = PlanningProblem::lattice((-1.5, 1.5), (0.5, 2.5), 0.5, &[], 0.0);
    let mut p = PlanningProblem::from_map(
        Pose::new(0.0, 0.0, core::f64::consts::FRAC_PI_2),
        features,
        gaps,
        Detour::Cost(rng.uniform(22.0, 45.0)),
        robot,
        Rig::default(),
        viewpoints,
        1 + (rng.next_u64() % 2) as u32,
    )
    .expect("random problem is valid");
    p.rig.sigma_e2 = rng.uniform(0.5, 8.0);
    p
}

pub(crate) fn opts(exhaustive: bool) -> PlannerOptions {
    PlannerOptions {
        exhaustive,
        undecided_nodes: 2,
        ..PlannerOptions::default()
    }
}

/// Plan `p` with branch and bound and exhaustively: both proven optimal,
/// equal to a relative 1e-9, the B&B plan's tree worth its value. Returns
/// both plans.
pub(crate) fn assert_bb_equals_exhaustive(p: &PlanningProblem, what: &str) -> (Plan, Plan) {
    let bb = plan(p, &opts(false));
    let ex = plan(p, &opts(true));
    assert!(bb.proven_optimal && ex.proven_optimal);
    let rel = (bb.expected_cost - ex.expected_cost).abs() / ex.expected_cost;
    assert!(
        rel <= 1e-9,
        "{what}: B&B {} vs exhaustive {}",
        bb.expected_cost,
        ex.expected_cost
    );
    // The plan's value is what the reconstructed tree says.
    assert!((bb.root.cost() - bb.expected_cost).abs() <= 1e-9 * bb.expected_cost);
    (bb, ex)
}

#[test]
fn branch_and_bound_equals_exhaustive_on_random_scenes() {
    let mut observing = 0;
    for seed in 0..60u64 {
        let (bb, _) = assert_bb_equals_exhaustive(&random_problem(seed), &format!("seed {seed}"));
        if matches!(bb.root, PlanNode::Observe { .. }) {
            observing += 1;
        }
    }
    // The scenes exercise the search, not just terminal actions.
    assert!(observing >= 10, "only {observing} scenes observe");
}

#[test]
fn branch_and_bound_equals_exhaustive_with_three_observations() {
    // Deeper plans exercise the slice caps of measured targets (with two
    // observations every depth-2 node is the last level).
    let mut deeper = 0;
    for seed in 200..215u64 {
        let mut p = random_problem(seed);
        p.max_observations = 3;
        p.viewpoints
            .retain(|v| ((v.x + v.y) * 2.0).round() as i64 % 2 == 0);
        let bb = plan(&p, &opts(false));
        let ex = plan(&p, &opts(true));
        let rel = (bb.expected_cost - ex.expected_cost).abs() / ex.expected_cost;
        assert!(
            rel <= 1e-9,
            "seed {seed}: B&B {} vs exhaustive {}",
            bb.expected_cost,
            ex.expected_cost
        );
        if bb.root.depth() >= 2 {
            deeper += 1;
        }
    }
    assert!(
        deeper >= 2,
        "only {deeper} scenes plan two or more observations"
    );
}

/// Plan `p` comparing every candidate's bound with its exact value; no
/// bound may exceed it. Returns the number of bounds checked.
pub(crate) fn assert_bounds_admissible(p: &PlanningProblem, what: &str) -> u64 {
    let r = plan(
        p,
        &PlannerOptions {
            check_bounds: true,
            undecided_nodes: 2,
            ..PlannerOptions::default()
        },
    );
    assert_eq!(
        r.stats.bound_violations, 0,
        "{what}: bound above exact by {}",
        r.stats.max_bound_excess
    );
    r.stats.bounds_computed
}

#[test]
fn every_lower_bound_is_below_the_exact_value() {
    let mut checked = 0;
    for seed in 100..160u64 {
        checked += assert_bounds_admissible(&random_problem(seed), &format!("seed {seed}"));
    }
    assert!(checked > 1000, "only {checked} bounds checked");
}

#[test]
fn root_bounds_are_admissible_and_the_optimum_is_their_minimum() {
    let p = random_problem(7);
    let obs = MinimalObservability::for_problem(&p);
    let tables = Tables::build(&p, &obs);
    let cfg = search::SearchConfig {
        exhaustive: true,
        undecided_nodes: 2,
        deadline: None,
        check_bounds: false,
    };
    let mut s = search::Search::new(&tables, cfg, p.max_observations as usize);
    let root = s.root();
    let cands = s.root_candidates_exact(&root);
    let (terminal, _) = s.best_terminal(&root, root.pos as usize);
    let best = cands.iter().map(|c| c.3).fold(terminal, f64::min);
    for &(v, g, b, exact) in &cands {
        assert!(
            b <= exact + 1e-9 * exact,
            "candidate ({v}, {g}): {b} > {exact}"
        );
    }
    let opt = plan(&p, &opts(false)).expected_cost;
    assert!((opt - best).abs() <= 1e-9 * best, "{opt} vs {best}");
}

fn scene(text: &str) -> PlanningProblem {
    Scene::from_toml_str(text).unwrap().problem().unwrap()
}

/// The plan of scene file `text` with the default options.
fn plan_default(text: &str) -> Plan {
    plan(&scene(text), &PlannerOptions::default())
}

#[test]
fn clearly_wider_gap_goes_through() {
    let r = plan_default(include_str!("../../scenes/wide.toml"));
    assert!(
        matches!(r.root, PlanNode::GoThrough { gap: 0, .. }),
        "{}",
        r.to_text()
    );
}

#[test]
fn clearly_narrower_gap_takes_the_detour() {
    let r = plan_default(include_str!("../../scenes/narrow.toml"));
    assert!(matches!(r.root, PlanNode::Detour { .. }), "{}", r.to_text());
}

#[test]
fn undecided_gap_with_cheap_observation_observes_first() {
    let r = plan_default(include_str!("../../scenes/undecided.toml"));
    assert!(
        matches!(r.root, PlanNode::Observe { gap: 0, .. }),
        "{}",
        r.to_text()
    );
    assert!(r.expected_cost < r.initial_incumbent);
}

#[test]
fn raising_observation_time_never_adds_observations() {
    for base in [
        include_str!("../../scenes/undecided.toml"),
        include_str!("../../scenes/fig9.toml"),
    ] {
        let mut p = scene(base);
        // A coarser lattice keeps the test fast.
        p.viewpoints.retain(|v| {
            ((v.x * 10.0).round() as i64) % 5 == 0 && ((v.y * 10.0).round() as i64) % 5 == 0
        });
        let mut last = f64::INFINITY;
        let mut seen_observe = false;
        for t_obs in [0.25, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0] {
            p.robot.observation_time = t_obs;
            let r = plan(&p, &PlannerOptions::default());
            let n = r.root.expected_observations();
            assert!(n <= last + 1e-9, "t_obs {t_obs}: {n} observations > {last}");
            seen_observe |= n > 0.0;
            last = n;
        }
        assert!(seen_observe);
        assert_eq!(last, 0.0, "a 32 s observation should never pay");
    }
}

#[test]
fn budget_returns_the_incumbent_flagged() {
    let p = scene(include_str!("../../scenes/fig11.toml"));
    let r = plan(
        &p,
        &PlannerOptions {
            budget: Some(std::time::Duration::from_millis(0)),
            ..PlannerOptions::default()
        },
    );
    assert!(!r.proven_optimal);
    assert!(r.expected_cost <= r.initial_incumbent);
    assert!(r.to_text().contains("NOT proven optimal"));
}

#[test]
fn json_has_next_move_branches_and_statistics() {
    let r = plan_default(include_str!("../../scenes/undecided.toml"));
    let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
    assert_eq!(v["root"]["action"], "observe");
    let branches = v["root"]["branches"].as_array().unwrap();
    let total: f64 = branches
        .iter()
        .map(|b| b["probability"].as_f64().unwrap())
        .sum();
    assert!((total - 1.0).abs() < 1e-9, "{total}");
    assert!(
        v["stats"]["candidates_by_depth"].as_array().unwrap()[0]
            .as_u64()
            .unwrap()
            > 0
    );
    assert!(v["expected_cost"].as_f64().unwrap() > 0.0);
}

#[test]
fn undecided_slices_keep_probability_and_stay_in_the_band() {
    let (w0, sw, lo, hi) = (0.58, 0.05, 0.52, 0.58);
    for n in [1, 2, 3, 5, 8] {
        let m = search::undecided_nodes(w0, sw, lo, hi, n, 0.55, 0.01);
        assert_eq!(m.len(), n);
        assert!(m.windows(2).all(|w| w[0] <= w[1]), "{m:?}");
        assert!(m.iter().all(|x| (lo..=hi).contains(x)), "{m:?}");
    }
}

#[test]
fn upper_slice_caps_bound_the_slice_caps() {
    let robot = 0.55;
    let mut rng = SeededRng::new(11);
    let mut up = Vec::new();
    for _ in 0..500 {
        let s1 = rng.uniform(0.002, 0.05);
        let (lo, hi) = (robot - 3.0 * s1, robot + 3.0 * s1);
        let w0 = rng.uniform(lo - 0.05, hi + 0.05);
        let sw = rng.uniform(0.001, 0.1);
        let n = 1 + (rng.next_u64() % 6) as usize;
        // With one observation left the caps are also eq. 5's P_passable
        // at the best viewpoint's variance.
        let best_var = (rng.uniform(0.0, 1.0) < 0.5).then(|| rng.uniform(1e-6, 4e-3));
        let exact: Vec<f64> = search::undecided_nodes(w0, sw, lo, hi, n, robot, s1)
            .into_iter()
            .map(|m| {
                let q = search::pass_cap(m, s1 * s1, robot);
                best_var.map_or(q, |bv| {
                    let w = glance_model::width::Width {
                        mean: m,
                        var: s1 * s1,
                    };
                    q.min(glance_model::width::outcome(&w, bv, robot).passable)
                })
            })
            .collect();
        search::upper_slice_caps(w0, sw, lo, hi, n, robot, s1, best_var, &mut up);
        assert_eq!(up.len(), n);
        for (e, u) in exact.iter().zip(&up) {
            assert!(e <= u, "w0 {w0} sw {sw} s1 {s1} n {n}: {exact:?} vs {up:?}");
        }
    }
}

#[test]
fn normal_quantile_inverts_the_cdf() {
    for p in [1e-10, 1e-4, 0.02, 0.3, 0.5, 0.77, 0.99, 1.0 - 1e-9] {
        let x = search::normal_quantile(p);
        assert!(
            (glance_model::width::normal_cdf(x) - p).abs() < 1e-12 * p.max(1e-3),
            "{p}"
        );
    }
}

#[test]
fn planner_seam_uses_the_full_models() {
    let s = glance_model::testkit::scene();
    let feature = s.feature();
    let boxes = [Obstacle::polygon(vec![
        Vector2::new(1.95, 0.45),
        Vector2::new(2.2, 0.45),
        Vector2::new(2.2, 0.65),
        Vector2::new(1.95, 0.65),
    ])];
    let full = ModelObservability::new(s.model, &boxes);
    assert_eq!(full.obstacles.len(), 1);
    assert!(full.obstacles[0].closed);
    let minimal = MinimalObservability {
        rig: &s.model.rig,
        obstacles: &boxes,
        segment: (s.model.z_bottom, s.model.z_top),
    };
    // The two models agree on the clear cases: a lateral view resolves, a
    // view along the first left ray does not, a view past the box is
    // occluded, and an unambiguous feature has nothing to resolve.
    let lateral = s.lateral();
    assert!(full.resolves(&lateral, &feature), "full model");
    assert!(
        minimal.resolves(&lateral, &feature),
        "planner's minimal model"
    );
    let along = s.on_first_left_ray(0.5);
    assert!(!full.resolves(&along, &feature) && !minimal.resolves(&along, &feature));
    let behind_box = Pose::looking_at(Vector2::new(2.6, -0.2), s.t);
    assert!(!full.visible(&behind_box, &s.t));
    assert!(!full.resolves(&behind_box, &feature));
    let single = Feature {
        id: 1,
        hypotheses: vec![feature.hypotheses[0]],
        p_none: 0.0,
    };
    assert!(full.resolves(&behind_box, &single));
    // Over a lattice they mostly agree (the minimal model checks the centre
    // sight line and the covariance at fewer points).
    let lattice = s.lattice();
    let poses = lattice.poses_looking_at(&aim_point(&feature));
    let agree = poses
        .iter()
        .filter(|p| full.resolves(p, &feature) == minimal.resolves(p, &feature))
        .count();
    assert!(agree * 10 >= poses.len() * 9, "{agree} of {}", poses.len());
}

#[test]
fn planner_plans_with_the_full_models() {
    let problem = Scene::from_toml_str(include_str!("../../scenes/fig11.toml"))
        .unwrap()
        .problem()
        .unwrap();
    let options = PlannerOptions::default();
    let full = plan_with(
        &problem,
        &ModelObservability::for_problem(&problem),
        &options,
    );
    let minimal = plan_minimal(&problem, &options);
    // `plan` is the library entry point and uses the full models.
    let default = plan(&problem, &options);
    assert!((default.expected_cost - full.expected_cost).abs() <= 1e-9 * full.expected_cost);
    for p in [&full, &minimal] {
        assert!(p.expected_cost.is_finite() && p.expected_cost > 0.0);
        assert!(p.expected_cost <= p.initial_incumbent * (1.0 + 1e-12));
        assert!(p.proven_optimal);
    }
    eprintln!(
        "fig11: full models {:.3} s, minimal {:.3} s, incumbent {:.3} s",
        full.expected_cost, minimal.expected_cost, full.initial_incumbent
    );
}

#[test]
fn next_best_view_goes_through_detours_or_looks_when_a_look_pays() {
    let wide = scene(include_str!("../../scenes/wide.toml"));
    assert!(matches!(
        next_best_view(&wide),
        PlanNode::GoThrough { gap: 0, .. }
    ));
    let narrow = scene(include_str!("../../scenes/narrow.toml"));
    assert!(matches!(next_best_view(&narrow), PlanNode::Detour { .. }));
    let mut undecided = scene(include_str!("../../scenes/undecided.toml"));
    let terminal = plan(&undecided, &PlannerOptions::default()).initial_incumbent;
    match next_best_view(&undecided) {
        PlanNode::Observe {
            gap,
            branches,
            expected_cost,
            motion_cost,
            observation_time,
            ..
        } => {
            assert_eq!(gap, 0);
            assert!(branches.is_empty());
            // It looks only when the one-look estimate beats acting now.
            assert!(expected_cost < terminal, "{expected_cost} vs {terminal}");
            assert!(expected_cost > motion_cost + observation_time);
        }
        other => panic!("{other:?}"),
    }
    // No look left: the best terminal action.
    undecided.max_observations = 0;
    assert!(!matches!(
        next_best_view(&undecided),
        PlanNode::Observe { .. }
    ));
}

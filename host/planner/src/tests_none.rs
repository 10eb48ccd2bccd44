//! "None of these" in the planner (model.md §6.10): an edge that may be none
//! of its hypotheses makes the gap's width unknown with that probability,
//! and going through it blind then breaks its chance constraint.

use super::*;
use crate::scene::Scene;
use crate::tests::{assert_bb_equals_exhaustive, assert_bounds_admissible, random_problem};

/// The `wide` scene (one gap 1.2 m wide, robot 0.55 m, detour 40 s) with
/// edge 1's `p_none` set to `p` (no key when `None`).
fn wide(p: Option<f64>) -> PlanningProblem {
    let text = include_str!("../../scenes/wide.toml");
    let text = match p {
        Some(p) => text.replacen("id = 1\n", &format!("id = 1\np_none = {p}\n"), 1),
        None => text.to_string(),
    };
    Scene::from_toml_str(&text).unwrap().problem().unwrap()
}

fn default_plan(p: &PlanningProblem) -> Plan {
    plan(p, &PlannerOptions::default())
}

#[test]
fn a_gap_known_passable_is_driven_blind_only_when_its_edges_are_known() {
    // p_none 0 (given or not): through at once, as before.
    let base = default_plan(&wide(None));
    assert!(matches!(base.root, PlanNode::GoThrough { gap: 0, .. }));
    let zero = default_plan(&wide(Some(0.0)));
    assert_eq!(zero.expected_cost, base.expected_cost);
    assert_eq!(format!("{:?}", zero.root), format!("{:?}", base.root));
    let (mut a, mut b) = (zero.stats.clone(), base.stats.clone());
    (a.wall_ms, b.wall_ms) = (0.0, 0.0);
    assert_eq!(a, b);
    // Within the chance constraint (below 1 − Φ(3)): still through.
    let small = default_plan(&wide(Some(1e-4)));
    assert!(matches!(small.root, PlanNode::GoThrough { gap: 0, .. }));
    // An edge that is none of its hypotheses half the time: not blind.
    let half = default_plan(&wide(Some(0.5)));
    assert!(
        !matches!(half.root, PlanNode::GoThrough { .. }),
        "{}",
        half.to_text()
    );
    assert!(half.expected_cost > base.expected_cost);
}

#[test]
fn a_look_settles_an_unknown_edge() {
    // With p_none 0.5 a look pays: half the time the gap is known and
    // driven, half the time its width is unknown and the detour is taken.
    let r = default_plan(&wide(Some(0.5)));
    let PlanNode::Observe { branches, .. } = &r.root else {
        panic!("expected a look: {}", r.to_text());
    };
    let total: f64 = branches.iter().map(|b| b.probability).sum();
    assert!((total - 1.0).abs() < 1e-12);
    let unknown: Vec<_> = branches
        .iter()
        .filter(|b| b.outcome == "unknown_edge")
        .collect();
    assert_eq!(unknown.len(), 1);
    assert!((unknown[0].probability - 0.5).abs() < 1e-12);
    assert!(matches!(unknown[0].then, PlanNode::Detour { .. }));
    for b in branches.iter().filter(|b| b.outcome != "unknown_edge") {
        assert!(
            matches!(b.then, PlanNode::GoThrough { gap: 0, .. }),
            "{}",
            r.to_text()
        );
    }
    // Nearly certainly unknown: the detour at once.
    let r = default_plan(&wide(Some(0.9)));
    assert!(matches!(r.root, PlanNode::Detour { .. }), "{}", r.to_text());
}

#[test]
fn a_chance_constraint_violation_is_never_planned() {
    // Without looks the gap cannot be settled: the detour, whatever it costs.
    let mut p = wide(Some(0.01));
    p.max_observations = 0;
    let r = default_plan(&p);
    assert!(matches!(r.root, PlanNode::Detour { .. }), "{}", r.to_text());
}

/// Random scenes with "none of these" on some edges.
fn random_with_none(seed: u64) -> PlanningProblem {
    let mut p = random_problem(seed);
    let n = p.features.len();
    for (k, f) in p.features.iter_mut().enumerate() {
        f.p_none = match (seed as usize + k) % 3 {
            0 => 0.0,
            1 => 0.05 + 0.4 * ((seed % 7) as f64) / 7.0,
            _ => 0.002,
        };
    }
    assert!(n >= 2);
    p
}

#[test]
fn branch_and_bound_equals_exhaustive_with_unknown_edges() {
    let mut unknown = 0;
    for seed in 0..40u64 {
        let p = random_with_none(seed);
        let (bb, _) = assert_bb_equals_exhaustive(&p, &format!("seed {seed}"));
        if let PlanNode::Observe { branches, .. } = &bb.root {
            let total: f64 = branches.iter().map(|b| b.probability).sum();
            assert!((total - 1.0).abs() < 1e-9, "seed {seed}: {total}");
            if branches.iter().any(|b| b.outcome == "unknown_edge") {
                unknown += 1;
            }
        }
    }
    assert!(unknown >= 5, "only {unknown} plans look at an unknown edge");
}

#[test]
fn lower_bounds_stay_admissible_with_unknown_edges() {
    let mut checked = 0;
    for seed in 100..140u64 {
        checked += assert_bounds_admissible(&random_with_none(seed), &format!("seed {seed}"));
    }
    assert!(checked > 500, "only {checked} bounds checked");
}

#[test]
fn a_scene_refuses_a_p_none_outside_0_1() {
    let text =
        include_str!("../../scenes/wide.toml").replacen("id = 1\n", "id = 1\np_none = 1.5\n", 1);
    let e = Scene::from_toml_str(&text).unwrap().problem();
    assert!(e.is_err());
}

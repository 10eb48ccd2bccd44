//! The parallel branch and bound against the sequential one: the same
//! expected cost (relative 1e-12) and the same plan, node for node.

use super::*;
use crate::scene::Scene;
use crate::tests::{opts, random_problem};
use crate::tests_walls::walled_problem;

/// Plan `p` on one thread and on `threads`: equal costs and plans.
fn assert_threads_agree(p: &PlanningProblem, base: &PlannerOptions, threads: usize, what: &str) {
    let one = plan(p, base);
    let many = plan(p, &PlannerOptions { threads, ..*base });
    assert!(one.proven_optimal && many.proven_optimal, "{what}");
    let rel = (one.expected_cost - many.expected_cost).abs() / one.expected_cost.abs().max(1e-300);
    assert!(
        rel <= 1e-12,
        "{what}: 1 thread {} vs {threads} threads {}",
        one.expected_cost,
        many.expected_cost
    );
    let a = serde_json::to_string(&one.root).expect("plan serialises");
    let b = serde_json::to_string(&many.root).expect("plan serialises");
    assert_eq!(a, b, "{what}: the plans differ with {threads} threads");
}

fn reference(text: &str, max_observations: Option<u32>) -> PlanningProblem {
    let mut p = Scene::from_toml_str(text)
        .and_then(|s| s.problem())
        .expect("reference scene");
    if let Some(m) = max_observations {
        p.max_observations = m;
    }
    p
}

#[test]
fn parallel_search_equals_sequential_on_the_reference_scenes() {
    let fig11 = include_str!("../../scenes/fig11.toml");
    for (what, p) in [
        ("fig11", reference(fig11, None)),
        ("fig11_max3", reference(fig11, Some(3))),
        (
            "walls",
            reference(include_str!("../../scenes/walls.toml"), None),
        ),
        (
            "fig9",
            reference(include_str!("../../scenes/fig9.toml"), None),
        ),
    ] {
        for threads in [2, 3] {
            assert_threads_agree(&p, &PlannerOptions::default(), threads, what);
        }
    }
}

#[test]
fn parallel_search_equals_sequential_on_random_scenes() {
    for seed in 0..60u64 {
        assert_threads_agree(
            &random_problem(seed),
            &opts(false),
            2,
            &format!("seed {seed}"),
        );
    }
    for seed in 200..215u64 {
        let mut p = random_problem(seed);
        p.max_observations = 3;
        assert_threads_agree(&p, &opts(false), 2, &format!("seed {seed} (3 obs)"));
    }
    for seed in 0..30u64 {
        for obs in [2, 3] {
            let p = walled_problem(seed, obs);
            assert_threads_agree(
                &p,
                &opts(false),
                2,
                &format!("walls seed {seed} ({obs} obs)"),
            );
        }
    }
}

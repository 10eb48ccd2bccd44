//! The closed-loop benchmark at CI size: policies through the simulated
//! board, the pty link, fusion and the planner on random corridor worlds
//! of the default suite (docs/closed-loop.md), with invariants that a
//! wrong pipeline, cost accounting or seeding breaks.
//!
//! The worlds have the default suite's walls across the floor: the
//! planner's moves are collision-free paths around them, so a refused leg
//! is a collision the planner caused.

use glance_eval::closed_loop::{self, BenchOptions, EpisodeRow, Policy};
use glance_sim::suite::Suite;

fn options(worlds: usize, policies: Vec<Policy>, jobs: usize) -> BenchOptions {
    let suite = Suite::builtin().unwrap();
    BenchOptions {
        suite,
        worlds,
        seed: 1,
        policies,
        fault_rate: 0.0,
        truth_missing: 0.0,
        shard: (0, 1),
        jobs,
    }
}

fn of<'a>(rows: &'a [EpisodeRow], world: usize, policy: &str) -> &'a EpisodeRow {
    rows.iter()
        .find(|r| r.world == world && r.policy == policy)
        .unwrap()
}

/// What a row says about the world and the robot (not the planning time),
/// bit for bit.
fn outcome(r: &EpisodeRow) -> String {
    let preds: Vec<(u64, bool)> = r
        .predictions
        .iter()
        .map(|(p, t)| (p.to_bits(), *t))
        .collect();
    format!(
        "{} {} {} {:x} {} {} {} {} {preds:?}",
        r.world,
        r.seed,
        r.policy,
        r.cost.to_bits(),
        r.observations,
        r.refused_legs,
        r.impassable_gap,
        r.go_through
    )
}

#[test]
fn twenty_worlds_keep_the_invariants_and_repeat_from_the_seed() {
    let policies = vec![
        Policy::Detour,
        Policy::LookOnce,
        Policy::Glance,
        Policy::GlancePrior,
        Policy::Nbv,
        Policy::Oracle,
    ];
    let report = closed_loop::run(&options(20, policies.clone(), 2), &|_, _| {}).unwrap();
    assert!(report.world_errors.is_empty(), "{:?}", report.world_errors);
    assert_eq!(report.worlds, 20);
    let rows = &report.rows;
    assert_eq!(rows.len(), 20 * policies.len());
    let mut clearly_worse = Vec::new();
    for w in 0..20 {
        let glance = of(rows, w, "glance");
        let oracle = of(rows, w, "oracle");
        let detour = of(rows, w, "detour");
        // Glance never collides and always arrives.
        assert_eq!(glance.refused_legs, 0, "world {w}: {glance:?}");
        assert!(glance.reached, "world {w}");
        assert!(glance.observations >= 1 && glance.plans >= 1);
        // The other planning policies arrive too; nbv looks first as glance.
        for name in ["glance-prior", "nbv"] {
            let r = of(rows, w, name);
            assert!(r.reached, "world {w}: {name} {r:?}");
            assert!(r.plans >= 1, "world {w}: {name}");
        }
        assert!(of(rows, w, "nbv").observations >= 1);
        // The oracle is the floor of every policy, world by world.
        for p in &policies {
            let r = of(rows, w, p.name());
            assert!(
                oracle.cost <= r.cost + 1e-9,
                "world {w}: oracle {} > {} {}",
                oracle.cost,
                p.name(),
                r.cost
            );
            assert_eq!(r.oracle_cost.to_bits(), oracle.cost.to_bits());
        }
        // Costs are times of the path driven plus the looks.
        assert!((detour.cost - detour.detour_cost).abs() < 1e-12);
        assert!(glance.cost >= glance.observations as f64 * 3.0 + oracle.cost - 1e-9);
        if detour.cost - oracle.cost > 10.0 {
            let prior = of(rows, w, "glance-prior");
            clearly_worse.push((prior.cost, detour.cost));
        }
    }
    // Where the detour is clearly worse (10 s over the oracle), planning
    // from the prior map is cheaper than the detour on average.
    assert!(clearly_worse.len() >= 5, "{clearly_worse:?}");
    let n = clearly_worse.len() as f64;
    let (g, d) = clearly_worse
        .iter()
        .fold((0.0, 0.0), |(g, d), (a, b)| (g + a / n, d + b / n));
    assert!(
        g < d,
        "glance-prior {g:.2} s, detour {d:.2} s on {n} worlds"
    );
    // The predictions are probabilities, about real gaps.
    let glance = report.policies.iter().find(|p| p.name == "glance").unwrap();
    let brier = glance.passable_brier.unwrap();
    assert!((0.0..0.25).contains(&brier), "{brier}");
    // The same worlds and outcomes again from the seed, on one worker.
    let again = closed_loop::run(&options(20, policies, 1), &|_, _| {}).unwrap();
    let a: Vec<_> = report.rows.iter().map(outcome).collect();
    let b: Vec<_> = again.rows.iter().map(outcome).collect();
    assert_eq!(a, b);
}

#[test]
fn shards_merge_into_the_whole_run() {
    let policies = vec![Policy::Detour, Policy::Oracle];
    let whole = closed_loop::run(&options(9, policies.clone(), 1), &|_, _| {}).unwrap();
    let parts: Vec<_> = (0..3)
        .map(|i| {
            let mut o = options(9, policies.clone(), 1);
            o.shard = (i, 3);
            closed_loop::run(&o, &|_, _| {}).unwrap()
        })
        .collect();
    assert!(parts.iter().all(|p| p.worlds == 3));
    let merged = closed_loop::BenchReport::merge(parts).unwrap();
    assert_eq!(merged.rows, whole.rows);
    assert_eq!(merged.policies, whole.policies);
    // A shard twice is refused.
    let mut o = options(9, policies, 1);
    o.shard = (1, 3);
    let p = closed_loop::run(&o, &|_, _| {}).unwrap();
    let e = closed_loop::BenchReport::merge(vec![p.clone(), p]).unwrap_err();
    assert!(e.contains("repeats"), "{e}");
}

#[test]
fn a_world_that_does_not_build_is_reported_with_its_seed_and_the_run_goes_on() {
    let mut o = options(12, vec![Policy::Detour, Policy::Oracle], 1);
    // Two to four gaps 1.05-1.15 m wide: four do not fit the hallway.
    o.suite.gaps.count = [2, 4];
    o.suite.gaps.width_offset = [0.5, 0.6];
    let r = closed_loop::run(&o, &|_, _| {}).unwrap();
    assert!(!r.world_errors.is_empty());
    assert!(
        r.world_errors.iter().all(|e| e.contains("(seed ")),
        "{:?}",
        r.world_errors
    );
    assert_eq!(r.worlds + r.world_errors.len(), 12);
    assert!(r.worlds > 0);
}

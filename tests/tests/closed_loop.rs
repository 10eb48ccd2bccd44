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
            let r = of(rows, w, &p.name());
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

/// `None` (the test reported as skipped) without `pomdp-py` in the venv.
fn pomcp_peer(test: &str) -> Option<closed_loop::pomcp::PomcpPeer> {
    if !closed_loop::pomcp::PomcpPeer::available() {
        glance_tests::qemu::skip(
            test,
            "no Python venv with pomdp-py at .xtask/py (run `cargo xtask setup`)",
        );
        return None;
    }
    Some(closed_loop::pomcp::PomcpPeer::start().unwrap())
}

/// A one-gap model: the gap's width `N(mean, 0.01²)`, looks perfect.
fn one_gap(mean: f64) -> glance_planner::pomdp::PomdpModel {
    use glance_planner::pomdp::{PomdpGap, PomdpLook, PomdpModel, PomdpTerminals};
    PomdpModel {
        robot_width: 0.55,
        observation_time: 3.0,
        looks_left: 1,
        features: vec![vec![0.5, 0.5], vec![1.0]],
        gaps: vec![PomdpGap {
            features: [0, 1],
            width: vec![vec![[mean, 1e-4]], vec![[mean - 0.2, 1e-4]]],
        }],
        start: PomdpTerminals {
            through: vec![20.0],
            detour: 40.0,
        },
        looks: vec![PomdpLook {
            gap: 0,
            viewpoint: [0.0, 1.0],
            obs_var: vec![vec![1e-6], vec![1e-6]],
            through: vec![19.0],
            detour: 41.0,
            motion: vec![1.0, 0.0],
        }],
    }
}

#[test]
fn pomcp_peer_decides_what_the_generative_model_says() {
    let Some(mut peer) = pomcp_peer("pomcp_peer_decides_what_the_generative_model_says") else {
        return;
    };
    use glance_planner::pomdp::PomdpAction;
    // Both hypotheses passable (0.9, 0.7 m): go through without looking.
    let d = peer.decide(&one_gap(0.9), 0.2, 1).unwrap();
    assert_eq!(d.action, PomdpAction::Through(0), "{d:?}");
    assert!(d.sims > 100, "{d:?}");
    // Half the time 0.5 m: through costs 20 + 0.5 · 40 = 40 s, the detour
    // 40 s, a look (4 s) that decides it 4 + 0.5 · 19 + 0.5 · 41 = 34 s.
    let d = peer.decide(&one_gap(0.7), 0.5, 2).unwrap();
    assert_eq!(d.action, PomdpAction::Look(0), "{d:?}");
    let e = d.expected.unwrap();
    assert!((e - 34.0).abs() < 3.0, "{d:?}");
    // Neither passable: the detour.
    let d = peer.decide(&one_gap(0.3), 0.2, 3).unwrap();
    assert_eq!(d.action, PomdpAction::Detour, "{d:?}");
    // A malformed model is an error, and the peer goes on.
    let mut bad = one_gap(0.9);
    bad.gaps[0].features = [0, 7];
    assert!(peer.decide(&bad, 0.05, 4).is_err());
    assert!(peer.decide(&one_gap(0.9), 0.05, 5).is_ok());
}

#[test]
fn pomcp_drives_the_pipeline_on_the_same_worlds() {
    if pomcp_peer("pomcp_drives_the_pipeline_on_the_same_worlds").is_none() {
        return;
    }
    let policies = vec![Policy::Glance, Policy::Pomcp(1), Policy::Oracle];
    let report = closed_loop::run(&options(6, policies, 2), &|_, _| {}).unwrap();
    assert!(report.world_errors.is_empty(), "{:?}", report.world_errors);
    for w in 0..6 {
        let r = of(&report.rows, w, "pomcp");
        let oracle = of(&report.rows, w, "oracle");
        assert!(r.reached, "world {w}: {r:?}");
        assert!(r.observations >= 1 && r.plans >= 1, "world {w}: {r:?}");
        assert!(r.plan_ms > 0.0);
        assert!(oracle.cost <= r.cost + 1e-9, "world {w}");
        assert!(r.cost >= r.observations as f64 * 3.0 + oracle.cost - 1e-9);
    }
    let s = report.policies.iter().find(|p| p.name == "pomcp").unwrap();
    assert_eq!(s.worlds, 6);
}

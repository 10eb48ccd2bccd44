//! The greedy next-best-view baseline (the closed-loop benchmark's `nbv`,
//! docs/closed-loop.md): no tree, one look at a time.
//!
//! From the robot's position: if a gap is known passable (eq. 5) or no gap
//! is undecided or no look is left, the cheapest terminal action, as the
//! planner's. Otherwise, over every (viewpoint, undecided gap) the planner's
//! tables allow (both edges' hypotheses visible), with `P_dec` the chance
//! the look decides the gap and `P_pass` that it finds it passable
//! (eq. 5 per hypothesis pair, weighted), and `c` the drive, the turns and
//! the observation time: the look *pays* when
//! `c + P_pass · through(v, g) + (1 − P_pass) · detour(v)` is below the
//! best terminal action now; among those that pay, the one with the
//! largest `P_dec / c` (reduction of undecided probability per second).
//! None pays: the best terminal action.

use crate::plan::{terminal_node, PlanNode};
use crate::problem::PlanningProblem;
use crate::search::{Choice, GapStatus, Search, SearchConfig};
use crate::tables::{hyp_index, Tables};
use crate::ModelObservability;

/// The next move of the greedy baseline (module docs). An `Observe` node
/// has no branches; its `expected_cost` is the one-look estimate above.
pub fn next_best_view(problem: &PlanningProblem) -> PlanNode {
    let obs = ModelObservability::for_problem(problem);
    let t = Tables::build(problem, &obs);
    let search = one_look_search(&t, problem);
    let root = search.root();
    let p = root.pos as usize;
    let (best, choice) = search.best_terminal(&root, p);
    let n_g = t.n_g();
    let undecided: Vec<usize> = (0..n_g)
        .filter(|&g| search.gap_status(&root, g) == GapStatus::Undecided)
        .collect();
    if matches!(choice, Choice::Through(_)) || undecided.is_empty() || problem.max_observations == 0
    {
        return terminal_node(problem, &t, p, choice);
    }
    // (score, v, g, motion, expected)
    let mut pick: Option<(f64, usize, usize, f64, f64)> = None;
    for v in 0..t.n_v {
        for &g in &undecided {
            if !t.valid[v * n_g + g] {
                continue;
            }
            let (p_dec, p_pass) = look_chances(&t, v, g);
            let motion = search.observe_motion(&root, p, v, g);
            let look = motion + t.t_obs;
            let expected = look + p_pass * t.through[v * n_g + g] + (1.0 - p_pass) * t.detour[v];
            if expected.is_nan() || expected >= best || look <= 0.0 {
                continue;
            }
            let score = p_dec / look;
            if pick.is_none_or(|b| score > b.0) {
                pick = Some((score, v, g, motion, expected));
            }
        }
    }
    match pick {
        None => terminal_node(problem, &t, p, choice),
        Some((_, v, g, motion, expected)) => PlanNode::Observe {
            viewpoint: [t.pos[v].x, t.pos[v].y],
            heading: t.heading[v * n_g + g],
            gap: g,
            name: problem.gaps[g].name.clone(),
            motion_cost: motion,
            path: t.paths.polyline(p, v).iter().map(|q| [q.x, q.y]).collect(),
            observation_time: t.t_obs,
            expected_cost: expected,
            branches: Vec::new(),
        },
    }
}

/// The search whose single steps the one-look policies read (the greedy
/// baseline, [`crate::pomdp::export`]): pruning on, one undecided slice,
/// no deadline.
pub(crate) fn one_look_search<'a>(t: &'a Tables<'a>, problem: &PlanningProblem) -> Search<'a> {
    let cfg = SearchConfig {
        exhaustive: false,
        undecided_nodes: 1,
        deadline: None,
        check_bounds: false,
    };
    Search::new(t, cfg, problem.max_observations as usize)
}

/// The chances `(P_dec, P_pass)` that a first look at gap `g` from
/// viewpoint `v` decides it, and that it finds it passable (eq. 5 per
/// pair of its edges' hypotheses, weighted).
pub(crate) fn look_chances(t: &Tables, v: usize, g: usize) -> (f64, f64) {
    let n_g = t.n_g();
    let [fa, fb] = t.gap_features[g];
    let (mut p_dec, mut p_pass) = (0.0, 0.0);
    for ha in 0..t.n_hyp[fa] {
        for hb in 0..t.n_hyp[fb] {
            let w = t.weights[fa][ha] * t.weights[fb][hb];
            let o = &t.first[hyp_index(n_g, v, g, ha, hb)];
            p_dec += w * (o.passable + o.impassable);
            p_pass += w * o.passable;
        }
    }
    (p_dec, p_pass)
}

//! The vision-motion planner (SPEC §6; paper §2 and §4).
//!
//! Owns the AND/OR search that minimises the expected time to the goal
//! (motion + observation), branch and bound with the lower bound from the
//! assumption of perfect sensor information, and the plan it returns.
//!
//! Entry point: [`plan`] on a [`PlanningProblem`] (from a scene file,
//! [`crate::scene::Scene::problem`], or from a live map,
//! [`PlanningProblem::from_map`]) with [`PlannerOptions`]. The [`Plan`] says
//! the next move, the contingent branches with their probabilities and
//! expected costs, the expected total cost, whether it is proven optimal
//! (an anytime budget may stop the search early), and statistics.
//!
//! ```
//! use glance::planner::{plan, PlannerOptions};
//! use glance::scene::Scene;
//! let scene = Scene::from_toml_str(include_str!("../../scenes/wide.toml")).unwrap();
//! let p = plan(&scene.problem().unwrap(), &PlannerOptions::default());
//! assert!(p.proven_optimal);
//! println!("{}", p.to_text());
//! ```

pub mod model;
pub mod search;

use std::time::{Duration, Instant};

use serde::Serialize;

pub use model::{
    Detour, Gap, MinimalObservability, Observability, Obstacle, PlanningProblem, ProblemError,
    RobotModel, Tables,
};
pub use search::Stats;
use search::{Choice, OutcomeKind, Search, SearchConfig, State};

/// How to search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerOptions {
    /// Pruning off (verification): every candidate evaluated exactly.
    pub exhaustive: bool,
    /// Anytime budget: after this long the incumbent is returned, flagged
    /// not proven optimal.
    pub budget: Option<Duration>,
    /// Slices of the undecided band of eq. 5 (default 3).
    pub undecided_nodes: usize,
    /// Compare every candidate's lower bound with its exact value (forces
    /// the exhaustive search; counts violations in [`Stats`]).
    pub check_bounds: bool,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        Self {
            exhaustive: false,
            budget: None,
            undecided_nodes: 3,
            check_bounds: false,
        }
    }
}

/// A terminal or observing action in the plan.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "action", rename_all = "snake_case")]
pub enum PlanNode {
    /// Drive through a gap known passable, then to the goal.
    GoThrough {
        /// Gap index.
        gap: usize,
        /// Gap name.
        name: String,
        /// Time to the goal (s).
        cost: f64,
        /// Waypoints driven (m): from here, then the gap's route.
        path: Vec<[f64; 2]>,
    },
    /// Take the detour.
    Detour {
        /// Time to the goal (s).
        cost: f64,
        /// Waypoints driven (m), when the detour is a route.
        path: Vec<[f64; 2]>,
    },
    /// Move to a viewpoint and observe a gap.
    Observe {
        /// Viewpoint (m, world frame).
        viewpoint: [f64; 2],
        /// Heading of the rig there (rad).
        heading: f64,
        /// Target gap index.
        gap: usize,
        /// Target gap name.
        name: String,
        /// Motion time to the viewpoint (s).
        motion_cost: f64,
        /// Observation time (s).
        observation_time: f64,
        /// Expected time to the goal from here (s).
        expected_cost: f64,
        /// The possible results of the observation.
        branches: Vec<Branch>,
    },
}

impl PlanNode {
    /// Expected cost (s) from this node.
    pub fn cost(&self) -> f64 {
        match self {
            PlanNode::GoThrough { cost, .. } | PlanNode::Detour { cost, .. } => *cost,
            PlanNode::Observe { expected_cost, .. } => *expected_cost,
        }
    }

    /// Number of observations on the deepest path.
    pub fn depth(&self) -> usize {
        match self {
            PlanNode::Observe { branches, .. } => {
                1 + branches.iter().map(|b| b.then.depth()).max().unwrap_or(0)
            }
            _ => 0,
        }
    }

    /// Expected number of observations.
    pub fn expected_observations(&self) -> f64 {
        match self {
            PlanNode::Observe { branches, .. } => {
                1.0 + branches
                    .iter()
                    .map(|b| b.probability * b.then.expected_observations())
                    .sum::<f64>()
            }
            _ => 0.0,
        }
    }
}

/// One predicted result of an observation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Branch {
    /// Probability given the observation is made.
    pub probability: f64,
    /// Probability of reaching this branch from the start.
    pub path_probability: f64,
    /// Hypotheses found true on this branch: `(feature id, hypothesis index)`.
    pub hypotheses: Vec<(u32, usize)>,
    /// `passable`, `impassable`, `undecided` or `settled_*` (decided by the
    /// hypotheses alone).
    pub outcome: String,
    /// Posterior width mean (m) on an undecided branch.
    pub width_mean: Option<f64>,
    /// Expected cost from here (s).
    pub expected_cost: f64,
    /// What to do next.
    pub then: PlanNode,
}

/// The planner's answer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plan {
    /// Expected total time to the goal (s).
    pub expected_cost: f64,
    /// The cost of the best terminal action at the start (the first incumbent).
    pub initial_incumbent: f64,
    /// False when the budget ran out before the search finished.
    pub proven_optimal: bool,
    /// The plan, starting with the next move.
    pub root: PlanNode,
    /// Search statistics.
    pub stats: Stats,
    /// Candidate viewpoints in the problem.
    pub candidate_viewpoints: usize,
}

/// Plan with the full visibility and disambiguation models
/// ([`crate::disambiguation::ModelObservability`], SPEC §5).
pub fn plan(problem: &PlanningProblem, options: &PlannerOptions) -> Plan {
    let obs = crate::disambiguation::ModelObservability::for_problem(problem);
    plan_with(problem, &obs, options)
}

/// Plan with the planner's own, simpler observability model
/// ([`MinimalObservability`]).
pub fn plan_minimal(problem: &PlanningProblem, options: &PlannerOptions) -> Plan {
    let obs = MinimalObservability {
        rig: &problem.rig,
        obstacles: &problem.obstacles,
        segment: problem.segment,
    };
    plan_with(problem, &obs, options)
}

/// Plan with a given observability model (visibility + disambiguation).
pub fn plan_with(
    problem: &PlanningProblem,
    obs: &dyn Observability,
    options: &PlannerOptions,
) -> Plan {
    let start = Instant::now();
    let tables = Tables::build(problem, obs);
    plan_tables(problem, &tables, options, start)
}

/// Plan on precomputed tables (`start` is when timing began).
pub fn plan_tables(
    problem: &PlanningProblem,
    tables: &Tables,
    options: &PlannerOptions,
    start: Instant,
) -> Plan {
    let cfg = SearchConfig {
        exhaustive: options.exhaustive || options.check_bounds,
        undecided_nodes: options.undecided_nodes.max(1),
        deadline: options.budget.map(|b| start + b),
        check_bounds: options.check_bounds,
    };
    let mut search = Search::new(tables, cfg, problem.max_observations as usize);
    let root = search.root();
    let initial_incumbent = search.best_terminal(&root, root.pos as usize).0;
    let expected_cost = search.solve(&root);
    let node = build(problem, &search, &root, 1.0);
    let mut stats = search.stats.clone();
    stats.resolve_checks = tables.resolve_checks.get();
    stats.wall_ms = start.elapsed().as_secs_f64() * 1e3;
    Plan {
        expected_cost,
        initial_incumbent,
        proven_optimal: !search.timed_out,
        root: node,
        stats,
        candidate_viewpoints: tables.n_v,
    }
}

fn pt(v: &nalgebra::Vector2<f64>) -> [f64; 2] {
    [v.x, v.y]
}

fn build(problem: &PlanningProblem, search: &Search, s: &State, path_p: f64) -> PlanNode {
    let t = search.t;
    let p = s.pos as usize;
    let here = pt(&t.pos[p]);
    let (value, choice) = search
        .solved(s)
        .unwrap_or_else(|| search.best_terminal(s, p));
    match choice {
        Choice::Through(g) => {
            let mut path = vec![here];
            path.extend(problem.gaps[g].route.iter().map(pt));
            PlanNode::GoThrough {
                gap: g,
                name: problem.gaps[g].name.clone(),
                cost: t.through[p * t.n_g() + g],
                path,
            }
        }
        Choice::Detour => {
            let path = match &problem.detour {
                Detour::Route(r) => {
                    let mut path = vec![here];
                    path.extend(r.iter().map(pt));
                    path
                }
                Detour::Cost(_) => vec![here, pt(&problem.pose.position())],
            };
            PlanNode::Detour {
                cost: t.detour[p],
                path,
            }
        }
        Choice::Observe(v, g) => {
            let kids = search.children(s, v, g);
            let branches = kids
                .iter()
                .map(|c| {
                    let then = build(problem, search, &c.state, path_p * c.prob);
                    let (outcome, width_mean) = match c.outcome {
                        OutcomeKind::Passable => ("passable".to_string(), None),
                        OutcomeKind::Impassable => ("impassable".to_string(), None),
                        OutcomeKind::Undecided { k, n, mean } => {
                            (format!("undecided {}/{}", k + 1, n), Some(mean))
                        }
                        OutcomeKind::Settled(true) => ("settled_passable".to_string(), None),
                        OutcomeKind::Settled(false) => ("settled_impassable".to_string(), None),
                    };
                    Branch {
                        probability: c.prob,
                        path_probability: path_p * c.prob,
                        hypotheses: c
                            .hypotheses
                            .iter()
                            .map(|&(f, h)| (problem.features[f].id, h))
                            .collect(),
                        outcome,
                        width_mean,
                        expected_cost: then.cost(),
                        then,
                    }
                })
                .collect();
            PlanNode::Observe {
                viewpoint: pt(&t.pos[v]),
                heading: t.heading[v * t.n_g() + g],
                gap: g,
                name: problem.gaps[g].name.clone(),
                motion_cost: t.motion(p, v),
                observation_time: t.t_obs,
                expected_cost: value,
                branches,
            }
        }
    }
}

impl Plan {
    /// The plan as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }

    /// The plan as indented text: next move first, then the contingent
    /// branches, then the statistics.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "expected total cost: {:.3} s{}\n",
            self.expected_cost,
            if self.proven_optimal {
                " (optimal)"
            } else {
                " (budget ran out: best found, NOT proven optimal)"
            }
        ));
        s.push_str(&format!(
            "first incumbent (best terminal action): {:.3} s\n",
            self.initial_incumbent
        ));
        s.push_str("next move: ");
        text_node(&self.root, 0, &mut s);
        let st = &self.stats;
        s.push_str(&format!(
            "statistics: {} candidate viewpoints, {} nodes expanded, {} AND nodes, {} bounds, {} memo hits, {:.2} ms\n",
            self.candidate_viewpoints, st.nodes_expanded, st.and_nodes, st.bounds_computed, st.memo_hits, st.wall_ms
        ));
        for (d, (c, f)) in st
            .candidates_by_depth
            .iter()
            .zip(&st.pruned_fraction_by_depth)
            .enumerate()
        {
            s.push_str(&format!(
                "  depth {}: {} candidates, {:.1} % pruned\n",
                d + 1,
                c,
                100.0 * f
            ));
        }
        s
    }
}

fn text_node(n: &PlanNode, indent: usize, s: &mut String) {
    let pad = "  ".repeat(indent);
    match n {
        PlanNode::GoThrough { name, cost, .. } => {
            s.push_str(&format!("go through {name} ({cost:.3} s)\n"));
        }
        PlanNode::Detour { cost, .. } => {
            s.push_str(&format!("take the detour ({cost:.3} s)\n"));
        }
        PlanNode::Observe {
            viewpoint,
            heading,
            name,
            motion_cost,
            expected_cost,
            branches,
            ..
        } => {
            s.push_str(&format!(
                "move to ({:.2}, {:.2}) [{:.2} s], look at {name} (heading {:.1}°), expected {expected_cost:.3} s\n",
                viewpoint[0],
                viewpoint[1],
                motion_cost,
                heading.to_degrees()
            ));
            for b in branches {
                let hyps: Vec<String> = b
                    .hypotheses
                    .iter()
                    .map(|(f, h)| format!("f{f}=h{h}"))
                    .collect();
                let w = b
                    .width_mean
                    .map(|m| format!(" w={m:.3}"))
                    .unwrap_or_default();
                s.push_str(&format!(
                    "{pad}  p={:.3} [{}] {}{w} → {:.3} s: ",
                    b.probability,
                    hyps.join(" "),
                    b.outcome,
                    b.expected_cost
                ));
                text_node(&b.then, indent + 2, s);
            }
        }
    }
}

#[cfg(test)]
mod tests;

/// A candidate viewpoint (m) and its lower bound (s), if any target is valid.
pub type ViewpointBound = ([f64; 2], Option<f64>);

/// The lower bound (s) of every candidate viewpoint at the start (the
/// smallest over its valid targets; `None` when no target is valid there),
/// with the first incumbent (the best terminal action's cost). Paper Fig. 9.
pub fn root_lower_bounds(problem: &PlanningProblem) -> (f64, Vec<ViewpointBound>) {
    let obs = crate::disambiguation::ModelObservability::for_problem(problem);
    let tables = Tables::build(problem, &obs);
    let cfg = SearchConfig {
        exhaustive: false,
        undecided_nodes: PlannerOptions::default().undecided_nodes,
        deadline: None,
        check_bounds: false,
    };
    let search = Search::new(&tables, cfg, problem.max_observations as usize);
    let root = search.root();
    let incumbent = search.best_terminal(&root, root.pos as usize).0;
    let out = (0..tables.n_v)
        .map(|v| {
            let b = search
                .root_candidate_bound(&root, v)
                .filter(|b| b.is_finite());
            (pt(&tables.pos[v]), b)
        })
        .collect();
    (incumbent, out)
}

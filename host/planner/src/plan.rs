//! The plan the planner returns: the next move, the contingent branches
//! with their probabilities and expected costs, as text and JSON.

use serde::Serialize;

use crate::problem::{Detour, PlanningProblem};
use crate::search::{Choice, OutcomeKind, Search, State, Stats};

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
        /// The polyline driven (m, world frame): from here the shortest
        /// collision-free path to the route's first waypoint, then the
        /// gap's route.
        path: Vec<[f64; 2]>,
    },
    /// Take the detour.
    Detour {
        /// Time to the goal (s).
        cost: f64,
        /// The polyline driven (m, world frame): from here through the
        /// detour's waypoints (for a fixed-cost detour: back to the start),
        /// each leg the shortest collision-free path.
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
        /// The move to the viewpoint (m, world frame): the shortest
        /// collision-free path from here.
        path: Vec<[f64; 2]>,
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

fn pt(v: &nalgebra::Vector2<f64>) -> [f64; 2] {
    [v.x, v.y]
}

/// The plan node of a terminal choice (`Through` or `Detour`) from
/// position `p` of the tables.
pub(crate) fn terminal_node(
    problem: &PlanningProblem,
    t: &crate::tables::Tables,
    p: usize,
    choice: Choice,
) -> PlanNode {
    let here = pt(&t.pos[p]);
    match choice {
        Choice::Through(g) => {
            let route = &problem.gaps[g].route;
            let mut path: Vec<[f64; 2]> = match route.first() {
                Some(first) => t.paths.polyline_to(p, *first).iter().map(pt).collect(),
                None => vec![here],
            };
            path.extend(route.iter().skip(1).map(pt));
            PlanNode::GoThrough {
                gap: g,
                name: problem.gaps[g].name.clone(),
                cost: t.through[p * t.n_g() + g],
                path,
            }
        }
        _ => {
            let path = match &problem.detour {
                Detour::Route(r) => {
                    let mut path: Vec<[f64; 2]> = match r.first() {
                        Some(first) => t.paths.polyline_to(p, *first).iter().map(pt).collect(),
                        None => vec![here],
                    };
                    path.extend(t.paths.polyline_along(r).iter().skip(1).map(pt));
                    path
                }
                Detour::Cost(_) => t.paths.polyline(p, t.n_v).iter().map(pt).collect(),
            };
            PlanNode::Detour {
                cost: t.detour[p],
                path,
            }
        }
    }
}

pub(crate) fn build(
    problem: &PlanningProblem,
    search: &mut Search,
    s: &State,
    path_p: f64,
) -> PlanNode {
    let t = search.t;
    let p = s.pos as usize;
    let (value, choice) = search
        .solve_state(s)
        .unwrap_or_else(|| search.best_terminal(s, p));
    match choice {
        Choice::Through(_) | Choice::Detour => terminal_node(problem, t, p, choice),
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
                        OutcomeKind::Unknown => ("unknown_edge".to_string(), None),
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
                motion_cost: search.observe_motion(s, p, v, g),
                path: t.paths.polyline(p, v).iter().map(pt).collect(),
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

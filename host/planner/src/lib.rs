//! The vision-motion planner (model.md §6; paper §2 and §4).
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
//! use glance_planner::{plan, PlannerOptions};
//! use glance_planner::scene::Scene;
//! let scene = Scene::from_toml_str(include_str!("../../scenes/wide.toml")).unwrap();
//! let p = plan(&scene.problem().unwrap(), &PlannerOptions::default());
//! assert!(p.proven_optimal);
//! println!("{}", p.to_text());
//! ```

#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod greedy;
pub mod observability;
mod par;
pub mod paths;
mod plan;
pub mod pomdp;
pub mod problem;
pub mod roadmap;
pub mod scene;
pub mod search;
pub mod tables;
pub mod toml_de;

use std::time::{Duration, Instant};

pub use greedy::next_best_view;
pub use observability::{MinimalObservability, ModelObservability, Observability};
pub use plan::{Branch, Plan, PlanNode};
pub use problem::{polyline_length, Detour, Gap, PlanningProblem, ProblemError, RobotModel};
pub use roadmap::Roadmap;
pub use search::Stats;
pub use tables::Tables;

use search::{Search, SearchConfig};

/// How to search.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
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
    /// Threads of the branch and bound: 1 (the default) searches on the
    /// calling thread, `n > 1` shares the root's candidates among `n`
    /// threads, 0 uses every core ([`std::thread::available_parallelism`]).
    /// The plan and its expected cost are the same for every value; the
    /// exhaustive search always runs on one thread.
    pub threads: usize,
}

impl PlannerOptions {
    /// The number of threads [`Self::threads`] asks for (0: every core).
    pub fn thread_count(&self) -> usize {
        match self.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
    }
}

impl Default for PlannerOptions {
    fn default() -> Self {
        Self {
            exhaustive: false,
            budget: None,
            undecided_nodes: 3,
            check_bounds: false,
            threads: 1,
        }
    }
}

/// Plan with the full visibility and disambiguation models
/// ([`ModelObservability`], model.md §5).
pub fn plan(problem: &PlanningProblem, options: &PlannerOptions) -> Plan {
    let obs = ModelObservability::for_problem(problem);
    plan_with(problem, &obs, options)
}

/// Plan with the planner's own, simpler observability model
/// ([`MinimalObservability`]).
pub fn plan_minimal(problem: &PlanningProblem, options: &PlannerOptions) -> Plan {
    plan_with(
        problem,
        &MinimalObservability::for_problem(problem),
        options,
    )
}

/// Plan with a given observability model (visibility + disambiguation).
pub fn plan_with(
    problem: &PlanningProblem,
    obs: &dyn Observability,
    options: &PlannerOptions,
) -> Plan {
    let start = Instant::now();
    let tables = Tables::build_threads(problem, obs, options.thread_count());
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
    let (expected_cost, mut search) = Search::solve_threads(
        tables,
        cfg,
        problem.max_observations as usize,
        options.thread_count(),
    );
    let root = search.root();
    let initial_incumbent = search.best_terminal(&root, root.pos as usize).0;
    let mut stats = search.stats.clone();
    let node = plan::build(problem, &mut search, &root, 1.0);
    stats.resolve_checks = tables
        .resolve_checks
        .load(std::sync::atomic::Ordering::Relaxed);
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

/// The shortest collision-free path (m) from `a` to `b` among the
/// problem's obstacles inflated by the robot's clearance (`width / 2 +
/// margin`, [`roadmap`]): its length and its polyline from `a` to `b`,
/// world frame. `None` when either end is not clear or no path exists.
/// The planner prices and plans every move with these paths; a caller
/// asking many queries builds [`PlanningProblem::roadmap`] once and asks
/// [`Roadmap::shortest_path`].
pub fn shortest_path(
    problem: &PlanningProblem,
    a: nalgebra::Vector2<f64>,
    b: nalgebra::Vector2<f64>,
) -> Option<(f64, Vec<nalgebra::Vector2<f64>>)> {
    problem.roadmap().shortest_path(a, b)
}

/// The search the start's bound maps read ([`root_lower_bounds`],
/// [`first_look_bounds`]): pruning on, the default undecided slices, no
/// deadline.
fn bound_search<'a>(tables: &'a Tables<'a>, problem: &PlanningProblem) -> Search<'a> {
    let cfg = SearchConfig {
        exhaustive: false,
        undecided_nodes: PlannerOptions::default().undecided_nodes,
        deadline: None,
        check_bounds: false,
    };
    Search::new(tables, cfg, problem.max_observations as usize)
}

/// Estimated number of observations (AND nodes) an exhaustive search of
/// `problem` evaluates with the full models (see
/// [`search::Search::exhaustive_estimate`]); exhaustive search takes about
/// 5 µs per observation on one core, in memory bounded by the root's
/// candidates times their outcomes.
pub fn exhaustive_estimate(problem: &PlanningProblem, options: &PlannerOptions) -> f64 {
    let obs = ModelObservability::for_problem(problem);
    let tables = Tables::build(problem, &obs);
    let cfg = SearchConfig {
        exhaustive: true,
        undecided_nodes: options.undecided_nodes.max(1),
        deadline: None,
        check_bounds: false,
    };
    let search = Search::new(&tables, cfg, problem.max_observations as usize);
    search.exhaustive_estimate(&search.root())
}

/// The default limit on [`exhaustive_estimate`] above which `glance plan
/// --exhaustive` refuses (about four minutes).
pub const EXHAUSTIVE_LIMIT: f64 = 5e7;

/// The search area of one ambiguous feature (paper Fig. 11(a)): the
/// feature's id and the candidate viewpoints (m, world frame) from which a
/// look at a gap it bounds sees it under every hypothesis and resolves its
/// ambiguity (model.md §5), with the full models.
pub type SearchArea = (u32, Vec<[f64; 2]>);

/// The search area of every ambiguous feature of `problem` (Fig. 11(a)).
pub fn search_areas(problem: &PlanningProblem) -> Vec<SearchArea> {
    let obs = ModelObservability::for_problem(problem);
    let tables = Tables::build(problem, &obs);
    let n_g = tables.n_g();
    problem
        .features
        .iter()
        .enumerate()
        .filter(|(_, f)| f.is_ambiguous())
        .map(|(fi, f)| {
            let area = (0..tables.n_v)
                .filter(|&v| {
                    (0..n_g).any(|g| {
                        tables.gap_features[g].contains(&fi)
                            && tables.valid[v * n_g + g]
                            && tables.resolves_feature(v, g, fi)
                    })
                })
                .map(|v| [tables.pos[v].x, tables.pos[v].y])
                .collect();
            (f.id, area)
        })
        .collect()
}

/// A candidate viewpoint (m) and its lower bound (s), if any target is valid.
pub type ViewpointBound = ([f64; 2], Option<f64>);

/// The lower bound (s) of every candidate viewpoint at the start (the
/// smallest over its valid targets; `None` when no target is valid there),
/// with the first incumbent (the best terminal action's cost). Paper Fig. 9.
pub fn root_lower_bounds(problem: &PlanningProblem) -> (f64, Vec<ViewpointBound>) {
    let obs = ModelObservability::for_problem(problem);
    let tables = Tables::build(problem, &obs);
    let search = bound_search(&tables, problem);
    let root = search.root();
    let incumbent = search.best_terminal(&root, root.pos as usize).0;
    let out = (0..tables.n_v)
        .map(|v| {
            let b = search
                .root_candidate_bound(&root, v)
                .filter(|b| b.is_finite());
            ([tables.pos[v].x, tables.pos[v].y], b)
        })
        .collect();
    (incumbent, out)
}

/// The lower bound (s) of a first observation from each candidate
/// viewpoint, the smallest over the gaps whose features it sees under every
/// hypothesis (whether it resolves them or not; `+∞` where it sees none),
/// with the visibility and disambiguation model `obs`. The demo's
/// lower-bound map.
pub fn first_look_bounds(
    problem: &PlanningProblem,
    obs: &dyn Observability,
) -> Vec<([f64; 2], f64)> {
    let tables = Tables::build(problem, obs);
    let search = bound_search(&tables, problem);
    let root = search.root();
    let n_g = tables.n_g();
    (0..tables.n_v)
        .map(|v| {
            let b = (0..n_g)
                .filter(|g| tables.valid[v * n_g + g])
                .map(|g| search.candidate_bound(&root, tables.n_v, v, g))
                .fold(f64::INFINITY, f64::min);
            ([tables.pos[v].x, tables.pos[v].y], b)
        })
        .collect()
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_none;
#[cfg(test)]
mod tests_threads;
#[cfg(test)]
mod tests_walls;

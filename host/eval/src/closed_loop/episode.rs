//! One world driven by one policy: the demo's pipeline (simulated cameras →
//! the firmware core on the simulated board → the pty link → fusion →
//! planner → robot), replanning after every observation.
//!
//! The robot's true pose drifts from the pose the host believes
//! ([`Odometry`]): the cameras see from the true pose, fusion is given the
//! believed pose and its covariance. Legs are checked against the true
//! world on the commanded path ([`follow_leg`]); a refused leg is counted,
//! and the robot drives back along its trail to the start and takes the
//! detour.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Matrix3, Vector2};
use serde::{Deserialize, Serialize};

use glance_link::daemon::brain::{Brain, NoPlan};
use glance_link::wire::observation;
use glance_model::fusion::Observation;
use glance_model::geometry::Pose;
use glance_model::rng::SeededRng;
use glance_model::visibility::is_visible;
use glance_model::width::{distance, normal_cdf};
use glance_planner::{PlanNode, PlanningProblem};
use glance_sim::suite::GeneratedWorld;
use glance_sim::{Robot, World};

use super::pomcp::{self, PomcpPeer};
use super::station::Station;
use super::Policy;

/// Most observe–plan–move steps of one episode.
const MAX_STEPS: u32 = 8;

/// Most moves to a viewpoint that sees a gap hidden behind walls.
const MAX_EXPLORATIONS: u32 = 2;

/// What the simulator adds to an episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Realism {
    /// Odometry distance error (standard deviation, fraction of a move).
    pub odometry_distance: f64,
    /// Odometry heading error (standard deviation, rad per metre).
    pub odometry_heading: f64,
    /// Probability that a mixture loses its true hypothesis.
    pub truth_missing: f64,
}

/// One world × one policy: the row of the per-world table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// World index in the run.
    pub world: usize,
    /// The world's seed.
    pub seed: u64,
    /// Policy name.
    pub policy: String,
    /// Realised cost, seconds (motion + observations).
    pub cost: f64,
    /// The oracle's cost on this world, seconds.
    pub oracle_cost: f64,
    /// The detour's cost on this world, seconds.
    pub detour_cost: f64,
    /// The first plan's expected cost plus the first observation, seconds.
    pub expected_at_start: Option<f64>,
    /// Observations made.
    pub observations: u32,
    /// Reached the goal.
    pub reached: bool,
    /// Legs refused by the world that were not a gap's passage (a straight
    /// leg across a wall or an obstacle corner).
    pub refused_legs: u32,
    /// Drove into a gap narrower than the robot.
    pub impassable_gap: u32,
    /// Decisions to go through a gap.
    pub go_through: u32,
    /// Moves to see a gap no observation had shown (walls hid it).
    #[serde(default)]
    pub explorations: u32,
    /// Plans made.
    pub plans: u32,
    /// Total planning time, ms.
    pub plan_ms: f64,
    /// Longest plan, ms.
    pub plan_ms_max: f64,
    /// Predicted P(passable) of each gap at the first plan, with the truth.
    pub predictions: Vec<(f64, bool)>,
    /// Walls in the world.
    pub walls: usize,
    /// Bars beside a gap.
    pub bars: bool,
    /// Gaps in the world.
    pub gaps: usize,
    /// Detour extra length, m.
    pub detour_extra: f64,
}

impl EpisodeRow {
    /// A failure: drove into an impassable gap, or a refused leg.
    pub fn failed(&self) -> bool {
        self.refused_legs + self.impassable_gap > 0
    }
}

/// The robot's true pose beside the believed one, and the believed pose's
/// covariance `(x, y, θ)` (m², m·rad, rad²).
pub struct Odometry {
    /// Where the robot really is.
    pub truth: Pose,
    /// Covariance of the believed pose.
    pub cov: Matrix3<f64>,
    rng: SeededRng,
    sigma_d: f64,
    sigma_theta: f64,
}

impl Odometry {
    /// Start at `pose`, known exactly.
    pub fn new(pose: Pose, realism: &Realism, seed: u64) -> Self {
        Self {
            truth: pose,
            cov: Matrix3::zeros(),
            rng: SeededRng::new(seed ^ 0x0d0_0e7e),
            sigma_d: realism.odometry_distance,
            sigma_theta: realism.odometry_heading,
        }
    }

    /// A move commanded as: turn by `turn` (rad, exact), then drive `d`
    /// metres from believed heading `theta`. The truth gets a distance
    /// error `N(0, (σ_d d)²)` and a heading error `N(0, (σ_θ d)²)`; the
    /// covariance is propagated with the move's Jacobians.
    pub fn drive(&mut self, turn: f64, d: f64, theta: f64) {
        let (e1, e2) = self.rng.normal_pair();
        let sd = self.sigma_d * d;
        let st = self.sigma_theta * d;
        self.truth.theta += turn;
        let dd = d + sd * e1;
        self.truth.x += dd * self.truth.theta.cos();
        self.truth.y += dd * self.truth.theta.sin();
        self.truth.theta += st * e2;
        let (s, c) = theta.sin_cos();
        let f = Matrix3::new(1.0, 0.0, -d * s, 0.0, 1.0, d * c, 0.0, 0.0, 1.0);
        let q = Matrix3::new(
            c * c * sd * sd,
            c * s * sd * sd,
            0.0,
            c * s * sd * sd,
            s * s * sd * sd,
            0.0,
            0.0,
            0.0,
            st * st,
        );
        self.cov = f * self.cov * f.transpose() + q;
    }

    /// Turn in place by `turn` (rad, exact).
    pub fn turn(&mut self, turn: f64) {
        self.truth.theta += turn;
    }
}

/// Why a leg was refused.
pub struct Refused {
    /// The refused leg's end (m, world frame).
    pub to: Vector2<f64>,
}

/// Follow a planned path: the robot drives its legs in order from where it
/// is, each checked against the true world first; the first leg the world
/// does not allow is refused (the legs before it were driven). This is the
/// one place where a plan's waypoints become motion; the plan's paths are
/// the planner's collision-free paths among the map's obstacles, so a leg
/// is refused only where the true world differs from the map.
pub fn follow_leg(
    robot: &mut Robot,
    odo: &mut Odometry,
    world: &World,
    path: &[[f64; 2]],
) -> Result<(), Refused> {
    for p in path {
        let to = Vector2::new(p[0], p[1]);
        let from = robot.pose.position();
        let theta0 = robot.pose.theta;
        let d = (to - from).norm();
        if d < 1e-12 {
            continue;
        }
        robot.follow(world, &[to]).map_err(|_| Refused { to })?;
        let turn = wrap(robot.pose.theta - theta0);
        odo.drive(turn, d, robot.pose.theta);
    }
    Ok(())
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// The detour from where the robot is: straight to the detour's first
/// waypoint when the world allows it, else back along the trail to the
/// start (every leg of it was driven, so it is clear) and the detour.
fn fall_back(robot: &mut Robot, odo: &mut Odometry, g: &GeneratedWorld) -> Result<(), String> {
    if let Some(first) = g.scene.detour.route.first() {
        let here = robot.pose.position();
        if g.scene
            .world
            .clearance(&here, &Vector2::new(first[0], first[1]))
            >= robot.width / 2.0
        {
            return follow_leg(robot, odo, &g.scene.world, &g.scene.detour.route)
                .map_err(|r| format!("the detour is refused at ({:.2}, {:.2})", r.to.x, r.to.y));
        }
    }
    let back: Vec<[f64; 2]> = robot.trail.iter().rev().skip(1).copied().collect();
    follow_leg(robot, odo, &g.scene.world, &back).map_err(|r| {
        format!(
            "the way back to the start is refused at ({:.2}, {:.2})",
            r.to.x, r.to.y
        )
    })?;
    follow_leg(robot, odo, &g.scene.world, &g.scene.detour.route)
        .map_err(|r| format!("the detour is refused at ({:.2}, {:.2})", r.to.x, r.to.y))
}

/// Cost (s) of driving the polyline from the start through `route`, when
/// the world allows it.
fn route_cost(g: &GeneratedWorld, route: &[[f64; 2]]) -> Option<f64> {
    let mut r = Robot::new(
        g.scene.start_pose(),
        g.scene.robot.width,
        g.scene.robot.speed,
    );
    let pts: Vec<Vector2<f64>> = route.iter().map(|p| Vector2::new(p[0], p[1])).collect();
    r.follow(&g.scene.world, &pts).ok()
}

/// The oracle's cost: the cheapest route the world allows (gaps' and the
/// detour), no observation.
pub fn oracle_cost(g: &GeneratedWorld) -> Result<f64, String> {
    g.scene
        .gaps
        .iter()
        .map(|gap| route_cost(g, &gap.route))
        .chain(std::iter::once(route_cost(g, &g.scene.detour.route)))
        .flatten()
        .reduce(f64::min)
        .ok_or_else(|| "no route of the world is passable".into())
}

/// The detour's cost (s).
pub fn detour_cost(g: &GeneratedWorld) -> Result<f64, String> {
    route_cost(g, &g.scene.detour.route).ok_or_else(|| "the detour is not passable".into())
}

/// P(passable) of each gap of `problem`: `Σ w_a w_b Φ((μ_d − W) / σ_d)`
/// over the pairs of its edges' hypotheses (eqs. 2–3).
fn passable_predictions(problem: &PlanningProblem, g: &GeneratedWorld) -> Vec<(f64, bool)> {
    let w = problem.robot.width;
    problem
        .gaps
        .iter()
        .filter_map(|gap| {
            let f = |id: u32| problem.features.iter().find(|f| f.id == id);
            let (a, b) = (f(gap.features[0])?, f(gap.features[1])?);
            let mut p = 0.0;
            for ha in &a.hypotheses {
                for hb in &b.hypotheses {
                    let (m, v) = distance(&ha.position, &hb.position);
                    let s = v.max(1e-12).sqrt();
                    p += ha.weight * hb.weight * normal_cdf((m - w) / s);
                }
            }
            let truth = g.gaps.iter().find(|t| t.name == gap.name)?.passable;
            Some((p.clamp(0.0, 1.0), truth))
        })
        .collect()
}

/// Remove, with probability `p` per mixture, its true hypothesis: the one
/// nearest a true vertical edge of the world (within 0.1 m), seen from the
/// true pose. A mixture left empty is dropped.
fn lose_truth(
    obs: &mut Observation,
    truth: &Pose,
    edges: &[Vector2<f64>],
    p: f64,
    rng: &mut SeededRng,
) {
    if p <= 0.0 {
        return;
    }
    obs.mixtures.retain_mut(|m| {
        if rng.next_f64() >= p {
            return true;
        }
        let nearest = m
            .hypotheses
            .iter()
            .enumerate()
            .map(|(i, h)| {
                let at = truth.camera_to_world(&h.position.mean);
                let d = edges
                    .iter()
                    .map(|e| (e - at).norm())
                    .fold(f64::INFINITY, f64::min);
                (i, d)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((i, d)) = nearest {
            if d < 0.1 {
                m.hypotheses.remove(i);
                let s: f64 = m.hypotheses.iter().map(|h| h.weight).sum();
                m.hypotheses.iter_mut().for_each(|h| h.weight /= s);
            }
        }
        !m.hypotheses.is_empty()
    });
}

fn blank_row(g: &GeneratedWorld, index: usize, policy: Policy, costs: (f64, f64)) -> EpisodeRow {
    EpisodeRow {
        world: index,
        seed: g.seed,
        policy: policy.name(),
        cost: 0.0,
        oracle_cost: costs.0,
        detour_cost: costs.1,
        expected_at_start: None,
        observations: 0,
        reached: false,
        refused_legs: 0,
        impassable_gap: 0,
        go_through: 0,
        explorations: 0,
        plans: 0,
        plan_ms: 0.0,
        plan_ms_max: 0.0,
        predictions: Vec::new(),
        walls: g.walls,
        bars: g.bars,
        gaps: g.gaps.len(),
        detour_extra: g.detour_extra,
    }
}

/// The policies that do not look: `detour` and `oracle` (`costs` =
/// oracle's and detour's, s); their route is known clear.
pub fn offline(g: &GeneratedWorld, index: usize, policy: Policy, costs: (f64, f64)) -> EpisodeRow {
    let mut row = blank_row(g, index, policy, costs);
    row.cost = if policy == Policy::Oracle {
        costs.0
    } else {
        costs.1
    };
    row.go_through = (policy == Policy::Oracle && costs.0 < costs.1) as u32;
    row.reached = true;
    row
}

/// When no gap of the prior map has both edges in the map (walls hide
/// them): the nearest lattice viewpoint, reachable by a straight leg clear
/// of the prior map's obstacles, from which both edges of some gap are
/// visible (field of view, range, no occlusion), with the heading that
/// faces that gap. `None`: there is none.
fn explore(brain: &Brain, pose: &Pose) -> Option<([f64; 2], f64)> {
    let prior = &brain.prior;
    let l = &prior.viewpoints;
    let half = prior.robot.width / 2.0;
    let candidates = PlanningProblem::lattice(
        (l.x[0], l.x[1]),
        (l.y[0], l.y[1]),
        l.spacing,
        &prior.obstacles,
        half,
    );
    let here = pose.position();
    let clear = |to: &Vector2<f64>| {
        prior.obstacles.iter().all(|o| {
            o.edges().all(|(a, b)| {
                glance_sim::world::segment_segment_distance(&here, to, &a, &b) >= half + 0.02
            })
        })
    };
    candidates
        .iter()
        .filter_map(|v| {
            prior.gaps.iter().find_map(|g| {
                let e = |i: usize| Vector2::new(g.edges[i][0], g.edges[i][1] - 0.03);
                let mid = 0.5 * (e(0) + e(1));
                let heading = (mid.y - v.y).atan2(mid.x - v.x);
                let at = Pose::new(v.x, v.y, heading);
                let seen = |p: Vector2<f64>| is_visible(&brain.rig, &at, &p, &prior.obstacles);
                (seen(e(0)) && seen(e(1))).then_some(([v.x, v.y], heading))
            })
        })
        .filter(|(v, _)| {
            (Vector2::new(v[0], v[1]) - here).norm() > 0.2 && clear(&Vector2::new(v[0], v[1]))
        })
        .min_by(|a, b| {
            let d = |v: &[f64; 2]| (Vector2::new(v[0], v[1]) - here).norm();
            d(&a.0).total_cmp(&d(&b.0))
        })
}

/// Run a policy that looks (`glance`, `glance-prior`, `nbv`, `look-once`,
/// `pomcp-K`, which asks `peer`) on world `g` (index
/// `index`) through `station`.
pub fn run(
    station: &mut Station,
    mut peer: Option<&mut PomcpPeer>,
    g: &GeneratedWorld,
    index: usize,
    policy: Policy,
    realism: &Realism,
    costs: (f64, f64),
) -> Result<EpisodeRow, String> {
    let scene = &g.scene;
    let world = &scene.world;
    let mut robot = Robot::new(scene.start_pose(), scene.robot.width, scene.robot.speed);
    let mut odo = Odometry::new(robot.pose, realism, g.seed);
    let mut row = blank_row(g, index, policy, costs);
    let t_obs = scene.robot.observation_time;
    let goal = Vector2::new(scene.goal[0], scene.goal[1]);
    station.show_world(Arc::new(world.clone()), g.seed, g.right_gain);
    let edges: Vec<Vector2<f64>> = world.vertical_edges().iter().map(|e| e.position).collect();
    let mut loss_rng = SeededRng::new(g.seed ^ 0x7e57);
    let mut prior = g.prior.clone();
    if policy == Policy::LookOnce {
        prior.max_observations = 0;
    }
    let mut brain = Brain::new(prior, station.rig);
    let steps = if policy == Policy::LookOnce {
        1
    } else {
        MAX_STEPS
    };
    let mut done = false;
    let mut first_plan_at: Option<u32> = None;
    // glance-prior plans from the prior map before its first look: looking
    // at all is the plan's choice.
    brain.plan_unseen = policy == Policy::GlancePrior;
    for step in 0..steps {
        if step > 0 || !brain.plan_unseen {
            let wire = station.capture(odo.truth)?;
            row.observations += 1;
            let mut obs = observation(robot.pose, &wire);
            if odo.cov.iter().any(|c| *c != 0.0) {
                obs.pose_cov = Some(odo.cov);
            }
            lose_truth(
                &mut obs,
                &odo.truth,
                &edges,
                realism.truth_missing,
                &mut loss_rng,
            );
            brain.fuse(&obs);
        }
        // The plan made at the first plan looks at most M times ahead;
        // each replan gets what is left of that budget, so the robot
        // executes the tree it was promised (replanning with a fresh
        // horizon after every look can look forever at a gap no look
        // decides).
        if let Some(first) = first_plan_at {
            brain.prior.max_observations = g
                .prior
                .max_observations
                .saturating_sub(row.observations - first);
        }
        let t0 = Instant::now();
        let mut pomcp_ms = None;
        let planned = if policy == Policy::Nbv {
            brain.problem(&robot.pose).map(|(problem, _)| {
                let next = glance_planner::next_best_view(&problem);
                let expected = next.cost();
                (problem, next, expected)
            })
        } else if let Some(factor) = policy.pomcp_factor() {
            let peer = peer.as_deref_mut().ok_or("no POMCP peer")?;
            let seed = g.seed ^ u64::from(step) << 32;
            pomcp::plan(&brain, &robot.pose, peer, factor, seed)?.map(|d| {
                pomcp_ms = Some(d.ms);
                (d.problem, d.node, d.expected)
            })
        } else {
            brain
                .plan(&robot.pose)
                .map(|(problem, plan, _)| (problem, plan.root, plan.expected_cost))
        };
        let ms = pomcp_ms.unwrap_or_else(|| t0.elapsed().as_secs_f64() * 1e3);
        row.plans += 1;
        row.plan_ms += ms;
        row.plan_ms_max = row.plan_ms_max.max(ms);
        let (path, through, heading) = match planned {
            Ok((problem, root, expected_cost)) => {
                if first_plan_at.is_none() {
                    first_plan_at = Some(row.observations);
                }
                if row.expected_at_start.is_none() {
                    // The first plan's expectation plus what was spent
                    // before it (the observations, any exploring move).
                    row.expected_at_start =
                        Some(expected_cost + robot.motion_time() + row.observations as f64 * t_obs);
                    row.predictions = passable_predictions(&problem, g);
                }
                match root {
                    PlanNode::GoThrough { path, gap, .. } => (path, Some(gap), None),
                    PlanNode::Detour { path, .. } if !path.is_empty() => (path, None, None),
                    PlanNode::Detour { .. } => (scene.detour.route.clone(), None, None),
                    // The planner's collision-free move (around the map's
                    // obstacles inflated by the robot's clearance).
                    PlanNode::Observe {
                        viewpoint,
                        heading,
                        path,
                        ..
                    } => {
                        let path = if path.is_empty() {
                            vec![viewpoint]
                        } else {
                            path
                        };
                        (path, None, Some(heading))
                    }
                }
            }
            Err(NoPlan::NoGapSeen) => match explore(&brain, &robot.pose) {
                Some((v, h))
                    if policy != Policy::LookOnce && row.explorations < MAX_EXPLORATIONS =>
                {
                    row.explorations += 1;
                    (vec![v], None, Some(h))
                }
                _ => (scene.detour.route.clone(), None, None),
            },
            Err(NoPlan::Problem(e)) => return Err(format!("the planner refused the problem: {e}")),
        };
        if let Some(gi) = through {
            row.go_through += 1;
            if scene.gaps.get(gi).is_none() {
                return Err(format!(
                    "the plan names gap {gi}, the world has {}",
                    scene.gaps.len()
                ));
            }
        }
        if follow_leg(&mut robot, &mut odo, world, &path).is_err() {
            let narrow = through
                .and_then(|gi| {
                    let name = &brain.prior.gaps.get(gi)?.name;
                    g.gaps.iter().find(|t| &t.name == name)
                })
                .is_some_and(|t| !t.passable);
            if narrow {
                row.impassable_gap += 1;
            } else {
                row.refused_legs += 1;
            }
            fall_back(&mut robot, &mut odo, g)?;
            done = true;
            break;
        }
        if let Some(h) = heading {
            odo.turn(wrap(h - robot.pose.theta));
            robot.turn_to(h);
        }
        if (robot.pose.position() - goal).norm() < 0.05 {
            done = true;
            break;
        }
        if policy == Policy::LookOnce {
            break;
        }
    }
    if !done && (robot.pose.position() - goal).norm() >= 0.05 {
        // Out of steps (or look-once after its one look): the detour.
        fall_back(&mut robot, &mut odo, g)?;
    }
    row.reached = (robot.pose.position() - goal).norm() < 0.05;
    row.cost = robot.motion_time() + row.observations as f64 * t_obs;
    Ok(row)
}

//! Random scenes with walls between the start, the viewpoint lattice and
//! the gaps (straight lines cross them): branch and bound equals
//! exhaustive search, every bound is admissible, and no planned path comes
//! within the robot's clearance of an obstacle — the last checked here by
//! a segment–polygon distance of the test's own, not the planner's code.

use nalgebra::Vector2;

use super::tests::{assert_bb_equals_exhaustive, assert_bounds_admissible, opts, random_problem};
use super::*;
use glance_model::rng::SeededRng;
use glance_model::visibility::Obstacle;

type V2 = Vector2<f64>;

/// A thin wall (a 4 cm thick rectangle) from `a` to `b`.
fn wall(a: V2, b: V2) -> Obstacle {
    let d = (b - a).normalize();
    let n = V2::new(-d.y, d.x) * 0.02;
    Obstacle::polygon(vec![a + n, b + n, b - n, a - n])
}

/// A random problem of [`random_problem`] with three walls: one across a
/// lattice row (between the start and the viewpoints behind it), one
/// along a lattice column, one between the lattice and the gaps. The
/// lattice keeps the points inside no wall; those within the clearance
/// of one stay in it, unreachable.
pub(crate) fn walled_problem(seed: u64, max_observations: u32) -> PlanningProblem {
    let mut p = random_problem(seed);
    let mut rng = SeededRng::new(seed ^ 0x0005_eed0_fa11);
    let y_gap = p.gaps[0].route[0].y;
    let row = [1.0, 1.5][(rng.next_u64() % 2) as usize];
    let x0 = rng.uniform(-1.4, 0.2);
    let col = [-1.0, -0.5, 0.5, 1.0][(rng.next_u64() % 4) as usize];
    let y1 = rng.uniform(1.6, 2.0);
    let xg = rng.uniform(-1.0, 0.4);
    let yw = rng.uniform(2.65, (y_gap - 0.45).max(2.7));
    p.obstacles = vec![
        wall(V2::new(x0, row), V2::new(x0 + rng.uniform(0.8, 1.4), row)),
        wall(V2::new(col, 0.6), V2::new(col, y1)),
        wall(V2::new(xg, yw), V2::new(xg + rng.uniform(0.5, 1.0), yw)),
    ];
    p.viewpoints = PlanningProblem::lattice((-1.5, 1.5), (0.5, 2.5), 0.5, &p.obstacles, 0.0);
    p.max_observations = max_observations;
    // A safety margin on top of the half width.
    p.robot.margin = 0.03;
    if max_observations >= 3 {
        p.viewpoints
            .retain(|v| ((v.x + v.y) * 2.0).round() as i64 % 2 == 0);
    }
    p.validate().expect("walled problem is valid");
    p
}

fn segment_distance(a: &V2, b: &V2, c: &V2, d: &V2) -> f64 {
    let cross = |o: &V2, p: &V2, q: &V2| (p.x - o.x) * (q.y - o.y) - (p.y - o.y) * (q.x - o.x);
    let (d1, d2, d3, d4) = (
        cross(c, d, a),
        cross(c, d, b),
        cross(a, b, c),
        cross(a, b, d),
    );
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0;
    }
    let pt = |p: &V2, s: &V2, e: &V2| {
        let se = e - s;
        let t = if se.norm_squared() > 0.0 {
            ((p - s).dot(&se) / se.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (s + se * t)).norm()
    };
    pt(a, c, d)
        .min(pt(b, c, d))
        .min(pt(c, a, b))
        .min(pt(d, a, b))
}

/// Distance (m) from the segment `a → b` to the polygon `poly` (0 when it
/// touches or enters it).
fn segment_polygon_distance(a: &V2, b: &V2, poly: &[V2]) -> f64 {
    let n = poly.len();
    let inside = |p: &V2| {
        let mut c = false;
        for i in 0..n {
            let (u, v) = (poly[i], poly[(i + 1) % n]);
            if (u.y > p.y) != (v.y > p.y) && p.x < u.x + (p.y - u.y) * (v.x - u.x) / (v.y - u.y) {
                c = !c;
            }
        }
        c
    };
    if inside(a) || inside(b) {
        return 0.0;
    }
    (0..n)
        .map(|i| segment_distance(a, b, &poly[i], &poly[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

fn polyline(path: &[[f64; 2]]) -> Vec<V2> {
    path.iter().map(|p| V2::new(p[0], p[1])).collect()
}

/// The smallest rotation (rad) between two headings.
fn angle_between(a: f64, b: f64) -> f64 {
    let d = (b - a).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

/// Every path of the plan tree from position `at` with heading `heading`:
/// starts there, keeps the clearance from every obstacle; a move's motion
/// cost is its length over the speed plus its turns (to each leg, then to
/// the viewpoint's heading) over the turn rate. Returns the number of
/// paths checked.
fn check_paths(p: &PlanningProblem, node: &PlanNode, at: V2) -> usize {
    check_paths_from(p, node, at, p.pose.theta)
}

fn check_paths_from(p: &PlanningProblem, node: &PlanNode, at: V2, from: f64) -> usize {
    let clearance = p.robot.clearance();
    let check = |path: &[V2], what: &str| {
        assert!(
            (path[0] - at).norm() < 1e-9,
            "{what} starts at {:?}, not {at:?}",
            path[0]
        );
        for w in path.windows(2) {
            for (i, o) in p.obstacles.iter().enumerate() {
                let d = segment_polygon_distance(&w[0], &w[1], &o.vertices);
                assert!(
                    d >= clearance - 1e-6,
                    "{what}: leg {:?} → {:?} within {d} m of obstacle {i}",
                    w[0],
                    w[1]
                );
            }
        }
    };
    match node {
        PlanNode::GoThrough { path, .. } => {
            check(&polyline(path), "go through");
            1
        }
        PlanNode::Detour { path, .. } => {
            check(&polyline(path), "detour");
            1
        }
        PlanNode::Observe {
            viewpoint,
            heading,
            path,
            motion_cost,
            branches,
            ..
        } => {
            let path = polyline(path);
            check(&path, "move");
            let to = V2::new(viewpoint[0], viewpoint[1]);
            assert!((path[path.len() - 1] - to).norm() < 1e-9);
            let len = polyline_length(&path);
            let mut h = from;
            let mut rot = 0.0;
            for w in path.windows(2) {
                let e = w[1] - w[0];
                if e.norm() > 1e-9 {
                    rot += angle_between(h, e.y.atan2(e.x));
                    h = e.y.atan2(e.x);
                }
            }
            rot += angle_between(h, *heading);
            let expect = len / p.robot.speed + rot / p.robot.turn_rate_deg.to_radians();
            assert!(
                (expect - motion_cost).abs() <= 1e-9 * motion_cost.max(1.0),
                "move cost {motion_cost} s but path {len} m and turns {rot} rad give {expect} s"
            );
            1 + branches
                .iter()
                .map(|b| check_paths_from(p, &b.then, to, *heading))
                .sum::<usize>()
        }
    }
}

/// Whether any straight line from the start to a viewpoint, or from a
/// viewpoint to a gap's first waypoint, comes within the clearance of a
/// wall (the scene exercises the paths).
fn straight_lines_blocked(p: &PlanningProblem) -> bool {
    let c = p.robot.clearance();
    let start = p.pose.position();
    let near = |a: &V2, b: &V2| {
        p.obstacles
            .iter()
            .any(|o| segment_polygon_distance(a, b, &o.vertices) < c)
    };
    p.viewpoints
        .iter()
        .any(|v| near(&start, v) || p.gaps.iter().any(|g| near(v, &g.route[0])))
}

fn compare(seed: u64, max_observations: u32) -> (bool, usize, bool) {
    let p = walled_problem(seed, max_observations);
    let (bb, ex) =
        assert_bb_equals_exhaustive(&p, &format!("seed {seed} ({max_observations} obs)"));
    let n =
        check_paths(&p, &bb.root, p.pose.position()) + check_paths(&p, &ex.root, p.pose.position());
    let bent = plan_bends(&bb.root);
    assert!(
        straight_lines_blocked(&p),
        "seed {seed}: no straight line crosses a wall"
    );
    (matches!(bb.root, PlanNode::Observe { .. }), n, bent)
}

/// Whether some path of the plan is not a straight segment.
fn plan_bends(n: &PlanNode) -> bool {
    match n {
        PlanNode::GoThrough { path, .. } | PlanNode::Detour { path, .. } => path.len() > 3,
        PlanNode::Observe { path, branches, .. } => {
            path.len() > 2 || branches.iter().any(|b| plan_bends(&b.then))
        }
    }
}

#[test]
fn branch_and_bound_equals_exhaustive_among_walls_with_two_observations() {
    let (mut observing, mut paths, mut bent) = (0, 0, 0);
    for seed in 0..50u64 {
        let (o, n, b) = compare(seed, 2);
        observing += o as usize;
        paths += n;
        bent += b as usize;
    }
    assert!(observing >= 10, "only {observing} scenes observe");
    assert!(bent >= 5, "only {bent} plans go around a wall");
    assert!(paths >= 100, "{paths}");
}

#[test]
fn branch_and_bound_equals_exhaustive_among_walls_with_three_observations() {
    let (mut observing, mut bent) = (0, 0);
    for seed in 300..350u64 {
        let (o, _, b) = compare(seed, 3);
        observing += o as usize;
        bent += b as usize;
    }
    assert!(observing >= 10, "only {observing} scenes observe");
    assert!(bent >= 5, "only {bent} plans go around a wall");
}

#[test]
fn every_lower_bound_is_admissible_among_walls() {
    let mut checked = 0;
    for seed in 0..50u64 {
        for obs in [2, 3] {
            let p = walled_problem(seed + 1000 * obs as u64, obs);
            checked += assert_bounds_admissible(&p, &format!("seed {seed} ({obs} obs)"));
        }
    }
    assert!(checked > 1000, "only {checked} bounds checked");
}

#[test]
fn unreachable_viewpoints_are_no_candidates_and_the_goal_is_reached_around_walls() {
    // A room around the lattice's left half: its viewpoints are unreachable.
    let mut p = walled_problem(3, 2);
    let room = [
        V2::new(-1.75, 0.3),
        V2::new(-0.75, 0.3),
        V2::new(-0.75, 2.7),
        V2::new(-1.75, 2.7),
    ];
    for i in 0..4 {
        p.obstacles.push(wall(room[i], room[(i + 1) % 4]));
    }
    p.viewpoints = PlanningProblem::lattice((-1.5, 1.5), (0.5, 2.5), 0.5, &p.obstacles, 0.0);
    p.validate().unwrap();
    let obs = MinimalObservability::for_problem(&p);
    let t = Tables::build(&p, &obs);
    for (v, q) in p.viewpoints.iter().enumerate() {
        if q.x < -0.75 {
            assert!(!t.paths.reachable[v], "{q:?} inside the room is reachable");
            assert!((0..p.gaps.len()).all(|g| !t.valid[v * p.gaps.len() + g]));
        }
    }
    let r = plan(&p, &opts(false));
    check_paths(&p, &r.root, p.pose.position());
}

fn scene_problem(text: &str) -> PlanningProblem {
    crate::scene::Scene::from_toml_str(text)
        .unwrap()
        .problem()
        .unwrap()
}

#[test]
fn the_walls_scene_plans_around_its_wall() {
    let p = scene_problem(include_str!("../../scenes/walls.toml"));
    let r = plan(&p, &PlannerOptions::default());
    assert!(r.proven_optimal);
    let start = p.pose.position();
    let wall = &p.obstacles[0].vertices;
    let c = p.robot.clearance();
    let PlanNode::Observe {
        viewpoint, path, ..
    } = &r.root
    else {
        panic!("walls: the plan does not observe first: {:?}", r.root);
    };
    let v = V2::new(viewpoint[0], viewpoint[1]);
    // The straight lines to the chosen viewpoint and to a gap's entrance
    // cross the wall; the planned move bends around it.
    assert!(segment_polygon_distance(&start, &v, wall) < c);
    assert!(p
        .gaps
        .iter()
        .any(|g| segment_polygon_distance(&start, &g.route[0], wall) < c));
    assert!(path.len() > 2, "{path:?}");
    assert!(check_paths(&p, &r.root, start) >= 3);
    // It costs more than the same scene without the wall.
    let open = scene_problem(include_str!("../../scenes/fig11.toml"));
    let r0 = plan(&open, &PlannerOptions::default());
    assert!(r.expected_cost > r0.expected_cost + 0.5);
}

#[test]
fn the_fig11_plan_observes_the_narrow_gap_then_looks_again_where_needed() {
    // Paper Fig. 11: observe first; where the first look leaves the
    // narrow gap impassable or undecided, a second look (at the wide gap
    // after an impassable one) decides what to drive; where it finds the narrow gap
    // passable, go through.
    let p = scene_problem(include_str!("../../scenes/fig11.toml"));
    let r = plan(&p, &PlannerOptions::default());
    let PlanNode::Observe { gap, branches, .. } = &r.root else {
        panic!("fig11 does not observe first: {:?}", r.root);
    };
    assert_eq!(p.gaps[*gap].name, "narrow gap (C-D)");
    assert_eq!(r.root.depth(), 2);
    let (mut through, mut second) = (0, 0);
    for b in branches {
        match (&b.outcome[..], &b.then) {
            ("passable", PlanNode::GoThrough { gap: g, .. }) => {
                assert_eq!(g, gap);
                through += 1;
            }
            (
                o,
                PlanNode::Observe {
                    gap: g2,
                    branches: bb,
                    ..
                },
            ) if o == "impassable" || o.starts_with("undecided") => {
                if o == "impassable" {
                    assert_ne!(
                        g2, gap,
                        "after an impassable narrow gap, look at the wide one"
                    );
                }
                assert!(bb.iter().all(|x| x.then.depth() == 0));
                assert!(bb.iter().any(|x| matches!(x.then, PlanNode::Detour { .. })));
                second += 1;
            }
            (o, n) if o == "impassable" || o.starts_with("undecided") => {
                panic!("branch {o} without a second look: {n:?}")
            }
            _ => {}
        }
    }
    assert!(through >= 1 && second >= 1, "{through} {second}");
}

#[test]
fn a_target_outside_the_field_of_view_is_not_observable() {
    // Every (viewpoint, target) the planner keeps sees every hypothesis of
    // both features within the horizontal field of view 2·atan(w/2/f) of
    // its heading (with the slack of the cameras' offset by half the
    // baseline), and some lattice points are refused for it.
    let p = scene_problem(include_str!("../../scenes/fig11.toml"));
    let obs = ModelObservability::for_problem(&p);
    let t = Tables::build(&p, &obs);
    let half = (p.rig.width as f64 / 2.0 / p.rig.f).atan();
    let n_g = p.gaps.len();
    let (mut kept, mut refused) = (0, 0);
    for v in 0..t.n_v {
        for g in 0..n_g {
            let h = t.heading[v * n_g + g];
            let inside = t.gap_features[g].iter().all(|&f| {
                p.features[f].hypotheses.iter().all(|hy| {
                    let d = hy.position.mean - t.pos[v];
                    let slack = (p.rig.baseline / 2.0 / d.norm()).atan();
                    angle_between(h, d.y.atan2(d.x)) <= half + slack
                })
            });
            if t.valid[v * n_g + g] {
                kept += 1;
                assert!(
                    inside,
                    "viewpoint {:?} keeps gap {g} outside its view",
                    t.pos[v]
                );
            } else if !inside {
                refused += 1;
            }
        }
    }
    assert!(
        kept > 100 && refused > 0,
        "{kept} kept, {refused} refused for the view"
    );
}

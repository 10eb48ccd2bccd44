//! One corridor world from `(suite, seed)`.
//!
//! Layout (world frame, metres): a hallway between walls at `x = ±2`, the
//! robot at `(x_s, 0)` facing `+y`. At `y = D` a line of panels 0.06 m
//! deep leaves the gaps, one per equal slot of the hallway's width, each
//! at a random place in its slot. The goal is beyond the line. The
//! hallway's left wall is a divider from `D − 0.8` to `D + 0.8`; behind it
//! runs the side lane of the detour (`start → (x_c, D − 1.2) → (x_c, D +
//! 1.2) → goal`), whose centre line `x_c` is placed so the detour is the
//! drawn extra length longer than the shortest gap route. Walls (0.1 m
//! deep, 1 m high) stand across the floor between the start and the gap
//! line; the gap routes and the detour go around them with waypoints
//! beside their ends.
//!
//! The prior map the robot plans with has the panels ending short of the
//! nominal gap edges (width `W + mean(width_offset)`): the true widths
//! are only observed.

use nalgebra::Vector2;
use serde::Serialize;

use glance_link::daemon::brain::{GapPrior, PriorMap, ViewpointLattice};
use glance_model::rng::SeededRng;
use glance_model::visibility::Obstacle;
use glance_planner::RobotModel;

use super::Suite;
use crate::demo::{DemoDetour, DemoRobot, DemoScene};
use crate::world::{Prism, Texture, World};

/// Half the hallway's width, metres.
const HALF: f64 = 2.0;
/// Depth of the panels of the gap line, metres.
const PANEL_DEPTH: f64 = 0.06;
/// How far short of a gap's nominal edges the prior map's panels end,
/// metres (more than the largest distance of a true edge from its
/// nominal place, a quarter of the width range).
const PRIOR_SLACK: f64 = 0.1;
/// Extra clearance kept from obstacles by generated waypoints, metres.
const MARGIN: f64 = 0.08;

/// The truth of one gap.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GapTruth {
    /// Name (as in the prior map).
    pub name: String,
    /// True width, metres.
    pub width: f64,
    /// The robot fits through (`width >= W`).
    pub passable: bool,
}

/// One generated world: the scene the simulator renders (its prior-map
/// fields at the nominal widths), the prior map and the truth.
#[derive(Clone, Debug)]
pub struct GeneratedWorld {
    /// The world's seed.
    pub seed: u64,
    /// The scene: task and the true world.
    pub scene: DemoScene,
    /// What the robot knows before looking (nominal panel outlines).
    pub prior: PriorMap,
    /// The gaps' true widths.
    pub gaps: Vec<GapTruth>,
    /// Walls across the floor.
    pub walls: usize,
    /// A panel next to a gap carries bars.
    pub bars: bool,
    /// Detour length minus the shortest gap route's, metres (as built).
    pub detour_extra: f64,
    /// Right camera gain relative to the left (1 = equal).
    pub right_gain: f64,
}

/// Why a world could not be built.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldError {
    /// The world's seed.
    pub seed: u64,
    /// What went wrong.
    pub reason: String,
}

impl std::fmt::Display for WorldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "world seed {}: {}", self.seed, self.reason)
    }
}

type V = Vector2<f64>;

fn v(x: f64, y: f64) -> V {
    Vector2::new(x, y)
}

/// Draw the world of `seed` from `suite`.
pub fn generate(suite: &Suite, seed: u64) -> Result<GeneratedWorld, WorldError> {
    let err = |reason: String| WorldError { seed, reason };
    let mut rng = SeededRng::new(seed ^ 0x5u64.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let u = |rng: &mut SeededRng, r: [f64; 2]| rng.uniform(r[0], r[1]);
    let count = |rng: &mut SeededRng, c: [u32; 2]| {
        c[0] + ((rng.next_f64() * (c[1] - c[0] + 1) as f64) as u32).min(c[1] - c[0])
    };
    let w = suite.robot.width;
    let g = &suite.gaps;
    let d = u(&mut rng, g.distance);
    let n_gaps = count(&mut rng, g.count) as usize;
    let start = v(rng.uniform(-1.2, 1.2), 0.0);
    let goal = v(rng.uniform(-1.2, 1.2), d + u(&mut rng, g.goal_beyond));
    let nominal = w + 0.5 * (g.width_offset[0] + g.width_offset[1]);
    // Gaps: one per slot, centre where the widest gap still fits with
    // 0.15 m of panel on each side.
    let slot = 2.0 * HALF / n_gaps as f64;
    let widest = w + g.width_offset[1];
    let mut gaps = Vec::new();
    for i in 0..n_gaps {
        let lo = -HALF + i as f64 * slot + widest / 2.0 + 0.15;
        let hi = -HALF + (i + 1) as f64 * slot - widest / 2.0 - 0.15;
        let cx = if hi > lo {
            rng.uniform(lo, hi)
        } else {
            (lo + hi) / 2.0
        };
        gaps.push((cx, w + u(&mut rng, g.width_offset)));
    }
    let mut edge = -HALF;
    for &(cx, gw) in &gaps {
        if cx - gw / 2.0 - edge < 0.1 {
            return Err(err(format!(
                "{n_gaps} gaps up to {widest:.2} m wide do not fit the 4 m hallway (a panel under 0.1 m)"
            )));
        }
        edge = cx + gw / 2.0;
    }
    let t = &suite.textures;
    let bars_at = (rng.next_f64() < t.bars_next_to_gap)
        .then(|| ((rng.next_f64() * n_gaps as f64) as usize).min(n_gaps - 1));
    let bars_left = rng.next_f64() < 0.5;
    let mut world = World {
        floor: 70.0,
        background: 205.0,
        light: [-0.6, -0.8],
        prisms: Vec::new(),
    };
    // Panels of the gap line.
    let mut x0 = -HALF;
    for k in 0..=n_gaps {
        let x1 = gaps.get(k).map_or(HALF, |&(cx, gw)| cx - gw / 2.0);
        let level = rng.uniform(25.0, 235.0);
        let texture = if rng.next_f64() < t.stripes {
            let widths: Vec<f64> = (0..4).map(|_| rng.uniform(0.15, 0.6)).collect();
            let levels = (0..4)
                .map(|j| if j % 2 == 0 { level } else { 255.0 - level })
                .collect();
            Texture::Stripes { widths, levels }
        } else {
            Texture::Plain { level }
        };
        let mut p = Prism::rect(
            &format!("panel {k}"),
            x0,
            d,
            x1,
            d + PANEL_DEPTH,
            1.0,
            texture,
        );
        // Bars on the front face (face 0, running +x) of the panel on the
        // chosen side of the chosen gap, the first 0.05 m from its edge.
        let bar_here = bars_at.is_some_and(|b| (bars_left && k == b) || (!bars_left && k == b + 1));
        if bar_here && x1 - x0 > 0.4 {
            let (period, bar_width) = (0.2, 0.06);
            let len = x1 - x0;
            let offset = if bars_left {
                (len - 0.05 - bar_width).rem_euclid(period)
            } else {
                0.05
            };
            p.faces = vec![Texture::Bars {
                period,
                bar_width,
                offset,
                background: 235.0,
                bar: 25.0,
            }];
        }
        world.prisms.push(p);
        if let Some(&(cx, gw)) = gaps.get(k) {
            x0 = cx + gw / 2.0;
        }
    }
    let bars = world.prisms.iter().any(|p| !p.faces.is_empty());
    // Walls across the floor before the gap line.
    let n_walls = count(&mut rng, suite.walls.count) as usize;
    let mut walls: Vec<(f64, f64, f64)> = Vec::new();
    // Two walls are 0.9 m apart in y or in x (a robot's passage and the
    // way round): redrawn up to 20 times, else left out.
    for _ in 0..n_walls {
        for _ in 0..20 {
            let len = u(&mut rng, suite.walls.length);
            let y = rng.uniform(1.2, (d - 1.4).max(1.3));
            let cx = rng.uniform(-HALF + len / 2.0, HALF - len / 2.0);
            let (a, b) = (cx - len / 2.0, cx + len / 2.0);
            let apart = |&(a2, b2, y2): &(f64, f64, f64)| {
                (y - y2).abs() >= 0.9 || a - b2 >= 0.9 || a2 - b >= 0.9
            };
            if walls.iter().all(apart) {
                walls.push((a, b, y));
                break;
            }
        }
    }
    let n_walls = walls.len();
    for (i, &(a, b, y)) in walls.iter().enumerate() {
        let level = rng.uniform(60.0, 200.0);
        world.prisms.push(Prism::rect(
            &format!("wall {i}"),
            a,
            y,
            b,
            y + 0.1,
            1.0,
            Texture::Plain { level },
        ));
    }
    let far = goal.y + 1.5;
    let y1 = d - 0.8;
    let y2 = d + 0.8;
    let wall = |name: &str, x0: f64, y0: f64, x1: f64, y1: f64, level: f64| {
        Prism::rect(name, x0, y0, x1, y1, 1.6, Texture::Plain { level })
    };
    world
        .prisms
        .push(wall("left divider", -HALF - 0.2, y1, -HALF, y2, 120.0));
    world
        .prisms
        .push(wall("right wall", HALF, -1.0, HALF + 0.2, far, 125.0));
    // The detour lane's centre line, placed for the drawn extra length.
    let lane_half = suite.detour.lane_width / 2.0;
    let gap_routes: Vec<Vec<V>> = gaps
        .iter()
        .map(|&(cx, _)| vec![v(cx, d - 0.4), v(cx, d + 0.5), goal])
        .collect();
    let probe = world.clone();
    let gap_routes: Vec<Vec<V>> = gap_routes
        .into_iter()
        .map(|r| around(&probe, start, &r, w / 2.0 + MARGIN))
        .collect::<Result<_, _>>()
        .map_err(|e| err(format!("a gap route: {e}")))?;
    let shortest = gap_routes
        .iter()
        .map(|r| polyline(start, r))
        .fold(f64::INFINITY, f64::min);
    let extra = u(&mut rng, suite.detour.extra_length);
    let detour_at = |xc: f64| vec![v(xc, y1 - 0.4), v(xc, y2 + 0.4), goal];
    let x_near = -HALF - 0.2 - w / 2.0 - MARGIN;
    let len_at = |xc: f64| polyline(start, &detour_at(xc)) - shortest;
    let xc = if len_at(x_near) >= extra {
        x_near
    } else {
        let (mut a, mut b) = (x_near, x_near - 20.0);
        for _ in 0..60 {
            let m = 0.5 * (a + b);
            if len_at(m) < extra {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    };
    let outer = xc - lane_half;
    world.prisms.push(wall(
        "lane outer wall",
        outer - 0.2,
        -1.0,
        outer,
        far,
        110.0,
    ));
    world.prisms.push(wall(
        "far wall",
        outer - 0.2,
        far,
        HALF + 0.2,
        far + 0.2,
        140.0,
    ));
    world.validate().map_err(err)?;
    let detour = around(&world, start, &detour_at(xc), w / 2.0 + MARGIN)
        .map_err(|e| err(format!("the detour: {e}")))?;
    for (i, r) in gap_routes.iter().enumerate() {
        if clearance(&world, start, r) < w / 2.0 + 1e-9 && gaps[i].1 >= w {
            return Err(err(format!("the route through gap {i} is blocked")));
        }
    }
    if world.clearance_at(&start) < w / 2.0 + MARGIN {
        return Err(err("the start is too close to a wall".into()));
    }
    let pt = |p: &V| [p.x, p.y];
    let gap_priors: Vec<GapPrior> = gaps
        .iter()
        .zip(&gap_routes)
        .enumerate()
        .map(|(i, (&(cx, _), r))| GapPrior {
            name: format!("gap {i}"),
            edges: [[cx - nominal / 2.0, d], [cx + nominal / 2.0, d]],
            route: r.iter().map(pt).collect(),
        })
        .collect();
    let truth = gaps
        .iter()
        .enumerate()
        .map(|(i, &(_, gw))| GapTruth {
            name: format!("gap {i}"),
            width: gw,
            passable: gw >= w,
        })
        .collect();
    let viewpoints = ViewpointLattice {
        x: [-HALF + 0.2, HALF - 0.2],
        y: [0.0, d - 0.8],
        spacing: 0.4,
    };
    let scene = DemoScene {
        name: format!("{} seed {seed}", suite.name),
        description: String::new(),
        goal: pt(&goal),
        max_observations: suite.robot.max_observations,
        robot: DemoRobot {
            start: pt(&start),
            heading_deg: 90.0,
            width: w,
            speed: suite.robot.speed,
            observation_time: suite.robot.observation_time,
        },
        detour: DemoDetour {
            route: detour.iter().map(pt).collect(),
        },
        gaps: gap_priors,
        viewpoints,
        world,
    };
    // The prior map: the true walls; the panels end PRIOR_SLACK short of
    // the nominal edges (the map knows roughly where a panel ends, not the
    // true widths: no true edge lies inside a prior outline, and fusion
    // refutes no width hypothesis near an edge).
    let mut prior = scene.prior();
    let mut nominal_world = World {
        prisms: Vec::new(),
        ..scene.world.clone()
    };
    let panel = |a: f64, b: f64| {
        Prism::rect(
            "",
            a,
            d,
            b,
            d + PANEL_DEPTH,
            1.0,
            Texture::Plain { level: 0.0 },
        )
    };
    let mut nx = -HALF;
    for &(cx, _) in &gaps {
        nominal_world
            .prisms
            .push(panel(nx, cx - nominal / 2.0 - PRIOR_SLACK));
        nx = cx + nominal / 2.0 + PRIOR_SLACK;
    }
    nominal_world.prisms.push(panel(nx, HALF));
    let n_panels = n_gaps + 1;
    prior.obstacles = nominal_world
        .prisms
        .iter()
        .chain(scene.world.prisms.iter().skip(n_panels))
        .map(|p| Obstacle::polygon((0..p.footprint.len()).map(|i| p.vertex(i)).collect()))
        .collect();
    prior.robot = RobotModel {
        width: w,
        speed: suite.robot.speed,
        observation_time: suite.robot.observation_time,
        ..RobotModel::default()
    };
    let right_gain = 1.0 + rng.uniform(-1.0, 1.0) * suite.sensing.gain_difference;
    let detour_extra = polyline(start, &detour) - shortest;
    Ok(GeneratedWorld {
        seed,
        scene,
        prior,
        gaps: truth,
        walls: n_walls,
        bars,
        detour_extra,
        right_gain,
    })
}

/// Length (m) of the polyline from `start` through `route`.
fn polyline(start: V, route: &[V]) -> f64 {
    let mut p = start;
    route
        .iter()
        .map(|q| {
            let l = (q - p).norm();
            p = *q;
            l
        })
        .sum()
}

/// Smallest clearance (m) of the polyline from `start` through `route`.
fn clearance(world: &World, start: V, route: &[V]) -> f64 {
    let mut p = start;
    route
        .iter()
        .map(|q| {
            let c = world.clearance(&p, q);
            p = *q;
            c
        })
        .fold(f64::INFINITY, f64::min)
}

/// `route` from `start` with the legs up to its first waypoint replaced
/// by the shortest way round the walls across the floor (a visibility graph
/// over points diagonally off the walls' corners; legs checked against
/// every prism but the gap line's panels, with clearance `need`, m). The
/// later legs are the gap line's and beyond: kept as they are.
fn around(world: &World, start: V, route: &[V], need: f64) -> Result<Vec<V>, String> {
    let Some((&first, rest)) = route.split_first() else {
        return Ok(Vec::new());
    };
    let solid: Vec<&Prism> = world
        .prisms
        .iter()
        .filter(|p| !p.name.starts_with("panel "))
        .collect();
    let clear = |a: &V, b: &V| solid.iter().all(|p| p.distance_to_segment(a, b) >= need);
    let off = need + 0.03;
    let mut nodes = vec![start, first];
    for p in solid.iter().filter(|p| p.name.starts_with("wall ")) {
        for i in 0..p.footprint.len() {
            let c = p.vertex(i);
            let centre = p
                .footprint
                .iter()
                .fold(v(0.0, 0.0), |s, q| s + v(q[0], q[1]))
                / p.footprint.len() as f64;
            let dx = if c.x > centre.x { off } else { -off };
            let dy = if c.y > centre.y { off } else { -off };
            let n = v(c.x + dx, c.y + dy);
            if world.clearance_at(&n) >= need && n.x.abs() < HALF - need {
                nodes.push(n);
            }
        }
    }
    // Dijkstra from node 0 to node 1 (a dozen nodes at most).
    let n = nodes.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[0] = 0.0;
    while let Some(i) = (0..n)
        .filter(|&i| !done[i] && dist[i].is_finite())
        .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
    {
        done[i] = true;
        if i == 1 {
            break;
        }
        for j in 0..n {
            if done[j] {
                continue;
            }
            let d = dist[i] + (nodes[j] - nodes[i]).norm();
            if d < dist[j] && clear(&nodes[i], &nodes[j]) {
                dist[j] = d;
                prev[j] = i;
            }
        }
    }
    if !dist[1].is_finite() {
        return Err("the walls leave no way round".into());
    }
    let mut path = vec![first];
    let mut k = prev[1];
    while k != 0 && k != usize::MAX {
        path.push(nodes[k]);
        k = prev[k];
    }
    path.reverse();
    path.extend_from_slice(rest);
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::suite::Suite;

    #[test]
    fn worlds_are_reproducible_and_follow_the_suite() {
        let s = Suite::builtin().unwrap();
        let mut built = 0;
        let mut with_bars = 0;
        let mut walls = 0;
        for seed in 0..60 {
            let Ok(a) = generate(&s, seed) else { continue };
            built += 1;
            let b = generate(&s, seed).unwrap();
            assert_eq!(a.scene, b.scene);
            let w = s.robot.width;
            for g in &a.gaps {
                assert!(g.width >= w - 0.10 - 1e-12 && g.width <= w + 0.15 + 1e-12);
            }
            assert!((2..=3).contains(&a.gaps.len()));
            assert!(a.walls <= 3);
            walls += a.walls;
            with_bars += a.bars as usize;
            // The detour is passable in the true world.
            let mut p = v(a.scene.robot.start[0], a.scene.robot.start[1]);
            for q in &a.scene.detour.route {
                let q = v(q[0], q[1]);
                assert!(a.scene.world.clearance(&p, &q) >= w / 2.0, "seed {seed}");
                p = q;
            }
            assert!(
                a.detour_extra >= 1.0 - 1e-6,
                "seed {seed}: {}",
                a.detour_extra
            );
        }
        assert!(built >= 57, "{built} of 60 built");
        assert!((15..=45).contains(&with_bars), "{with_bars}");
        assert!(walls > 30, "{walls}");
    }
}

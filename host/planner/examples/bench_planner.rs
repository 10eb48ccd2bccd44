//! Planner benchmark (run by `cargo xtask bench planner [--json]`).
//!
//! For the reference scenes `fig9`, `fig11` and `walls`: median wall time
//! of several runs, expected cost, the exhaustive expected cost where its
//! work estimate is small enough to run (else `null`), candidates and
//! fraction pruned per depth. Also `fig11_max3`: fig11 allowing three
//! observations. Then scaling rows
//! over candidates (100 → 10 000), depth (1 → 4) and targets (1 → 4) on
//! generated Fig. 11-like scenes. Every row also has `cpu_ms`, the median
//! thread CPU time (the one-core figure on a shared machine). Every scene
//! and the depth rows run on one thread and on every core (`threads`; the
//! scene rows say whether the plans are the same). Rows whose search hit
//! the per-row budget are reported on stderr.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use glance_model::gauss::{Feature, Gaussian2, Hypothesis};
use glance_model::geometry::Pose;
use glance_model::rig::Rig;
use glance_planner::scene::Scene;
use glance_planner::{
    exhaustive_estimate, plan, Detour, Gap, Plan, PlannerOptions, PlanningProblem, RobotModel,
};

/// Largest exhaustive-search estimate (observations) the bench runs.
const EXHAUSTIVE_BENCH: f64 = 1.5e7;
use nalgebra::{Matrix2, Vector2};
use serde_json::json;

fn cpu_time() -> f64 {
    // Thread CPU time (s): the "one core" cost on a shared machine.
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    #[allow(unsafe_code)]
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if r == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        0.0
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

/// Median wall and CPU milliseconds of `runs` plans, and the last plan.
fn timed(p: &PlanningProblem, o: &PlannerOptions, runs: usize) -> (f64, f64, Plan) {
    let (mut walls, mut cpus) = (Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..runs.max(1) {
        let (w0, c0) = (Instant::now(), cpu_time());
        let r = plan(p, o);
        walls.push(w0.elapsed().as_secs_f64() * 1e3);
        cpus.push((cpu_time() - c0) * 1e3);
        last = Some(r);
    }
    let last = last.unwrap_or_else(|| plan(p, o));
    (median(walls), median(cpus), last)
}

/// A Fig. 11-like scene with `targets` gaps side by side, about
/// `candidates` viewpoints and `depth` observations.
fn scaling_problem(candidates: usize, depth: u32, targets: usize) -> PlanningProblem {
    let y = 4.0;
    // Every gap about the robot's width: all are worth a look.
    let widths = [0.62, 0.66, 0.6, 0.64];
    let mut xs = vec![-1.2];
    for k in 0..targets {
        let last = *xs.last().unwrap_or(&0.0);
        xs.push(last + widths[k % widths.len()] + if k % 2 == 0 { 0.0 } else { 0.6 });
    }
    let cov = Matrix2::new(0.0016, 0.0, 0.0, 0.0064);
    let mut features = Vec::new();
    let mut gaps = Vec::new();
    let goal = Vector2::new(0.0, 8.5);
    let mut id = 1;
    for k in 0..targets {
        let a = Vector2::new(xs[k] + if k % 2 == 1 { 0.6 } else { 0.0 }, y);
        let b = Vector2::new(a.x + widths[k % widths.len()], y);
        for (j, p) in [a, b].iter().enumerate() {
            let ambiguous = (k + j) % 2 == 0;
            let hyps = if ambiguous {
                vec![
                    Hypothesis {
                        weight: 0.65,
                        position: Gaussian2::new(*p, cov),
                    },
                    Hypothesis {
                        weight: 0.35,
                        position: Gaussian2::new(p + Vector2::new(0.15, 0.3), cov),
                    },
                ]
            } else {
                vec![Hypothesis {
                    weight: 1.0,
                    position: Gaussian2::new(*p, cov),
                }]
            };
            features.push(Feature {
                id,
                hypotheses: hyps,
                p_none: 0.0,
            });
            id += 1;
        }
        let mid = Vector2::new((a.x + b.x) / 2.0, y);
        gaps.push(Gap {
            name: format!("gap {k}"),
            features: [id - 2, id - 1],
            route: vec![mid, Vector2::new(mid.x, 7.5), goal],
        });
    }
    let area = 5.0 * 2.8;
    let spacing = (area / candidates as f64).sqrt();
    let viewpoints = PlanningProblem::lattice((-2.5, 2.5), (0.5, 3.3), spacing, &[], 0.0);
    // Noisy edges (σ_e = 4 px) so that a width can stay undecided after a
    // look and deeper plans matter.
    let rig = Rig {
        sigma_e2: 16.0,
        ..Rig::default()
    };
    let mut p = PlanningProblem::from_map(
        Pose::new(0.0, 0.0, core::f64::consts::FRAC_PI_2),
        features,
        gaps,
        Detour::Route(vec![Vector2::new(4.5, 3.5), Vector2::new(4.5, 8.0), goal]),
        RobotModel::default(),
        rig,
        viewpoints,
        depth,
    )
    .unwrap_or_else(|e| panic!("scaling scene: {e}"));
    p.segment = (0.0, 0.8);
    p
}

fn main() {
    let json_out = std::env::args().any(|a| a == "--json");
    let quick = std::env::args().any(|a| a == "--quick");
    let runs = if quick { 1 } else { 5 };
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenes");
    let mut scenes = Vec::new();
    // `fig11_max3`: the fig11 scene allowing three observations instead of
    // two; `walls`: fig11 with a wall across the floor. The exhaustive
    // search runs where its estimate is at most `EXHAUSTIVE_BENCH`
    // observations (fig11, walls: about a minute each on one core).
    for (name, file, max_obs) in [
        ("fig9", "fig9", None),
        ("fig11", "fig11", None),
        ("fig11_max3", "fig11", Some(3)),
        ("walls", "walls", None),
    ] {
        let path = dir.join(format!("{file}.toml"));
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut problem = Scene::from_toml_str(&text)
            .and_then(|s| s.problem())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        if let Some(m) = max_obs {
            problem.max_observations = m;
        }
        let mut all = PlannerOptions::default();
        all.threads = 0;
        let cores = all.thread_count();
        let (wall, cpu, r) = timed(&problem, &PlannerOptions::default(), runs);
        let (wall_all, _, r_all) = timed(&problem, &all, runs);
        // The parallel search returns the sequential one's plan.
        let same_plan = serde_json::to_string(&r.root).ok()
            == serde_json::to_string(&r_all.root).ok()
            && r.expected_cost == r_all.expected_cost;
        let work = exhaustive_estimate(&problem, &PlannerOptions::default());
        let exhaustive_cost = if !quick && work <= EXHAUSTIVE_BENCH {
            let ex = plan(&problem, &{
                let mut o = PlannerOptions::default();
                o.exhaustive = true;
                o
            });
            ex.proven_optimal.then_some(ex.expected_cost)
        } else {
            None
        };
        eprintln!(
            "bench planner: {name}: {} candidates, median wall {wall:.1} ms (1 thread), {wall_all:.1} ms ({cores} threads{}), cpu {cpu:.1} ms, expected {:.4} s, pruned {:?}, exhaustive {}",
            r.candidate_viewpoints,
            if same_plan { ", same plan" } else { ", DIFFERENT PLAN" },
            r.expected_cost,
            r.stats
                .pruned_fraction_by_depth
                .iter()
                .map(|f| format!("{:.1} %", 100.0 * f))
                .collect::<Vec<_>>(),
            exhaustive_cost.map_or("not run".to_string(), |c| format!("{c:.4} s"))
        );
        scenes.push(json!({
            "name": name,
            "wall_ms": wall,
            "cpu_ms": cpu,
            "threads": 1,
            "exhaustive_estimate": work,
            "expected_cost": r.expected_cost,
            "exhaustive_cost": exhaustive_cost,
            "candidates_by_depth": r.stats.candidates_by_depth,
            "pruned_fraction_by_depth": r.stats.pruned_fraction_by_depth,
        }));
        scenes.push(json!({
            "name": name,
            "wall_ms": wall_all,
            "threads": cores,
            "same_plan_as_one_thread": same_plan,
            "expected_cost": r_all.expected_cost,
            "exhaustive_cost": exhaustive_cost,
            "candidates_by_depth": r_all.stats.candidates_by_depth,
            "pruned_fraction_by_depth": r_all.stats.pruned_fraction_by_depth,
        }));
    }
    let mut rows = Vec::new();
    let mut cases: Vec<(usize, u32, usize)> = Vec::new();
    for c in [100, 300, 1000, 3000, 10_000] {
        cases.push((c, 2, 2));
    }
    for d in [1, 3, 4] {
        cases.push((300, d, 2));
    }
    for t in [1, 3, 4] {
        cases.push((300, 2, t));
    }
    for (c, d, t) in cases {
        let p = scaling_problem(c, d, t);
        // One thread, and every core for the depth rows.
        let threads: &[usize] = if t == 2 && c == 300 { &[1, 0] } else { &[1] };
        for &threads in threads {
            let mut o = PlannerOptions::default();
            o.budget = Some(Duration::from_secs(if quick { 2 } else { 30 }));
            o.threads = threads;
            let (wall, cpu, r) = timed(&p, &o, if quick { 1 } else { 3 });
            eprintln!(
                "bench planner: scaling candidates {} depth {d} targets {t} threads {}: wall {wall:.1} ms, cpu {cpu:.1} ms, plan depth {}, expected {:.3} s{}",
                p.viewpoints.len(),
                o.thread_count(),
                r.root.depth(),
                r.expected_cost,
                if r.proven_optimal { "" } else { " (budget ran out)" }
            );
            rows.push(json!({
                "candidates": p.viewpoints.len(),
                "depth": d,
                "targets": t,
                "threads": o.thread_count(),
                "wall_ms": wall,
                "cpu_ms": cpu,
            }));
        }
    }
    let out = json!({ "scenes": scenes, "scaling": rows });
    if json_out {
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        for s in out["scenes"].as_array().into_iter().flatten() {
            println!(
                "{:10} threads {} wall {:8.1} ms  expected {:.4} s  exhaustive {}  pruned {}",
                s["name"].as_str().unwrap_or(""),
                s["threads"],
                s["wall_ms"].as_f64().unwrap_or(0.0),
                s["expected_cost"].as_f64().unwrap_or(0.0),
                s["exhaustive_cost"],
                s["pruned_fraction_by_depth"]
            );
        }
        for r in out["scaling"].as_array().into_iter().flatten() {
            println!(
                "candidates {:6} depth {} targets {} threads {}  wall {:9.1} ms",
                r["candidates"],
                r["depth"],
                r["targets"],
                r["threads"],
                r["wall_ms"].as_f64().unwrap_or(0.0)
            );
        }
    }
}

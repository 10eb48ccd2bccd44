//! `glance bench closed-loop`: policies driven through the demo's whole
//! pipeline on random corridor worlds of a scene suite
//! ([`glance_sim::suite`]), each policy on the same worlds and seeds, with
//! the per-policy figures of docs/closed-loop.md ([`summary`]).
//!
//! Worlds run in parallel, one simulated board and link per worker kept
//! running between worlds ([`station::Station`]); a world's result depends
//! only on `(suite, its seed)`, not on the worker or the order (with
//! `fault_rate > 0` the faults follow the worker's byte stream, so those
//! runs repeat exactly only with one worker).

pub mod episode;
pub mod output;
pub mod pomcp;
pub mod station;
pub mod summary;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use glance_model::rng::SeededRng;
use glance_sim::suite::{generate, Suite};

pub use episode::{EpisodeRow, Realism};
pub use summary::{BenchReport, PolicySummary};

/// A policy of the benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Policy {
    /// The branch-and-bound plan, replanning after every observation; the
    /// first plan after a look from the start.
    Glance,
    /// As `glance`, but the first plan is made from the prior map before
    /// any look (a gap not seen yet enters the plan with the prior map's
    /// expected edges), so whether and where to look first is the plan's
    /// choice too.
    GlancePrior,
    /// Always the detour.
    Detour,
    /// One observation from the start, then a gap known passable (eq. 5)
    /// or the detour.
    LookOnce,
    /// Greedy next-best-view: after each look, the look with the largest
    /// chance of deciding a gap per second among those that pay
    /// ([`glance_planner::greedy`]), until a gap is passable or no look pays.
    Nbv,
    /// Knows the true widths: the cheapest passable route, no observation.
    Oracle,
    /// POMCP (`pomdp-py`, [`pomcp`]) on the decision problem the planner
    /// sees, replanning after every observation as `glance` does, with `K`
    /// times the planning time glance takes on the same problem: named
    /// `pomcp` for `K = 1`, else `pomcp-K`.
    Pomcp(u32),
}

impl Policy {
    /// Every policy, in table order.
    pub const ALL: [Policy; 8] = [
        Policy::Glance,
        Policy::GlancePrior,
        Policy::Detour,
        Policy::LookOnce,
        Policy::Nbv,
        Policy::Pomcp(1),
        Policy::Pomcp(100),
        Policy::Oracle,
    ];

    /// Its name on the command line and in the table.
    pub fn name(self) -> String {
        match self {
            Policy::Glance => "glance".into(),
            Policy::GlancePrior => "glance-prior".into(),
            Policy::Detour => "detour".into(),
            Policy::LookOnce => "look-once".into(),
            Policy::Nbv => "nbv".into(),
            Policy::Oracle => "oracle".into(),
            Policy::Pomcp(1) => "pomcp".into(),
            Policy::Pomcp(k) => format!("pomcp-{k}"),
        }
    }

    /// POMCP's planning time as a multiple of glance's at the same
    /// decision (`None`: not a POMCP policy).
    pub fn pomcp_factor(self) -> Option<f64> {
        match self {
            Policy::Pomcp(k) => Some(f64::from(k)),
            _ => None,
        }
    }

    /// Whether the policy looks (runs on the simulated board).
    pub fn looks(self) -> bool {
        !matches!(self, Policy::Detour | Policy::Oracle)
    }

    /// The policy named `s`.
    pub fn parse(s: &str) -> Result<Self, String> {
        if let Some(k) = s.strip_prefix("pomcp-") {
            return match k.parse::<u32>() {
                Ok(k) if k >= 1 => Ok(Policy::Pomcp(k)),
                _ => Err(format!(
                    "--policies: {s:?}: the POMCP budget factor must be a whole number >= 1"
                )),
            };
        }
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                let known: Vec<String> = Self::ALL.iter().map(|p| p.name()).collect();
                format!(
                    "--policies: unknown policy {s:?} (known: {}, pomcp-K)",
                    known.join(", ")
                )
            })
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// The suite.
    pub suite: Suite,
    /// Worlds in the whole run.
    pub worlds: usize,
    /// Seed of the run (world `i`'s seed is derived from it, [`world_seed`]).
    pub seed: u64,
    /// Policies, in table order.
    pub policies: Vec<Policy>,
    /// Byte fault rate of the link.
    pub fault_rate: f64,
    /// Probability that a mixture loses its true hypothesis.
    pub truth_missing: f64,
    /// This shard `(i, n)`: worlds `i, i + n, i + 2n, …`.
    pub shard: (usize, usize),
    /// Worker threads.
    pub jobs: usize,
}

/// The seed of world `index` of a run seeded `seed`.
pub fn world_seed(seed: u64, index: usize) -> u64 {
    SeededRng::new(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ index as u64).next_u64()
}

/// Run the benchmark; `progress` is told each world finished
/// `(done, total)`.
pub fn run(
    opts: &BenchOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<BenchReport, String> {
    let (si, sn) = opts.shard;
    if sn == 0 || si >= sn {
        return Err(format!("--shard {si}/{sn}: needs 0 <= I < N"));
    }
    let indices: Vec<usize> = (si..opts.worlds).step_by(sn).collect();
    let s = &opts.suite.sensing;
    let realism = Realism {
        odometry_distance: s.odometry_distance,
        odometry_heading: s.odometry_heading_deg_per_m.to_radians(),
        truth_missing: opts.truth_missing,
    };
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Result<Vec<EpisodeRow>, String>>> = Mutex::new(Vec::new());
    let finished = AtomicUsize::new(0);
    let fatal: Mutex<Option<String>> = Mutex::new(None);
    let started = std::time::Instant::now();
    let jobs = opts.jobs.clamp(1, indices.len().max(1));
    std::thread::scope(|scope| {
        for w in 0..jobs {
            let (next, out, finished, fatal, indices, realism) =
                (&next, &out, &finished, &fatal, &indices, &realism);
            scope.spawn(move || {
                let needs_board = opts.policies.iter().any(|p| p.looks());
                let mut peer = None;
                if opts.policies.iter().any(|p| p.pomcp_factor().is_some()) {
                    match pomcp::PomcpPeer::start() {
                        Ok(p) => peer = Some(p),
                        Err(e) => {
                            *lock(fatal) = Some(e);
                            return;
                        }
                    }
                }
                let mut station = if needs_board {
                    match station::Station::start(
                        s.noise_sigma,
                        s.blur_px,
                        opts.fault_rate,
                        opts.seed ^ w as u64,
                    ) {
                        Ok(st) => Some(st),
                        Err(e) => {
                            *lock(fatal) = Some(e);
                            return;
                        }
                    }
                } else {
                    None
                };
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&index) = indices.get(k) else { break };
                    let r = one_world(opts, index, station.as_mut(), peer.as_mut(), realism);
                    lock(out).push(r);
                    let n = finished.fetch_add(1, Ordering::Relaxed) + 1;
                    progress(n, indices.len());
                }
            });
        }
    });
    if let Some(e) = lock(&fatal).take() {
        return Err(e);
    }
    let mut rows = Vec::new();
    let mut world_errors = Vec::new();
    for r in lock(&out).drain(..) {
        match r {
            Ok(rs) => rows.extend(rs),
            Err(e) => world_errors.push(e),
        }
    }
    rows.sort_by(|a, b| (a.world, &a.policy).cmp(&(b.world, &b.policy)));
    world_errors.sort();
    Ok(BenchReport::new(
        opts,
        rows,
        world_errors,
        started.elapsed().as_secs_f64(),
    ))
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Every policy on world `index`; an error names the world and its seed.
fn one_world(
    opts: &BenchOptions,
    index: usize,
    station: Option<&mut station::Station>,
    mut peer: Option<&mut pomcp::PomcpPeer>,
    realism: &Realism,
) -> Result<Vec<EpisodeRow>, String> {
    let seed = world_seed(opts.seed, index);
    let named = |e: String| format!("world {index} (seed {seed}): {e}");
    let g = generate(&opts.suite, seed).map_err(|e| named(e.reason))?;
    let costs = (
        episode::oracle_cost(&g).map_err(named)?,
        episode::detour_cost(&g).map_err(named)?,
    );
    let mut station = station;
    let mut rows = Vec::new();
    for &p in &opts.policies {
        let row = match p {
            Policy::Detour | Policy::Oracle => Ok(episode::offline(&g, index, p, costs)),
            _ => match station.as_deref_mut() {
                Some(st) => episode::run(st, peer.as_deref_mut(), &g, index, p, realism, costs),
                None => Err("no simulated board".into()),
            },
        }
        .map_err(named)?;
        rows.push(row);
    }
    Ok(rows)
}

//! The per-policy figures of a closed-loop run (JSON field names as in
//! docs/closed-loop.md), the markdown table, and merging shards.

use serde::{Deserialize, Serialize};

use glance_model::rng::SeededRng;

use super::{BenchOptions, EpisodeRow};

/// One policy's figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicySummary {
    /// Policy name.
    pub name: String,
    /// Worlds it ran on.
    pub worlds: usize,
    /// Mean realised cost, s.
    pub mean_cost: f64,
    /// Half-width of the 95 % interval of the mean cost, s.
    pub ci95_cost: f64,
    /// Mean of cost − oracle's cost, s.
    pub mean_regret: f64,
    /// Worlds with a failure (drove into an impassable gap, or a refused
    /// leg).
    pub failures: usize,
    /// Of those: drove into a gap narrower than the robot.
    pub impassable_gaps: usize,
    /// Refused legs that were not a gap's passage (straight legs across a
    /// wall: the planner prices straight legs).
    pub refused_legs: usize,
    /// Decisions to go through a gap.
    pub go_through: usize,
    /// Worlds where the goal was reached.
    pub reached: usize,
    /// Mean observations per world.
    pub mean_observations: f64,
    /// Mean planning time per plan, ms.
    pub mean_plan_ms: f64,
    /// Longest plan, ms.
    pub max_plan_ms: f64,
    /// Mean expected cost at the start (policies that plan), s.
    pub mean_expected_at_start: Option<f64>,
    /// Mean realised / mean expected at start.
    pub calibration_ratio: Option<f64>,
    /// Its 95 % interval (bootstrap over worlds).
    pub calibration_ci95: Option<[f64; 2]>,
    /// Brier score of the first plan's P(passable) per gap.
    pub passable_brier: Option<f64>,
}

/// A closed-loop run: what ran and every policy's figures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchReport {
    /// Suite name.
    pub suite: String,
    /// Worlds asked for (the whole run, every shard).
    pub worlds_requested: usize,
    /// Worlds run (this shard, built).
    pub worlds: usize,
    /// The run's seed.
    pub seed: u64,
    /// Byte fault rate of the link.
    pub fault_rate: f64,
    /// Probability that a mixture loses its true hypothesis.
    pub truth_missing: f64,
    /// Shards merged, or this shard as `I/N`.
    pub shards: Vec<String>,
    /// Worlds that failed to build or run, with their seeds.
    pub world_errors: Vec<String>,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Per policy.
    pub policies: Vec<PolicySummary>,
    /// Per world and policy (written to `--out`; not in `--json`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rows: Vec<EpisodeRow>,
}

impl BenchReport {
    /// The report of one run.
    pub fn new(
        opts: &BenchOptions,
        rows: Vec<EpisodeRow>,
        world_errors: Vec<String>,
        wall_s: f64,
    ) -> Self {
        let names: Vec<String> = opts.policies.iter().map(|p| p.name()).collect();
        let mut r = Self {
            suite: opts.suite.name.clone(),
            worlds_requested: opts.worlds,
            worlds: 0,
            seed: opts.seed,
            fault_rate: opts.fault_rate,
            truth_missing: opts.truth_missing,
            shards: vec![format!("{}/{}", opts.shard.0, opts.shard.1)],
            world_errors,
            wall_s,
            policies: Vec::new(),
            rows,
        };
        r.summarise(&names);
        r
    }

    fn summarise(&mut self, names: &[String]) {
        self.policies = names
            .iter()
            .map(|n| {
                let rows: Vec<&EpisodeRow> = self.rows.iter().filter(|r| &r.policy == n).collect();
                summarise(n, &rows)
            })
            .collect();
        let mut worlds: Vec<usize> = self.rows.iter().map(|r| r.world).collect();
        worlds.sort_unstable();
        worlds.dedup();
        self.worlds = worlds.len();
    }

    /// Merge shard reports (same suite, seed and policies) into one.
    pub fn merge(parts: Vec<BenchReport>) -> Result<BenchReport, String> {
        let mut it = parts.into_iter();
        let mut m = it.next().ok_or("nothing to merge")?;
        let names: Vec<String> = m.policies.iter().map(|p| p.name.clone()).collect();
        for p in it {
            if p.suite != m.suite || p.seed != m.seed || p.worlds_requested != m.worlds_requested {
                return Err(format!(
                    "shard {:?} is of another run (suite {}, seed {}, {} worlds; expected {}, {}, {})",
                    p.shards, p.suite, p.seed, p.worlds_requested, m.suite, m.seed, m.worlds_requested
                ));
            }
            let pn: Vec<String> = p.policies.iter().map(|p| p.name.clone()).collect();
            if pn != names {
                return Err(format!("shard {:?} ran other policies: {pn:?}", p.shards));
            }
            if p.rows.iter().any(|r| {
                m.rows
                    .iter()
                    .any(|q| q.world == r.world && q.policy == r.policy)
            }) {
                return Err(format!(
                    "shard {:?} repeats worlds already merged",
                    p.shards
                ));
            }
            m.shards.extend(p.shards);
            m.world_errors.extend(p.world_errors);
            m.rows.extend(p.rows);
            m.wall_s = m.wall_s.max(p.wall_s);
        }
        m.rows
            .sort_by(|a, b| (a.world, &a.policy).cmp(&(b.world, &b.policy)));
        m.world_errors.sort();
        m.summarise(&names);
        Ok(m)
    }

    /// The markdown table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "suite `{}`, {} worlds (seed {}), truth-missing {}, fault rate {}\n\n",
            self.suite, self.worlds, self.seed, self.truth_missing, self.fault_rate
        );
        s.push_str("| policy | worlds | mean cost (s) | ±95 % | mean regret (s) | failures | impassable gap | refused legs | go through | mean obs | plan ms mean / max | calibration | Brier |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for p in &self.policies {
            let cal = match (p.calibration_ratio, p.calibration_ci95) {
                (Some(r), Some([lo, hi])) => format!("{r:.3} [{lo:.3}, {hi:.3}]"),
                _ => "–".into(),
            };
            let brier = p.passable_brier.map_or("–".into(), |b| format!("{b:.3}"));
            s.push_str(&format!(
                "| {} | {} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} | {:.2} | {:.1} / {:.1} | {} | {} |\n",
                p.name,
                p.worlds,
                p.mean_cost,
                p.ci95_cost,
                p.mean_regret,
                p.failures,
                p.impassable_gaps,
                p.refused_legs,
                p.go_through,
                p.mean_observations,
                p.mean_plan_ms,
                p.max_plan_ms,
                cal,
                brier
            ));
        }
        if !self.world_errors.is_empty() {
            s.push_str(&format!(
                "\n{} worlds did not run:\n",
                self.world_errors.len()
            ));
            for e in &self.world_errors {
                s.push_str(&format!("- {e}\n"));
            }
        }
        s
    }
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

fn summarise(name: &str, rows: &[&EpisodeRow]) -> PolicySummary {
    let n = rows.len();
    let m = mean(rows.iter().map(|r| r.cost));
    let var = if n > 1 {
        rows.iter().map(|r| (r.cost - m).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    let plans: u32 = rows.iter().map(|r| r.plans).sum();
    let plan_ms: f64 = rows.iter().map(|r| r.plan_ms).sum();
    let with_exp: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| r.expected_at_start.map(|e| (r.cost, e)))
        .collect();
    let preds: Vec<(f64, bool)> = rows
        .iter()
        .flat_map(|r| r.predictions.iter().copied())
        .collect();
    let (mean_exp, ratio, ci) = if with_exp.is_empty() {
        (None, None, None)
    } else {
        let ratio = |xs: &[(f64, f64)]| {
            xs.iter().map(|x| x.0).sum::<f64>() / xs.iter().map(|x| x.1).sum::<f64>()
        };
        // Bootstrap over worlds, fixed seed: 2000 resamples.
        let mut rng = SeededRng::new(0xb007);
        let mut rs: Vec<f64> = (0..2000)
            .map(|_| {
                let sample: Vec<(f64, f64)> = (0..with_exp.len())
                    .map(|_| {
                        with_exp[((rng.next_f64() * with_exp.len() as f64) as usize)
                            .min(with_exp.len() - 1)]
                    })
                    .collect();
                ratio(&sample)
            })
            .collect();
        rs.sort_by(f64::total_cmp);
        (
            Some(mean(with_exp.iter().map(|x| x.1))),
            Some(ratio(&with_exp)),
            Some([rs[50], rs[1949]]),
        )
    };
    PolicySummary {
        name: name.into(),
        worlds: n,
        mean_cost: m,
        ci95_cost: if n > 1 {
            1.96 * (var / n as f64).sqrt()
        } else {
            0.0
        },
        mean_regret: mean(rows.iter().map(|r| r.cost - r.oracle_cost)),
        failures: rows.iter().filter(|r| r.failed()).count(),
        impassable_gaps: rows.iter().filter(|r| r.impassable_gap > 0).count(),
        refused_legs: rows.iter().map(|r| r.refused_legs as usize).sum(),
        go_through: rows.iter().map(|r| r.go_through as usize).sum(),
        reached: rows.iter().filter(|r| r.reached).count(),
        mean_observations: mean(rows.iter().map(|r| r.observations as f64)),
        mean_plan_ms: if plans > 0 {
            plan_ms / plans as f64
        } else {
            0.0
        },
        max_plan_ms: rows.iter().map(|r| r.plan_ms_max).fold(0.0, f64::max),
        mean_expected_at_start: mean_exp,
        calibration_ratio: ratio,
        calibration_ci95: ci,
        passable_brier: (!preds.is_empty()).then(|| {
            mean(
                preds
                    .iter()
                    .map(|(p, t)| (p - if *t { 1.0 } else { 0.0 }).powi(2)),
            )
        }),
    }
}

//! `glance bench closed-loop` and `glance bench merge`: policies through
//! the whole simulated pipeline on random worlds of a scene suite
//! (docs/closed-loop.md).

use std::io::Write as _;
use std::path::PathBuf;

use clap::{Args, Subcommand};

use glance_eval::closed_loop::{self, output, BenchOptions, BenchReport, Policy};
use glance_sim::suite::Suite;

/// `glance bench …`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Run policies on random worlds of a suite through the simulated pipeline.
    ClosedLoop(ClosedLoopArgs),
    /// Combine the `--out` directories of shards into one table.
    Merge(MergeArgs),
}

/// Arguments of `glance bench closed-loop`.
#[derive(Debug, Args)]
pub struct ClosedLoopArgs {
    /// Scene suite (TOML; default: the built-in suites/default.toml).
    #[arg(long)]
    pub suite: Option<PathBuf>,
    /// Worlds in the whole run.
    #[arg(long, default_value_t = 20)]
    pub worlds: usize,
    /// Seed of the run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Policies, comma-separated (glance, glance-prior, detour, look-once, nbv, pomcp,
    /// pomcp-K, oracle; `pomcp-K` has K times glance's planning time, `pomcp` 1; they need
    /// `pomdp-py`, `cargo xtask setup`).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "glance,glance-prior,detour,look-once,nbv,oracle"
    )]
    pub policies: Vec<String>,
    /// Fraction of board → host bytes damaged on the link.
    #[arg(long, default_value_t = 0.0)]
    pub fault_rate: f64,
    /// Probability that a mixture loses its true hypothesis before fusion.
    #[arg(long, default_value_t = 0.0)]
    pub truth_missing: f64,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write per-world rows (CSV), the report (JSON) and plots (SVG) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run shard I of N (`I/N`): worlds I, I + N, I + 2N, …
    #[arg(long, default_value = "0/1")]
    pub shard: String,
    /// Worker threads (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

/// Arguments of `glance bench merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// `--out` directories (or their report.json) of the shards.
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write the merged rows, report and plots here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Run a `bench` subcommand.
pub fn run(cmd: BenchCommand) -> Result<(), String> {
    match cmd {
        BenchCommand::ClosedLoop(a) => closed_loop_run(a),
        BenchCommand::Merge(a) => {
            let parts = a
                .parts
                .iter()
                .map(|p| output::read(p))
                .collect::<Result<Vec<_>, _>>()?;
            finish(BenchReport::merge(parts)?, a.json, a.out)
        }
    }
}

fn closed_loop_run(a: ClosedLoopArgs) -> Result<(), String> {
    let suite = match &a.suite {
        Some(p) => Suite::load(p)?,
        None => Suite::builtin()?,
    };
    let policies = a
        .policies
        .iter()
        .map(|s| Policy::parse(s.trim()))
        .collect::<Result<Vec<_>, _>>()?;
    let shard = parse_shard(&a.shard)?;
    for (name, v) in [
        ("--fault-rate", a.fault_rate),
        ("--truth-missing", a.truth_missing),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(format!("{name}: {v} is not a probability in [0, 1]"));
        }
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let opts = BenchOptions {
        suite,
        worlds: a.worlds,
        seed: a.seed,
        policies,
        fault_rate: a.fault_rate,
        truth_missing: a.truth_missing,
        shard,
        jobs,
    };
    let progress = |done: usize, total: usize| {
        let width = 30;
        let filled = done * width / total.max(1);
        eprint!(
            "\r[{}{}] {done}/{total} worlds",
            "#".repeat(filled),
            ".".repeat(width - filled)
        );
        if done == total {
            eprintln!();
        }
        let _ = std::io::stderr().flush();
    };
    let report = closed_loop::run(&opts, &progress)?;
    finish(report, a.json, a.out)
}

fn finish(mut report: BenchReport, json: bool, out: Option<PathBuf>) -> Result<(), String> {
    if let Some(dir) = &out {
        output::write(&report, dir)?;
    }
    report.rows.clear();
    if json {
        println!(
            "{}",
            serde_json::to_string(&report).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--shard {s:?}: expected I/N with 0 <= I < N");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

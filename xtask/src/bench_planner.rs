//! `cargo xtask bench planner [--json] [--quick]`: runs the planner
//! benchmark (`host/planner/examples/bench_planner.rs`) in release mode and forwards
//! its output. JSON shape: `{"scenes": [{"name", "wall_ms", "cpu_ms",
//! "threads", "expected_cost", "exhaustive_cost", "exhaustive_estimate",
//! "candidates_by_depth", "pruned_fraction_by_depth"}], "scaling":
//! [{"candidates", "depth", "targets", "wall_ms", "cpu_ms"}]}`; scenes
//! `fig9`, `fig11`, `fig11_max3` (fig11 with three observations) and
//! `walls`.

use std::process::Command;

use clap::Args;

use crate::sh;

/// The command line of `bench planner`.
#[derive(Debug, Args)]
pub struct Options {
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
    /// One run per scene and short budgets (a smoke test).
    #[arg(long)]
    quick: bool,
}

/// Run the planner benchmark.
pub fn run(o: &Options) -> Result<(), String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut c = Command::new(cargo);
    c.current_dir(sh::root()).args([
        "run",
        "--quiet",
        "--release",
        "-p",
        "glance-planner",
        "--example",
        "bench_planner",
        "--",
    ]);
    c.args(o.json.then_some("--json"))
        .args(o.quick.then_some("--quick"));
    let status = c
        .status()
        .map_err(|e| format!("cannot start the planner benchmark: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("planner benchmark failed with {status}"))
    }
}

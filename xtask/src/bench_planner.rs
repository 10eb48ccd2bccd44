//! `cargo xtask bench planner [--json] [--quick]`: runs the planner
//! benchmark (`host/examples/bench_planner.rs`) in release mode and forwards
//! its output. JSON shape: `{"scenes": [{"name", "wall_ms", "cpu_ms",
//! "expected_cost", "exhaustive_cost", "candidates_by_depth",
//! "pruned_fraction_by_depth"}], "scaling": [{"candidates", "depth",
//! "targets", "wall_ms", "cpu_ms"}]}`; scenes `fig9`, `fig11` and
//! `fig11_max3` (fig11 with three observations).

use std::process::Command;

use crate::sh;

/// Run the planner benchmark with `args` (`--json`, `--quick`).
pub fn run(args: &[String]) -> Result<(), String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut c = Command::new(cargo);
    c.current_dir(sh::root()).args([
        "run",
        "--quiet",
        "--release",
        "-p",
        "glance-host",
        "--example",
        "bench_planner",
        "--",
    ]);
    c.args(args);
    let status = c
        .status()
        .map_err(|e| format!("cannot start the planner benchmark: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("planner benchmark failed with {status}"))
    }
}

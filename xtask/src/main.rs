//! `cargo xtask`: project automation, in Rust so it runs wherever cargo does.
//!
//! * `cargo xtask setup` — make this machine able to build and test
//!   everything (idempotent; prints each step).
//! * `cargo xtask test` — the README's test command and CI's only step.
//! * `cargo xtask qemu`, `cargo xtask bench ...` — the firmware in QEMU,
//!   and the benchmarks; each lives in its own module.
//! * `cargo xtask soak`, `cargo xtask fuzz`, `cargo xtask miri` — the
//!   daemon for minutes through faults, the fuzz targets, Miri.

#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod bench;
mod bench_firmware;
mod bench_planner;
mod fuzz;
mod m4cycles;
mod miri;
mod qemu;
mod setup;
mod setup_extra;
mod sh;
mod soak;
mod test;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Project automation: setup, test, qemu, bench.
#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Install toolchain components, the thumb target, system packages.
    Setup {
        /// Also the nightly tools of `fuzz` and `miri` (not needed by CI).
        #[arg(long)]
        nightly: bool,
    },
    /// Setup, then fmt, clippy, docs, thumb builds, board builds, all tests.
    Test {
        /// Passed on to `cargo test` (for example a test filter).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Run the firmware on QEMU mps2-an386, UART0 on a pty (path printed).
    Qemu(qemu::QemuArgs),
    /// The benchmarks.
    #[command(subcommand)]
    Bench(Bench),
    /// The daemon against a board for minutes, through byte faults, board
    /// resets and port reopenings; checks what it accepted.
    Soak(soak::SoakArgs),
    /// Every cargo-fuzz target, one after another (nightly; not in CI).
    Fuzz(fuzz::FuzzArgs),
    /// Miri on the no_std crates' tests and the host's unsafe code (nightly).
    Miri(miri::MiriArgs),
}

#[derive(Debug, Subcommand)]
enum Bench {
    /// Instructions per pixel, flash, static RAM, bytes per hypothesis.
    Firmware(bench_firmware::Options),
    /// Planner: reference scenes, pruning per depth, scaling rows.
    Planner(bench_planner::Options),
    /// Throughput of the firmware core vs OpenCV FastLineDetector (Mpx/s).
    Core {
        /// Passed on to `glance eval bench` (e.g. `--repeat 9 --json`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Setup { nightly } => setup::run().and_then(|_| {
            if nightly {
                setup_extra::nightly_tools(true, true)
            } else {
                Ok(())
            }
        }),
        Command::Test { args } => test::run(&args),
        Command::Qemu(a) => qemu::run(a),
        Command::Bench(Bench::Firmware(o)) => bench_firmware::run(o),
        Command::Bench(Bench::Planner(o)) => bench_planner::run(&o),
        Command::Bench(Bench::Core { args }) => bench::core(&args),
        Command::Soak(a) => soak::run(&a),
        Command::Fuzz(a) => fuzz::run(&a),
        Command::Miri(a) => miri::run(&a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: error: {e}");
            ExitCode::FAILURE
        }
    }
}

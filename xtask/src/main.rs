//! `cargo xtask`: project automation, in Rust so it runs wherever cargo does.
//!
//! * `cargo xtask setup` — make this machine able to build and test
//!   everything (idempotent; prints each step).
//! * `cargo xtask test` — the README's test command and CI's only step.
//!
//! Later subcommands (`qemu`, `bench`) live in their own modules.

mod bench;
mod bench_firmware;
mod bench_planner;
mod m4cycles;
mod qemu;
mod setup;
mod setup_extra;
mod sh;
mod test;

use std::process::ExitCode;

const USAGE: &str = "\
usage: cargo xtask <command>

commands:
  setup              install toolchain components, the thumb target, system packages
  test               setup, then fmt, clippy, docs, thumb builds, board builds, all tests
  qemu [ELF] [--rows FILE] [--scene NAME]
                     run the firmware on QEMU mps2-an386, UART0 on a pty (path printed)
  bench firmware [--json] [--scene NAME] [--profile] [--digest] [--preset spec|real-camera|real-camera-board] [--set NAME=VALUE]... [--all]
                     instructions per pixel, flash, static RAM, bytes per hypothesis
  bench planner [--json]
                     planner: reference scenes, pruning per depth, scaling rows
  bench core         throughput of the firmware core vs OpenCV FastLineDetector (Mpx/s)
";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup::run().map(|_| ()),
        Some("test") => test::run(&args[1..]),
        Some("qemu") => qemu::run(&args[1..]),
        Some("bench") => match args.get(1).map(String::as_str) {
            Some("firmware") => bench_firmware::run(&args[2..]),
            Some("planner") => bench_planner::run(&args[2..]),
            Some("core") => bench::run(&args[1..]),
            _ => Err(format!(
                "usage: cargo xtask bench firmware|planner|core [--json]\n{USAGE}"
            )),
        },
        Some("-h" | "--help" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => Err(format!("unknown command `{other}`\n{USAGE}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: error: {e}");
            ExitCode::FAILURE
        }
    }
}

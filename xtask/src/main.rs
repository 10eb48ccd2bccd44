//! `cargo xtask`: project automation, in Rust so it runs wherever cargo does.
//!
//! * `cargo xtask setup` — make this machine able to build and test
//!   everything (idempotent; prints each step).
//! * `cargo xtask test` — the README's test command and CI's only step.
//!
//! Later subcommands (`qemu`, `bench`) live in their own modules.

mod bench;
mod setup;
mod setup_extra;
mod sh;
mod test;

use std::process::ExitCode;

const USAGE: &str = "\
usage: cargo xtask <command>

commands:
  setup              install toolchain components, the thumb target, system packages
  test               setup, then fmt, clippy, thumb builds, board builds, all tests
  bench core         throughput of the firmware core vs OpenCV FastLineDetector (Mpx/s)
";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup::run().map(|_| ()),
        Some("test") => test::run(&args[1..]),
        Some("bench") => bench::run(&args[1..]),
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

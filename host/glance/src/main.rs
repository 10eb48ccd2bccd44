//! `glance`: the command-line front end. See `glance --help`.

use std::process::ExitCode;

fn main() -> ExitCode {
    match glance::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("glance: error: {e}");
            ExitCode::FAILURE
        }
    }
}

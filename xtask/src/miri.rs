//! `cargo xtask miri`: Miri (the Rust interpreter that checks for
//! undefined behaviour) on the tests of the `no_std` crates — the
//! protocol, the firmware core (its portable paths, the Cortex-M4 scan's
//! portable twins, and the x86-64 SSE2 scan, whose intrinsics Miri
//! implements) and the board's request loop — and on the simulated
//! board's pseudo-terminal. Tests that run millions of cases (the
//! exhaustive `f32` checks, the statistical ones) are `cfg_attr(miri,
//! ignore)`; others run fewer cases under `cfg(miri)`. Needs the nightly
//! toolchain with Miri, which it installs first
//! (`setup_extra::nightly_tools`). Not part of `cargo xtask test`.

use std::process::Command;

use clap::Args;

use crate::sh::{self, step};

/// Arguments of `cargo xtask miri`.
#[derive(Debug, Args)]
pub struct MiriArgs {
    /// Only the tests whose name contains this (passed to the test harness).
    pub filter: Option<String>,
}

/// The crates and test targets Miri runs, with why.
pub const SUITES: &[(&str, &str)] = &[
    (
        "glance-protocol",
        "wire types, COBS, CRC, hypothesis codec (no unsafe; UB-free arithmetic)",
    ),
    (
        "glance-firmware",
        "the core's portable paths, the Cortex-M4 twins, the x86-64 SSE2 scan's unsafe call",
    ),
    (
        "glance-board-link",
        "the request loop over an in-memory link",
    ),
];

/// Run Miri.
pub fn run(args: &MiriArgs) -> Result<(), String> {
    crate::setup_extra::nightly_tools(false, true)?;
    let root = sh::root();
    for (krate, what) in SUITES {
        step(&format!("miri: {krate} ({what})"));
        let mut c = Command::new("cargo");
        c.current_dir(&root)
            .args(["+nightly", "miri", "test", "-p", krate, "--lib"])
            .env("MIRIFLAGS", "-Zmiri-strict-provenance");
        if let Some(f) = &args.filter {
            c.args(["--", f]);
        }
        sh::run(&mut c)?;
    }
    Ok(())
}

//! `cargo xtask miri`: Miri (the Rust interpreter that checks for
//! undefined behaviour) on the tests of the `no_std` crates — the
//! protocol, the firmware core (its portable paths, the Cortex-M4 scan's
//! portable twins, and the x86-64 SSE2 scan, whose intrinsics Miri
//! implements) and the board's request loop. Tests that run millions of
//! cases (the exhaustive `f32` checks, the statistical ones) are
//! `cfg_attr(miri, ignore)`; others run fewer cases under `cfg(miri)`
//! (`testkit::scaled` of each crate).
//!
//! `libm` is built with `force-soft-floats`: its x86-64 `sqrtf` is inline
//! assembly (`sqrtss`), which Miri cannot run; the soft one gives the same
//! correctly rounded results. What Miri does not reach: the Cortex-M4
//! assembly and the raw-pointer code around it (thumb only; QEMU runs it,
//! checked against the portable paths by the QEMU tests), and the host
//! crates' C calls (`openpty`, `poll`, `fcntl` of the simulated board's
//! pseudo-terminal and the soak's wire), which Miri does not implement.
//!
//! Needs the nightly toolchain with Miri, which it installs first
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

/// Run Miri: one `cargo miri test` over [`SUITES`] (so `libm`'s feature
/// applies to all), every suite to its end (`--no-fail-fast`).
pub fn run(args: &MiriArgs) -> Result<(), String> {
    crate::setup_extra::nightly_tools(false, true)?;
    let root = sh::root();
    for (krate, what) in SUITES {
        step(&format!("miri: {krate} ({what})"));
    }
    let mut c = Command::new("cargo");
    c.current_dir(&root).args(["+nightly", "miri", "test"]);
    for (krate, _) in SUITES {
        c.args(["-p", krate]);
    }
    c.args([
        "--lib",
        "--no-fail-fast",
        "--features",
        "libm/force-soft-floats",
    ])
    // Isolation off: proptest reads its regression files.
    .env(
        "MIRIFLAGS",
        "-Zmiri-strict-provenance -Zmiri-disable-isolation",
    );
    if let Some(f) = &args.filter {
        c.args(["--", f]);
    }
    sh::run(&mut c)
}

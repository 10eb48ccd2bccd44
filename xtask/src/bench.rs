//! `cargo xtask bench core`: the host throughput benchmark of the firmware
//! core beside OpenCV's FastLineDetector, on the real pairs in
//! `../shared/data/stereo` (or `GLANCE_STEREO_DATA`), converted to grey.
//!
//! It builds the `glance` binary with the `bench-core` profile (release
//! with fat LTO and one codegen unit, as a deployed binary is built; the
//! same outputs bit for bit) and runs
//! `glance eval bench DATA...`, which times the whole core (all rows pushed,
//! then `finish`) and, in the same run, FastLineDetector through
//! `scripts/opencv_peer.py` (the venv made by `cargo xtask setup`), and
//! prints Mpx/s for both, per scene. Extra arguments are passed on (e.g.
//! `--repeat 9 --json`).

use std::process::Command;

use crate::sh::{self, step};

/// `cargo xtask bench core [glance eval bench options]`.
pub fn core(extra: &[String]) -> Result<(), String> {
    let data = crate::qemu::stereo_dir();
    if !data.is_dir() {
        return Err(format!(
            "{}: no stereo data (set GLANCE_STEREO_DATA)",
            data.display()
        ));
    }
    step(&format!(
        "core vs FastLineDetector on {} (profile bench-core: release + fat LTO, one codegen unit)",
        data.display()
    ));
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    sh::run(
        Command::new(cargo)
            .current_dir(sh::root())
            .args([
                "run",
                "--profile",
                "bench-core",
                "-q",
                "-p",
                "glance",
                "--bin",
                "glance",
                "--",
                "eval",
                "bench",
            ])
            .arg(&data)
            .args(extra),
    )
}

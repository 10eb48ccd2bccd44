//! Extra setup steps owned by later parts of the project (Python peers for the
//! evaluation, ...). Each step checks first and acts only when needed.

use std::path::PathBuf;
use std::process::Command;

use crate::sh::{self, note, step};

/// A setup step: receives whether `apt-get update` already ran this time.
pub type Step = fn(&mut bool) -> Result<(), String>;

/// Every extra step, in order.
pub const STEPS: &[Step] = &[opencv_peer];

/// PyPI packages of the OpenCV peer (`scripts/opencv_peer.py`), of the
/// calibration samples (`scripts/calibration_samples.py`) and of the
/// independent MCAP reader of the recording tests (`mcap`, with
/// `zstandard` for its compressed chunks), and the POMCP peer of the
/// closed-loop benchmark (`scripts/pomcp_peer.py`, `pomdp-py`).
const PEER_PACKAGES: &[&str] = &[
    "opencv-contrib-python-headless",
    "numpy",
    "mcap",
    "zstandard",
    "pomdp-py",
];

/// The virtual environment holding the OpenCV peer's packages.
pub fn peer_venv() -> PathBuf {
    sh::root().join(".xtask").join("py")
}

/// The peer's Python interpreter.
pub fn peer_python() -> PathBuf {
    peer_venv().join("bin").join("python3")
}

fn peer_ready() -> bool {
    let py = peer_python();
    py.is_file()
        && sh::ok(Command::new(&py).args([
            "-c",
            "import cv2, numpy, mcap.reader, zstandard, pomdp_py; cv2.ximgproc.createFastLineDetector(); cv2.StereoSGBM_create()",
        ]))
}

/// The OpenCV peer of the evaluation and of the core benchmark, the POMCP
/// peer of the closed-loop benchmark, and the
/// MCAP reader of the recording tests: a venv at `.xtask/py` with
/// [`PEER_PACKAGES`] from PyPI.
fn opencv_peer(apt_updated: &mut bool) -> Result<(), String> {
    let venv = peer_venv();
    step(&format!(
        "Python peers (OpenCV, POMCP, MCAP reader): {} in {}",
        PEER_PACKAGES.join(" "),
        venv.display()
    ));
    if peer_ready() {
        note("in place");
        return Ok(());
    }
    if !sh::have("python3") {
        note("python3 missing: installing Debian's python3");
        crate::setup::install_packages(&["python3"], apt_updated)?;
    }
    if !sh::ok(Command::new("python3").args(["-c", "import venv, ensurepip"])) {
        note("python3 venv/ensurepip missing: installing Debian's python3-venv");
        crate::setup::install_packages(&["python3-venv"], apt_updated)?;
    }
    if !peer_python().is_file() {
        note(&format!(
            "creating the virtual environment {}",
            venv.display()
        ));
        sh::run(Command::new("python3").arg("-m").arg("venv").arg(&venv))?;
    }
    note("installing from PyPI with pip");
    sh::run(
        Command::new(peer_python())
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .args(PEER_PACKAGES),
    )?;
    if !peer_ready() {
        return Err(format!(
            "the Python venv {} still cannot import cv2.ximgproc, mcap, zstandard and pomdp_py",
            venv.display()
        ));
    }
    note("ready");
    Ok(())
}

/// The nightly tools of `cargo xtask fuzz` and `cargo xtask miri` (not
/// part of CI's set-up): the nightly toolchain, with `cargo-fuzz`
/// (`fuzz`) or the `miri` and `rust-src` components and Miri's sysroot
/// (`miri`). Each install is bounded in time; what is in place is kept.
pub fn nightly_tools(fuzz: bool, miri: bool) -> Result<(), String> {
    use std::time::Duration;
    step("nightly toolchain");
    let nightly_ok = || sh::ok(Command::new("cargo").args(["+nightly", "--version"]));
    if nightly_ok() {
        note("in place");
    } else {
        sh::run_with_timeout(
            Command::new("rustup").args([
                "toolchain",
                "install",
                "nightly",
                "--profile",
                "minimal",
            ]),
            Duration::from_secs(600),
        );
        if !nightly_ok() {
            return Err("no nightly toolchain: run `rustup toolchain install nightly`".into());
        }
    }
    if fuzz {
        step("cargo-fuzz");
        if sh::ok(Command::new("cargo").args(["fuzz", "--version"])) {
            note("in place");
        } else {
            sh::run_with_timeout(
                Command::new("cargo").args(["install", "cargo-fuzz", "--locked"]),
                Duration::from_secs(900),
            );
            if !sh::ok(Command::new("cargo").args(["fuzz", "--version"])) {
                return Err("cargo-fuzz missing: run `cargo install cargo-fuzz`".into());
            }
        }
    }
    if miri {
        step("Miri (nightly components miri, rust-src; its sysroot)");
        let miri_ok = || sh::ok(Command::new("cargo").args(["+nightly", "miri", "--version"]));
        if miri_ok() {
            note("in place");
        } else {
            sh::run_with_timeout(
                Command::new("rustup").args([
                    "component",
                    "add",
                    "--toolchain",
                    "nightly",
                    "miri",
                    "rust-src",
                ]),
                Duration::from_secs(300),
            );
            if !miri_ok() {
                return Err(
                    "Miri missing: run `rustup component add --toolchain nightly miri rust-src`"
                        .into(),
                );
            }
        }
        if !sh::run_with_timeout(
            Command::new("cargo").args(["+nightly", "miri", "setup"]),
            Duration::from_secs(600),
        ) {
            return Err("`cargo +nightly miri setup` failed or timed out".into());
        }
    }
    Ok(())
}

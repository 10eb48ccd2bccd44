//! `cargo xtask setup`: make this machine able to run everything.
//!
//! Idempotent: each step first checks whether its work is already done and
//! only then acts. The way the thumb target is built (the *route*) is
//! remembered in `.xtask/route` so later commands use it without probing.
//!
//! Routes for `thumbv7em-none-eabihf`:
//! 1. `rustup`: the target is installed in the active rustup toolchain (or
//!    `rustup target add` succeeds within a time bound).
//! 2. `debian`: Debian's `rustc-web cargo-web rust-web-src lld-19`; thumb
//!    crates are built with `RUSTC=/usr/bin/rustc RUSTC_BOOTSTRAP=1
//!    /usr/bin/cargo -Z build-std=core,compiler_builtins
//!    -Z build-std-features=compiler-builtins-mem`, linked by `ld.lld-19`.
//!
//! `GLANCE_THUMB_ROUTE=rustup|debian` forces a route (to exercise the
//! fallback on a machine where rustup works).

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use crate::sh::{self, note, step};

/// The thumb target every board and no_std crate is built for.
pub const THUMB: &str = "thumbv7em-none-eabihf";

/// Debian packages the QEMU tests need (the host crates need none:
/// `serialport` is built without `libudev`).
const SYSTEM_PACKAGES: &[&str] = &["qemu-system-arm"];
/// Debian packages of the fallback thumb route.
const DEBIAN_RUST: &[&str] = &["rustc-web", "cargo-web", "rust-web-src", "lld-19"];

/// How thumb crates are built on this machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// The rustup toolchain has the target.
    Rustup,
    /// Debian's rustc with `-Z build-std`.
    Debian,
}

impl Route {
    fn name(self) -> &'static str {
        match self {
            Route::Rustup => "rustup",
            Route::Debian => "debian",
        }
    }

    /// A `cargo` command for thumb builds on this route, with `args` (for
    /// example `["build", "--release"]`) followed by the route's own flags
    /// (before a `--`, so that `clippy ... -- -D warnings` keeps its
    /// lint flags last).
    pub fn cargo(self, args: &[&str]) -> Command {
        match self {
            Route::Rustup => {
                let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
                c.args(args);
                c
            }
            Route::Debian => {
                let mut c = Command::new("/usr/bin/cargo");
                c.env("RUSTC", "/usr/bin/rustc")
                    .env("RUSTC_BOOTSTRAP", "1")
                    .env("CARGO_TARGET_THUMBV7EM_NONE_EABIHF_LINKER", "ld.lld-19");
                let split = args.iter().position(|a| *a == "--").unwrap_or(args.len());
                let (cargo_args, tool_args) = args.split_at(split);
                c.args(cargo_args)
                    .args([
                        "-Z",
                        "build-std=core,compiler_builtins",
                        "-Z",
                        "build-std-features=compiler-builtins-mem",
                    ])
                    .args(tool_args);
                c
            }
        }
    }
}

fn route_file() -> PathBuf {
    sh::root().join(".xtask").join("route")
}

fn remembered_route() -> Option<Route> {
    match std::fs::read_to_string(route_file()).ok()?.trim() {
        "rustup" => Some(Route::Rustup),
        "debian" => Some(Route::Debian),
        _ => None,
    }
}

fn remember(route: Route) -> Result<(), String> {
    let f = route_file();
    if let Some(dir) = f.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    std::fs::write(&f, route.name()).map_err(|e| format!("cannot write {}: {e}", f.display()))
}

fn rustup_has_target() -> bool {
    sh::output(Command::new("rustup").args(["target", "list", "--installed"]))
        .map(|s| s.lines().any(|l| l.trim() == THUMB))
        .unwrap_or(false)
}

fn debian_route_works() -> bool {
    std::path::Path::new("/usr/bin/rustc").is_file()
        && std::path::Path::new("/usr/bin/cargo").is_file()
        && sh::have("ld.lld-19")
        && installed(&["rust-web-src"]).is_empty()
}

/// The route forced by `GLANCE_THUMB_ROUTE=rustup|debian`, if any (used to
/// exercise the fallback on a machine where rustup works).
fn forced_route() -> Option<Route> {
    match std::env::var("GLANCE_THUMB_ROUTE").ok()?.as_str() {
        "rustup" => Some(Route::Rustup),
        "debian" => Some(Route::Debian),
        _ => None,
    }
}

/// The route to use now: the remembered one if it still works (and is not
/// overridden by `GLANCE_THUMB_ROUTE`), else none.
pub fn route() -> Result<Route, String> {
    let remembered = remembered_route();
    if forced_route().is_some() && forced_route() != remembered {
        return Err("GLANCE_THUMB_ROUTE asks for another route: run `cargo xtask setup`".into());
    }
    match remembered {
        Some(Route::Rustup) if rustup_has_target() => Ok(Route::Rustup),
        Some(Route::Debian) if debian_route_works() => Ok(Route::Debian),
        _ => Err(
            "no working route to build for thumbv7em-none-eabihf: run `cargo xtask setup`".into(),
        ),
    }
}

/// Which of `pkgs` are *not* installed (per dpkg).
fn installed(pkgs: &[&str]) -> Vec<String> {
    pkgs.iter()
        .filter(|p| {
            !sh::output(Command::new("dpkg-query").args(["-W", "-f=${Status}", p]))
                .map(|s| s.contains("install ok installed"))
                .unwrap_or(false)
        })
        .map(|p| p.to_string())
        .collect()
}

fn is_root() -> bool {
    sh::output(Command::new("id").arg("-u"))
        .map(|s| s.trim() == "0")
        .unwrap_or(false)
}

/// Install Debian packages, or say exactly what to install by hand.
fn apt_install(missing: &[String], apt_updated: &mut bool) -> Result<(), String> {
    if missing.is_empty() {
        return Ok(());
    }
    if !sh::have("apt-get") {
        return Err(format!(
            "this is not a Debian-like system; install by hand the equivalents of: {}",
            missing.join(" ")
        ));
    }
    if !is_root() {
        return Err(format!(
            "not root; install by hand: sudo apt-get update && sudo apt-get install -y {}",
            missing.join(" ")
        ));
    }
    if !*apt_updated {
        sh::run(Command::new("apt-get").arg("update").arg("-q"))?;
        *apt_updated = true;
    }
    sh::run(
        Command::new("apt-get")
            .env("DEBIAN_FRONTEND", "noninteractive")
            .args(["install", "-y", "-q", "--no-install-recommends"])
            .args(missing),
    )
}

/// Run every setup step; returns the thumb route in use.
pub fn run() -> Result<Route, String> {
    let mut apt_updated = false;

    step("rustfmt and clippy");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let have_fmt = sh::ok(Command::new(&cargo).args(["fmt", "--version"]));
    let have_clippy = sh::ok(Command::new(&cargo).args(["clippy", "--version"]));
    if have_fmt && have_clippy {
        note("in place");
    } else if sh::have("rustup") {
        sh::run_with_timeout(
            Command::new("rustup").args(["component", "add", "rustfmt", "clippy"]),
            Duration::from_secs(300),
        );
        if !sh::ok(Command::new(&cargo).args(["fmt", "--version"]))
            || !sh::ok(Command::new(&cargo).args(["clippy", "--version"]))
        {
            return Err("rustfmt/clippy missing: run `rustup component add rustfmt clippy`".into());
        }
    } else {
        return Err(
            "rustfmt/clippy missing and no rustup: install them with your toolchain".into(),
        );
    }

    step(&format!("system packages: {}", SYSTEM_PACKAGES.join(" ")));
    let missing = installed(SYSTEM_PACKAGES);
    if missing.is_empty() {
        note("in place");
    } else {
        apt_install(&missing, &mut apt_updated)?;
    }

    step(&format!("thumb target {THUMB}"));
    let route = if let Ok(r) = route() {
        note(&format!("in place (route `{}`)", r.name()));
        r
    } else if forced_route() != Some(Route::Debian) && rustup_has_target() {
        note("installed in the rustup toolchain");
        Route::Rustup
    } else if forced_route() != Some(Route::Debian)
        && sh::have("rustup")
        && sh::run_with_timeout(
            Command::new("rustup").args(["target", "add", THUMB]),
            Duration::from_secs(180),
        )
        && rustup_has_target()
    {
        Route::Rustup
    } else {
        note("rustup cannot provide the target; using Debian's rustc with -Z build-std");
        let missing = installed(DEBIAN_RUST);
        apt_install(&missing, &mut apt_updated)?;
        if !debian_route_works() {
            return Err(format!(
                "no route to {THUMB}: install `rustup target add {THUMB}` or Debian's {}",
                DEBIAN_RUST.join(" ")
            ));
        }
        Route::Debian
    };
    if remembered_route() != Some(route) {
        remember(route)?;
        note(&format!(
            "remembered route `{}` in .xtask/route",
            route.name()
        ));
    }

    for extra in crate::setup_extra::STEPS {
        extra(&mut apt_updated)?;
    }

    step("setup complete");
    Ok(route)
}

/// Install Debian packages for an extra step (see `setup_extra`); returns
/// whether anything was installed.
#[allow(dead_code)] // used by the extra steps as they are added
pub fn install_packages(pkgs: &[&str], apt_updated: &mut bool) -> Result<bool, String> {
    let missing = installed(pkgs);
    if missing.is_empty() {
        return Ok(false);
    }
    apt_install(&missing, apt_updated)?;
    Ok(true)
}

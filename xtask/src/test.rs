//! `cargo xtask test`: the README's test command and CI's only step.
//!
//! Steps, each failing loudly: setup; `cargo fmt --check` on both
//! workspaces; `cargo clippy -D warnings` on both; `protocol`, `firmware`
//! and `board-link` built and linted (clippy) for the thumb target
//! (proving `no_std` without heap); every board
//! built; `cargo test` on the host workspace (which includes the QEMU
//! hardware-in-the-loop tests, fed the board ELFs built before); a
//! one-minute soak of the daemon (`soak::ci`, counted as one test; not
//! run when a test filter is given). The output
//! ends with one summary line `glance: N passed, N failed, N skipped`.
//!
//! Tests that need data or tools this machine lacks report themselves as
//! skipped by writing a line to the file named by `GLANCE_SKIP_LOG`; the
//! summary counts those as skipped, not passed.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use crate::setup::{self, Route, THUMB};
use crate::sh::{self, step};

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

/// Build the no_std libraries for the thumb target.
pub fn thumb_libs(route: Route) -> Result<(), String> {
    let root = sh::root();
    for krate in ["protocol", "firmware", "board-link"] {
        let manifest = root.join(krate).join("Cargo.toml");
        let manifest = manifest.to_string_lossy().into_owned();
        let mut c = route.cargo(&["build", "--manifest-path", &manifest, "--target", THUMB]);
        c.env("CARGO_TARGET_DIR", root.join("target").join("thumb-libs"));
        sh::run(&mut c)?;
        // Clippy on the thumb target too: the boards workspace's clippy
        // does not lint these path dependencies, and their Cortex-M4 code
        // (`cfg(target_arch = "arm")`) is not compiled on the host.
        let mut c = route.cargo(&[
            "clippy",
            "--manifest-path",
            &manifest,
            "--lib",
            "--target",
            THUMB,
            "--",
            "-D",
            "warnings",
        ]);
        c.env("CARGO_TARGET_DIR", root.join("target").join("thumb-libs"));
        sh::run(&mut c)?;
    }
    Ok(())
}

/// A cargo command run inside `boards/` on the thumb route. Its target
/// folder is always `boards/target` (whatever `CARGO_TARGET_DIR` says for
/// the host build), so the board ELF is at one known path,
/// [`crate::qemu::ELF_REL`], which `cargo xtask test` hands to the tests.
pub fn boards_cargo(route: Route, args: &[&str]) -> Command {
    let root = sh::root();
    let mut c = route.cargo(args);
    c.current_dir(root.join("boards"))
        .env("CARGO_TARGET_DIR", root.join("boards").join("target"));
    c
}

#[derive(Default)]
struct Totals {
    passed: u64,
    failed: u64,
    ignored: u64,
    suites: u64,
}

fn parse_result(line: &str, t: &mut Totals) {
    // "test result: ok. 12 passed; 0 failed; 1 ignored; 0 measured; 0 filtered out; ..."
    let Some(rest) = line.trim().strip_prefix("test result: ") else {
        return;
    };
    t.suites += 1;
    for part in rest.split(';') {
        let words: Vec<&str> = part.split_whitespace().collect();
        let n = words
            .iter()
            .find_map(|w| w.parse::<u64>().ok())
            .unwrap_or(0);
        if part.contains(" passed") {
            t.passed += n;
        } else if part.contains(" failed") {
            t.failed += n;
        } else if part.contains(" ignored") {
            t.ignored += n;
        }
    }
}

/// Run `cargo test` on the host workspace, streaming its output, and return
/// the totals.
fn host_tests(extra: &[String]) -> Result<Totals, String> {
    let root = sh::root();
    let skip_log = root.join("target").join("glance-skipped.log");
    let _ = std::fs::create_dir_all(root.join("target"));
    let _ = std::fs::remove_file(&skip_log);
    let mut c = cargo();
    c.current_dir(&root)
        .args(["test", "--workspace", "--release"])
        .args(extra)
        .env("GLANCE_SKIP_LOG", &skip_log)
        // The ELF the boards step just built, whatever the host's target dir.
        .env("GLANCE_QEMU_ELF", root.join(crate::qemu::ELF_REL))
        .env(
            "GLANCE_STM32F4_ELF",
            root.join(crate::qemu::STM32F4_ELF_REL),
        )
        .stdout(Stdio::piped());
    println!("xtask: $ {}", sh::show(&c));
    let mut child = c
        .spawn()
        .map_err(|e| format!("cannot start cargo test: {e}"))?;
    let mut totals = Totals::default();
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            println!("{line}");
            parse_result(&line, &mut totals);
        }
    }
    let status = child.wait().map_err(|e| e.to_string())?;
    let skipped: Vec<String> = std::fs::read_to_string(&skip_log)
        .map(|s| s.lines().map(str::to_owned).collect())
        .unwrap_or_default();
    for s in &skipped {
        println!("xtask: skipped: {s}");
    }
    let skipped_n = skipped.len() as u64;
    totals.passed = totals.passed.saturating_sub(skipped_n);
    totals.ignored += skipped_n;
    if !status.success() && totals.failed == 0 {
        // A build failure or a crashed test binary: count it as a failure.
        totals.failed = 1;
    }
    Ok(totals)
}

/// Run every check. `args` go to `cargo test` (for example a test filter).
pub fn run(args: &[String]) -> Result<(), String> {
    let route = setup::run()?;
    let root = sh::root();

    step("format: host workspace");
    sh::run(cargo().current_dir(&root).args(["fmt", "--all", "--check"]))?;
    step("format: boards workspace");
    sh::run(
        cargo()
            .current_dir(root.join("boards"))
            .args(["fmt", "--all", "--check"]),
    )?;

    step("clippy: host workspace");
    sh::run(cargo().current_dir(&root).args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--release",
        "--",
        "-D",
        "warnings",
    ]))?;

    step("docs: host workspace (broken links are errors)");
    sh::run(
        cargo()
            .current_dir(&root)
            .args(["doc", "--workspace", "--no-deps", "--exclude", "xtask"])
            .env("RUSTDOCFLAGS", "-D warnings"),
    )?;

    step("no_std libraries for the thumb target");
    thumb_libs(route)?;

    step("clippy: boards workspace");
    sh::run(&mut boards_cargo(
        route,
        &["clippy", "--release", "--", "-D", "warnings"],
    ))?;
    step("build: every board");
    sh::run(&mut boards_cargo(route, &["build", "--release"]))?;

    step("tests: host workspace (unit, property, end-to-end, QEMU)");
    let mut t = host_tests(args)?;
    if args.is_empty() {
        step("soak: the daemon for 1 minute against the simulated board (1 % byte faults, resets, reopenings)");
        match crate::soak::ci() {
            Ok(_) => t.passed += 1,
            Err(e) => {
                println!("xtask: {e}");
                t.failed += 1;
            }
        }
    }
    println!(
        "xtask: {} test suites; {} passed, {} failed, {} skipped",
        t.suites, t.passed, t.failed, t.ignored
    );
    // The closing line CI reads.
    println!(
        "glance: {} passed, {} failed, {} skipped",
        t.passed, t.failed, t.ignored
    );
    if t.failed > 0 {
        return Err(format!("{} test(s) failed", t.failed));
    }
    Ok(())
}

//! `cargo xtask fuzz [--seconds N] [TARGET...]`: every cargo-fuzz target
//! of the tree, one after another, each for `N` seconds (default 60) or
//! `--runs` executions, whichever comes first; a table of the executions
//! each made. Not part of `cargo xtask test` (CI runs the property tests
//! instead); needs the nightly toolchain and cargo-fuzz, which it installs
//! first (`setup_extra::nightly_tools`).

use std::process::{Command, Stdio};

use clap::Args;

use crate::sh::{self, note, step};

/// Every fuzz target: its cargo-fuzz folder and name, and what it checks.
pub const TARGETS: &[(&str, &str, &str)] = &[
    (
        "protocol/fuzz",
        "decoder",
        "frame decoder: delivered frames check, counts add up",
    ),
    (
        "board-link/fuzz",
        "request_loop",
        "board request loop: valid replies, a refused Configure changes nothing",
    ),
    (
        "firmware/fuzz",
        "core",
        "firmware core: mixtures, overflow accounting, every fast path = portable",
    ),
    (
        "host/fuzz",
        "scene",
        "scene-file parsers: no panic, errors name a field",
    ),
];

/// Arguments of `cargo xtask fuzz`.
#[derive(Debug, Args)]
pub struct FuzzArgs {
    /// Seconds per target.
    #[arg(long, default_value_t = 60)]
    pub seconds: u64,
    /// At most this many executions per target.
    #[arg(long, default_value_t = 10_000_000)]
    pub runs: u64,
    /// Only these targets (default: all).
    pub targets: Vec<String>,
}

/// `Done N runs in S second(s)`, libFuzzer's last line.
fn done_line(out: &str) -> Option<(u64, u64)> {
    let line = out.lines().rev().find(|l| l.starts_with("Done "))?;
    let w: Vec<&str> = line.split_whitespace().collect();
    Some((w.get(1)?.parse().ok()?, w.get(4)?.parse().ok()?))
}

/// Run the fuzz targets.
pub fn run(args: &FuzzArgs) -> Result<(), String> {
    crate::setup_extra::nightly_tools(true, false)?;
    let root = sh::root();
    let mut rows = Vec::new();
    let mut failed = Vec::new();
    for (dir, target, what) in TARGETS {
        if !args.targets.is_empty() && !args.targets.iter().any(|t| t == target) {
            continue;
        }
        step(&format!("fuzz {target} ({what}) for {} s", args.seconds));
        let corpus = root.join(dir).join("corpus").join(target);
        std::fs::create_dir_all(&corpus).map_err(|e| format!("{}: {e}", corpus.display()))?;
        if *target == "scene" {
            // Seeds: the reference scenes.
            for e in std::fs::read_dir(root.join("host/scenes"))
                .into_iter()
                .flatten()
                .flatten()
            {
                let _ = std::fs::copy(e.path(), corpus.join(e.file_name()));
            }
        }
        let mut c = Command::new("cargo");
        c.current_dir(&root)
            .args(["+nightly", "fuzz", "run", "--fuzz-dir", dir, target, "--"])
            .arg(format!("-max_total_time={}", args.seconds))
            .arg(format!("-runs={}", args.runs))
            .args(["-max_len=8192", "-rss_limit_mb=4096"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        println!("xtask: $ {}", sh::show(&c));
        let out = c
            .output()
            .map_err(|e| format!("cannot start cargo fuzz: {e}"))?;
        let text = String::from_utf8_lossy(&out.stderr).into_owned();
        match (out.status.success(), done_line(&text)) {
            (true, Some((runs, secs))) => {
                note(&format!(
                    "{target}: {runs} executions in {secs} s, no failure"
                ));
                rows.push((*target, runs, secs));
            }
            _ => {
                let tail: Vec<&str> = text.lines().rev().take(40).collect();
                for l in tail.iter().rev() {
                    println!("{l}");
                }
                failed.push(*target);
            }
        }
    }
    println!("xtask: fuzz target | executions | seconds");
    for (t, r, s) in &rows {
        println!("xtask: {t} | {r} | {s}");
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "fuzz target(s) failed: {} (the input is in their artifacts/ folder)",
            failed.join(", ")
        ))
    }
}

//! `cargo xtask bench firmware [--json] [--scene NAME] [--elf ELF] [--profile]
//! [--digest] [--preset spec|real-camera|real-camera-board] [--set NAME=VALUE]...
//! [--all]`: the firmware core's cost on the Cortex-M4 target.
//!
//! `--all` runs every scene (the four pairs and `flat`) under every preset,
//! each twice (counts, then `--digest`), and prints one table: the check
//! that a change meant only to make the core faster left every output byte
//! as it was (compare the digest column before and after).
//!
//! `--set NAME=VALUE` (repeatable) overrides one threshold of the preset on
//! the board (its `th.NAME=0xBITS` word, the `f64`'s bits; names and units as
//! `glance_firmware::Thresholds::set` and `glance eval stereo --set`), for
//! the cost of other thresholds, e.g. `--set t_g=24`.
//!
//! `--digest` also prints `mixture_digest`, an FNV-1a hash of every byte of
//! every mixture frame the board produced: two builds with the same digest
//! on every scene and preset sent the same bytes (the check for changes
//! that should only make the core faster). Hashing costs about 5
//! instructions per wire byte inside the timed `finish`, so compare
//! instruction counts from runs without it.
//!
//! `--preset` picks the thresholds: `spec` (default; `Config::DEFAULT`,
//! the board's boot configuration), `real-camera` (`Config::REAL_CAMERA`,
//! neighbourhood support included) or `real-camera-board`
//! (`Config::REAL_CAMERA_BOARD`, the same with the left's acceptance for
//! the right image, what the daemon sends a board); the board's
//! `preset=NAME` word.
//!
//! `--scene flat` benchmarks a uniform grey frame (the per-pixel floor of
//! the scan, no edge point). `--profile` repeats the run, without the board's scan self-check (its
//! `nocheck` word), under QEMU's translation-block trace and
//! prints guest instructions per function (a ~1 GB temporary log under
//! `target/bench-firmware/`, deleted afterwards), with the estimated
//! Cortex-M4 cycles of `m4cycles` (JSON `estimated_cortex_m4_cycles`:
//! cycles per pixel, stereo fps at 168 MHz, the worst row pair's cycles).
//!
//! The mps2-an386 board is run in QEMU with `-icount shift=0,align=off,sleep=off`
//! (every guest instruction advances virtual time by exactly 1 ns) and the
//! board's `bench` command line word. The board streams every frame of a
//! row file (a real stereo pair from the stereo data folder, scaled to
//! 320×240 grey) through the firmware core, reading CMSDK timer 0 (25 MHz,
//! so 40 instructions per tick) around `push_rows` and around `finish`,
//! encodes every mixture into protocol frames (counting bytes, not sending
//! them), and prints one line `glance-bench key=value ...` on semihosting
//! stdout. It also times a calibration loop of known length (2 instructions
//! per iteration); this command checks that loop against the 40 instructions
//! per tick conversion (within 1 %) before it reports anything, so a QEMU
//! whose timer or icount behaves differently fails loudly.
//!
//! Reported (JSON with `--json`):
//! * `instructions_per_pixel`: pipeline instructions (`push_rows` + `finish`)
//!   per pixel per camera, i.e. divided by `2·W·H·frames`. Target ≤ 8.
//! * `instructions_per_pixel_rows`, `..._finish`: the two parts;
//!   `..._edge_scan` and `..._linking` split the rows part (the edge scan
//!   timed on its own, linking = rows − scan), with `edge_points` and
//!   `instructions_per_edge_point_linking`.
//! * `flash_bytes`: vector table + code + read-only data + `.data` image.
//! * `static_ram_bytes`: `.data` + `.bss` + `.uninit` (no heap exists).
//!   Target ≤ 32 KiB. The stack is separate: `stack_bytes_used` is its
//!   high-water mark over the run (painted stack, `boards/mps2-an386/src/stack.rs`).
//! * `bytes_per_hypothesis`: wire bytes of all mixture frames (COBS framed,
//!   with CRC) divided by the hypotheses they carry.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

use crate::m4cycles;
use crate::qemu::{self, QemuRun, Serial};
use crate::sh;

/// Progress on stderr: stdout carries only the result.
fn note(msg: &str) {
    eprintln!("xtask: ==> {msg}");
}

/// Instructions per timer tick under `-icount shift=0` with the 25 MHz
/// timer clock.
const INSTRUCTIONS_PER_TICK: f64 = 40.0;
/// Instructions per iteration of the board's calibration loop
/// (`subs r0, #1; bne 1b`).
const CALIB_INSTRUCTIONS_PER_ITERATION: f64 = 2.0;

fn field(kv: &BTreeMap<String, String>, key: &str) -> Result<f64, String> {
    kv.get(key)
        .ok_or_else(|| format!("board bench line lacks `{key}`"))?
        .parse::<f64>()
        .map_err(|e| format!("board bench field `{key}`: {e}"))
}

/// Parse `glance-bench k=v k=v ...` from the board's output.
fn parse_bench_line(out: &str) -> Result<BTreeMap<String, String>, String> {
    let line = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("glance-bench "))
        .ok_or_else(|| format!("the board printed no `glance-bench` line; it printed:\n{out}"))?;
    if let Some(err) = line.strip_prefix("error: ") {
        return Err(format!("board: {err}"));
    }
    Ok(line
        .split_whitespace()
        .filter_map(|w| w.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect())
}

/// The command line of `bench firmware`.
#[derive(Debug, clap::Args)]
pub struct Options {
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
    /// Also estimate Cortex-M4 cycles per function from QEMU's trace.
    #[arg(long)]
    profile: bool,
    /// Also hash the mixture bytes on the board.
    #[arg(long)]
    digest: bool,
    /// Every scene of the stereo data and the uniform frame, under every
    /// preset, with digests.
    #[arg(long)]
    all: bool,
    /// One threshold over the preset, `NAME=VALUE` (names as
    /// `Thresholds::set`); repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_set)]
    sets: Vec<(String, f64)>,
    /// The stereo pair (a folder of the stereo data, or `flat`).
    #[arg(long, default_value = qemu::DEFAULT_SCENE)]
    scene: String,
    /// The board ELF (default: build the boards workspace first).
    #[arg(long)]
    elf: Option<PathBuf>,
    /// The board's threshold preset.
    #[arg(long, default_value = "spec", value_parser = PRESETS)]
    preset: String,
}

/// The presets `--preset` takes (the board's `preset=NAME` word).
const PRESETS: [&str; 3] = ["spec", "real-camera", "real-camera-board"];
/// The scenes `--all` runs: the four pairs and the uniform frame.
const ALL_SCENES: [&str; 5] = ["tsukuba", "teddy", "motorcycle", "books", "flat"];

/// `--set NAME=VALUE`, checked here to name the option (the board checks
/// again).
fn parse_set(kv: &str) -> Result<(String, f64), String> {
    glance_firmware::Thresholds::parse_setting(kv)
        .map(|(k, x)| (k.to_string(), x))
        .map_err(|e| format!("{kv}: {e}"))
}

/// Run the benchmark and print its figures.
pub fn run(o: Options) -> Result<(), String> {
    let elf = match o.elf.clone() {
        Some(e) => e,
        None => {
            note("build: boards workspace (release)");
            qemu::build_board(true)?
        }
    };
    if o.all {
        return run_all(&o, &elf);
    }
    let report = measure(&elf, &o.scene, &o.preset, &o.sets, o.digest, o.profile)?;
    print_report(&report, o.json)
}

/// One run of the board on `scene` under `preset`: the report (JSON).
fn measure(
    elf: &std::path::Path,
    scene: &str,
    preset: &str,
    sets: &[(String, f64)],
    digest: bool,
    profile: bool,
) -> Result<serde_json::Value, String> {
    note(&format!(
        "row file: `{scene}` from {} scaled to 320x240 grey",
        qemu::stereo_dir().display()
    ));
    let pair = if scene == "flat" {
        // A uniform grey frame: no edge point at all, so the figure is the
        // per-pixel floor of the scan.
        let g = qemu::Grey {
            width: qemu::BOARD_W,
            height: qemu::BOARD_H,
            data: vec![128; qemu::BOARD_W * qemu::BOARD_H],
        };
        (g.clone(), g)
    } else {
        qemu::board_pair(scene)?
    };
    let work = sh::root().join("target").join("bench-firmware");
    let rows = work.join(format!("{scene}.rows"));
    qemu::write_rows_file(&rows, &[pair])?;
    let rows = std::fs::canonicalize(&rows).map_err(|e| format!("{}: {e}", rows.display()))?;

    let mut q = QemuRun::mps2(
        elf,
        Some(work.join("defmt.bin")),
        [
            "bench".into(),
            format!("rows={}", rows.display()),
            format!("preset={preset}"),
        ]
        .into_iter()
        .chain(digest.then(|| "digest".to_string()))
        .chain(
            sets.iter()
                .map(|(k, v)| format!("th.{k}={:#x}", v.to_bits())),
        )
        .collect(),
    );
    q.serial[0] = Serial::Null;
    q.icount = true;
    let mut cmd: Command = q.command()?;
    qemu::die_with_parent(&mut cmd);
    note("QEMU mps2-an386 with -icount shift=0,align=off,sleep=off");
    eprintln!("xtask: $ {}", sh::show(&cmd));
    let out = cmd
        .output()
        .map_err(|e| format!("cannot start qemu-system-arm: {e}"))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        return Err(format!(
            "the board failed ({}):\n{stdout}{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let kv = parse_bench_line(&stdout)?;
    let traced = if profile {
        note("profile: the same run with QEMU's TB trace (-d in_asm,exec,nochain)");
        let log = work.join("trace.log");
        // Without the board's scan self-check, whose reference scans of
        // 8 400 rows would otherwise be most of the trace.
        let mut traced = q.clone();
        traced.words.push("nocheck".into());
        let mut cmd = traced.command()?;
        cmd.args(["-d", "in_asm,exec,nochain", "-D"]).arg(&log);
        qemu::die_with_parent(&mut cmd);
        let out = cmd
            .output()
            .map_err(|e| format!("cannot start qemu-system-arm: {e}"))?;
        if !out.status.success() {
            return Err(format!("profiling run failed ({})", out.status));
        }
        let file = std::fs::File::open(&log).map_err(|e| format!("{}: {e}", log.display()))?;
        let by_symbol = m4cycles::profile(std::io::BufReader::new(file));
        let _ = std::fs::remove_file(&log);
        let total: u64 = by_symbol.iter().map(|s| s.instructions).sum();
        eprintln!("instructions by function (whole run without the self-check: calibration loop, the separate edge-scan pass and the pipeline), and estimated Cortex-M4 cycles per instruction (nominal):");
        for s in by_symbol.iter().take(20) {
            eprintln!(
                "{:>12} {:>5.1}%  CPI {:.2}  {}",
                s.instructions,
                100.0 * s.instructions as f64 / total.max(1) as f64,
                s.cycles[1] as f64 / s.instructions.max(1) as f64,
                s.name
            );
        }
        Some(by_symbol)
    } else {
        None
    };

    let calib_iter = field(&kv, "calib_iterations")?;
    let calib_ticks = field(&kv, "calib_ticks")?;
    let measured_ipt = calib_iter * CALIB_INSTRUCTIONS_PER_ITERATION / calib_ticks;
    if (measured_ipt / INSTRUCTIONS_PER_TICK - 1.0).abs() > 0.01 {
        return Err(format!(
            "timer calibration: {measured_ipt:.3} instructions per tick, expected {INSTRUCTIONS_PER_TICK} (is -icount shift=0 in effect?)"
        ));
    }
    let frames = field(&kv, "frames")?;
    let (w, h) = (field(&kv, "width")?, field(&kv, "height")?);
    let pixels_per_camera = frames * w * h;
    let rows_instr = field(&kv, "rows_ticks")? * INSTRUCTIONS_PER_TICK;
    let finish_instr = field(&kv, "finish_ticks")? * INSTRUCTIONS_PER_TICK;
    // The longest single row pair (absent from ELFs before it).
    let worst_row_instr = field(&kv, "worst_row_ticks")
        .ok()
        .map(|t| t * INSTRUCTIONS_PER_TICK);
    let per_px = |i: f64| i / (2.0 * pixels_per_camera);
    let scan_instr = field(&kv, "scan_ticks")? * INSTRUCTIONS_PER_TICK;
    let edge_points = field(&kv, "edge_points")?;
    let hypotheses = field(&kv, "hypotheses")?;
    let mixtures = field(&kv, "mixtures")?;
    let wire_bytes = field(&kv, "mixture_wire_bytes")?;
    let sizes = qemu::elf_sizes(elf)?;
    let static_ram = sizes.data + sizes.bss + sizes.uninit;
    let stack = field(&kv, "stack_bytes_used").unwrap_or(f64::NAN);
    // The board's self-check of its edge scan against the reference (an
    // ELF from before the check, given with `--elf`, has none).
    match field(&kv, "scan_check_mismatches") {
        Ok(bad) if bad != 0.0 => {
            return Err(format!(
                "the board's edge scan differs from the reference EdgeScanner on {bad} of {} rows",
                field(&kv, "scan_check_rows")?
            ))
        }
        Ok(_) => {}
        Err(_) => note("this ELF has no edge-scan self-check (built before it)"),
    }

    // With `--digest`: the board's FNV-1a of the mixture bytes (a string
    // `0x........`).
    let digest_field = kv.get("mixture_digest").cloned();
    if digest && digest_field.is_none() {
        return Err(
            "--digest: the board printed no mixture_digest (an ELF from before it?)".into(),
        );
    }
    // Estimated Cortex-M4 cycles (`--profile`): the trace's cycles per
    // instruction of the edge scan and of the rest of the pipeline (the
    // calibration loop left out), applied to the exact instruction counts.
    let cycles = traced.as_ref().map(|by_symbol| {
        let part = |pick: &dyn Fn(&str) -> bool| {
            let (mut i, mut c) = (0u64, [0u64; 3]);
            for s in by_symbol.iter().filter(|s| pick(&s.name)) {
                i += s.instructions;
                for (a, b) in c.iter_mut().zip(s.cycles) {
                    *a += b;
                }
            }
            c.map(|c| c as f64 / i.max(1) as f64)
        };
        let is_scan = |n: &str| n.contains("glance_firmware4edge");
        let cpi_scan = part(&|n: &str| is_scan(n));
        let cpi_rest = part(&|n: &str| !is_scan(n) && !n.contains("calibrate"));
        let scan_px = per_px(scan_instr);
        let rest_px = per_px(rows_instr + finish_instr) - scan_px;
        let per_pixel: Vec<f64> = (0..3)
            .map(|k| cpi_scan[k] * scan_px + cpi_rest[k] * rest_px)
            .collect();
        // The worst row pair at the rows' blended cycles per instruction.
        let link_px = per_px(rows_instr - scan_instr);
        let worst: Vec<Option<f64>> = (0..3)
            .map(|k| {
                let cpi_rows = (cpi_scan[k] * scan_px + cpi_rest[k] * link_px)
                    / (scan_px + link_px).max(f64::MIN_POSITIVE);
                worst_row_instr.map(|i| i * cpi_rows)
            })
            .collect();
        let fps: Vec<f64> = per_pixel
            .iter()
            .map(|c| 168e6 / (c * 2.0 * w * h))
            .collect();
        serde_json::json!({
            "model": "Cortex-M4 TRM instruction timings, zero wait states; low / nominal / high bracket the pipeline refill (1/2/3), SDIV (2/7/12) and load pipelining",
            "cycles_per_pixel": per_pixel,
            "stereo_fps_at_168_mhz": fps,
            "cycles_per_instruction_edge_scan": cpi_scan,
            "cycles_per_instruction_rest": cpi_rest,
            "worst_row_pair_cycles": worst,
        })
    });
    let report = serde_json::json!({
        "board": "mps2-an386 (QEMU, Cortex-M4F)",
        "scene": scene,
        "preset": preset,
        "set": sets.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>(),
        "frames": frames,
        "width": w,
        "height": h,
        "counter": "CMSDK APB timer 0 at 25 MHz under -icount shift=0 (40 instructions per tick)",
        "calibration_instructions_per_tick": measured_ipt,
        "instructions_per_pixel": per_px(rows_instr + finish_instr),
        "instructions_per_pixel_rows": per_px(rows_instr),
        "instructions_per_pixel_finish": per_px(finish_instr),
        "instructions_per_pixel_edge_scan": per_px(scan_instr),
        "instructions_per_pixel_linking": per_px(rows_instr - scan_instr),
        "edge_points": edge_points,
        "edge_points_per_pixel": edge_points / (2.0 * pixels_per_camera),
        "instructions_per_edge_point_linking": if edge_points > 0.0 { (rows_instr - scan_instr) / edge_points } else { f64::NAN },
        "instructions_per_frame": (rows_instr + finish_instr) / frames,
        "instructions_worst_row_pair": worst_row_instr,
        "flash_bytes": sizes.flash,
        "static_ram_bytes": static_ram,
        "data_bytes": sizes.data,
        "bss_bytes": sizes.bss,
        "stack_bytes_used": stack,
        "heap_bytes": 0,
        "mixtures": mixtures,
        "hypotheses": hypotheses,
        "mixture_wire_bytes": wire_bytes,
        "bytes_per_hypothesis": if hypotheses > 0.0 { wire_bytes / hypotheses } else { f64::NAN },
        "bytes_per_mixture": if mixtures > 0.0 { wire_bytes / mixtures } else { f64::NAN },
        "mixture_digest": digest_field,
        "estimated_cortex_m4_cycles": cycles,
        "board_fields": kv,
        "targets": {
            "instructions_per_pixel_max": 8,
            "static_ram_bytes_max": 32768,
        },
    });
    Ok(report)
}

/// Print one report: as JSON, or as the summary lines.
fn print_report(report: &serde_json::Value, json: bool) -> Result<(), String> {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(report).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    let f = |k: &str| report[k].as_f64().unwrap_or(f64::NAN);
    println!(
        "firmware on mps2-an386: {:.2} instructions/pixel/camera (rows {:.2} = edge scan {:.2} + linking {:.2}; finish {:.2}); flash {} B; static RAM {} B; {:.1} bytes/hypothesis ({:.0} mixtures, {:.0} hypotheses)",
        f("instructions_per_pixel"),
        f("instructions_per_pixel_rows"),
        f("instructions_per_pixel_edge_scan"),
        f("instructions_per_pixel_linking"),
        f("instructions_per_pixel_finish"),
        report["flash_bytes"],
        report["static_ram_bytes"],
        f("bytes_per_hypothesis"),
        f("mixtures"),
        f("hypotheses")
    );
    let c = &report["estimated_cortex_m4_cycles"];
    if !c.is_null() {
        let v = |k: &str, i: usize| c[k][i].as_f64().unwrap_or(f64::NAN);
        println!(
            "estimated Cortex-M4 cycles/pixel/camera {:.1} (range {:.1}-{:.1}; CPI edge scan {:.2}, rest {:.2}): {:.0} stereo fps at 168 MHz (range {:.0}-{:.0}), zero wait states; worst row pair {:.0} cycles",
            v("cycles_per_pixel", 1),
            v("cycles_per_pixel", 0),
            v("cycles_per_pixel", 2),
            v("cycles_per_instruction_edge_scan", 1),
            v("cycles_per_instruction_rest", 1),
            v("stereo_fps_at_168_mhz", 1),
            v("stereo_fps_at_168_mhz", 2),
            v("stereo_fps_at_168_mhz", 0),
            v("worst_row_pair_cycles", 1),
        );
    }
    if let Some(d) = report["mixture_digest"].as_str() {
        println!("mixture digest {d} (FNV-1a of the mixture frames; the instruction counts above include hashing them)");
    }
    Ok(())
}

/// `--all`: every scene under every preset, each run twice (the counts,
/// then the mixture digest, whose hashing would inflate `finish`); a
/// Markdown table, or a JSON array with `--json`. `--set` applies to all.
fn run_all(o: &Options, elf: &std::path::Path) -> Result<(), String> {
    let mut rows = Vec::new();
    for preset in PRESETS {
        for scene in ALL_SCENES {
            let counts = measure(elf, scene, preset, &o.sets, false, false)?;
            let digested = measure(elf, scene, preset, &o.sets, true, false)?;
            rows.push(serde_json::json!({
                "preset": preset,
                "scene": scene,
                "instructions_per_pixel": counts["instructions_per_pixel"],
                "instructions_per_pixel_edge_scan": counts["instructions_per_pixel_edge_scan"],
                "instructions_per_pixel_linking": counts["instructions_per_pixel_linking"],
                "instructions_per_pixel_finish": counts["instructions_per_pixel_finish"],
                "mixtures": counts["mixtures"],
                "hypotheses": counts["hypotheses"],
                "static_ram_bytes": counts["static_ram_bytes"],
                "flash_bytes": counts["flash_bytes"],
                "stack_bytes_used": counts["stack_bytes_used"],
                "mixture_digest": digested["mixture_digest"],
            }));
        }
    }
    if o.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!("| preset | scene | instructions per pixel per camera = scan + linking + finish | mixtures / hypotheses | stack B | digest |");
    println!("|---|---|---|---|---|---|");
    for r in &rows {
        let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "| `{}` | {} | {:.2} = {:.2} + {:.2} + {:.2} | {:.0} / {:.0} | {:.0} | `{}` |",
            r["preset"].as_str().unwrap_or("?"),
            r["scene"].as_str().unwrap_or("?"),
            f("instructions_per_pixel"),
            f("instructions_per_pixel_edge_scan"),
            f("instructions_per_pixel_linking"),
            f("instructions_per_pixel_finish"),
            f("mixtures"),
            f("hypotheses"),
            f("stack_bytes_used"),
            r["mixture_digest"].as_str().unwrap_or("?"),
        );
    }
    if let Some(r) = rows.first() {
        println!(
            "static RAM {} B, flash {} B",
            r["static_ram_bytes"], r["flash_bytes"]
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_line_is_found_and_parsed() {
        let out = "glance: hello\nglance-bench frames=1 width=320 rows_ticks=17\n";
        let kv = parse_bench_line(out).expect("parsed");
        assert_eq!(field(&kv, "rows_ticks").ok(), Some(17.0));
        assert!(field(&kv, "missing").is_err());
        assert!(parse_bench_line("nothing here").is_err());
        assert!(parse_bench_line("glance-bench error: no rows").is_err());
    }
}

//! The firmware's Cortex-M4 code paths against the host-native core.
//!
//! The board's linker walk, edge scan and parts of the fit and the encoder
//! have Cortex-M4-only code (inline assembly, FPU instructions) that host
//! tests cannot run. Here the mps2-an386 board runs its `bench` mode under
//! QEMU on frames built to reach their corner cases (chain and segment
//! capacity overflows, gaps, slanted and broken chains, chains that cross,
//! adjacent edges of opposite polarity, blank rows, saturated pixels) and
//! on a real pair, under several threshold sets, and prints an FNV-1a
//! digest of every mixture frame it produced; the host-native core (the
//! portable code) must produce the same bytes and counters.
//!
//! Needs the board ELF (built by `cargo xtask test` before the tests) and
//! `qemu-system-arm`; without them the test records itself as skipped in
//! `GLANCE_SKIP_LOG` and returns. Without the stereo data it runs the
//! synthetic frames only and records the real pair as skipped.

use std::collections::BTreeMap;
use std::time::Duration;

use glance_firmware::testkit::SplitMix64;
use glance_firmware::{wire::FrameSink, Config, Qvga};
use glance_protocol::FrameEncoder;
use glance_tests::qemu::{self, Grey, H, W};

const TEST: &str = "qemu_bench_mixtures_equal_host_native_under_many_thresholds";

/// FNV-1a, 32 bits, as the board's `digest` word (`bench.rs`).
#[derive(Default)]
struct FnvWriter {
    hash: Option<u32>,
    bytes: usize,
}

impl embedded_io::ErrorType for FnvWriter {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for FnvWriter {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        let mut h = self.hash.unwrap_or(0x811c_9dc5);
        for &b in buf {
            h = (h ^ u32::from(b)).wrapping_mul(0x0100_0193);
        }
        self.hash = Some(h);
        self.bytes += buf.len();
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// What the board's bench line reports that the host-native run can
/// reproduce.
#[derive(Debug, PartialEq, Eq)]
struct Outcome {
    digest: u32,
    wire_bytes: usize,
    mixtures: u32,
    unmatched: u32,
    overflows: u32,
    segments_left: u32,
    segments_right: u32,
}

/// The host-native core over `frames`, as the board's bench runs it: frame
/// `k` opened with `begin(k)`, every row pushed, `finish` into a
/// `FrameSink` over one writer and one encoder.
fn host_native(config: Config, frames: &[(Grey, Grey)]) -> Outcome {
    let mut core = Box::new(Qvga::new(config));
    let mut out = FnvWriter::default();
    let mut enc = FrameEncoder::new();
    let (mut mixtures, mut unmatched, mut overflows, mut seg_l, mut seg_r) = (0, 0, 0, 0, 0);
    for (k, (left, right)) in frames.iter().enumerate() {
        core.begin(k as u32);
        for v in 0..H {
            core.push_rows(
                left.row(v).unwrap_or_default(),
                right.row(v).unwrap_or_default(),
            )
            .expect("rows of the board width");
        }
        let mut sink = FrameSink::new(&mut out, &mut enc);
        let summary = core.finish(&mut sink);
        mixtures += u32::from(sink.sent);
        unmatched += summary.counters.unmatched;
        overflows += summary.counters.overflows();
        seg_l += u32::from(summary.segments_left);
        seg_r += u32::from(summary.segments_right);
    }
    Outcome {
        digest: out.hash.unwrap_or(0x811c_9dc5),
        wire_bytes: out.bytes,
        mixtures,
        unmatched,
        overflows,
        segments_left: seg_l,
        segments_right: seg_r,
    }
}

/// The board's bench line as `key → value`.
fn bench_line(out: &str) -> Option<BTreeMap<String, String>> {
    let line = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("glance-bench "))?;
    Some(
        line.split_whitespace()
            .filter_map(|w| w.split_once('='))
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
    )
}

fn board_outcome(kv: &BTreeMap<String, String>) -> Outcome {
    let num = |k: &str| -> u64 {
        kv.get(k)
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("bench line lacks {k}: {kv:?}"))
    };
    let digest = kv
        .get("mixture_digest")
        .and_then(|d| u32::from_str_radix(d.trim_start_matches("0x"), 16).ok())
        .unwrap_or_else(|| panic!("bench line lacks mixture_digest: {kv:?}"));
    Outcome {
        digest,
        wire_bytes: num("mixture_wire_bytes") as usize,
        mixtures: num("mixtures") as u32,
        unmatched: num("unmatched") as u32,
        overflows: num("overflows") as u32,
        segments_left: num("segments_left") as u32,
        segments_right: num("segments_right") as u32,
    }
}

fn frame(f: impl Fn(usize, usize) -> u8) -> Grey {
    Grey {
        width: W,
        height: H,
        data: (0..H)
            .flat_map(|v| (0..W).map(move |u| (v, u)))
            .map(|(v, u)| f(v, u))
            .collect(),
    }
}

/// Noise in `-a..=a` from a seeded generator, per pixel.
fn noise(seed: u64, a: i32) -> impl Fn(usize, usize) -> i32 {
    move |v, u| {
        let mut r = SplitMix64::new(seed ^ ((v as u64) << 32 | u as u64));
        (r.next_u64() % (2 * a as u64 + 1)) as i32 - a
    }
}

fn clamp(x: i32) -> u8 {
    x.clamp(0, 255) as u8
}

/// Frames built to reach the linker's and the matcher's corner cases.
fn synthetic_frames() -> Vec<(Grey, Grey)> {
    let mut out = Vec::new();
    // 1. Bars of several widths and contrasts at disparities 3..40 px, with
    //    noise: long chains, matches, ambiguous repeats.
    let bars = |d: f32, seed: u64| {
        let n = noise(seed, 3);
        frame(move |v, u| {
            let x = u as f32 + d * (v as f32 / H as f32 + 0.5);
            let k = (x / 13.0) as i32;
            let level = if k % 3 == 0 { 60 + 40 * (k % 4) } else { 150 };
            clamp(level + n(v, u))
        })
    };
    out.push((bars(0.0, 1), bars(-20.0, 2)));
    // 2. Uniform random bytes: an edge point every few pixels, so chains
    //    and segments overflow their capacities.
    let rnd = |seed: u64| {
        frame(move |v, u| {
            let mut r = SplitMix64::new(seed ^ ((v as u64) << 32 | u as u64));
            r.next_u64() as u8
        })
    };
    out.push((rnd(3), rnd(4)));
    // 3. Slanted edges (0.02..0.6 px per row) with rows blanked in runs of
    //    1..4 (gaps to bridge or not), polarities alternating.
    let slanted = |shift: f32, seed: u64| {
        let n = noise(seed, 2);
        frame(move |v, u| {
            if v % 11 < (v / 11) % 5 {
                return 128;
            }
            let mut level = 90;
            for j in 0..12 {
                let slope = 0.02 + 0.05 * j as f32;
                let x0 = 10.0 + 25.0 * j as f32 + shift + slope * v as f32;
                if (u as f32) > x0 {
                    level = if j % 2 == 0 { 170 } else { 90 };
                }
            }
            clamp(level + n(v, u))
        })
    };
    out.push((slanted(0.0, 5), slanted(-7.5, 6)));
    // 4. Mostly blank rows, a band of one- and two-pixel saturated stripes
    //    (adjacent edges of opposite polarity: degenerate windows) and a
    //    few steps at the rows' very ends.
    let stripes = |shift: usize| {
        frame(move |v, u| {
            if !(60..180).contains(&v) {
                return 128;
            }
            if u < 3 || u + 3 >= W {
                return if (u + v) % 2 == 0 { 0 } else { 255 };
            }
            let x = u + shift;
            if (x / 3) % 4 == 0 || x % 7 == 0 {
                255
            } else {
                0
            }
        })
    };
    out.push((stripes(0), stripes(5)));
    // 5. Vertical rising edges present in even rows only (a ramp too
    //    gentle for an edge point in odd rows, so their chains are carried
    //    over the odd rows with their old keys), each crossed back and
    //    forth by a falling edge (±0.6 px per row), the first pair near
    //    the rows' start: carried entries whose new keys come out of the
    //    list's order and are inserted before others (the board's walk
    //    moves the entries itself), down to the list's start.
    let crossing = |shift: f32, seed: u64| {
        let n = noise(seed, 2);
        frame(move |v, u| {
            let x = u as f32;
            let mut level = 120;
            for j in 0..8 {
                let c = 8.0 + 40.0 * j as f32 + shift;
                let t = ((v + 7 * j) % 40) as f32 / 40.0;
                let tri = if t < 0.5 {
                    4.0 * t - 1.0
                } else {
                    3.0 - 4.0 * t
                };
                if v % 2 == 0 {
                    level += if x > c { 70 } else { 0 };
                } else {
                    level += (70.0 * ((x - c + 8.0) / 16.0).clamp(0.0, 1.0)) as i32;
                }
                if x > c + 6.0 * tri {
                    level -= 70;
                }
            }
            clamp(level + n(v, u))
        })
    };
    out.push((crossing(0.0, 7), crossing(-5.0, 8)));
    // 6. A uniform frame (no edge point at all).
    out.push((frame(|_, _| 77), frame(|_, _| 77)));
    out
}

#[test]
fn qemu_bench_mixtures_equal_host_native_under_many_thresholds() {
    let Some(elf) = qemu::board_elf() else {
        qemu::skip(TEST, "board ELF not built (run `cargo xtask test`)");
        return;
    };
    if !qemu::have_qemu() {
        qemu::skip(TEST, "qemu-system-arm not installed");
        return;
    }
    let mut frames = synthetic_frames();
    match qemu::stereo_pair_320x240("tsukuba") {
        Ok(pair) => frames.push(pair),
        Err(e) => qemu::skip(
            &format!("{TEST} (real pair only)"),
            &format!("stereo data: {e}"),
        ),
    }
    let dir = std::env::temp_dir().join(format!("glance-qemu-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let rows = dir.join("frames.rows");
    qemu::write_frames_file(&rows, &frames).expect("write the row file");

    let cases: &[(&str, &[(&str, f64)])] = &[
        ("spec", &[]),
        ("real-camera", &[]),
        ("real-camera-board", &[]),
        ("spec", &[("gap", 0.0)]),
        ("spec", &[("gap", 5.0), ("link_tol", 2.5)]),
        ("spec", &[("t_g", 4.0), ("n_min", 3.0)]),
        ("spec", &[("link_tol", 0.0), ("c_max", 0.6), ("r_max", 2.0)]),
        (
            "real-camera-board",
            &[("t_g", 40.0), ("gap_right", 4.0), ("n_min_right", 4.0)],
        ),
    ];
    let mut mixtures_seen = 0;
    for (preset, sets) in cases {
        let mut config = match *preset {
            "spec" => Config::DEFAULT,
            "real-camera" => Config::REAL_CAMERA,
            _ => Config::REAL_CAMERA_BOARD,
        };
        let mut words = vec![
            "bench".to_string(),
            format!("rows={}", rows.display()),
            format!("preset={preset}"),
            "digest".to_string(),
        ];
        for (name, value) in sets.iter() {
            config
                .thresholds
                .set(name, *value)
                .expect("a valid threshold");
            words.push(format!("th.{name}={:#x}", value.to_bits()));
        }
        let (status, out) =
            qemu::run_to_exit(&elf, &words, Duration::from_secs(120)).expect("QEMU runs");
        assert!(
            status.success(),
            "{preset} {sets:?}: the board failed:\n{out}"
        );
        let kv = bench_line(&out).unwrap_or_else(|| panic!("no bench line:\n{out}"));
        assert_eq!(
            kv.get("scan_check_mismatches").map(String::as_str),
            Some("0"),
            "{preset} {sets:?}: the board's scan differs from EdgeScanner"
        );
        let board = board_outcome(&kv);
        let host = host_native(config, &frames);
        assert_eq!(
            board, host,
            "{preset} {sets:?}: board and host-native differ"
        );
        mixtures_seen += host.mixtures;
    }
    // The frames do produce output (a digest of nothing would be equal too).
    assert!(mixtures_seen > 100, "only {mixtures_seen} mixtures in all");
    let _ = std::fs::remove_dir_all(&dir);
}

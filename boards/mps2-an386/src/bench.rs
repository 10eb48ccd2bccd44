//! Benchmark mode (`bench` on the command line): every frame of the row
//! file through the firmware core, timed with CMSDK timer 0.
//!
//! Timed: each `push_rows` call, and `finish` with a sink that converts and
//! frames every mixture into a buffer exactly as the link does (bytes are
//! counted, not sent: the UART's speed is not the core's cost). Not timed:
//! reading the rows from the host file. Timed separately, for the
//! breakdown: the edge scan alone (`edge::scan_row` over both rows, the
//! first stage of `push_rows`), so linking = `rows_ticks − scan_ticks`.
//! Not timed either: a self-check of this target's edge scan (the
//! Cortex-M4F DSP path of `edge::scan_row`) against the plain reference
//! `EdgeScanner`, on every row of the first frame and on synthetic rows, at
//! several thresholds (`scan_check_rows`, `scan_check_mismatches`); the
//! `nocheck` word skips it (both then read 0), so that an instruction
//! trace of the run (`cargo xtask bench firmware --profile`) is the
//! pipeline's. The
//! output is one line on semihosting stdout that `cargo xtask bench
//! firmware` parses:
//!
//! `glance-bench frames=.. width=.. height=.. calib_iterations=.. calib_ticks=..
//! rows_ticks=.. worst_row_ticks=.. worst_row=.. finish_ticks=.. scan_ticks=.. edge_points=.. segments_left=.. segments_right=.. mixtures=..
//! hypotheses=.. mixture_wire_bytes=.. overflows=.. stack_bytes_used=.. scan_check_rows=.. scan_check_mismatches=..`
//! and, with the `digest` word, ` mixture_digest=0x........` (FNV-1a of
//! every byte of every mixture frame, in order, over all frames).

use cortex_m_semihosting::hprintln;
use glance_firmware::{edge::scan_row, wire::FrameSink, EdgePoint, EdgeScanner, Qvga};
use glance_protocol::FrameEncoder;
use rand_xoshiro::rand_core::{Rng as _, SeedableRng as _};
use rand_xoshiro::SplitMix64;

use crate::rows::RowSource;
use crate::timer::Ticks;
use crate::WIDTH;

/// Iterations of the calibration loop (2 instructions each).
const CALIB_ITERATIONS: u32 = 1_000_000;

/// Time `CALIB_ITERATIONS` iterations of `subs r0, #1; bne 1b`. Not
/// inlined, so that a profile can tell the loop from the pipeline.
#[inline(never)]
fn calibrate(ticks: &Ticks) -> u32 {
    let t0 = ticks.now();
    // SAFETY: a register-only countdown loop.
    unsafe {
        core::arch::asm!(
            "2:",
            "subs {n}, #1",
            "bne 2b",
            n = inout(reg) CALIB_ITERATIONS => _,
            options(nomem, nostack),
        );
    }
    ticks.now().wrapping_sub(t0)
}

/// An `embedded_io::Write` that counts bytes and drops them; with
/// `digest` set it also folds every byte into a 32-bit FNV-1a hash (the
/// `digest` word: an identity check of the output between builds, which
/// costs a few instructions per byte inside the timed `finish`).
#[derive(Default)]
struct CountingWriter {
    bytes: u32,
    digest: Option<u32>,
}

/// FNV-1a's 32-bit offset basis and prime.
const FNV_BASIS: u32 = 0x811c_9dc5;
const FNV_PRIME: u32 = 0x0100_0193;

impl embedded_io::ErrorType for CountingWriter {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for CountingWriter {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        self.bytes = self.bytes.saturating_add(buf.len() as u32);
        if let Some(h) = self.digest.as_mut() {
            for &b in buf {
                *h = (*h ^ u32::from(b)).wrapping_mul(FNV_PRIME);
            }
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// Thresholds of the scan self-check (besides the configured one).
const CHECK_T_G: [u8; 9] = [1, 2, 3, 8, 15, 16, 17, 40, 255];

/// Whether `scan_row(row, t_g)` yields exactly the reference
/// `EdgeScanner`'s points (`scratch` is the output buffer).
fn scan_matches(row: &[u8; WIDTH], t_g: u8, scratch: &mut [EdgePoint; WIDTH]) -> bool {
    let (n, dropped) = scan_row(row, t_g, scratch);
    let mut reference = EdgeScanner::new(row, t_g);
    let same = scratch
        .get(..n)
        .is_some_and(|got| got.iter().all(|e| reference.next() == Some(*e)));
    same && dropped == 0 && reference.next().is_none()
}

/// Synthetic rows for the self-check: random bytes, noisy steps,
/// saturated 0/255 and nearly flat rows (as the firmware's host test),
/// from a splitmix64 sequence (`rand_xoshiro`, the project's one PRNG).
fn synthetic_row(case: u32, rng: &mut SplitMix64, row: &mut [u8; WIDTH]) {
    let mut next = || rng.next_u64();
    let mut level = (next() % 256) as i32;
    for p in row.iter_mut() {
        let r = next();
        *p = match case % 4 {
            0 => r as u8,
            1 => {
                if r % 20 == 0 {
                    level = ((r >> 8) % 256) as i32;
                }
                (level + ((r >> 16) % 7) as i32 - 3).clamp(0, 255) as u8
            }
            2 => {
                if r & 1 == 0 {
                    0
                } else {
                    255
                }
            }
            _ => 100 + (r % 5) as u8,
        };
    }
}

/// The scan self-check: every row of the file's first frame (the row
/// source wraps to it after the last frame) at [`CHECK_T_G`] and the
/// configured `t_g`, then 400 synthetic rows at [`CHECK_T_G`]. Returns the
/// rows checked and those whose edge points differ from `EdgeScanner`'s;
/// `None` on a row-file error.
#[inline(never)]
fn self_check(rows: &mut RowSource<WIDTH>, t_g: u8) -> Option<(u32, u32)> {
    let mut left = [0u8; WIDTH];
    let mut right = [0u8; WIDTH];
    let mut scratch = [EdgePoint::EMPTY; WIDTH];
    let (mut checked, mut bad) = (0u32, 0u32);
    while rows.start_frame().ok()? != 0 {}
    while rows.next_row(&mut left, &mut right).ok()?.is_some() {
        for row in [&left, &right] {
            for t in CHECK_T_G.into_iter().chain([t_g]) {
                checked += 1;
                bad += u32::from(!scan_matches(row, t, &mut scratch));
            }
        }
    }
    let mut rng = SplitMix64::seed_from_u64(77);
    for case in 0..400u32 {
        synthetic_row(case, &mut rng, &mut left);
        for t in CHECK_T_G {
            checked += 1;
            bad += u32::from(!scan_matches(&left, t, &mut scratch));
        }
    }
    Some((checked, bad))
}

/// Run the benchmark; prints the result line. False on a row-file error.
pub fn run(
    core: &mut Qvga,
    mut rows: RowSource<WIDTH>,
    ticks: &Ticks,
    digest: bool,
    check: bool,
) -> bool {
    // Paint again below this frame: the mark is the stack the pipeline
    // needs below its caller, whatever the compiler inlines into `main`
    // (this frame holds the bench's own row and edge buffers).
    crate::stack::paint();
    let calib_ticks = calibrate(ticks);
    let mut left = [0u8; WIDTH];
    let mut right = [0u8; WIDTH];
    let (mut rows_ticks, mut finish_ticks, mut scan_ticks) = (0u64, 0u64, 0u64);
    // The longest single `push_rows` (a line-locked camera's budget).
    let (mut worst_row_ticks, mut worst_row) = (0u32, 0u16);
    let mut edges = 0u32;
    let mut scratch = [EdgePoint::EMPTY; WIDTH];
    let (mut seg_l, mut seg_r, mut overflows) = (0u32, 0u32, 0u32);
    let mut writer = CountingWriter {
        bytes: 0,
        digest: digest.then_some(FNV_BASIS),
    };
    let mut enc = FrameEncoder::new();
    let (mut mixtures, mut hypotheses, mut unmatched) = (0u32, 0u32, 0u32);
    let frames = rows.frames();
    for _ in 0..frames {
        let k = match rows.start_frame() {
            Ok(k) => k,
            Err(e) => {
                defmt::error!("bench: {}", e);
                hprintln!("glance-bench error: row file: {:?}", e);
                return false;
            }
        };
        core.begin(k);
        loop {
            let v = match rows.next_row(&mut left, &mut right) {
                Ok(Some(v)) => v,
                Ok(None) => break,
                Err(e) => {
                    hprintln!("glance-bench error: row file: {:?}", e);
                    return false;
                }
            };
            // The edge scan alone (`scan_row`, the first stage of
            // `push_rows`, on both rows), to split the row cost into
            // scanning and linking.
            let t_g = core.config().thresholds.t_g;
            let t0 = ticks.now();
            let (nl, _) = scan_row(&left, t_g, &mut scratch);
            let (nr, _) = scan_row(&right, t_g, &mut scratch);
            scan_ticks += u64::from(ticks.now().wrapping_sub(t0));
            edges += (nl + nr) as u32;
            let t0 = ticks.now();
            let r = core.push_rows(&left, &right);
            let dt = ticks.now().wrapping_sub(t0);
            rows_ticks += u64::from(dt);
            if dt > worst_row_ticks {
                (worst_row_ticks, worst_row) = (dt, v);
            }
            if r.is_err() {
                hprintln!("glance-bench error: row refused");
                return false;
            }
        }
        let mut sink = FrameSink::new(&mut writer, &mut enc);
        let t0 = ticks.now();
        let summary = core.finish(&mut sink);
        finish_ticks += u64::from(ticks.now().wrapping_sub(t0));
        mixtures += u32::from(sink.sent);
        // Hypotheses on the wire: those of the sent mixtures (a mixture
        // without hypotheses is not sent; unencodable ones are dropped).
        hypotheses += summary.hypotheses.saturating_sub(sink.unencodable);
        unmatched += summary.counters.unmatched;
        seg_l += u32::from(summary.segments_left);
        seg_r += u32::from(summary.segments_right);
        overflows += summary.counters.overflows();
        defmt::info!(
            "bench frame {=u32}: {=u16} left / {=u16} right segments, {=u16} mixtures",
            k,
            summary.segments_left,
            summary.segments_right,
            summary.mixtures
        );
    }
    // The self-check after the pipeline's stack mark (its buffers are
    // not the pipeline's).
    let stack_used = crate::stack::used();
    let t_g = core.config().thresholds.t_g;
    let (check_rows, check_bad) = if check {
        let Some(counts) = self_check(&mut rows, t_g) else {
            hprintln!("glance-bench error: row file (self-check)");
            return false;
        };
        counts
    } else {
        (0, 0)
    };
    hprintln!(
        "glance-bench frames={} width={} height={} calib_iterations={} calib_ticks={} rows_ticks={} worst_row_ticks={} worst_row={} finish_ticks={} scan_ticks={} edge_points={} segments_left={} segments_right={} mixtures={} hypotheses={} mixture_wire_bytes={} unmatched={} overflows={} stack_bytes_used={} scan_check_rows={} scan_check_mismatches={}{}",
        frames,
        WIDTH,
        rows.height(),
        CALIB_ITERATIONS,
        calib_ticks,
        rows_ticks,
        worst_row_ticks,
        worst_row,
        finish_ticks,
        scan_ticks,
        edges,
        seg_l,
        seg_r,
        mixtures,
        hypotheses,
        writer.bytes,
        unmatched,
        overflows,
        stack_used,
        check_rows,
        check_bad,
        Digest(writer.digest)
    );
    true
}

/// The bench line's optional ` mixture_digest=0x........` field.
struct Digest(Option<u32>);

impl core::fmt::Display for Digest {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.0 {
            Some(h) => write!(f, " mixture_digest={h:#010x}"),
            None => Ok(()),
        }
    }
}

//! glance firmware core: vertical line segments from streamed stereo rows,
//! their quantization-error covariance, and stereo mixtures (model.md §2–§3).
//!
//! `no_std`, no heap, no `alloc`, and no panics on any input: every
//! capacity is a const generic, every overflow is counted. `unsafe` only
//! around SIMD instructions (the Cortex-M4F's DSP instructions and the
//! x86-64 SSE2 edge scan) and the Cortex-M4F's assembly row walk of the
//! linker.
//!
//! # Data flow
//!
//! ```text
//!  left row ──► EdgeScanner ──► Linker (chains → Segments) ─┐
//!  right row ─► EdgeScanner ──► Linker (chains → Segments) ─┴► match_segment ──► Mixture ──► MixtureSink
//! ```
//!
//! 1. [`edge`]: `g(u) = I(u+1) − I(u−1)`, edge point = local maximum of `|g|`
//!    with `|g| >= T_g`, sub-pixel column from a four-sample centroid (1/256
//!    px fixed point; why not the parabola: see [`EdgeScanner`]), polarity,
//!    contrast. No vertical smoothing (it would correlate the errors of
//!    neighbouring rows, which the per-row error model assumes independent).
//! 2. [`segment`]: an edge point continues the active chain of the same
//!    polarity whose last point is within ±1 px (nearest wins), bridging
//!    gaps of up to `G` rows; exact integer running sums
//!    `n, Σv, Σu, Σv², Σuv, Σu²`; a finished chain is fitted,
//!    `u = a + c (v − v̄)`, and accepted if `n >= N_min`, `|c| <= c_max`,
//!    RMS residual `<= r_max`.
//! 3. [`matching`]: candidates, scores, top `K`, triangulation and the
//!    linearised covariance, in the camera frame (`X` right, `Z` forward,
//!    metres).
//!
//! # Quantization-error model
//!
//! Each edge point's column has variance `σ² = max(σ_e², s²)` px², where
//! `σ_e² =` [`edge::SIGMA_E2`] (3.0e-5 px², the detector's error on
//! noise-free 8-bit edges, measured by
//! `edge::tests::sigma_e2_measured_on_synthetic_edges`) and `s²` is the
//! residual variance of the segment's own fit (pixel noise). A segment's
//! column at row `v_m` has variance `σ² (1/n + (v_m − v̄)²/S_vv)`; the
//! overlap approximation is described in [`matching`].
//!
//! # Real cameras: [`Thresholds::REAL_CAMERA`]
//!
//! [`Config::DEFAULT`] is model.md §2–§3 as written, and the synthetic tests use
//! it. On real pairs a straight edge breaks into chains that differ between
//! the views, so [`Thresholds::REAL_CAMERA`] (used by `glance eval stereo`)
//! keeps the left segments (the observations) as they are and loosens only
//! what makes a right segment a *candidate*: right chains accepted from 5
//! points, 2 px RMS residual and slope 0.3 px/row
//! ([`Thresholds::for_right`]); the overlap gated against the shorter
//! segment (`rho_shorter`, so every right piece is offered); collinear
//! pieces within 1 px of disparity merged into one hypothesis (`merge_d`,
//! scores added); `Δc_max` 0.2 px/row; score scales `σ_c` 0.1 px/row and
//! `σ_k` 0.35 (a short real segment's slope is noisy); an intensity term
//! on the mean grey level 2–5 px beside the edge (`sigma_i` 8 on the side
//! that agrees better, `sigma_i_far` 16 on the other; [`EdgePoint::sides`]);
//! a uniqueness term (`uniqueness` 1, [`matching::match_segment_unique`]);
//! and a correlated variance per match in the error model (`corr_var`
//! 0.0834 px², calibrated on motorcycle). Per pixel only the side
//! intensities of each edge point are added; the rest is per finished
//! chain or per candidate pair. Recall and top-1 error of both presets on
//! the Middlebury pairs are in `docs/measurements.md` (command
//! `cargo run --release -- eval stereo ../shared/data/stereo --preset
//! spec|real-camera`). The wider linking window (`link_tol` 1.5 px) is
//! available but measured worse (chains absorb neighbouring texture and
//! fail the residual test), so it stays at the contract's ±1 px.
//!
//! # API (what boards, the simulator and the evaluation call)
//!
//! - [`Config`] `{ rig: `[`Rig`]`, thresholds: `[`Thresholds`]` }`, with
//!   [`Config::DEFAULT`] for the default rig; [`Config::apply`] takes the
//!   host's `Configure` (`glance_protocol::Configuration`: every
//!   threshold — the contract's and the matching settings beyond it, so either
//!   preset, [`Config::DEFAULT`] or [`Config::REAL_CAMERA`] — and the rig,
//!   σ_e² included), all or nothing, and names the first bad field
//!   ([`wire::BadConfig`]).
//! - [`StereoCore<W, C, S, P = 0>`](StereoCore): `W`-pixel rows, `C` active
//!   chains (and edge points per row), `S` segments per camera, and `P`
//!   slots of [`matching::CandidateCache`] (the uniqueness pass's
//!   candidates, so that the matching pass does not test the pairs again;
//!   the same mixtures with any `P`). [`Qvga`] for the boards (320 px,
//!   96/96, no cache), [`Wide<W>`](Wide) for full-width host tools
//!   (512/512, box it). [`StereoCore::new`] is `const` (put it in a
//!   `static`); [`StereoCore::begin`] resets in place.
//! - Per frame: [`begin(frame_id)`](StereoCore::begin), then
//!   [`push_rows(left, right)`](StereoCore::push_rows) top to bottom
//!   (wrong length → [`RowError`], counted), then
//!   [`finish(&mut sink)`](StereoCore::finish) → [`Summary`] (with
//!   [`Counters`]); `sink` is any [`MixtureSink`] and receives one
//!   [`Mixture`] per left segment (hypotheses may be empty = unmatched).
//! - [`Mixture`] `{ index, geometry: `[`SegmentGeometry`]`, hypotheses:
//!   heapless::Vec<`[`Hypothesis`]`, 4>, candidates }`; [`Hypothesis`]
//!   `{ weight, mean: [X, Z], cov: [[..]], image: `[`ImageMatch`]` }`
//!   (camera frame, metres; `image` has `u_left`, `u_right`, `v_m` and
//!   their variances, for disparity-level evaluation).
//! - The link: [`wire::FrameSink`] (a [`MixtureSink`] over any
//!   `embedded_io::Write`, skips unmatched mixtures), [`wire::send`],
//!   [`StereoCore::hello`], [`StereoCore::capacities`],
//!   [`Config::rig_params`], [`Mixture::to_wire`],
//!   [`Summary::wire_counters`], [`wire::FrameSink::observation_end`].
//! - Tests and tools: feature `testkit` (module `testkit`: `SplitMix64`,
//!   `step_row`, `vertical_segment`, `Scene` of `Bar`s with exact
//!   `TrueEdge`s).
//!
//! # Memory and speed
//!
//! Static memory (test `tests::static_memory_of_qvga_fits_64_kib`):
//! [`Qvga`] holds two linkers of 128 chains and 256 segments, a 128-entry
//! edge buffer, 256 uniqueness scores, the neighbourhood support's tables
//! and the 256-slot column index of the right segments, under 64 KiB (the
//! STM32F446 has 128 KiB); one
//! [`Mixture`] on the stack is 280 bytes; [`wire::send`] uses a 256-byte
//! frame buffer on the stack. [`StereoCore::unconfigured`] is all zero
//! bytes, so a board's `static` of it sits in `.bss` (no flash image).
//!
//! Cost on a Cortex-M4 (QEMU `mps2-an386`, `-icount shift=0`, `cargo
//! xtask bench firmware`): a flat run costs under 3 instructions per pixel
//! (the exact `UQSUB8` test of several columns per step in the edge scan);
//! a textured image spends its budget per edge point (the local-maximum
//! test, sub-pixel fit and side intensities in the scan, then linking),
//! and `finish` per segment pair. The current figures per scene and preset
//! are in `docs/measurements.md`.
//!
//! On a host the scan finds threshold crossings and local maxima sixteen
//! columns per step with code the compiler vectorises; `cargo xtask bench
//! core` compares the whole core with OpenCV's FastLineDetector.
//!
//! # Using it
//!
//! ```
//! use glance_firmware::{Config, Qvga, Mixture};
//!
//! let mut core = Qvga::new(Config::DEFAULT);
//! core.begin(7);
//! let row = [128u8; 320];
//! for _ in 0..240 {
//!     core.push_rows(&row, &row).unwrap();
//! }
//! let mut out: heapless::Vec<Mixture, 8> = heapless::Vec::new();
//! let summary = core.finish(&mut out);
//! assert_eq!(summary.frame_id, 7);
//! assert_eq!(summary.mixtures, 0); // a flat image has no segments
//! ```
#![no_std]
// No unwrap, expect or panic outside the tests: every failure is a value.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
// `unsafe` exists in the target-specific code under `arch` and in one call
// of it, each allowed there by name: the Cortex-M4F assembly
// (`arch/cortex_m4`: the DSP instruction wrappers and the edge scan's
// blocks in `edge/`, the linker's row walk in `link/`, on the linker's own
// arrays and bounds checked in the assembly), and `edge::scan`'s call of
// the x86-64 SSE2 scan in `arch/x86_64` (a `#[target_feature(enable =
// "sse2")]` function; SSE2 is part of the x86-64 baseline).
#![deny(unsafe_code)]
#![warn(missing_docs)]

#[cfg(test)]
extern crate std;

mod arch;
pub mod config;
pub mod core;
pub mod edge;
pub mod matching;
pub mod segment;
#[cfg(any(test, feature = "testkit"))]
pub mod testkit;
#[cfg(test)]
mod tests;
pub mod wire;

pub use crate::config::{Config, Rig, SetError, Thresholds};
pub use crate::core::{Counters, FnSink, MixtureSink, RowError, StereoCore, Summary};
pub use crate::edge::{EdgePoint, EdgeScanner, Polarity, SIGMA_E2, SUBPIXEL};
pub use crate::matching::{Hypothesis, ImageMatch, Mixture, SegmentGeometry};
pub use crate::segment::{LinkCounters, Segment, MAX_ROWS, MAX_WIDTH};

/// Largest number of hypotheses per mixture (the default `K`).
pub const MAX_HYPOTHESES: usize = 4;

/// Default active-chain capacity per camera for 320-pixel rows.
pub const QVGA_CHAINS: usize = 128;
/// Default segment capacity per camera for 320-pixel rows.
pub const QVGA_SEGMENTS: usize = 256;

/// The core for the default rig's 320-pixel rows (boards, simulator).
pub type Qvga = StereoCore<320, QVGA_CHAINS, QVGA_SEGMENTS>;

/// The core for `W`-pixel rows with capacities for large images (host
/// evaluation at the data's full width; about 150 KiB, box it).
pub type Wide<const W: usize> = StereoCore<W, 512, 512>;

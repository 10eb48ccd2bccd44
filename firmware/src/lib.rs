//! glance firmware core: vertical line segments from streamed stereo rows,
//! their quantization-error covariance, and stereo mixtures (SPEC §2–§3).
//!
//! `no_std`, no heap, no `alloc`, no `unsafe`, and no panics on any input:
//! every capacity is a const generic, every overflow is counted.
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
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(test)]
extern crate std;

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

pub use crate::config::{Config, Rig, Thresholds};
pub use crate::core::{Counters, FnSink, MixtureSink, RowError, StereoCore, Summary};
pub use crate::edge::{EdgePoint, EdgeScanner, Polarity, SIGMA_E2, SUBPIXEL};
pub use crate::matching::{Hypothesis, ImageMatch, Mixture, SegmentGeometry};
pub use crate::segment::{LinkCounters, Segment, MAX_ROWS, MAX_WIDTH};

/// Largest number of hypotheses per mixture (the default `K`).
pub const MAX_HYPOTHESES: usize = 4;

/// Default active-chain capacity per camera for 320-pixel rows.
pub const QVGA_CHAINS: usize = 96;
/// Default segment capacity per camera for 320-pixel rows.
pub const QVGA_SEGMENTS: usize = 96;

/// The core for the default rig's 320-pixel rows (boards, simulator).
pub type Qvga = StereoCore<320, QVGA_CHAINS, QVGA_SEGMENTS>;

/// The core for `W`-pixel rows with capacities for large images (host
/// evaluation at the data's full width; about 150 KiB, box it).
pub type Wide<const W: usize> = StereoCore<W, 512, 512>;

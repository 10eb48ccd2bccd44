//! Linking of edge points into vertical chains and the streaming
//! least-squares line fit that turns a finished chain into a [`Segment`]
//! (model.md §2.2–§2.4). One [`Linker`] per camera.
//!
//! Memory is fixed by the const generics: at most `C` active chains and `S`
//! stored segments per camera. An edge point that finds no free chain is
//! counted in [`LinkCounters::chain_overflow`]; an accepted segment that
//! finds no free slot in [`LinkCounters::segment_overflow`].
//!
//! Per row the linker does one merge pass over the row's edge points
//! (increasing column) and the active chains (kept sorted by their last
//! column), so the cost is `O(edges + chains)` per row. The list entries
//! also carry each chain's last row and polarity, so the walk decides
//! carry-or-finish and the window's candidates from the list alone. On the
//! Cortex-M4 the walk is one block of inline assembly (`walk_m4`: the
//! carry run, the window scan, adding a point, starting a chain,
//! finishing a short one and inserting a carried entry in order; it calls
//! the fit of a long one), with the chains' last columns in a side array
//! and the rest (capacity overflows) in Rust; it produces the same chains, segments and counters in the same
//! order as the portable walk. Sums are exact integers relative to the
//! chain's first point (columns in 1/[`SUBPIXEL`](crate::edge::SUBPIXEL) px); floating point is
//! used once per finished chain.

mod fit;
mod link;
#[cfg(test)]
mod tests;

#[cfg(glance_m4)]
pub(crate) use fit::Store;
pub use link::Linker;
#[cfg(glance_m4)]
pub(crate) use link::{insert_sorted, Entry, List};

use crate::edge::Polarity;

/// Largest number of rows per frame (and so per chain); rows beyond are
/// counted and ignored. Together with `W <= MAX_WIDTH` this bounds every
/// running sum so that no integer arithmetic can overflow.
pub const MAX_ROWS: usize = 4096;
/// Largest image width the core accepts (a compile-time check).
pub const MAX_WIDTH: usize = 4096;

/// A fitted vertical line segment of one image (model.md §2.3): `u(v) = a +
/// c (v − v̄)` over rows `v_top..=v_bot`. Columns and rows in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Segment {
    /// First row (inclusive).
    pub v_top: u16,
    /// Last row (inclusive).
    pub v_bot: u16,
    /// Number of edge points `n`.
    pub n: u16,
    /// Gradient polarity.
    pub polarity: Polarity,
    /// `a`: column of the fit at `v̄`, px.
    pub u_mean: f32,
    /// `v̄`: mean row of the edge points.
    pub v_mean: f32,
    /// `c`: slope, px per row.
    pub slope: f32,
    /// `S_vv = Σ (v − v̄)²`, rows².
    pub s_vv: f32,
    /// RMS residual of the fit, px.
    pub rms: f32,
    /// Mean contrast `|g|`, grey levels.
    pub contrast: f32,
    /// Mean intensity on each side of the edge, `[left, right]`, grey
    /// levels (see [`EdgePoint::sides`](crate::edge::EdgePoint::sides)).
    pub sides: [f32; 2],
    /// Per-edge variance used by the quantization-error model, px²:
    /// `max(σ_e², s²)` with `s² = RSS / (n − 2)` the residual variance of
    /// this fit (pixel noise shows up there; the floor `σ_e²` is the
    /// detector's quantization error).
    pub var_edge: f32,
}

impl Segment {
    /// Column of the fitted line at row `v`, px.
    pub fn u_at(&self, v: f32) -> f32 {
        self.u_mean + self.slope * (v - self.v_mean)
    }

    /// Variance of [`u_at`](Self::u_at), px² (model.md §2.4):
    /// `σ² (1/n + (v − v̄)² / S_vv)` with `σ² = var_edge`.
    pub fn var_at(&self, v: f32) -> f32 {
        let dv = v - self.v_mean;
        let n = if self.n == 0 { 1.0 } else { self.n as f32 };
        let svv = if self.s_vv > 0.0 { self.s_vv } else { 1.0 };
        self.var_edge * (1.0 / n + dv * dv / svv)
    }

    /// Rows covered, `v_bot − v_top + 1`.
    pub fn rows(&self) -> u16 {
        self.v_bot.saturating_sub(self.v_top).saturating_add(1)
    }
}

/// Counters of one camera's linker for the current frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LinkCounters {
    /// Edge points found.
    pub edges: u32,
    /// Edge points dropped because the row's edge buffer was full.
    pub edges_dropped: u32,
    /// Edge points dropped because all `C` chains were in use.
    pub chain_overflow: u32,
    /// Chains finished (accepted or not).
    pub chains: u32,
    /// Accepted segments dropped because all `S` slots were in use.
    pub segment_overflow: u32,
    /// Chains rejected as too short (`n < N_min`).
    pub rejected_short: u32,
    /// Chains rejected as too slanted (`|c| > c_max`).
    pub rejected_slanted: u32,
    /// Chains rejected for their fit residual (`> r_max`).
    pub rejected_residual: u32,
}

impl LinkCounters {
    /// All zero (`const`).
    pub const ZERO: LinkCounters = LinkCounters {
        edges: 0,
        edges_dropped: 0,
        chain_overflow: 0,
        chains: 0,
        segment_overflow: 0,
        rejected_short: 0,
        rejected_slanted: 0,
        rejected_residual: 0,
    };
}

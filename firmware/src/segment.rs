//! Linking of edge points into vertical chains and the streaming
//! least-squares line fit that turns a finished chain into a [`Segment`]
//! (SPEC §2.2–§2.4). One [`Linker`] per camera.
//!
//! Memory is fixed by the const generics: at most `C` active chains and `S`
//! stored segments per camera. An edge point that finds no free chain is
//! counted in [`LinkCounters::chain_overflow`]; an accepted segment that
//! finds no free slot in [`LinkCounters::segment_overflow`].
//!
//! Per row the linker does one merge pass over the row's edge points
//! (increasing column) and the active chains (kept sorted by their last
//! column), so the cost is `O(edges + chains)` per row. Sums are exact
//! integers relative to the chain's first point (columns in
//! 1/[`SUBPIXEL`] px); floating point is used once per finished chain.

use crate::config::Thresholds;
use crate::edge::{EdgePoint, Polarity, SUBPIXEL};

/// Largest number of rows per frame (and so per chain); rows beyond are
/// counted and ignored. Together with `W <= MAX_WIDTH` this bounds every
/// running sum so that no integer arithmetic can overflow.
pub const MAX_ROWS: usize = 4096;
/// Largest image width the core accepts (a compile-time check).
pub const MAX_WIDTH: usize = 4096;

/// An active chain: running sums of its edge points, relative to its first
/// point (`du` in 1/[`SUBPIXEL`] px, `dv` in rows).
#[derive(Clone, Copy, Debug)]
struct Chain {
    u_first: i32,
    u_last: i32,
    v_first: u16,
    v_last: u16,
    polarity: Polarity,
    n: u32,
    sv: u32,
    svv: u64,
    su: i64,
    suv: i64,
    suu: i64,
    sk: u32,
    /// Sums of the side intensities `[left, right]`, grey levels.
    si: [u32; 2],
}

impl Chain {
    const EMPTY: Chain = Chain {
        u_first: 0,
        u_last: 0,
        v_first: 0,
        v_last: 0,
        polarity: Polarity::Rising,
        n: 0,
        sv: 0,
        svv: 0,
        su: 0,
        suv: 0,
        suu: 0,
        sk: 0,
        si: [0, 0],
    };

    fn start(e: &EdgePoint, v: u16) -> Chain {
        Chain {
            u_first: e.u_fx,
            u_last: e.u_fx,
            v_first: v,
            v_last: v,
            polarity: e.polarity,
            n: 1,
            sk: e.contrast as u32,
            si: [e.sides[0] as u32, e.sides[1] as u32],
            ..Chain::EMPTY
        }
    }

    #[inline(always)]
    fn add(&mut self, e: &EdgePoint, v: u16) {
        // Bounds (MAX_ROWS, MAX_WIDTH): dv < 2^12, |du| < 2^20, n <= 2^12,
        // so every sum below fits its type with a wide margin and wrapping
        // arithmetic is exact (and cheap on a Cortex-M4).
        let dv = v.saturating_sub(self.v_first) as u32;
        let du = e.u_fx.wrapping_sub(self.u_first);
        self.n = self.n.wrapping_add(1);
        self.sv = self.sv.wrapping_add(dv);
        self.svv = self.svv.wrapping_add((dv * dv) as u64);
        self.su = self.su.wrapping_add(du as i64);
        self.suv = self.suv.wrapping_add(du as i64 * dv as i64);
        self.suu = self.suu.wrapping_add(du as i64 * du as i64);
        self.sk = self.sk.wrapping_add(e.contrast as u32);
        self.si[0] = self.si[0].wrapping_add(e.sides[0] as u32);
        self.si[1] = self.si[1].wrapping_add(e.sides[1] as u32);
        self.u_last = e.u_fx;
        self.v_last = v;
    }

    /// Fit and test the chain.
    fn segment(&self, th: &Thresholds, sigma_e2: f32) -> Result<Segment, Reject> {
        let n = self.n;
        if n < th.n_min.max(3) as u32 {
            return Err(Reject::Short);
        }
        let ni = n as i128;
        let (sv, su) = (self.sv as i128, self.su as i128);
        // n·S_vv, n·S_uv, n·S_uu (exact; units rows², fx·rows, fx²).
        let nsvv = ni * self.svv as i128 - sv * sv;
        let nsuv = ni * self.suv as i128 - su * sv;
        let nsuu = ni * self.suu as i128 - su * su;
        if nsvv <= 0 {
            return Err(Reject::Short);
        }
        // n²·S_vv·RSS = (n S_uu)(n S_vv) − (n S_uv)², exact and >= 0.
        let rss_num = (nsuu * nsvv - nsuv * nsuv).max(0);
        let nf = n as f32;
        let s_vv = nsvv as f32 / nf;
        let scale = SUBPIXEL as f32;
        let c = (nsuv as f32 / nsvv as f32) / scale;
        let rss = (rss_num as f32 / (nsvv as f32 * nf)) / (scale * scale);
        let rms = libm::sqrtf(rss / nf);
        let vertical = libm::fabsf(c) <= th.c_max; // NaN thresholds reject
        if !vertical {
            return Err(Reject::Slanted);
        }
        let straight = rms <= th.r_max;
        if !straight {
            return Err(Reject::Residual);
        }
        let v_mean = self.v_first as f32 + self.sv as f32 / nf;
        let u_mean = (self.u_first as f32 + self.su as f32 / nf) / scale;
        let s2 = rss / (nf - 2.0);
        Ok(Segment {
            v_top: self.v_first,
            v_bot: self.v_last,
            n: n.min(u16::MAX as u32) as u16,
            polarity: self.polarity,
            u_mean,
            v_mean,
            slope: c,
            s_vv,
            rms,
            contrast: self.sk as f32 / nf,
            sides: [self.si[0] as f32 / nf, self.si[1] as f32 / nf],
            var_edge: if s2 > sigma_e2 { s2 } else { sigma_e2 },
        })
    }
}

/// A fitted vertical line segment of one image (SPEC §2.3): `u(v) = a +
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

    /// Variance of [`u_at`](Self::u_at), px² (SPEC §2.4):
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

/// Why a finished chain is not a segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Reject {
    Short,
    Slanted,
    Residual,
}

/// Linker and segment store of one camera: at most `C` active chains, `S`
/// segments per frame.
#[derive(Clone, Debug)]
pub struct Linker<const C: usize, const S: usize> {
    chains: [Chain; C],
    /// Active chains sorted by `key` (their last column at the start of the
    /// current row).
    order: [u16; C],
    key: [i32; C],
    order_len: usize,
    next: [u16; C],
    next_key: [i32; C],
    free: [u16; C],
    free_len: usize,
    segments: [Segment; S],
    seg_len: usize,
    counters: LinkCounters,
}

const EMPTY_SEGMENT: Segment = Segment {
    v_top: 0,
    v_bot: 0,
    n: 0,
    polarity: Polarity::Rising,
    u_mean: 0.0,
    v_mean: 0.0,
    slope: 0.0,
    s_vv: 0.0,
    rms: 0.0,
    contrast: 0.0,
    sides: [0.0, 0.0],
    var_edge: 0.0,
};

impl<const C: usize, const S: usize> Default for Linker<C, S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const C: usize, const S: usize> Linker<C, S> {
    const CHECK: () = assert!(C <= u16::MAX as usize, "chain capacity must fit u16");

    /// An empty linker (cheap, `const`).
    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK;
        let mut free = [0u16; C];
        let mut i = 0;
        while i < C {
            free[i] = (C - 1 - i) as u16;
            i += 1;
        }
        Self {
            chains: [Chain::EMPTY; C],
            order: [0; C],
            key: [0; C],
            order_len: 0,
            next: [0; C],
            next_key: [0; C],
            free,
            free_len: C,
            segments: [EMPTY_SEGMENT; S],
            seg_len: 0,
            counters: LinkCounters::ZERO,
        }
    }

    /// Forget all chains, segments and counters (in place, O(C)).
    pub fn reset(&mut self) {
        self.order_len = 0;
        self.free_len = C;
        for (i, f) in self.free.iter_mut().enumerate() {
            *f = (C - 1 - i) as u16;
        }
        self.seg_len = 0;
        self.counters = LinkCounters::default();
    }

    /// Segments accepted so far in this frame.
    pub fn segments(&self) -> &[Segment] {
        self.segments.get(..self.seg_len).unwrap_or(&[])
    }

    /// Counters of this frame.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// Number of active chains.
    pub fn active(&self) -> usize {
        self.order_len
    }

    #[inline(never)]
    fn finish_chain(&mut self, idx: usize, th: &Thresholds, sigma_e2: f32) {
        self.counters.chains = self.counters.chains.saturating_add(1);
        let c = &mut self.counters;
        match self.chains.get(idx).map(|ch| ch.segment(th, sigma_e2)) {
            Some(Ok(seg)) => {
                if let Some(slot) = self.segments.get_mut(self.seg_len) {
                    *slot = seg;
                    self.seg_len += 1;
                } else {
                    c.segment_overflow = c.segment_overflow.saturating_add(1);
                }
            }
            Some(Err(Reject::Short)) => c.rejected_short = c.rejected_short.saturating_add(1),
            Some(Err(Reject::Slanted)) => c.rejected_slanted = c.rejected_slanted.saturating_add(1),
            Some(Err(Reject::Residual)) => {
                c.rejected_residual = c.rejected_residual.saturating_add(1)
            }
            None => {}
        }
        if let Some(f) = self.free.get_mut(self.free_len) {
            *f = idx as u16;
            self.free_len += 1;
        }
    }

    /// Keep an unmatched or matched chain for the next row, or finish it if
    /// it has missed more than `G` rows.
    #[inline(always)]
    fn carry(&mut self, idx: usize, next_len: &mut usize, v: u16, th: &Thresholds, sigma_e2: f32) {
        let Some(c) = self.chains.get(idx) else {
            return;
        };
        let missed = v.saturating_sub(c.v_last);
        if missed > th.gap as u16 {
            self.finish_chain(idx, th, sigma_e2);
        } else {
            let key = c.u_last;
            self.push_next(idx, key, next_len);
        }
    }

    fn push_next(&mut self, idx: usize, key: i32, next_len: &mut usize) {
        if let (Some(slot), Some(k)) = (
            self.next.get_mut(*next_len),
            self.next_key.get_mut(*next_len),
        ) {
            *slot = idx as u16;
            *k = key;
            *next_len += 1;
        }
    }

    /// Link the edge points of row `v` (increasing column order);
    /// `dropped` edge points of this row did not fit the caller's buffer.
    pub fn push_row(
        &mut self,
        v: u16,
        edges: impl Iterator<Item = EdgePoint>,
        th: &Thresholds,
        sigma_e2: f32,
        dropped: u32,
    ) {
        self.counters.edges_dropped = self.counters.edges_dropped.saturating_add(dropped);
        self.counters.edges = self.counters.edges.saturating_add(dropped);
        // ±link_tol px in 1/SUBPIXEL px (NaN and negative act as 0).
        let tol = (th.link_tol.clamp(0.0, 8.0) * SUBPIXEL as f32) as i32;
        let mut i = 0usize;
        let mut next_len = 0usize;
        let mut found = 0u32;
        for e in edges {
            found = found.wrapping_add(1);
            // Chains entirely left of the window can no longer be continued.
            while i < self.order_len {
                let (Some(&k), Some(&idx)) = (self.key.get(i), self.order.get(i)) else {
                    break;
                };
                if k >= e.u_fx - tol {
                    break;
                }
                self.carry(idx as usize, &mut next_len, v, th, sigma_e2);
                i += 1;
            }
            // Nearest free chain of the same polarity within ±1 px.
            let mut best: Option<usize> = None;
            let mut best_d = i32::MAX;
            let mut j = i;
            while j < self.order_len {
                let (Some(&k), Some(&idx)) = (self.key.get(j), self.order.get(j)) else {
                    break;
                };
                if k > e.u_fx + tol {
                    break;
                }
                if let Some(c) = self.chains.get(idx as usize) {
                    let d = (k - e.u_fx).abs();
                    if c.polarity == e.polarity && c.v_last != v && d < best_d {
                        best = Some(idx as usize);
                        best_d = d;
                    }
                }
                j += 1;
            }
            if let Some(c) = best.and_then(|b| self.chains.get_mut(b)) {
                c.add(&e, v);
            } else if self.free_len > 0 {
                self.free_len -= 1;
                let idx = self.free.get(self.free_len).copied().unwrap_or(0) as usize;
                if let Some(c) = self.chains.get_mut(idx) {
                    *c = Chain::start(&e, v);
                    self.push_next(idx, e.u_fx, &mut next_len);
                }
            } else {
                self.counters.chain_overflow = self.counters.chain_overflow.saturating_add(1);
            }
        }
        while i < self.order_len {
            let Some(&idx) = self.order.get(i) else {
                break;
            };
            self.carry(idx as usize, &mut next_len, v, th, sigma_e2);
            i += 1;
        }
        self.counters.edges = self.counters.edges.saturating_add(found);
        // Insertion sort by last column (nearly sorted: O(n)).
        let n = next_len.min(C);
        let (next, keys) = (&mut self.next[..n], &mut self.next_key[..n]);
        for a in 1..n {
            let (idx, key) = (next[a], keys[a]);
            let mut b = a;
            while b > 0 && keys[b - 1] > key {
                next[b] = next[b - 1];
                keys[b] = keys[b - 1];
                b -= 1;
            }
            next[b] = idx;
            keys[b] = key;
        }
        self.order[..n].copy_from_slice(next);
        self.key[..n].copy_from_slice(keys);
        self.order_len = next_len;
    }

    /// Finish every active chain (end of frame).
    pub fn flush(&mut self, th: &Thresholds, sigma_e2: f32) {
        let n = self.order_len;
        self.order_len = 0;
        for i in 0..n {
            if let Some(&idx) = self.order.get(i) {
                self.finish_chain(idx as usize, th, sigma_e2);
            }
        }
    }
}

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
//! column), so the cost is `O(edges + chains)` per row. The list entries
//! also carry each chain's last row and polarity, so the walk decides
//! carry-or-finish and the window's candidates from the list alone. On the
//! Cortex-M4 the walk is one block of inline assembly (`walk_m4`: the
//! carry run, the window scan, adding a point, starting a chain,
//! finishing a short one and inserting a carried entry in order; it calls
//! the fit of a long one), with the chains' last columns in a side array
//! and the rest (capacity overflows) in Rust; it produces the same chains, segments and counters in the same
//! order as the portable walk. Sums are exact integers relative to the
//! chain's first point (columns in 1/[`SUBPIXEL`] px); floating point is
//! used once per finished chain.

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
#[cfg(not(glance_m4))]
#[derive(Clone, Copy, Debug)]
struct Chain {
    u_first: i32,
    /// Last column (hosts; the Cortex-M4 keeps it in [`Linker`]'s
    /// `u_last`, next to the other chains' last columns).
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

/// An active chain (Cortex-M4): the same sums without the last column
/// (in [`Linker`]'s `u_last`), `repr(C)` in this order (64 bytes), which
/// the assembly that adds points and starts chains relies on (`walk_m4`):
/// `svv` 0, `su` 8, `suv` 16, `suu` 24, `n` 32, `sv` 36, `sk` 40, `si` 44
/// and 48, `u_first` 52, `v_first` 56, `v_last` 58, `polarity` 60 (the
/// sums a point adds to in four, four and five consecutive words).
#[cfg(glance_m4)]
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Chain {
    svv: u64,
    su: i64,
    suv: i64,
    suu: i64,
    n: u32,
    sv: u32,
    sk: u32,
    /// Sums of the side intensities `[left, right]`, grey levels.
    si: [u32; 2],
    u_first: i32,
    v_first: u16,
    v_last: u16,
    polarity: Polarity,
}

// The offsets `walk_m4`'s assembly uses (Cortex-M4).
#[cfg(glance_m4)]
const _: () = {
    assert!(core::mem::offset_of!(Chain, svv) == 0);
    assert!(core::mem::offset_of!(Chain, su) == 8);
    assert!(core::mem::offset_of!(Chain, suv) == 16);
    assert!(core::mem::offset_of!(Chain, suu) == 24);
    assert!(core::mem::offset_of!(Chain, n) == 32);
    assert!(core::mem::offset_of!(Chain, sv) == 36);
    assert!(core::mem::offset_of!(Chain, sk) == 40);
    assert!(core::mem::offset_of!(Chain, si) == 44);
    assert!(core::mem::offset_of!(Chain, u_first) == 52);
    assert!(core::mem::offset_of!(Chain, v_first) == 56);
    assert!(core::mem::offset_of!(Chain, v_last) == 58);
    assert!(core::mem::offset_of!(Chain, polarity) == 60);
    assert!(core::mem::size_of::<Chain>() == 64);
};

impl Chain {
    const EMPTY: Chain = Chain {
        u_first: 0,
        #[cfg(not(glance_m4))]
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
            #[cfg(not(glance_m4))]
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

    /// Add edge point `e` of row `v` to the sums.
    #[cfg(not(glance_m4))]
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

    /// Fewer edge points than `N_min` (and than 3, the fit's least).
    #[inline(always)]
    fn is_short(&self, th: &Thresholds) -> bool {
        self.n < th.n_min.max(3) as u32
    }

    /// `(n·S_vv, n·S_uv, n·S_uu)` (exact) by i64 arithmetic, when the sums
    /// are small enough for every product and difference to be exact:
    /// `n < 2^16`, `svv`, `|suv|`, `suu` (as unsigned) below `2^46` and
    /// `sv`, `|su|` below `2^31`, so that each product is below `2^62` in
    /// magnitude and each difference below `2^63` (every chain of an image
    /// at most 512 px wide and [`MAX_ROWS`] high: `|du| < 2^17`, `n <=
    /// 2^12`, so `suu < 2^46`). `None` otherwise (the caller uses i128).
    #[inline(always)]
    fn moments_i64(&self) -> Option<(i64, i64, i64)> {
        const B: u64 = 1 << 46;
        let small = self.n < 1 << 16
            && self.svv < B
            && self.suv.unsigned_abs() < B
            && (self.suu as u64) < B
            && self.sv < 1 << 31
            && i32::try_from(self.su).is_ok();
        if !small {
            return None;
        }
        let n = self.n as i64;
        let (sv, su) = (self.sv as i64, self.su);
        Some((
            n * self.svv as i64 - sv * sv,
            n * self.suv - su * sv,
            n * self.suu - su * su,
        ))
    }

    /// Fit and test the chain.
    fn segment(&self, th: &Thresholds, sigma_e2: f32) -> Result<Segment, Reject> {
        let n = self.n;
        if self.is_short(th) {
            return Err(Reject::Short);
        }
        // n·S_vv, n·S_uv, n·S_uu (exact; units rows², fx·rows, fx²), and
        // n²·S_vv·RSS = (n S_uu)(n S_vv) − (n S_uv)², exact and >= 0, as
        // f32. When all three moments fit an i32 (every realistic chain)
        // the product is an exact i64 and the conversions are cheap; the
        // i128 path gives the same values otherwise (both round the same
        // exact integers). The moments come from i64 arithmetic when the
        // sums are small enough for it to be exact (`moments_i64`), else
        // from i128.
        let m = match self.moments_i64() {
            Some((a, b, c)) => match (i32::try_from(a), i32::try_from(b), i32::try_from(c)) {
                (Ok(a), Ok(b), Ok(c)) => Ok((a, b, c)),
                _ => Err((a as i128, b as i128, c as i128)),
            },
            None => {
                let ni = n as i128;
                let (sv, su) = (self.sv as i128, self.su as i128);
                let a = ni * self.svv as i128 - sv * sv;
                let b = ni * self.suv as i128 - su * sv;
                let c = ni * self.suu as i128 - su * su;
                match (i32::try_from(a), i32::try_from(b), i32::try_from(c)) {
                    (Ok(a), Ok(b), Ok(c)) => Ok((a, b, c)),
                    _ => Err((a, b, c)),
                }
            }
        };
        let nsvv_positive = match m {
            Ok((a, _, _)) => a > 0,
            Err((a, _, _)) => a > 0,
        };
        if !nsvv_positive {
            return Err(Reject::Short);
        }
        let (nsvv_f, nsuv_f, rss_num_f) = match m {
            Ok((a, b, c)) => {
                let rss = (c as i64 * a as i64 - b as i64 * b as i64).max(0);
                (a as f32, b as f32, i64_to_f32(rss))
            }
            Err((nsvv, nsuv, nsuu)) => {
                let rss = (nsuu * nsvv - nsuv * nsuv).max(0);
                (nsvv as f32, nsuv as f32, rss as f32)
            }
        };
        let nf = n as f32;
        let s_vv = nsvv_f / nf;
        let scale = SUBPIXEL as f32;
        let c = (nsuv_f / nsvv_f) / scale;
        let vertical = libm::fabsf(c) <= th.c_max; // NaN thresholds reject
        if !vertical {
            return Err(Reject::Slanted);
        }
        let rss = (rss_num_f / (nsvv_f * nf)) / (scale * scale);
        let rms = sqrt(rss / nf);
        let straight = rms <= th.r_max;
        if !straight {
            return Err(Reject::Residual);
        }
        let v_mean = self.v_first as f32 + self.sv as f32 / nf;
        let u_mean = (self.u_first as f32 + i64_to_f32(self.su) / nf) / scale;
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

/// `x as f32` (the same correctly rounded value), on the Cortex-M4 by
/// hardware conversions from `u32` ([`u64_to_f32`]; it converts an `i64`
/// in software).
#[cfg(glance_m4)]
#[inline(always)]
fn i64_to_f32(x: i64) -> f32 {
    match i32::try_from(x) {
        Ok(y) => y as f32,
        Err(_) => {
            let m = u64_to_f32(x.unsigned_abs());
            if x < 0 {
                -m
            } else {
                m
            }
        }
    }
}

/// `x as f32` (one instruction on the host).
#[cfg(not(glance_m4))]
#[inline(always)]
fn i64_to_f32(x: i64) -> f32 {
    x as f32
}

/// `x as f32`, correctly rounded (to nearest, ties to even), from one
/// `u32` conversion: the 32 bits from `x`'s leading one, with bit 0 set if
/// any bit below them is (so the rounding sees them), converted, then
/// scaled by a power of two (exact). Used by the Cortex-M4 (where `u32 as
/// f32` is one `VCVT`), tested on hosts against `as f32`.
#[cfg_attr(not(glance_m4), allow(dead_code))]
#[inline(always)]
fn u64_to_f32(x: u64) -> f32 {
    let hi = (x >> 32) as u32;
    if hi == 0 {
        return x as u32 as f32;
    }
    let s = hi.leading_zeros();
    let m = x << s;
    let top = (m >> 32) as u32 | (m as u32 != 0) as u32;
    // 2^(32 − s), 1 <= 32 − s <= 32: a normal f32.
    let scale = f32::from_bits((127 + 32 - s) << 23);
    top as f32 * scale
}

/// `√x`, correctly rounded (IEEE 754): `libm::sqrtf` on hosts, the FPU's
/// `VSQRT.F32` on the Cortex-M4F (also correctly rounded, so the same
/// value; five instructions instead of about 110 per fitted chain), as
/// [`glance_protocol::fmath::sqrtf`].
#[inline(always)]
fn sqrt(x: f32) -> f32 {
    glance_protocol::fmath::sqrtf(x)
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
    /// Two lists of active chains (sorted by key = last column at the
    /// start of a row): `cur` is this row's, the other one is built for the
    /// next row; they swap roles instead of being copied.
    lists: [List<C>; 2],
    cur: usize,
    order_len: usize,
    store: Store<C, S>,
    /// Last column of the chain in each slot, 1/[`SUBPIXEL`] px (the
    /// Cortex-M4 walk: a carried chain's new key is one load from here).
    #[cfg(glance_m4)]
    u_last: [i32; C],
    /// Largest row pushed since the reset (hosts): the entries' tags (row
    /// modulo 2^12) decide exactly while rows do not decrease and stay
    /// below [`MAX_ROWS`].
    #[cfg(not(glance_m4))]
    v_max: u16,
}

/// An active chain in a row's list: its last column (1/[`SUBPIXEL`] px)
/// and its slot.
#[derive(Clone, Copy, Debug)]
#[cfg_attr(glance_m4, repr(C))]
struct Entry {
    key: i32,
    /// The slot and the chain's last row and polarity, so that the row's
    /// walk decides carry-or-finish and the window's candidates from the
    /// entry alone. Hosts: the slot in the low 16 bits, the last row
    /// modulo 2^12 in bits 16..28, the polarity in bit 28 (`Falling`).
    /// Cortex-M4: the slot in bits 0..15, the polarity in bit 15, the
    /// last row (all 16 bits) in bits 16..32 (see `m4_tag`).
    idx: u32,
}

impl Entry {
    /// The chain's slot.
    #[cfg(not(glance_m4))]
    #[inline(always)]
    fn slot(&self) -> u16 {
        self.idx as u16
    }

    /// The chain's slot.
    #[cfg(glance_m4)]
    #[inline(always)]
    fn slot(&self) -> u16 {
        (self.idx & 0x7fff) as u16
    }
}

/// A row's list of active chains: entries `e[..len]` (sorted by key), and
/// on the Cortex-M4 room for one more after them, `e[len]` or `end` (so
/// `repr(C)`), where the walk writes its sentinel ([`SENTINEL`]).
#[derive(Clone, Debug)]
#[repr(C)]
struct List<const C: usize> {
    e: [Entry; C],
    #[cfg(glance_m4)]
    end: Entry,
}

impl<const C: usize> List<C> {
    /// All zero bytes (so a linker is; the walk writes the sentinel).
    const EMPTY: List<C> = List {
        e: [Entry { key: 0, idx: 0 }; C],
        #[cfg(glance_m4)]
        end: Entry { key: 0, idx: 0 },
    };
}

/// The entry after the last one of the row's list on the Cortex-M4: its
/// key `i32::MAX` ends `walk_m4`'s carry runs (no key is above it) and its
/// window scans (no window's end is above it but one at `i32::MAX`, which
/// the walk scans with a bound instead), without a test of the list's end.
#[cfg(glance_m4)]
const SENTINEL: Entry = Entry {
    key: i32::MAX,
    idx: 0,
};

/// The tag bits of a Cortex-M4 [`Entry`] of a chain whose last point is in
/// row `v` with polarity `p`: `v` in bits 16..32, bit 15 set for `Rising`
/// (inverted, so that a same-polarity entry has bit 15 set after `^`).
#[cfg(glance_m4)]
#[inline(always)]
fn m4_tag(v: u16, p: Polarity) -> u32 {
    (v as u32) << 16 | ((p == Polarity::Rising) as u32) << 15
}

/// The tag bits of an [`Entry`] of a chain whose last point is in row `v`
/// with polarity `p` (`v < MAX_ROWS = 2^12`).
#[cfg(not(glance_m4))]
#[inline(always)]
fn entry_tag(v: u16, p: Polarity) -> u32 {
    ((v as u32 & 0xfff) | ((p == Polarity::Falling) as u32) << 12) << 16
}

/// Insert the entry `$e` into the sorted list `$list[..*$nl]` after every
/// entry whose key is at most its key (stable), growing the list by one.
/// At most one entry per chain slot, so `*$nl < C` always holds; a full
/// list is left as it is. (A macro: the walks' closures expand it in place,
/// which the host's walk measured faster than a call.)
macro_rules! insert_sorted {
    ($list:expr, $nl:expr, $e:expr) => {{
        let (list, nl, e): (&mut [Entry; C], &mut usize, Entry) = ($list, $nl, $e);
        if *nl < C {
            let mut b = *nl;
            while let Some(&prev) = b.checked_sub(1).and_then(|p| list.get(p)) {
                if prev.key <= e.key {
                    break;
                }
                if let Some(slot) = list.get_mut(b) {
                    *slot = prev;
                }
                b -= 1;
            }
            if let Some(slot) = list.get_mut(b) {
                *slot = e;
            }
            *nl += 1;
        }
    }};
}

/// What finishing a chain writes: the free chain slots, the segments and
/// the counters.
#[derive(Clone, Debug)]
struct Store<const C: usize, const S: usize> {
    /// Freed slots (a stack) ...
    free: [u16; C],
    free_len: usize,
    /// ... and slots `fresh..C`, never used since the reset (so a new or
    /// reset linker is all zero bytes and resets in O(1)).
    fresh: usize,
    segments: [Segment; S],
    seg_len: usize,
    counters: LinkCounters,
}

impl<const C: usize, const S: usize> Store<C, S> {
    /// A free chain slot: the last freed one, else the next never used.
    #[inline(always)]
    fn alloc(&mut self) -> Option<u16> {
        if let Some(f) = self.free_len.checked_sub(1) {
            self.free_len = f;
            self.free.get(f).copied()
        } else if self.fresh < C {
            self.fresh += 1;
            Some((self.fresh - 1) as u16)
        } else {
            None
        }
    }

    /// Fit and test `chain` (slot `idx`), keep its segment if accepted,
    /// count the outcome and free the slot. Most finished chains are
    /// shorter than `N_min` (texture); they are counted here, inline,
    /// and only the others go to the out-of-line fit.
    #[inline(always)]
    fn finish(&mut self, chain: &Chain, idx: u16, th: &Thresholds, sigma_e2: f32) {
        if chain.is_short(th) {
            let c = &mut self.counters;
            c.chains = c.chains.saturating_add(1);
            c.rejected_short = c.rejected_short.saturating_add(1);
            self.release(idx);
        } else {
            self.finish_fit(chain, idx, th, sigma_e2);
        }
    }

    /// Return slot `idx` to the free stack.
    #[inline(always)]
    fn release(&mut self, idx: u16) {
        if let Some(f) = self.free.get_mut(self.free_len) {
            *f = idx;
            self.free_len += 1;
        }
    }

    /// [`Store::finish`] for a chain long enough to be fitted.
    #[inline(never)]
    fn finish_fit(&mut self, chain: &Chain, idx: u16, th: &Thresholds, sigma_e2: f32) {
        let c = &mut self.counters;
        c.chains = c.chains.saturating_add(1);
        match chain.segment(th, sigma_e2) {
            Ok(seg) => {
                if let Some(slot) = self.segments.get_mut(self.seg_len) {
                    *slot = seg;
                    self.seg_len += 1;
                } else {
                    c.segment_overflow = c.segment_overflow.saturating_add(1);
                }
            }
            Err(Reject::Short) => c.rejected_short = c.rejected_short.saturating_add(1),
            Err(Reject::Slanted) => c.rejected_slanted = c.rejected_slanted.saturating_add(1),
            Err(Reject::Residual) => c.rejected_residual = c.rejected_residual.saturating_add(1),
        }
        self.release(idx);
    }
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
    /// The Cortex-M4 entries hold the slot in 15 bits.
    #[cfg(glance_m4)]
    const CHECK_M4: () = assert!(C <= 1 << 15, "chain capacity must fit 15 bits");

    /// An empty linker (cheap, `const`).
    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK;
        #[cfg(glance_m4)]
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK_M4;
        Self {
            chains: [Chain::EMPTY; C],
            lists: [List::EMPTY; 2],
            cur: 0,
            order_len: 0,
            #[cfg(glance_m4)]
            u_last: [0; C],
            #[cfg(not(glance_m4))]
            v_max: 0,
            store: Store {
                free: [0; C],
                free_len: 0,
                fresh: 0,
                segments: [EMPTY_SEGMENT; S],
                seg_len: 0,
                counters: LinkCounters::ZERO,
            },
        }
    }

    /// Forget all chains, segments and counters (in place, O(1)).
    pub fn reset(&mut self) {
        self.order_len = 0;
        #[cfg(not(glance_m4))]
        {
            self.v_max = 0;
        }
        let st = &mut self.store;
        st.free_len = 0;
        st.fresh = 0;
        st.seg_len = 0;
        st.counters = LinkCounters::default();
    }

    /// Segments accepted so far in this frame.
    pub fn segments(&self) -> &[Segment] {
        self.store.segments.get(..self.store.seg_len).unwrap_or(&[])
    }

    /// Counters of this frame.
    pub fn counters(&self) -> LinkCounters {
        self.store.counters
    }

    /// Number of active chains.
    pub fn active(&self) -> usize {
        self.order_len
    }

    /// Link the edge points of row `v` (increasing column order);
    /// `dropped` edge points of this row did not fit the caller's buffer.
    ///
    /// One merge walk over the edge points and this row's chain list
    /// (sorted by last column): chains left of an edge point's window are
    /// carried to the next row's list (or finished after more than `G`
    /// missed rows), the nearest free chain of the same polarity within
    /// the window takes the point, else it starts a chain. Entries go into
    /// the next row's list by insertion (stable; the list is nearly sorted,
    /// so this is O(1) per entry).
    pub fn push_row(
        &mut self,
        v: u16,
        edges: &[EdgePoint],
        th: &Thresholds,
        sigma_e2: f32,
        dropped: u32,
    ) {
        #[cfg(not(glance_m4))]
        let tags = {
            let exact = v < MAX_ROWS as u16 && v >= self.v_max;
            self.v_max = self.v_max.max(v);
            exact
        };
        let Self {
            chains,
            lists,
            cur,
            order_len,
            store,
            #[cfg(glance_m4)]
            u_last,
            ..
        } = self;
        let counters = &mut store.counters;
        counters.edges_dropped = counters.edges_dropped.saturating_add(dropped);
        counters.edges = counters
            .edges
            .saturating_add(dropped)
            .saturating_add(edges.len().min(u32::MAX as usize) as u32);
        // ±link_tol px in 1/SUBPIXEL px (NaN and negative act as 0).
        let tol = (th.link_tol.clamp(0.0, 8.0) * SUBPIXEL as f32) as i32;
        let gap = th.gap as u16;
        #[cfg(not(glance_m4))]
        {
            let [l0, l1] = lists;
            let (old, new) = if *cur == 0 { (l0, l1) } else { (l1, l0) };
            let (old, new) = (&mut old.e[..(*order_len).min(C)], &mut new.e);
            let nl = if tags {
                link_row_host::<C, S, true>(
                    chains, store, old, new, v, edges, th, sigma_e2, tol, gap,
                )
            } else {
                link_row_host::<C, S, false>(
                    chains, store, old, new, v, edges, th, sigma_e2, tol, gap,
                )
            };
            *cur ^= 1;
            *order_len = nl;
        }
        #[cfg(glance_m4)]
        {
            let [l0, l1] = lists;
            let (old, new) = if *cur == 0 { (l0, l1) } else { (l1, l0) };
            let len = (*order_len).min(C);
            let nl = link_row_m4::<C, S>(
                chains, u_last, store, old, len, &mut new.e, v, edges, th, sigma_e2, tol, gap,
            );
            *cur ^= 1;
            *order_len = nl;
        }
    }

    /// Finish every active chain (end of frame).
    pub fn flush(&mut self, th: &Thresholds, sigma_e2: f32) {
        let n = self.order_len.min(C);
        self.order_len = 0;
        let list = if self.cur == 0 {
            &self.lists[0].e
        } else {
            &self.lists[1].e
        };
        for o in &list[..n] {
            let idx = o.slot();
            if let Some(c) = self.chains.get(idx as usize) {
                self.store.finish(c, idx, th, sigma_e2);
            }
        }
    }
}

/// [`Linker::push_row`]'s merge walk on hosts: the same walk, with the
/// carry-or-finish decision and the window's free-chain test made from the
/// tagged entries when `TAGS` (no chain read before those branches; the
/// chain is read for its new key, a finish, or the point's sums), and a
/// window of at most two entries (the usual case) compared by selects.
/// Without `TAGS` (rows pushed out of order or beyond [`MAX_ROWS`]) the
/// decisions read the chains; the tags are kept either way.
#[cfg(not(glance_m4))]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn link_row_host<const C: usize, const S: usize, const TAGS: bool>(
    chains: &mut [Chain; C],
    store: &mut Store<C, S>,
    old: &mut [Entry],
    new: &mut [Entry; C],
    v: u16,
    edges: &[EdgePoint],
    th: &Thresholds,
    sigma_e2: f32,
    tol: i32,
    gap: u16,
) -> usize {
    let mut nl = 0usize;
    // Stable insertion into the next row's list.
    let insert = |new: &mut [Entry; C], nl: &mut usize, e: Entry| insert_sorted!(new, nl, e);
    // Carry entry `o` to the next row's list (key: its chain's last
    // column, this row's point if it took one), or finish its chain.
    let carry = |o: Entry,
                 chains: &[Chain; C],
                 store: &mut Store<C, S>,
                 new: &mut [Entry; C],
                 nl: &mut usize| {
        let Some(c) = chains.get(o.slot() as usize) else {
            return;
        };
        let v_last = if TAGS {
            ((o.idx >> 16) & 0xfff) as u16
        } else {
            c.v_last
        };
        if v.saturating_sub(v_last) > gap {
            store.finish(c, o.slot(), th, sigma_e2);
        } else {
            insert(
                new,
                nl,
                Entry {
                    key: c.u_last,
                    idx: o.idx,
                },
            );
        }
    };
    let mut i = 0usize;
    for e in edges {
        let (lo, hi) = (e.u_fx - tol, e.u_fx + tol);
        // Chains entirely left of the window can no longer be continued.
        while let Some(&o) = old.get(i) {
            if o.key >= lo {
                break;
            }
            carry(o, chains, store, new, &mut nl);
            i += 1;
        }
        // Nearest free chain (not yet extended in this row) of the same
        // polarity within the window (first in list order on ties).
        let e_tag = entry_tag(v, e.polarity);
        let free_at = |o: &Entry| {
            if TAGS {
                // Same polarity (bit 28 of `x` clear) and last row not `v`
                // (bits 16..28 of `x` not all clear), without a branch.
                let x = (o.idx ^ e_tag) & (0x1fff << 16);
                x.wrapping_sub(1 << 16) < 0xfff << 16
            } else {
                chains
                    .get(o.slot() as usize)
                    .is_some_and(|c| c.polarity == e.polarity && c.v_last != v)
            }
        };
        const NONE: Entry = Entry {
            key: i32::MAX,
            idx: 0,
        };
        let at = |k: usize| old.get(k).copied().unwrap_or(NONE);
        let (c0, c1) = (at(i), at(i + 1));
        let best = if c1.key > hi {
            if (c0.key <= hi) & free_at(&c0) {
                Some(i)
            } else {
                None
            }
        } else if at(i + 2).key > hi {
            // At most two entries in the window: by selects.
            let ok0 = (c0.key <= hi) & free_at(&c0);
            let ok1 = (c1.key <= hi) & free_at(&c1);
            let pick1 = ok1 & (!ok0 | (c1.key.abs_diff(e.u_fx) < c0.key.abs_diff(e.u_fx)));
            let j = i + pick1 as usize;
            if ok0 | ok1 {
                Some(j)
            } else {
                None
            }
        } else {
            let mut best = None;
            let mut best_d = i32::MAX;
            for (j, o) in old.iter().enumerate().skip(i) {
                if o.key > hi {
                    break;
                }
                let d = (o.key - e.u_fx).abs();
                if d < best_d && free_at(o) {
                    best = Some(j);
                    best_d = d;
                }
            }
            best
        };
        if let Some(o) = best.and_then(|j| old.get_mut(j)) {
            if let Some(c) = chains.get_mut(o.slot() as usize) {
                c.add(e, v);
            }
            o.idx = o.slot() as u32 | e_tag;
        } else if let Some(idx) = store.alloc() {
            if let Some(c) = chains.get_mut(idx as usize) {
                *c = Chain::start(e, v);
                insert(
                    new,
                    &mut nl,
                    Entry {
                        key: e.u_fx,
                        idx: idx as u32 | e_tag,
                    },
                );
            }
        } else {
            store.counters.chain_overflow = store.counters.chain_overflow.saturating_add(1);
        }
    }
    for &o in old.get(i..).unwrap_or(&[]) {
        carry(o, chains, store, new, &mut nl);
    }
    nl
}

/// [`Linker::push_row`]'s merge walk on the Cortex-M4: the host's walk
/// with the entries tagged by [`m4_tag`] (all 16 bits of the last row, so
/// exact for any row order) and the chains' last columns in `u_last`, so
/// that deciding carry-or-finish, the carried entry's new key and the
/// window's free-chain test touch no chain. One block of assembly
/// ([`walk_m4`]) walks the row's edge points: it carries the entries left
/// of each window (finishing short chains), scans the window, adds the
/// point to the chain it picks or starts one, and has the chains to fit
/// finished by a call ([`finish_long`]); it stops for what it leaves here:
/// a full free stack or list ([`carry_one`]), and a start that cannot
/// append or finds no slot.
#[cfg(glance_m4)]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn link_row_m4<const C: usize, const S: usize>(
    chains: &mut [Chain; C],
    u_last: &mut [i32; C],
    store: &mut Store<C, S>,
    old_list: &mut List<C>,
    len: usize,
    new: &mut [Entry; C],
    v: u16,
    edges: &[EdgePoint],
    th: &Thresholds,
    sigma_e2: f32,
    tol: i32,
    gap: u16,
) -> usize {
    let len = len.min(C);
    if edges.is_empty() && len == 0 {
        // Nothing to carry, nothing to link (a blank row).
        return 0;
    }
    // The sentinel after the row's entries.
    match old_list.e.get_mut(len) {
        Some(s) => *s = SENTINEL,
        None => old_list.end = SENTINEL,
    }
    let index = |p: usize, base: usize, size: usize| p.wrapping_sub(base) / size;
    const E: usize = core::mem::size_of::<Entry>();
    const P: usize = core::mem::size_of::<EdgePoint>();
    // The walk's cursors between blocks: the next entry of `old`, the
    // length of `new`, the key of its last entry (`i32::MIN` if none), the
    // next point.
    let (mut i, mut nl, mut last, mut k) = (0usize, 0usize, i32::MIN, 0usize);
    // A chain is finished when `v − v_last > gap`, i.e. `v_last < v −
    // gap`: its entry (last row in bits 16..32) is below `thr`.
    let thr = (v.saturating_sub(gap) as u32) << 16;
    // One block of the walk from the cursors: its result and the cursors
    // after it (a macro: the first block is built outside the loop, so
    // that the Walk is written once per row, not copied from spill slots).
    macro_rules! block {
        () => {{
            // The block's pointers, derived afresh for each block (the code
            // here uses the slices in between): one raw root each for the
            // row's list (with the sentinel), the next row's array and the
            // store (whose fields the block and `finish_long` both write).
            let base = core::ptr::from_mut(&mut *old_list)
                .cast::<Entry>()
                .cast_const();
            let nb = new.as_mut_ptr();
            let sp = core::ptr::from_mut(&mut *store);
            let cp = chains.as_mut_ptr();
            let ctx = FinishCtx::<C, S> {
                store: sp,
                chains: cp,
                th,
                sigma_e2,
            };
            // SAFETY: `sp` comes from `store` (valid, exclusive here): the
            // field addresses only (no read, no reference).
            #[allow(unsafe_code)]
            let (cc, sc, fp, fl, fr) = unsafe {
                (
                    core::ptr::addr_of_mut!((*sp).counters.chains),
                    core::ptr::addr_of_mut!((*sp).counters.rejected_short),
                    core::ptr::addr_of_mut!((*sp).free).cast::<u16>(),
                    core::ptr::addr_of_mut!((*sp).free_len),
                    core::ptr::addr_of_mut!((*sp).fresh),
                )
            };
            let mut w = Walk {
                e_cmp: [(v as u32) << 16, (v as u32) << 16 | 1 << 15],
                p: base.wrapping_add(i),
                pe: base.wrapping_add(len),
                q: nb.wrapping_add(nl),
                last,
                thr,
                u_last: u_last.as_mut_ptr(),
                qe: nb.wrapping_add(C),
                n: C as u32,
                tol,
                v_tag: (v as u32) << 16,
                chains: cp,
                v: v as u32,
                e: edges.as_ptr().wrapping_add(k),
                e_end: edges.as_ptr().wrapping_add(edges.len()),
                chains_counter: cc,
                short_counter: sc,
                free: fp,
                free_len: fl,
                fresh: fr,
                n_min: th.n_min.max(3) as u32,
                qb: nb,
                ctx: core::ptr::from_ref(&ctx).cast::<()>(),
            };
            let r = walk_m4::<C, S>(&mut w);
            (r, w.p as usize, w.q as usize, w.last, w.e as usize)
        }};
    }
    let mut b = block!();
    loop {
        let (r, wp, wq, wlast, we) = b;
        let old = old_list.e.get_mut(..len).unwrap_or(&mut []);
        i = index(wp, old.as_ptr() as usize, E);
        nl = index(wq, new.as_ptr() as usize, E);
        last = wlast;
        if r == 2 {
            break;
        }
        k = index(we, edges.as_ptr() as usize, P);
        if r == 1 {
            // The entry at `i`, left for `carry_one`.
            if let Some(&o) = old.get(i) {
                last = carry_one(o, thr, chains, u_last, store, new, &mut nl, th, sigma_e2);
            }
            i += 1;
            b = block!();
            continue;
        }
        // The point `k` (then the next one): a chain to start (`r == 0`),
        // or the entry at address `r` whose slot is out of range.
        let Some(e) = edges.get(k) else {
            break;
        };
        k += 1;
        let u = e.u_fx;
        let e_tag = m4_tag(v, e.polarity);
        if r != 0 {
            let j = index(r, old.as_ptr() as usize, E);
            if let Some(o) = old.get_mut(j) {
                o.idx = o.slot() as u32 | e_tag;
            }
        } else if let Some(idx) = store.alloc() {
            if let (Some(c), Some(ul)) =
                (chains.get_mut(idx as usize), u_last.get_mut(idx as usize))
            {
                *c = Chain::start(e, v);
                *ul = u;
                insert_sorted!(
                    &mut *new,
                    &mut nl,
                    Entry {
                        key: u,
                        idx: idx as u32 | e_tag,
                    }
                );
                last = new.get(nl.wrapping_sub(1)).map_or(i32::MIN, |e| e.key);
            }
        } else {
            store.counters.chain_overflow = store.counters.chain_overflow.saturating_add(1);
        }
        b = block!();
    }
    // The entries at `i32::MAX` (the block carried those left of it).
    let old = old_list.e.get(..len).unwrap_or(&[]);
    for &o in old.get(i..).unwrap_or(&[]) {
        carry_one(o, thr, chains, u_last, store, new, &mut nl, th, sigma_e2);
    }
    nl
}

/// [`link_row_m4`]'s state for [`walk_m4`] (`repr(C)`: the assembly
/// loads and stores its fields by the offsets checked below).
#[cfg(glance_m4)]
#[repr(C)]
struct Walk {
    /// `e_cmp` of a rising and of a falling point: `v_tag`, and `v_tag |
    /// 1 << 15` (offsets 0, 4; one load indexed by the polarity's byte).
    e_cmp: [u32; 2],
    /// The end of the next row's list so far (8), and the key of its last
    /// entry (its largest; `i32::MIN` if none) (12).
    q: *mut Entry,
    last: i32,
    /// Entries below `thr` are to be finished (16).
    thr: u32,
    /// The chains' last columns, `n` (= `C`) of them (20; `n` at 28).
    u_last: *mut i32,
    /// The end of the next row's array (24).
    qe: *mut Entry,
    n: u32,
    /// The window's half width, 1/[`SUBPIXEL`] px (32).
    tol: i32,
    /// The row `v` in bits 16..32 (36), the chains (40), `v` (44).
    v_tag: u32,
    chains: *mut Chain,
    v: u32,
    /// The next edge point and the end of the row's points (48, 52).
    e: *const EdgePoint,
    e_end: *const EdgePoint,
    /// For a short chain's finish and a chain's start: the counters of
    /// finished and of short chains (56, 60), the free slots' stack and
    /// its length (64, 68), the first never used slot (72), and `N_min`
    /// (at least 3) (76).
    chains_counter: *mut u32,
    short_counter: *mut u32,
    free: *mut u16,
    free_len: *mut usize,
    fresh: *mut usize,
    n_min: u32,
    /// The start of the next row's array (80), for an insertion.
    qb: *mut Entry,
    /// The `FinishCtx<C, S>` for [`finish_long`] (84).
    ctx: *const (),
    /// The next entry of the row's list, and its end (88, 92).
    p: *const Entry,
    pe: *const Entry,
}

/// What [`finish_long`] needs to finish a long chain from inside
/// [`walk_m4`]: the store and the chains (the same raw pointers as the
/// block's), the thresholds and `σ_e²`.
#[cfg(glance_m4)]
struct FinishCtx<'a, const C: usize, const S: usize> {
    store: *mut Store<C, S>,
    chains: *mut Chain,
    th: &'a Thresholds,
    sigma_e2: f32,
}

/// [`walk_m4`]'s call (`BL`, AAPCS) for a chain to finish that is not
/// short: [`Store::finish`] of chain `slot` (`slot < C`, checked again),
/// as [`carry_one`] would, without leaving the block.
#[cfg(glance_m4)]
#[allow(unsafe_code)]
extern "C" fn finish_long<const C: usize, const S: usize>(ctx: *const (), slot: u32) {
    // SAFETY: `ctx` is the `FinishCtx<C, S>` that `link_row_m4` built for
    // the block that calls this (alive on its stack); its `store` and
    // `chains` point at the linker's `Store` and `C` chains, which no
    // reference aliases while the block runs (the block itself does not
    // touch them during the call), so the references made here are
    // exclusive (store) and shared (chains) for the call.
    let ctx = unsafe { &*ctx.cast::<FinishCtx<'_, C, S>>() };
    let store = unsafe { &mut *ctx.store };
    let chains = unsafe { &*ctx.chains.cast::<[Chain; C]>() };
    if let Some(c) = chains.get(slot as usize) {
        store.finish(c, slot as u16, ctx.th, ctx.sigma_e2);
    }
}

#[cfg(glance_m4)]
#[allow(unsafe_code)]
const _: () = {
    use core::mem::offset_of;
    assert!(offset_of!(Walk, e_cmp) == 0 && core::mem::size_of::<[u32; 2]>() == 8);
    assert!(offset_of!(Walk, q) == 8 && offset_of!(Walk, last) == 12);
    assert!(offset_of!(Walk, thr) == 16 && offset_of!(Walk, u_last) == 20);
    assert!(offset_of!(Walk, qe) == 24 && offset_of!(Walk, n) == 28);
    assert!(offset_of!(Walk, tol) == 32 && offset_of!(Walk, v_tag) == 36);
    assert!(offset_of!(Walk, chains) == 40 && offset_of!(Walk, v) == 44);
    assert!(offset_of!(Walk, e) == 48 && offset_of!(Walk, e_end) == 52);
    assert!(offset_of!(Walk, chains_counter) == 56 && offset_of!(Walk, short_counter) == 60);
    assert!(offset_of!(Walk, free) == 64 && offset_of!(Walk, free_len) == 68);
    assert!(offset_of!(Walk, fresh) == 72 && offset_of!(Walk, n_min) == 76);
    assert!(offset_of!(Walk, qb) == 80 && offset_of!(Walk, ctx) == 84);
    assert!(offset_of!(Walk, p) == 88 && offset_of!(Walk, pe) == 92);
    assert!(offset_of!(Entry, key) == 0 && offset_of!(Entry, idx) == 4);
    assert!(core::mem::size_of::<Entry>() == 8);
    // The block reads a point's contrast and sides as one word: the
    // contrast in its low half, the sides in bytes 2 and 3.
    assert!(offset_of!(EdgePoint, contrast) % 4 == 0);
    assert!(offset_of!(EdgePoint, sides) == offset_of!(EdgePoint, contrast) + 2);
    let _types: fn(&EdgePoint) -> (u16, [u8; 2]) = |e| (e.contrast, e.sides);
    // The block reads a point's polarity as its byte: 0 rising, 1 falling.
    // SAFETY: `Polarity` is a one-byte fieldless enum (checked), so the
    // transmute reads its one byte.
    assert!(core::mem::size_of::<Polarity>() == 1);
    assert!(unsafe { core::mem::transmute::<Polarity, u8>(Polarity::Rising) } == 0);
    assert!(unsafe { core::mem::transmute::<Polarity, u8>(Polarity::Falling) } == 1);
};

/// [`link_row_m4`]'s carry of entry `o` when the run leaves it: finish its
/// chain (`idx < thr`) or insert it into `new` (stable, by its new key
/// `u_last[slot]`); returns the key of `new`'s last entry (`i32::MIN` if
/// empty). Out of line: the block leaves only a full free stack or list
/// here, which is rare.
#[cfg(glance_m4)]
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn carry_one<const C: usize, const S: usize>(
    o: Entry,
    thr: u32,
    chains: &[Chain; C],
    u_last: &[i32; C],
    store: &mut Store<C, S>,
    new: &mut [Entry; C],
    nl: &mut usize,
    th: &Thresholds,
    sigma_e2: f32,
) -> i32 {
    let slot = o.slot();
    if o.idx < thr {
        if let Some(c) = chains.get(slot as usize) {
            store.finish(c, slot, th, sigma_e2);
        }
    } else if let Some(&key) = u_last.get(slot as usize) {
        insert_sorted!(new, nl, Entry { key, idx: o.idx });
    }
    new.get(nl.wrapping_sub(1)).map_or(i32::MIN, |e| e.key)
}

/// `walk_m4`'s carry run as assembly lines, for its two copies (before a
/// point's window and after the row's last point): label `$append` appends
/// the entry in `r8`, `r9` at `q` and moves on; label `$test` takes the
/// next entry while it is left of `lo` (`r12`; `$mid` once it is known to
/// be, with the entry in `r8`, `r9`), going to `$done` at the
/// window (or the list's end: the sentinel's key is above every `lo`), to
/// `$finish` for a chain to finish, to `$exit` for one `carry_one` must
/// take (a slot out of range, a full list). An entry whose new key is
/// below `last` is inserted in order (labels 55 to 57, with three words
/// pushed on the stack). It keeps `r11` (the point's column) and uses
/// `r1`, `r8`, `r9`.
#[cfg(glance_m4)]
macro_rules! carry_run_asm {
    ($append:literal, $test:literal, $done:literal, $finish:literal, $exit:literal, $mid:literal) => {
        concat!(
            $append,
            ":\n",
            "strd r8, r9, [r2], #8\n",
            "mov r3, r8\n",
            "adds r0, r0, #8\n",
            $test,
            ":\n",
            "ldrd r8, r9, [r0]\n",
            "cmp r8, r12\n",
            "bge ",
            $done,
            "\n",
            $mid,
            ":\n",
            "cmp r9, r5\n",
            "blo ",
            $finish,
            "\n",
            "ubfx r1, r9, #0, #15\n",
            "cmp r1, #{n}\n",
            "bhs ",
            $exit,
            "\n",
            "ldr r8, [r4, r1, lsl #2]\n",
            "cmp r8, r3\n",
            "blt 55f\n",
            "ldr r1, [lr, #24]\n",
            "cmp r2, r1\n",
            "blo ",
            $append,
            "b\n",
            "b ",
            $exit,
            "\n",
            // The new key is below `last`: the stable insertion moves the
            // entries with a larger key up by one (from `q` down to `qb`),
            // as `insert_sorted!` does; `last` stays.
            "55:\n",
            "ldr r1, [lr, #24]\n",
            "cmp r2, r1\n",
            "bhs ",
            $exit,
            "\n",
            "push {{r3, r5, r12}}\n",
            "ldr r12, [lr, #80]\n",
            "mov r1, r2\n",
            "56:\n",
            "cmp r1, r12\n",
            "bls 57f\n",
            "ldrd r3, r5, [r1, #-8]\n",
            "cmp r3, r8\n",
            "ble 57f\n",
            "strd r3, r5, [r1]\n",
            "subs r1, r1, #8\n",
            "b 56b\n",
            "57:\n",
            "strd r8, r9, [r1]\n",
            "pop {{r3, r5, r12}}\n",
            "adds r2, r2, #8\n",
            "adds r0, r0, #8\n",
            "b ",
            $test,
            "b\n",
        )
    };
}

/// Whether `x` is a Thumb-2 modified immediate that `CMP` takes (an 8-bit
/// value, or one with its top bit set shifted left by at most 24; the
/// replicated byte patterns are not needed here). Tested on hosts.
#[cfg_attr(not(glance_m4), allow(dead_code))]
const fn thumb_imm(x: usize) -> bool {
    if x < 256 {
        return true;
    }
    let mut s = 0;
    while s <= 24 {
        let m = x >> s;
        if m >= 128 && m < 256 && m << s == x {
            return true;
        }
        s += 1;
    }
    false
}

/// `walk_m4`'s finish of a short chain (`r9` = its entry's `idx`; uses
/// `r1`, `r8`, `r9`) as
/// assembly lines, for its two carry runs: at label `$label`, the chain
/// (slot in range, `n < n_min`, room on the free stack; else to label
/// `13` for `carry_one`) is counted as finished and short, its slot
/// pushed on the free stack, and the walk goes on at `$back`.
#[cfg(glance_m4)]
macro_rules! short_finish_asm {
    ($label:literal, $back:literal) => {
        concat!(
            $label,
            ":\n",
            "ubfx r1, r9, #0, #15\n",
            "cmp r1, #{n}\n",
            "bhs 13b\n",
            "ldr r8, [lr, #40]\n",
            "add r8, r8, r1, lsl #6\n",
            "ldr r8, [r8, #32]\n",
            "ldr r9, [lr, #76]\n",
            "cmp r8, r9\n",
            "bhs 58f\n",
            "ldr r8, [lr, #68]\n",
            "ldr r9, [r8]\n",
            "cmp r9, #{n}\n",
            "bhs 13b\n",
            "ldr r8, [lr, #64]\n",
            "strh r1, [r8, r9, lsl #1]\n",
            "adds r9, r9, #1\n",
            "ldr r8, [lr, #68]\n",
            "str r9, [r8]\n",
            "ldr r8, [lr, #56]\n",
            "ldr r9, [r8]\n",
            "adds r9, r9, #1\n",
            "it cs\n",
            "mvncs r9, #0\n",
            "str r9, [r8]\n",
            "ldr r8, [lr, #60]\n",
            "ldr r9, [r8]\n",
            "adds r9, r9, #1\n",
            "it cs\n",
            "mvncs r9, #0\n",
            "str r9, [r8]\n",
            "adds r0, r0, #8\n",
            "b ",
            $back,
            "\n",
            // A long chain (slot r1): `finish_long(ctx, slot)`, with `p`,
            // `q`, `last` kept in `w` and `r12`, `lr` on the stack (the
            // callee keeps r4, r5, r8..r11).
            "58:\n",
            "str r0, [lr, #88]\n",
            "strd r2, r3, [lr, #8]\n",
            "push {{r12, lr}}\n",
            "ldr r0, [lr, #84]\n",
            "bl {finish}\n",
            "pop {{r12, lr}}\n",
            "ldr r0, [lr, #88]\n",
            "ldrd r2, r3, [lr, #8]\n",
            "adds r0, r0, #8\n",
            "b ",
            $back,
            "\n",
        )
    };
}

/// [`link_row_m4`]'s walk from the point `w.e` on, one block of assembly.
///
/// Per point at column `u`, the carry run (17 instructions per entry):
/// while the next entry `*p` has a key below `u − tol` (the sentinel at
/// `pe` ends it), its slot `s` is below `n`, and either its chain is to be
/// finished (`idx < thr`) and is short (`n < n_min`; 32 instructions: the
/// two counters and the free stack, as `Store::finish`), or `q < qe`:
/// finish it, or insert `(u_last[s], idx)` into the next row's list
/// (stable; an append at `q` if the new key is at least `last`, else
/// entries move up as in `insert_sorted!`). A chain to finish that is not
/// short is finished by a call of [`finish_long`] (`BL`, about 10
/// instructions around it). An entry left of the window for another
/// reason (a full free stack or list) returns 1 (for [`carry_one`]).
/// Then the window (15 instructions per entry in it): the nearest entry
/// from `p` on with key at most `u + tol` whose chain is free for the
/// point (`x = idx ^ e_cmp`, `e_cmp = v_tag | falling << 15`, has bit 15
/// set, the same polarity, and bits 16..32 not all clear, last row not
/// `v`), the first on ties. If there is one, its tag becomes `slot |
/// m4_tag(v, polarity)`, `u_last[slot] = u`, and the point is added to
/// chain `slot` as the portable `Chain::add` does (about 38 instructions,
/// `LDM`/`STM` of the sums); if `slot >= n` the entry's address is
/// returned instead. If there is none, a chain starts as `Store::alloc`
/// and `Chain::start` do (about 45 instructions) when a slot is free and
/// the entry `(u, slot | m4_tag(v, polarity))` can be appended to the
/// next row's list; else returns 0 (for `link_row_m4`). After the last
/// point the same carry run with `lo = i32::MAX`, then returns 2. `w.p`,
/// `w.q`, `w.last` and `w.e` follow.
#[cfg(glance_m4)]
#[allow(unsafe_code)]
#[inline(never)]
fn walk_m4<const C: usize, const S: usize>(w: &mut Walk) -> usize {
    let res: usize;
    // SAFETY: `w` is `repr(C)` (the offsets checked above) and set up by
    // `link_row_m4` from its slices and `Store`'s fields just before the
    // block: `p .. pe` are entries of the row's list, `q .. qe` the free
    // part of the next row's array (different arrays, both moved only by
    // whole entries within them), `e .. e_end` the row's points,
    // `u_last`, `chains` and `free` arrays of `n` (= `C`) elements, the
    // other pointers single fields; the row's list has one more entry at
    // `pe`, the sentinel (`List`, `SENTINEL`), and `qb .. qe` is the whole
    // next row's array. The block reads entries of the row's list only up
    // to `pe` (a carry run and a window scan stop at the sentinel's key,
    // `i32::MAX`, or at `pe` if the window's end is `i32::MAX`), writes
    // `[q, q + 8)` only while `q < qe` (an insertion moves entries of
    // `qb .. q` up by one, reading `[c − 8, c)` only for `c > qb`), reads a
    // point (`u_fx`, `contrast`, `polarity`, `sides` at their
    // `offset_of!`) only while `e < e_end`, reads or writes `u_last[s]`,
    // chain `s` (64 bytes, `repr(C)`, offsets checked at `Chain`) and
    // `free[f]` only for `s < n`, `f < n`. It writes the entries it
    // appends, the tag of the entry it picks, the chains it adds to or
    // starts and their `u_last` elements, the two counters, `free`,
    // `free_len`, `fresh`, and `w.p`, `w.q`, `w.last`, `w.e`; nothing
    // else, but for its call of `finish_long` (AAPCS, stack aligned as at
    // the block's entry, r4..r11 kept by the callee), which writes what
    // `Store::finish` writes (the segments, counters and free stack, by
    // the same raw pointers: `w` holds `p`, `q`, `last` meanwhile). It
    // pushes three words on the stack (an insertion) or two (the call)
    // and pops them; it sets the condition flags (and GE, by `UQSUB16`).
    unsafe {
        core::arch::asm!(
            "ldr r0, [lr, #88]",
            "ldr r10, [lr, #48]",
            "b 10f",
            // The window from p on: r12 = hi, r5 = e_cmp, r4 = best
            // distance, r3 = best, r2 = the scan.
            // The scan stops at the first key above hi: at the sentinel at
            // the latest, unless hi = i32::MAX (then the scan at 22 bounds
            // it by the list's end, r1).
            "14:",
            "strd r2, r3, [lr, #8]",
            "59:",
            "ldr r12, [lr, #32]",
            "add r12, r11, r12",
            "ldrb r5, [r10, #{op}]",
            "ldr r5, [lr, r5, lsl #2]",
            "mvn r4, #0x80000000",
            "movs r3, #0",
            "mov r2, r0",
            "cmp r12, r4",
            "bne 16f",
            "ldr r1, [lr, #92]",
            "b 23f",
            "15:",
            "adds r2, r2, #8",
            "16:",
            "ldrd r8, r9, [r2]",
            "cmp r8, r12",
            "bgt 17f",
            "subs r8, r8, r11",
            "it mi",
            "rsbmi r8, r8, #0",
            "cmp r8, r4",
            "bge 15b",
            "eor r9, r9, r5",
            "lsrs r9, r9, #16",
            "itt hi",
            "movhi r3, r2",
            "movhi r4, r8",
            "b 15b",
            "17:",
            "cmp r3, #0",
            "beq 18f",
            // Add the point to the chain of entry r3: its slot r9.
            "ldr r9, [r3, #4]",
            "ubfx r9, r9, #0, #15",
            "cmp r9, #{n}",
            "bhs 19f",
            "eor r5, r5, #0x8000",
            "orr r5, r5, r9",
            "str r5, [r3, #4]",
            "ldr r8, [lr, #20]",
            "str r11, [r8, r9, lsl #2]",
            "ldr r8, [lr, #40]",
            "add r3, r8, r9, lsl #6",
            // r2 = du, r4 = dv (v − v_first, saturated), then the sums:
            // svv, su at 0 and suv, suu at 16 (four words each), n, sv,
            // sk, si at 32 (five words).
            "ldr r8, [r3, #52]",
            "sub r2, r11, r8",
            "ldrh r8, [r3, #56]",
            "ldr r9, [lr, #44]",
            "uqsub16 r4, r9, r8",
            "strh r9, [r3, #58]",
            "ldm r3!, {{r5, r8, r9, r11}}",
            "umlal r5, r8, r4, r4",
            "adds r9, r9, r2",
            "adc r11, r11, r2, asr #31",
            "stmdb r3, {{r5, r8, r9, r11}}",
            "ldm r3!, {{r5, r8, r9, r11}}",
            "smlal r5, r8, r2, r4",
            "smlal r9, r11, r2, r2",
            "stmdb r3, {{r5, r8, r9, r11}}",
            "ldm r3, {{r5, r8, r9, r11, r12}}",
            "adds r5, r5, #1",
            "add r8, r8, r4",
            // The point's contrast and sides, one word (checked below).
            "ldr r4, [r10, #{oc}]",
            "uxtah r9, r9, r4",
            "uxtab r11, r11, r4, ror #16",
            "add r12, r12, r4, lsr #24",
            "stm r3, {{r5, r8, r9, r11, r12}}",
            "add r10, r10, #{pe}",
            // Next point (after an add, without a branch).
            "10:",
            "ldr r8, [lr, #52]",
            "cmp r10, r8",
            "bhs 30f",
            "ldr r11, [r10, #{ou}]",
            "ldr r12, [lr, #32]",
            "sub r12, r11, r12",
            // No entry to carry: the window (q and last stay in `w`).
            "ldrd r8, r9, [r0]",
            "cmp r8, r12",
            "bge 59b",
            "ldrd r2, r3, [lr, #8]",
            "ldrd r5, r4, [lr, #16]",
            "b 60f",
            // The carry run to lo = r12.
            carry_run_asm!("11", "12", "14b", "20f", "13f", "60"),
            // An entry left of the window for `carry_one`.
            "13:",
            "strd r2, r3, [lr, #8]",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "movs r0, #1",
            "b 40f",
            // No chain: start one in slot r4 (the free stack's top, else
            // the first never used) if it can be appended to the next
            // row's list; else `link_row_m4` starts it.
            "18:",
            "ldrd r2, r3, [lr, #8]",
            "cmp r11, r3",
            "blt 28f",
            "ldr r8, [lr, #24]",
            "cmp r2, r8",
            "bhs 28f",
            "ldr r8, [lr, #68]",
            "ldr r9, [r8]",
            "subs r9, r9, #1",
            "blo 25f",
            "cmp r9, #{n}",
            "bhs 28f",
            "ldr r4, [lr, #64]",
            "ldrh r4, [r4, r9, lsl #1]",
            "cmp r4, #{n}",
            "bhs 28f",
            "str r9, [r8]",
            "b 26f",
            "25:",
            "ldr r8, [lr, #72]",
            "ldr r4, [r8]",
            "cmp r4, #{n}",
            "bhs 28f",
            "adds r9, r4, #1",
            "str r9, [r8]",
            "26:",
            "ldr r8, [lr, #40]",
            "add r8, r8, r4, lsl #6",
            "movs r9, #0",
            "movs r12, #0",
            "strd r9, r12, [r8]",
            "strd r9, r12, [r8, #8]",
            "strd r9, r12, [r8, #16]",
            "strd r9, r12, [r8, #24]",
            "movs r9, #1",
            "strd r9, r12, [r8, #32]",
            "ldrh r9, [r10, #{oc}]",
            "ldrb r12, [r10, #{os0}]",
            "strd r9, r12, [r8, #40]",
            "ldrb r9, [r10, #{os1}]",
            "strd r9, r11, [r8, #48]",
            // v_first = v_last = v, the polarity (and zero padding).
            "ldr r9, [lr, #44]",
            "orr r9, r9, r9, lsl #16",
            "ldrb r12, [r10, #{op}]",
            "strd r9, r12, [r8, #56]",
            "ldr r8, [lr, #20]",
            "str r11, [r8, r4, lsl #2]",
            "eor r5, r5, #0x8000",
            "orr r5, r5, r4",
            "strd r11, r5, [r2], #8",
            "strd r2, r11, [lr, #8]",
            "add r10, r10, #{pe}",
            "b 10b",
            "28:",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "movs r0, #0",
            "b 40f",
            // A chain to finish (r9 = its entry's idx): a short one here,
            // then back to the run at 12; else for `carry_one`.
            short_finish_asm!("20", "12b"),
            // A chain to finish (r9 = its entry's idx): a short one here,
            // then back to the run at 32; else for `carry_one`.
            short_finish_asm!("21", "32f"),
            // A slot out of range: the entry to `link_row_m4`.
            "19:",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "mov r0, r3",
            "b 40f",
            // The window scan of 15 with hi = i32::MAX, to the list's end.
            "22:",
            "adds r2, r2, #8",
            "23:",
            "cmp r2, r1",
            "bhs 17b",
            "ldrd r8, r9, [r2]",
            "cmp r8, r12",
            "bgt 17b",
            "subs r8, r8, r11",
            "it mi",
            "rsbmi r8, r8, #0",
            "cmp r8, r4",
            "bge 22b",
            "eor r9, r9, r5",
            "lsrs r9, r9, #16",
            "itt hi",
            "movhi r3, r2",
            "movhi r4, r8",
            "b 22b",
            // After the last point: the carry run to i32::MAX.
            "30:",
            "ldrd r2, r3, [lr, #8]",
            "ldrd r5, r4, [lr, #16]",
            "mvn r12, #0x80000000",
            "b 32f",
            carry_run_asm!("31", "32", "34f", "21b", "13b", "62"),
            "34:",
            "strd r2, r3, [lr, #8]",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "movs r0, #2",
            "40:",
            ou = const core::mem::offset_of!(EdgePoint, u_fx),
            oc = const core::mem::offset_of!(EdgePoint, contrast),
            op = const core::mem::offset_of!(EdgePoint, polarity),
            os0 = const core::mem::offset_of!(EdgePoint, sides),
            os1 = const core::mem::offset_of!(EdgePoint, sides) + 1,
            pe = const core::mem::size_of::<EdgePoint>(),
            finish = sym finish_long::<C, S>,
            n = const {
                assert!(thumb_imm(C), "walk_m4 compares with C as an immediate");
                C
            },
            in("lr") w as *mut Walk,
            lateout("r0") res,
            out("r1") _,
            out("r2") _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
            out("r8") _,
            out("r9") _,
            out("r10") _,
            out("r11") _,
            out("r12") _,
            // `finish_long` (AAPCS) may change s0..s15 too (r0..r3, r12
            // are outputs above, lr is restored).
            out("s0") _,
            out("s1") _,
            out("s2") _,
            out("s3") _,
            out("s4") _,
            out("s5") _,
            out("s6") _,
            out("s7") _,
            out("s8") _,
            out("s9") _,
            out("s10") _,
            out("s11") _,
            out("s12") _,
            out("s13") _,
            out("s14") _,
            out("s15") _,
        );
    }
    res
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec::Vec;

    use crate::testkit::SplitMix64;

    /// `SplitMix64` with a bounded draw.
    struct Mix(SplitMix64);

    impl Mix {
        fn below(&mut self, n: u64) -> u64 {
            self.0.next_u64() % n
        }
    }

    /// Rows of edge points (increasing column): a few near-vertical lines
    /// with broken stretches, plus texture points of either polarity.
    fn rows(seed: u64, n_rows: usize) -> Vec<Vec<EdgePoint>> {
        let mut r = Mix(SplitMix64::new(seed));
        let lines: Vec<(i32, i32, Polarity)> = (0..12)
            .map(|k| {
                let pol = if r.below(2) == 0 {
                    Polarity::Rising
                } else {
                    Polarity::Falling
                };
                (k * 2_600 + 900, r.below(40) as i32 - 20, pol)
            })
            .collect();
        (0..n_rows)
            .map(|v| {
                let mut row: Vec<EdgePoint> = Vec::new();
                for &(u0, du, pol) in &lines {
                    if r.below(8) != 0 {
                        row.push(EdgePoint {
                            u_fx: u0 + du * v as i32 + r.below(200) as i32 - 100,
                            contrast: 20 + r.below(200) as u16,
                            polarity: pol,
                            sides: [r.below(256) as u8, r.below(256) as u8],
                        });
                    }
                }
                for _ in 0..r.below(30) {
                    row.push(EdgePoint {
                        u_fx: r.below(32_000) as i32,
                        contrast: 1 + r.below(255) as u16,
                        polarity: if r.below(2) == 0 {
                            Polarity::Rising
                        } else {
                            Polarity::Falling
                        },
                        sides: [r.below(256) as u8, r.below(256) as u8],
                    });
                }
                row.sort_by_key(|e| e.u_fx);
                row
            })
            .collect()
    }

    /// Segments (rows relative to the first row `v0`, `v̄` left out) and
    /// counters of one linker fed `rows` from row `v0` on.
    fn link<const C: usize, const S: usize>(
        rows: &[Vec<EdgePoint>],
        v0: u16,
    ) -> (Vec<Segment>, LinkCounters) {
        let mut th = Thresholds::DEFAULT;
        th.n_min = 4;
        let mut l: Linker<C, S> = Linker::new();
        for (k, row) in rows.iter().enumerate() {
            l.push_row(v0 + k as u16, row, &th, 0.01, 0);
        }
        l.flush(&th, 0.01);
        let segs = l
            .segments()
            .iter()
            .map(|s| Segment {
                v_top: s.v_top - v0,
                v_bot: s.v_bot - v0,
                v_mean: 0.0,
                ..*s
            })
            .collect();
        (segs, l.counters())
    }

    #[test]
    fn thumb_immediates_are_the_encodable_ones() {
        // The Thumb-2 modified immediates without the replicated patterns:
        // 0..=255, and 1bcdefgh shifted left by 1..=24.
        let mut all = std::collections::BTreeSet::new();
        all.extend(0..256usize);
        for m in 128..256usize {
            for s in 1..=24 {
                all.insert(m << s);
            }
        }
        for x in 0..(1usize << 20) {
            assert_eq!(thumb_imm(x), all.contains(&x), "{x}");
        }
        for &x in &all {
            assert!(thumb_imm(x), "{x}");
        }
        assert!(thumb_imm(96) && thumb_imm(1 << 15) && !thumb_imm(257) && !thumb_imm(1000 + 1));
    }

    #[test]
    fn u64_to_f32_rounds_as_the_cast() {
        let mut r = SplitMix64::new(7);
        let check = |x: u64| {
            assert_eq!(u64_to_f32(x).to_bits(), (x as f32).to_bits(), "{x:#x}");
            let y = x as i64;
            assert_eq!(i64_to_f32(y).to_bits(), (y as f32).to_bits(), "{y}");
        };
        for k in 0..64 {
            let p = 1u64 << k;
            // Powers of two, their neighbours, and the ties around every
            // rounding position (25 significant bits, then more).
            for d in [0, 1, 2, 3] {
                check(p.wrapping_add(d));
                check(p.wrapping_sub(d));
            }
            for t in 0..40 {
                let tie = p | p.checked_shr(24 + t).unwrap_or(0);
                check(tie);
                check(tie.wrapping_add(1));
                check(tie.wrapping_sub(1));
                check(tie | 1);
            }
        }
        for _ in 0..200_000 {
            let x = r.next_u64();
            check(x);
            check(x >> (x % 64));
            check(x & 0xffff_ff80_0000_0000);
            check((x & 0xffff_ff80_0000_0000) | 1 << (x % 39));
        }
        check(u64::MAX);
        check(i64::MIN as u64);
        check(i64::MAX as u64);
    }

    #[test]
    fn fit_moments_in_i64_are_the_exact_ones() {
        // The i64 moments, where given, equal the i128 ones: at the bounds
        // of `moments_i64` and at random sums below and above them.
        let mut r = SplitMix64::new(11);
        const B: u64 = 1 << 46;
        let pick = |r: &mut SplitMix64, lim: u64| match r.next_u64() % 4 {
            0 => lim - 1,
            1 => lim,
            2 => r.next_u64() % lim,
            _ => r.next_u64() >> (r.next_u64() % 64),
        };
        let mut given = 0;
        for _ in 0..100_000 {
            let sign = |r: &mut SplitMix64, x: u64| {
                if r.next_u64() % 2 == 0 {
                    x as i64
                } else {
                    (x as i64).wrapping_neg()
                }
            };
            let c = Chain {
                n: pick(&mut r, 1 << 16) as u32,
                svv: pick(&mut r, B),
                suv: {
                    let x = pick(&mut r, B);
                    sign(&mut r, x)
                },
                suu: pick(&mut r, B) as i64,
                sv: pick(&mut r, 1 << 31) as u32,
                su: {
                    let x = pick(&mut r, 1 << 31);
                    sign(&mut r, x)
                },
                ..Chain::EMPTY
            };
            let Some((a, b, cc)) = c.moments_i64() else {
                continue;
            };
            given += 1;
            let ni = c.n as i128;
            let (sv, su) = (c.sv as i128, c.su as i128);
            assert_eq!(a as i128, ni * c.svv as i128 - sv * sv, "{c:?}");
            assert_eq!(b as i128, ni * c.suv as i128 - su * sv, "{c:?}");
            assert_eq!(cc as i128, ni * c.suu as i128 - su * su, "{c:?}");
        }
        assert!(given > 1_000, "{given}");
    }

    #[test]
    fn rows_beyond_max_rows_link_as_rows_below() {
        // From row 0 the host walk decides from the entries' tags; beyond
        // MAX_ROWS it reads the chains: both must link alike, with ample
        // and with exhausted capacities.
        for seed in 0..4 {
            let rows = rows(seed, 300);
            let low = link::<1024, 256>(&rows, 0);
            let high = link::<1024, 256>(&rows, MAX_ROWS as u16 + 100);
            assert!(low.0.len() > 5, "seed {seed}: {} segments", low.0.len());
            assert_eq!(low, high, "seed {seed}");
            let low = link::<24, 8>(&rows, 0);
            let high = link::<24, 8>(&rows, MAX_ROWS as u16 + 100);
            assert!(low.1.chain_overflow > 0 && low.1.segment_overflow > 0);
            assert_eq!(low, high, "seed {seed}, small capacities");
        }
    }
}

//! The chain fit: a chain's exact integer running sums, the streaming
//! least-squares line `u = a + c (v − v̄)` of a finished chain and its
//! acceptance tests (`N_min`, `c_max`, `r_max`), and the store of the
//! accepted segments.

use super::{LinkCounters, Segment};
use crate::arch::i64_to_f32;
use crate::config::Thresholds;
use crate::edge::{EdgePoint, Polarity, SUBPIXEL};

/// An active chain: running sums of its edge points, relative to its first
/// point (`du` in 1/[`SUBPIXEL`] px, `dv` in rows).
#[cfg(not(glance_m4))]
#[derive(Clone, Copy, Debug)]
pub(crate) struct Chain {
    pub(crate) u_first: i32,
    /// Last column (hosts; the Cortex-M4 keeps it in [`Linker`](super::Linker)'s
    /// `u_last`, next to the other chains' last columns).
    pub(crate) u_last: i32,
    pub(crate) v_first: u16,
    pub(crate) v_last: u16,
    pub(crate) polarity: Polarity,
    pub(crate) n: u32,
    pub(crate) sv: u32,
    pub(crate) svv: u64,
    pub(crate) su: i64,
    pub(crate) suv: i64,
    pub(crate) suu: i64,
    pub(crate) sk: u32,
    /// Sums of the side intensities `[left, right]`, grey levels.
    pub(crate) si: [u32; 2],
}

/// An active chain (Cortex-M4): its layout is the assembly's.
#[cfg(glance_m4)]
pub(crate) use crate::arch::cortex_m4::link::Chain;

impl Chain {
    pub(crate) const EMPTY: Chain = Chain {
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

    pub(crate) fn start(e: &EdgePoint, v: u16) -> Chain {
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
    pub(crate) fn add(&mut self, e: &EdgePoint, v: u16) {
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
    pub(crate) fn is_short(&self, th: &Thresholds) -> bool {
        self.n < th.n_min.max(3) as u32
    }

    /// `(n·S_vv, n·S_uv, n·S_uu)` (exact) by i64 arithmetic, when the sums
    /// are small enough for every product and difference to be exact:
    /// `n < 2^16`, `svv`, `|suv|`, `suu` (as unsigned) below `2^46` and
    /// `sv`, `|su|` below `2^31`, so that each product is below `2^62` in
    /// magnitude and each difference below `2^63` (every chain of an image
    /// at most 512 px wide and [`MAX_ROWS`](super::MAX_ROWS) high: `|du| < 2^17`, `n <=
    /// 2^12`, so `suu < 2^46`). `None` otherwise (the caller uses i128).
    #[inline(always)]
    pub(crate) fn moments_i64(&self) -> Option<(i64, i64, i64)> {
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
    pub(crate) fn segment(&self, th: &Thresholds, sigma_e2: f32) -> Result<Segment, Reject> {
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

/// `√x`, correctly rounded ([`crate::arch::sqrtf`]: the FPU's `VSQRT.F32`
/// on the Cortex-M4F, five instructions instead of about 110 per fitted
/// chain).
#[inline(always)]
fn sqrt(x: f32) -> f32 {
    crate::arch::sqrtf(x)
}

/// Why a finished chain is not a segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Reject {
    Short,
    Slanted,
    Residual,
}

/// What finishing a chain writes: the free chain slots, the segments and
/// the counters.
#[derive(Clone, Debug)]
pub(crate) struct Store<const C: usize, const S: usize> {
    /// Freed slots (a stack) ...
    pub(crate) free: [u16; C],
    pub(crate) free_len: usize,
    /// ... and slots `fresh..C`, never used since the reset (so a new or
    /// reset linker is all zero bytes and resets in O(1)).
    pub(crate) fresh: usize,
    pub(crate) segments: [Segment; S],
    pub(crate) seg_len: usize,
    pub(crate) counters: LinkCounters,
}

impl<const C: usize, const S: usize> Store<C, S> {
    /// A free chain slot: the last freed one, else the next never used.
    #[inline(always)]
    pub(crate) fn alloc(&mut self) -> Option<u16> {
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
    pub(crate) fn finish(&mut self, chain: &Chain, idx: u16, th: &Thresholds, sigma_e2: f32) {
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
    pub(crate) fn release(&mut self, idx: u16) {
        if let Some(f) = self.free.get_mut(self.free_len) {
            *f = idx;
            self.free_len += 1;
        }
    }

    /// [`Store::finish`] for a chain long enough to be fitted.
    #[inline(never)]
    pub(crate) fn finish_fit(&mut self, chain: &Chain, idx: u16, th: &Thresholds, sigma_e2: f32) {
        let c = &mut self.counters;
        c.chains = c.chains.saturating_add(1);
        match chain.segment(th, sigma_e2) {
            Ok(seg) => {
                if let Some(slot) = self.segments.get_mut(self.seg_len) {
                    *slot = seg;
                    self.seg_len += 1;
                } else {
                    // Full: one segment is dropped either way, and it is
                    // the one with the fewest edge points (the new one on
                    // a tie), so a full table keeps the longest segments
                    // of the frame, not its upper rows'.
                    c.segment_overflow = c.segment_overflow.saturating_add(1);
                    let stored = self.segments.get_mut(..self.seg_len).unwrap_or(&mut []);
                    let mut shortest: Option<&mut Segment> = None;
                    for s in stored.iter_mut() {
                        if shortest.as_ref().is_none_or(|m| s.n < m.n) {
                            shortest = Some(s);
                        }
                    }
                    if let Some(m) = shortest {
                        if seg.n > m.n {
                            *m = seg;
                        }
                    }
                }
            }
            Err(Reject::Short) => c.rejected_short = c.rejected_short.saturating_add(1),
            Err(Reject::Slanted) => c.rejected_slanted = c.rejected_slanted.saturating_add(1),
            Err(Reject::Residual) => c.rejected_residual = c.rejected_residual.saturating_add(1),
        }
        self.release(idx);
    }
}

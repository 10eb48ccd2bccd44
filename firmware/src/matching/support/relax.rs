//! The relaxation of [`Support`]: each segment's neighbours, the
//! compatibility of their hypotheses, and the Jacobi steps of
//! `w_i(h) ← w_i(h) · (1 + β Σ_j max w_j(h'))` with renormalisation.

use super::{Support, DISPARITY_STEPS, MAX_SUPPORT_ITERATIONS, WEIGHT_ONE};
use crate::arch::{fmax, fmax_num};
use crate::config::Config;
use crate::segment::Segment;
use crate::MAX_HYPOTHESES;

/// A neighbour `j` of a left segment `i` in [`Support`], with the
/// compatibility of their hypotheses: bit `k · K + k'` is set when
/// hypothesis `k` of `i` is compatible with hypothesis `k'` of `j`
/// (`K` = [`MAX_HYPOTHESES`]). Neighbours with no compatible hypothesis
/// give no support and are not stored.
#[derive(Clone, Copy, Debug)]
pub(super) struct Pair {
    /// Left segment index of the neighbour.
    pub(super) j: u16,
    /// Compatibility bits.
    pub(super) mask: u16,
}

const _: () = assert!(MAX_HYPOTHESES * MAX_HYPOTHESES <= 16);

/// Neighbour `k` of [`Support`]'s pool: `pairs[k]`, then two a word in
/// `extra` (`j` in bits 0..16 and `mask` in bits 16..32 of each half).
#[inline(always)]
fn get_pair(pairs: &[Pair], extra: &[u64], k: usize) -> Option<Pair> {
    match pairs.get(k) {
        Some(&p) => Some(p),
        None => {
            let e = k - pairs.len();
            let half = (*extra.get(e / 2)? >> (32 * (e % 2))) as u32;
            Some(Pair {
                j: half as u16,
                mask: (half >> 16) as u16,
            })
        }
    }
}

/// Store neighbour `k` (see [`get_pair`]); false if there is no room.
fn put_pair(pairs: &mut [Pair], extra: &mut [u64], k: usize, p: Pair) -> bool {
    if let Some(slot) = pairs.get_mut(k) {
        *slot = p;
        return true;
    }
    let e = k - pairs.len();
    let Some(w) = extra.get_mut(e / 2) else {
        return false;
    };
    let shift = 32 * (e % 2);
    let half = (p.j as u64 | (p.mask as u64) << 16) << shift;
    *w = (*w & !(0xFFFF_FFFFu64 << shift)) | half;
    true
}

/// How far, px, a left segment's fitted column can be from its `u_mean`
/// at the row where [`Support`] compares it with a neighbour (within its
/// rows, or up to half the gap `gap` beyond them), plus 1 px of slack; NaN
/// when the slope or the mean row is not finite.
fn reach(s: &Segment, gap: u16) -> f32 {
    let rows = fmax(s.v_mean - s.v_top as f32, s.v_bot as f32 - s.v_mean);
    libm::fabsf(s.slope) * (rows + 0.5 * gap as f32 + 1.0) + 1.0
}

/// Recorded disparities (1/16 px, 0 = none) in px.
fn disparities_px(ds: &[u16; MAX_HYPOTHESES]) -> [f32; MAX_HYPOTHESES] {
    let mut d = [0.0f32; MAX_HYPOTHESES];
    for (x, &q) in d.iter_mut().zip(ds.iter()) {
        *x = q as f32 / DISPARITY_STEPS;
    }
    d
}

/// PMF's disparity-gradient test of two hypotheses whose disparities
/// differ by `dd` px, on left segments `du` px apart:
/// `|dd| <= dg · max(|du − dd/2|, 1)` (the cyclopean separation).
#[inline(always)]
fn compatible(du: f32, dd: f32, dg: f32) -> bool {
    let sep = fmax_num(libm::fabsf(du - 0.5 * dd), 1.0);
    libm::fabsf(dd) <= dg * sep
}

impl<const S: usize> Support<S> {
    /// [`relax`](Self::relax) with at most `pool` neighbours kept (the tests
    /// compare a full pool, a partly full one and none).
    pub(crate) fn relax_with(
        &mut self,
        cfg: &Config,
        lefts: &[Segment],
        pool: usize,
        extra: &mut [u64],
    ) -> bool {
        let th = &cfg.thresholds;
        if !Self::enabled(cfg) {
            return false;
        }
        let beta = th.support;
        let radius = th.support_radius;
        let gap = th.support_gap;
        let dg = th.support_dg;
        let n = self.len.min(lefts.len()).min(S).min(u16::MAX as usize + 1);
        let steps = th.support_iterations.min(MAX_SUPPORT_ITERATIONS);
        let key = |i: u16| lefts.get(i as usize).map_or(f32::NAN, |s| s.u_mean);
        let order = self.order.get_mut(..n).unwrap_or(&mut []);
        for (k, o) in order.iter_mut().enumerate() {
            *o = k as u16;
        }
        // `total_cmp` is a total order (NaN columns sort to the ends).
        order.sort_unstable_by(|&a, &b| key(a).total_cmp(&key(b)));
        self.reach_max = lefts
            .iter()
            .take(n)
            .map(|s| reach(s, gap))
            .filter(|r| r.is_finite())
            .fold(0.0, f32::max);
        let lent = self.find_pairs(n, lefts, radius, gap, dg, pool, extra);
        for _ in 0..steps {
            let src = self.current & 1;
            let dst = src ^ 1;
            let mut at = 0;
            for i in 0..n {
                let new = if i < self.cached {
                    let count = self.pair_count.get(i).map_or(0, |&c| c as usize);
                    at += count;
                    self.step_cached(i, src, beta, at - count..at, extra)
                } else {
                    self.step(i, n, lefts, src, beta, radius, gap, dg)
                };
                if let Some(w) = self.weight.get_mut(dst).and_then(|b| b.get_mut(i)) {
                    *w = new;
                }
            }
            self.current = dst;
        }
        lent
    }

    /// The slice of `order` (the first `n`) whose `u_mean` can be within
    /// the radius of left segment `l` (all of it when the bounds are not
    /// finite).
    fn window<'a>(
        order: &'a [u16; S],
        reach_max: f32,
        n: usize,
        lefts: &[Segment],
        l: &Segment,
        radius: f32,
        gap: u16,
    ) -> &'a [u16] {
        let order = order.get(..n).unwrap_or(&[]);
        let slack = radius + reach(l, gap) + reach_max;
        let (lo, hi) = (l.u_mean - slack, l.u_mean + slack);
        let key = |o: u16| lefts.get(o as usize).map_or(f32::NAN, |s| s.u_mean);
        if lo.is_finite() && hi.is_finite() {
            let first = order.partition_point(|&o| key(o).total_cmp(&lo).is_lt());
            let end = order.partition_point(|&o| key(o).total_cmp(&hi).is_le());
            order.get(first..end.max(first)).unwrap_or(&[])
        } else {
            order
        }
    }

    /// Whether left segment `j` (`lefts[j]`, recorded) is a neighbour of
    /// left segment `i` (`l`): another segment with a hypothesis, rows
    /// within `gap` of each other, and columns within `radius` px at the
    /// middle of the shared rows. Then `j`'s recorded disparities and the
    /// column difference `du = u_l − u_j`, px, there.
    fn neighbour(
        &self,
        i: usize,
        l: &Segment,
        j: usize,
        lefts: &[Segment],
        radius: f32,
        gap: u16,
    ) -> Option<(&[u16; MAX_HYPOTHESES], f32)> {
        let (r, dj) = (lefts.get(j)?, self.disparity.get(j)?);
        if j == i
            || dj.first().is_none_or(|&q| q == 0)
            || r.v_top > l.v_bot.saturating_add(gap)
            || l.v_top > r.v_bot.saturating_add(gap)
        {
            return None;
        }
        let v_m = 0.5 * (l.v_top.max(r.v_top) as f32 + l.v_bot.min(r.v_bot) as f32);
        let du = l.u_at(v_m) - r.u_at(v_m);
        // NaN: not a neighbour.
        (libm::fabsf(du) <= radius).then_some((dj, du))
    }

    /// Fill `pairs` with the neighbours of the first `n` left segments
    /// (those with at least two hypotheses; the others keep their weights)
    /// and the compatibility of their hypotheses, as [`step`](Self::step)
    /// finds them, until the pool (`S`, then two a word in `extra`; at most
    /// `pool`) is full; sets `cached`. True if it wrote to `extra`.
    #[allow(clippy::too_many_arguments)]
    fn find_pairs(
        &mut self,
        n: usize,
        lefts: &[Segment],
        radius: f32,
        gap: u16,
        dg: f32,
        pool: usize,
        extra: &mut [u64],
    ) -> bool {
        let cap = S.saturating_add(2 * extra.len()).min(pool);
        let mut len = 0usize;
        self.cached = 0;
        for i in 0..n {
            let (Some(l), Some(&ds)) = (lefts.get(i), self.disparity.get(i)) else {
                return len > S;
            };
            let mut count = 0u8;
            if ds.get(1).is_some_and(|&q| q != 0) {
                let d = disparities_px(&ds);
                for &o in Self::window(&self.order, self.reach_max, n, lefts, l, radius, gap) {
                    let j = o as usize;
                    let Some((dj, du)) = self.neighbour(i, l, j, lefts, radius, gap) else {
                        continue;
                    };
                    // Branch-free over all `K × K` (the recorded
                    // hypotheses are a prefix: disparity 0 marks the end).
                    let dj_px = disparities_px(dj);
                    let mut mask = 0u16;
                    for (k, (&dk, &q)) in d.iter().zip(ds.iter()).enumerate() {
                        let mut row = 0u16;
                        for (kj, (&dj_k, &qj)) in dj_px.iter().zip(dj.iter()).enumerate() {
                            let ok = compatible(du, dk - dj_k, dg) && qj != 0;
                            row |= (ok as u16) << kj;
                        }
                        if q != 0 {
                            mask |= row << (k * MAX_HYPOTHESES);
                        }
                    }
                    if mask == 0 {
                        // Adds nothing to any hypothesis' support.
                        continue;
                    }
                    if len >= cap {
                        return len > S; // pool full: segments from `i` on search again
                    }
                    if count == u8::MAX {
                        return len > S; // too many to count: the same
                    }
                    if !put_pair(&mut self.pairs, extra, len, Pair { j: o, mask }) {
                        return len > S; // (cannot happen: `len < cap`)
                    }
                    len += 1;
                    count += 1;
                }
            }
            if let Some(c) = self.pair_count.get_mut(i) {
                *c = count;
            }
            self.cached = i + 1;
        }
        len > S
    }

    /// [`step`](Self::step) of a segment whose neighbours are
    /// `pairs[range]` (`i < cached`): the same weights.
    fn step_cached(
        &self,
        i: usize,
        src: usize,
        beta: f32,
        range: core::ops::Range<usize>,
        extra: &[u64],
    ) -> [u16; MAX_HYPOTHESES] {
        let (Some(ds), Some(buf)) = (self.disparity.get(i), self.weight.get(src)) else {
            return [0; MAX_HYPOTHESES];
        };
        let Some(&ws) = buf.get(i) else {
            return [0; MAX_HYPOTHESES];
        };
        if ds.get(1).is_none_or(|&q| q == 0) {
            return ws;
        }
        let mut support = [0.0f32; MAX_HYPOTHESES];
        for p in range.filter_map(|k| get_pair(&self.pairs, extra, k)) {
            // A hypothesis without a compatible one (or a neighbour
            // without a slot, which cannot happen) adds exactly 0.
            let wj = buf.get(p.j as usize).copied().unwrap_or_default();
            let mut best = [0u16; MAX_HYPOTHESES];
            for (k, b) in best.iter_mut().enumerate() {
                // Only the compatible ones (few of the `K`): the largest
                // weight among them, 0 without one (weights are not
                // negative, so the same as the maximum over all with the
                // others masked to 0).
                let mut row = (p.mask >> (k * MAX_HYPOTHESES)) & ((1 << MAX_HYPOTHESES) - 1);
                while row != 0 {
                    let kj = row.trailing_zeros() as usize;
                    row &= row - 1;
                    if let Some(&w) = wj.get(kj) {
                        *b = (*b).max(w);
                    }
                }
            }
            for (s, &b) in support.iter_mut().zip(best.iter()) {
                *s += b as f32 / WEIGHT_ONE;
            }
        }
        renormalise(ds, &ws, &support, beta)
    }

    /// One segment's weights after one step (from buffer `src`).
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        i: usize,
        n: usize,
        lefts: &[Segment],
        src: usize,
        beta: f32,
        radius: f32,
        gap: u16,
        dg: f32,
    ) -> [u16; MAX_HYPOTHESES] {
        let (Some(l), Some(ds), Some(buf)) =
            (lefts.get(i), self.disparity.get(i), self.weight.get(src))
        else {
            return [0; MAX_HYPOTHESES];
        };
        let Some(&ws) = buf.get(i) else {
            return [0; MAX_HYPOTHESES];
        };
        // Fewer than two hypotheses: renormalising leaves the weights as
        // they are.
        if ds.get(1).is_none_or(|&q| q == 0) {
            return ws;
        }
        let d = disparities_px(ds);
        let mut support = [0.0f32; MAX_HYPOTHESES];
        for &o in Self::window(&self.order, self.reach_max, n, lefts, l, radius, gap) {
            let j = o as usize;
            let Some((dj, du)) = self.neighbour(i, l, j, lefts, radius, gap) else {
                continue;
            };
            let Some(wj) = buf.get(j) else {
                continue;
            };
            // The neighbour's disparities in px once, not once per `k`.
            let dj_px = disparities_px(dj);
            for (k, s) in support.iter_mut().enumerate() {
                let Some(&dk) = d.get(k) else {
                    continue;
                };
                if ds.get(k).is_none_or(|&q| q == 0) {
                    continue;
                }
                let mut best = 0u16;
                for ((&qj, &w), &dq) in dj.iter().zip(wj.iter()).zip(dj_px.iter()) {
                    if qj == 0 {
                        break;
                    }
                    // The weight first: the test is pure, and most weights
                    // after the first compatible one are no larger.
                    if w > best && compatible(du, dk - dq, dg) {
                        best = w;
                    }
                }
                *s += best as f32 / WEIGHT_ONE;
            }
        }
        renormalise(ds, &ws, &support, beta)
    }
}

/// Weights `ws` (of hypotheses with disparity `ds` > 0) times
/// `1 + β · support`, renormalised and quantised (`ws` when the total is
/// not positive and finite).
fn renormalise(
    ds: &[u16; MAX_HYPOTHESES],
    ws: &[u16; MAX_HYPOTHESES],
    support: &[f32; MAX_HYPOTHESES],
    beta: f32,
) -> [u16; MAX_HYPOTHESES] {
    let mut new = [0.0f32; MAX_HYPOTHESES];
    let mut total = 0.0f32;
    for k in 0..MAX_HYPOTHESES {
        if ds.get(k).is_some_and(|&q| q > 0) {
            let (Some(&w), Some(&s), Some(x)) = (ws.get(k), support.get(k), new.get_mut(k)) else {
                continue;
            };
            *x = w as f32 / WEIGHT_ONE * (1.0 + beta * s);
            total += *x;
        }
    }
    if !(total > 0.0 && total.is_finite()) {
        return *ws;
    }
    let mut out = [0u16; MAX_HYPOTHESES];
    for k in 0..MAX_HYPOTHESES {
        if ds.get(k).is_some_and(|&q| q > 0) {
            if let (Some(o), Some(&x)) = (out.get_mut(k), new.get(k)) {
                *o = quantize_weight(x / total);
            }
        }
    }
    out
}

/// A weight in `[0, 1]` as 1/65535 steps, at least 1 (NaN: 1).
pub(super) fn quantize_weight(w: f32) -> u16 {
    ((w * WEIGHT_ONE + 0.5) as u16).max(1)
}

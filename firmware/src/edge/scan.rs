//! The portable word-parallel scan of a row: the exact `|g| >= T_g` test
//! and the local-maximum test sixteen columns per step in code the host
//! compiler vectorises, and the point of an interior column from one
//! chunk of the row. [`scan_row`](super::scan_row) runs it on hosts; the
//! Cortex-M4F's scan (`arch::cortex_m4::edge`) shares its per-column
//! parts.

#[cfg(any(test, not(glance_m4)))]
use super::edge_at;
use super::{centroid, EdgePoint, Polarity, SUBPIXEL};

/// Exact `|g(u)| >= t` test of one column (same arithmetic as the
/// [`EdgeScanner`](super::EdgeScanner)).
#[inline(always)]
pub(crate) fn passes(a: u8, b: u8, t: i32, span: u32) -> bool {
    (b as i32 - a as i32 + t - 1) as u32 > span
}

/// The edge point at column `u`, which has `|g(u)| >= T_g`, if `u` is a
/// local maximum; exactly [`edge_at`] for every `u`, with a fast path for
/// the interior columns `3..=len−4` ([`interior_edge`]).
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
pub(crate) fn edge_at_fast(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_fast_with(row, u, edge_at)
}

/// [`edge_at_fast`] with `near_end` (exactly [`edge_at`]) for the columns
/// within five pixels of the row's ends.
#[inline(always)]
pub(crate) fn edge_at_fast_with(
    row: &[u8],
    u: usize,
    near_end: impl Fn(&[u8], usize) -> Option<EdgePoint>,
) -> Option<EdgePoint> {
    match u
        .checked_sub(5)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<11>())
    {
        Some(w) => interior_edge(w, 0, u),
        None => near_end(row, u),
    }
}

/// [`edge_at`] for an interior column `u` (`5 <= u <= len−6`) whose
/// eleven bytes `I(u−5..=u+5)` are `w[k..k+11]` (the caller's chunk of the
/// row): the five gradients `g(u−2..=u+2)` from those bytes, the
/// local-maximum test, the sub-pixel centroid reusing them and the side
/// intensities (no second look at the row, and no clamping: all columns
/// are inside the row).
#[inline(always)]
pub(crate) fn interior_edge<const N: usize>(w: &[u8; N], k: usize, u: usize) -> Option<EdgePoint> {
    let px = |j: usize| w.get(k + j).copied().unwrap_or(0);
    let i = |j: usize| px(j + 2) as i32;
    // g(c) = I(c+1) − I(c−1) with I(c) = i(c − u + 3); all five columns
    // lie in 1..=len−2, so none is an outside zero.
    let g0 = i(4) - i(2);
    let neg = g0 < 0;
    let sg = |g: i32| if neg { -g } else { g };
    let (ac, al, ar) = (sg(g0), sg(i(3) - i(1)), sg(i(5) - i(3)));
    if !(ac > al && ac >= ar) {
        return None;
    }
    // The same centroid as `subpixel`, p = u (ar > al) or u − 1. Hosts
    // choose without a branch (the side is a coin toss on real images);
    // the Cortex-M4 branches (fewer instructions, cheap branches).
    let delta = if cfg!(glance_m4) {
        let (s0, s1, s2, s3, shift) = if ar > al {
            (al, ac, ar, sg(i(6) - i(4)), 0)
        } else {
            (sg(i(2) - i(0)), al, ac, ar, -SUBPIXEL)
        };
        centroid([s0, s1, s2, s3], shift, ac, al, ar)
    } else {
        let m = -((ar > al) as i32);
        let pick = |right: i32, left: i32| left ^ ((right ^ left) & m);
        let (gl, gr) = (sg(i(2) - i(0)), sg(i(6) - i(4)));
        let window = [pick(al, gl), pick(ac, al), pick(ar, ac), pick(gr, ar)];
        centroid(window, pick(0, -SUBPIXEL), ac, al, ar)
    };
    // Side means of I(u−5..=u−2) and I(u+2..=u+5), rounded (as `subpixel`).
    let side =
        |j: usize| (px(j) as u16 + px(j + 1) as u16 + px(j + 2) as u16 + px(j + 3) as u16 + 2) / 4;
    Some(EdgePoint {
        u_fx: u as i32 * SUBPIXEL + delta,
        contrast: ac as u16,
        sides: [side(0) as u8, side(7) as u8],
        polarity: if neg {
            Polarity::Falling
        } else {
            Polarity::Rising
        },
    })
}

/// Bit `k` set iff `|hi[k] − lo[k]| > t1`, i.e. column `u + k` of a chunk
/// passes `|g| >= T_g` (`lo` = `I(u−1..)`, `hi` = `I(u+1..)`). Plain code
/// that the host compiler vectorises (the threshold test alone; tests).
#[cfg(test)]
pub(crate) fn mask16(lo: &[u8; 16], hi: &[u8; 16], t1: u8) -> u32 {
    let mut any = 0u8;
    for k in 0..16 {
        any |= lo[k].abs_diff(hi[k]).saturating_sub(t1);
    }
    if any == 0 {
        return 0;
    }
    let mut m = 0u32;
    for k in 0..16 {
        m |= ((lo[k].abs_diff(hi[k]) > t1) as u32) << k;
    }
    m
}

/// Bit `k` set iff interior column `u + k` (`k < 16`) is an edge point:
/// `|g| > t1` and a local maximum in the sense of [`EdgeScanner`](super::EdgeScanner), with
/// `w` = `I(u−3..u+19)`. Per column, with `P = max(g, 0)` and
/// `N = max(−g, 0)` (saturating byte differences), a rising point is
/// `P(u) > t1`, `P(u) > P(u−1)`, `P(u) >= P(u+1)` (a neighbour of the
/// other sign has `P = 0`, which the signed test also passes), a falling
/// one the same with `N`. Plain lane-by-lane code on byte arrays, which
/// the host compiler turns into a few vector instructions.
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
pub(crate) fn maxima16<const EARLY: bool>(w: &[u8; 22], t1: u8) -> u32 {
    // Byte views `I(u−3+o ..)`, sixteen lanes each.
    let at = |o: usize| -> [u8; 16] {
        let mut v = [0u8; 16];
        v.copy_from_slice(&w[o..o + 16]);
        v
    };
    let (a, b, c, d, e, f) = (at(1), at(3), at(2), at(4), at(3), at(5));
    // Lane k: g(u−1+k) = b − a, g(u+k) = d − c, g(u+1+k) = f − e.
    // With `EARLY`, first the threshold alone: most chunks of a real image
    // have no column with |g| >= T_g (the x86-64 scan takes no branch per
    // chunk, and does without).
    if EARLY {
        let mut any = 0u8;
        for k in 0..16 {
            any |= d[k].abs_diff(c[k]).saturating_sub(t1);
        }
        if any == 0 {
            return 0;
        }
    }
    let mut hit = [0u8; 16];
    for k in 0..16 {
        let (pl, pc, pr) = (
            b[k].saturating_sub(a[k]),
            d[k].saturating_sub(c[k]),
            f[k].saturating_sub(e[k]),
        );
        let (nl, nc, nr) = (
            a[k].saturating_sub(b[k]),
            c[k].saturating_sub(d[k]),
            e[k].saturating_sub(f[k]),
        );
        // x > y as (x ⊖ y) != 0, x >= y as (y ⊖ x) == 0; `&`, not `&&`:
        // no branches, so the loop vectorises.
        let rising = (pc.saturating_sub(t1) != 0)
            & (pc.saturating_sub(pl) != 0)
            & (pr.saturating_sub(pc) == 0);
        let falling = (nc.saturating_sub(t1) != 0)
            & (nc.saturating_sub(nl) != 0)
            & (nr.saturating_sub(nc) == 0);
        hit[k] = (rising | falling) as u8;
    }
    // Bytes of 0/1 to bits: one multiplication per eight lanes (lane `k`
    // lands on bit 56 + k of the product, without carries).
    const GATHER: u64 = 0x0102_0408_1020_4080;
    let mut lo = [0u8; 8];
    let mut hi = [0u8; 8];
    lo.copy_from_slice(&hit[..8]);
    hi.copy_from_slice(&hit[8..]);
    let lo = (u64::from_le_bytes(lo).wrapping_mul(GATHER) >> 56) as u32;
    let hi = (u64::from_le_bytes(hi).wrapping_mul(GATHER) >> 56) as u32;
    lo | hi << 8
}

/// [`scan_row`](super::scan_row) of hosts: the interior columns sixteen per step (on
/// x86-64 [`x86::interior`](crate::arch::x86_64::edge::interior), with the sub-pixel fits eight at a time;
/// elsewhere, or with `portable`, [`interior16`] and one fit per edge
/// point), the columns near the ends one at a time.
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
pub(crate) fn scan_row_wide(
    row: &[u8],
    t_g: u8,
    out: &mut [EdgePoint],
    portable: bool,
) -> (usize, u32) {
    let n = row.len();
    let mut len = 0usize;
    let mut dropped = 0u32;
    if n < 3 {
        return (0, 0);
    }
    let t = t_g.max(1) as i32;
    let span = (2 * t - 2) as u32;
    let t1 = (t - 1) as u8;
    let scalar = |u: usize| match (row.get(u.wrapping_sub(1)), row.get(u + 1)) {
        (Some(&a), Some(&b)) => passes(a, b, t, span),
        _ => false,
    };
    let push = |out: &mut [EdgePoint], len: &mut usize, dropped: &mut u32, e: Option<EdgePoint>| {
        if let Some(e) = e {
            if let Some(slot) = out.get_mut(*len) {
                *slot = e;
                *len += 1;
            } else {
                *dropped = dropped.saturating_add(1);
            }
        }
    };
    // Columns 1..=4 (not interior), one at a time.
    let mut u = 1usize;
    while u < 5 && u + 1 < n {
        if scalar(u) {
            push(out, &mut len, &mut dropped, edge_at(row, u));
        }
        u += 1;
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    if !portable {
        // SAFETY: `x86::interior` only needs SSE2, which this target has
        // (the module exists only with `target_feature = "sse2"`).
        #[allow(unsafe_code)]
        let next =
            unsafe { crate::arch::x86_64::edge::interior(row, u, t1, out, &mut len, &mut dropped) };
        u = next;
    }
    if portable || cfg!(not(all(target_arch = "x86_64", target_feature = "sse2"))) {
        u = interior16(row, u, t1, |c| {
            push(out, &mut len, &mut dropped, edge_at_fast(row, c))
        });
    }
    // The last few columns, one at a time.
    while u + 1 < n {
        if scalar(u) {
            push(out, &mut len, &mut dropped, edge_at_fast(row, u));
        }
        u += 1;
    }
    (len, dropped)
}

/// The interior columns from `u` (`>= 5`) sixteen per step with
/// [`maxima16`] while the bytes `I(u−5..u+21)` exist (hosts: the compiler
/// vectorises it); `found(c)` for every edge point's column `c`, in
/// increasing order. Returns the first column not examined.
#[cfg(any(test, not(glance_m4)))]
#[inline(always)]
pub(crate) fn interior16(row: &[u8], mut u: usize, t1: u8, mut found: impl FnMut(usize)) -> usize {
    while let Some(w) = u
        .checked_sub(3)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<22>())
        .filter(|_| u + 21 <= row.len())
    {
        let mut m = maxima16::<true>(w, t1);
        while m != 0 {
            let k = m.trailing_zeros() as usize & 15;
            m &= m - 1;
            found(u + k);
        }
        u += 16;
    }
    u
}

//! The interior of [`scan_row`](crate::edge::scan_row) on x86-64 hosts (SSE2,
//! part of every x86-64 CPU): exactly the points of
//! `interior_edge` at the columns
//! `maxima16` flags, without a branch per edge point.
//!
//! Per sixteen columns, the mask of edge points (`maxima16`
//! without its early exit) becomes their columns in a short queue by a
//! table of bit positions ([`SET_BITS`]), with no branch per chunk or per
//! point. Eight queued columns at a time are then fitted together
//! ([`points8`]), one 16-bit lane per edge point: the eight windows
//! `I(c−5..c+11)` are transposed into eleven vectors of eight pixels (31
//! unpack instructions), and the gradients, the centroid window, its
//! division, the side means and the polarity are a few vector
//! instructions each.
//!
//! The centroid's `floor((2·num + den) / (2·den))` is one `f32` division
//! here, exact for these operands: see `floor_div_f32`, its scalar twin,
//! which `floor_div_f32_matches_integer_division` checks on every
//! denominator against the integer division.
//!
//! No `unsafe` inside: the functions are `#[target_feature(enable =
//! "sse2")]`, in which the intrinsics without pointer operands are safe,
//! and loads and stores go through `u64` words. The one `unsafe` is
//! `scan_row`'s call of [`interior`] (sound: SSE2 is part of the x86-64
//! baseline, and this module exists only where `target_feature = "sse2"`).

use core::arch::x86_64::{
    __m128i, _mm_add_epi16, _mm_and_si128, _mm_andnot_si128, _mm_cmpgt_epi16, _mm_cvtepi32_ps,
    _mm_cvtsi128_si64, _mm_cvttps_epi32, _mm_div_ps, _mm_madd_epi16, _mm_max_epi16, _mm_min_epi16,
    _mm_movemask_epi8, _mm_or_si128, _mm_packs_epi32, _mm_set1_epi16, _mm_set1_epi32,
    _mm_set_epi64x, _mm_setzero_si128, _mm_srai_epi16, _mm_srli_epi16, _mm_sub_epi16,
    _mm_unpackhi_epi16, _mm_unpackhi_epi32, _mm_unpackhi_epi64, _mm_unpackhi_epi8,
    _mm_unpacklo_epi16, _mm_unpacklo_epi32, _mm_unpacklo_epi8, _mm_xor_si128,
};

use crate::edge::{edge_at_fast, maxima16, EdgePoint, Polarity, SUBPIXEL};

/// Edge points per batch (lanes of 16 bits in a 128-bit vector).
const LANES: usize = 8;

/// `SET_BITS[b]`: the positions of the set bits of byte `b`, in
/// increasing order, then zeros; `b.count_ones()` of them are valid.
static SET_BITS: [[u8; 8]; 256] = {
    let mut t = [[0u8; 8]; 256];
    let mut b = 0;
    while b < 256 {
        let (mut k, mut n) = (0, 0);
        while k < 8 {
            if b & (1 << k) != 0 {
                t[b][n] = k as u8;
                n += 1;
            }
            k += 1;
        }
        b += 1;
    }
    t
};

/// `COUNT[b]` = `b.count_ones()` (x86-64's baseline has no `POPCNT`).
static COUNT: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut b = 0;
    while b < 256 {
        t[b] = (b as u8).count_ones() as u8;
        b += 1;
    }
    t
};

/// The interior columns of `row` from `u` (`>= 5`) up to `len − 4`:
/// sixteen per step while the bytes `I(u−3..u+19)` exist and `u + 21 <=
/// len`, then one step on the chunk that ends at the row's end (only its
/// columns not yet examined). Their edge points are appended to `out` from
/// `*len`, those that do not fit counted in `dropped`. Returns the first
/// column not examined.
///
/// Per step, the edge points' columns are found by
/// `maxima16` (without its early exit) and appended to
/// a short queue without a branch (the positions of each byte of the mask
/// from [`SET_BITS`]); whenever eight are queued they are fitted at once
/// ([`points8`]), and the last few at the end.
///
/// # Safety
///
/// The CPU must have SSE2 (every x86-64 CPU has).
#[target_feature(enable = "sse2")]
pub(crate) fn interior(
    row: &[u8],
    mut u: usize,
    t1: u8,
    out: &mut [EdgePoint],
    len: &mut usize,
    dropped: &mut u32,
) -> usize {
    // Columns waiting for their fit: fewer than LANES between steps, and
    // a step adds at most sixteen (each byte's eight written at once). A
    // fitted batch is removed by moving the whole rest of the queue (a
    // fixed-size move, no `memmove` call).
    const QUEUE: usize = 3 * LANES;
    let mut queue = [0u32; QUEUE];
    let mut queued = 0usize;
    if row.len() > u32::MAX as usize {
        return u;
    }
    // One step: the edge points of columns `$at..$at+16` (`$w` =
    // `I($at−3..$at+19)`) whose bits are in `$keep`, queued; full batches
    // fitted.
    macro_rules! step {
        ($at:expr, $w:expr, $keep:expr) => {{
            let m = maxima16::<false>($w, t1) & $keep;
            for (half, byte) in [(0, m & 0xff), (8, (m >> 8) & 0xff)] {
                let b = byte as usize & 0xff;
                if let (Some(slots), Some(bits)) =
                    (queue.get_mut(queued..queued + 8), SET_BITS.get(b))
                {
                    for (q, k) in slots.iter_mut().zip(bits) {
                        *q = ($at + half) as u32 + *k as u32;
                    }
                }
                queued += COUNT.get(b).copied().unwrap_or(0) as usize;
            }
            if queued >= LANES {
                fit(row, queue.first_chunk::<LANES>(), LANES, out, len, dropped);
                queue.copy_within(LANES.., 0);
                queued -= LANES;
                if queued >= LANES {
                    fit(row, queue.first_chunk::<LANES>(), LANES, out, len, dropped);
                    queue.copy_within(LANES.., 0);
                    queued -= LANES;
                }
            }
        }};
    }
    while let Some(w) = u
        .checked_sub(3)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<22>())
        .filter(|_| u + 21 <= row.len())
    {
        step!(u, w, u32::MAX);
        u += 16;
    }
    // The columns left up to `len − 4`: the step whose chunk ends at the
    // row's end, without the columns already examined.
    let last = row.len().saturating_sub(19).min(u);
    if let Some(w) = last
        .checked_sub(3)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<22>())
        .filter(|_| u < last + 16)
    {
        step!(last, w, u32::MAX << (u - last));
        u = last + 16;
    }
    fit(row, queue.first_chunk::<LANES>(), queued, out, len, dropped);
    u
}

/// Append the edge points of the first `n <= LANES` columns of `cols`
/// to `out` from `*len` (those that do not fit counted in `dropped`): at
/// once by [`points8`] when the row has `I(c−5..c+11)` for each of them,
/// else one at a time ([`edge_at_fast`]).
#[target_feature(enable = "sse2")]
#[inline]
fn fit(
    row: &[u8],
    cols: Option<&[u32; LANES]>,
    n: usize,
    out: &mut [EdgePoint],
    len: &mut usize,
    dropped: &mut u32,
) {
    let Some(cols) = cols else {
        return;
    };
    let n = n.min(LANES);
    let room = out.len().saturating_sub(*len).min(n);
    *dropped = dropped.saturating_add((n - room) as u32);
    let Some(dst) = out.get_mut(*len..*len + room) else {
        return;
    };
    *len += room;
    let window = |c: u32| {
        (c as usize)
            .checked_sub(5)
            .and_then(|s| row.get(s..))
            .and_then(|s| s.first_chunk::<16>())
    };
    // The windows exist for all or, at the row's end, for a first few.
    let last = cols.get(room.wrapping_sub(1)).copied().unwrap_or(0);
    match window(last) {
        Some(&pad) if room > 0 => {
            let mut win = [pad; LANES];
            for (w, &c) in win.iter_mut().zip(cols).take(room) {
                if let Some(s) = window(c) {
                    *w = *s;
                }
            }
            points8(&win, cols, dst);
        }
        _ => {
            for (e, &c) in dst.iter_mut().zip(cols) {
                if let Some(p) = edge_at_fast(row, c as usize) {
                    *e = p;
                }
            }
        }
    }
}

/// The sixteen bytes `w` as a vector (two `u64` loads).
#[target_feature(enable = "sse2")]
#[inline]
fn load(w: &[u8; 16]) -> __m128i {
    let (lo, hi) = w.split_at(8);
    let word = |b: &[u8]| {
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        i64::from_le_bytes(a)
    };
    _mm_set_epi64x(word(hi), word(lo))
}

/// The eight 16-bit lanes of `v`.
#[target_feature(enable = "sse2")]
#[inline]
fn lanes(v: __m128i) -> [i16; LANES] {
    let lo = _mm_cvtsi128_si64(v).to_le_bytes();
    let hi = _mm_cvtsi128_si64(_mm_unpackhi_epi64(v, v)).to_le_bytes();
    let mut out = [0i16; LANES];
    for (k, o) in out.iter_mut().enumerate() {
        let b = if k < 4 { &lo } else { &hi };
        let j = 2 * (k % 4);
        *o = i16::from_le_bytes([b[j], b[j + 1]]);
    }
    out
}

/// `pick(right, left)` per lane: `right` where `m` is all ones, else
/// `left`.
#[target_feature(enable = "sse2")]
#[inline]
fn pick(m: __m128i, right: __m128i, left: __m128i) -> __m128i {
    _mm_or_si128(_mm_and_si128(m, right), _mm_andnot_si128(m, left))
}

/// `(a / b)` of the eight 16-bit lanes as `f32` divisions, truncated
/// towards zero and saturated to 16 bits; `pair` is `a` and `b`
/// interleaved (`unpack(a, b)`), `ka`, `kb` scale them (`a·ka` and `b·kb`
/// as 32-bit lanes by `pmaddwd`).
#[target_feature(enable = "sse2")]
#[inline]
fn div_trunc(a: __m128i, b: __m128i, ka: (i16, i16), kb: (i16, i16)) -> __m128i {
    let pack = |x: i16, y: i16| _mm_set1_epi32((x as u16 as i32) | ((y as u16 as i32) << 16));
    let (ma, mb) = (pack(ka.0, ka.1), pack(kb.0, kb.1));
    let half = |p: __m128i| {
        let num = _mm_cvtepi32_ps(_mm_madd_epi16(p, ma));
        let den = _mm_cvtepi32_ps(_mm_madd_epi16(p, mb));
        _mm_cvttps_epi32(_mm_div_ps(num, den))
    };
    let lo = half(_mm_unpacklo_epi16(a, b));
    let hi = half(_mm_unpackhi_epi16(a, b));
    _mm_packs_epi32(lo, hi)
}

/// The edge points at the interior columns `cols[l]`, each a local
/// maximum with `|g| >= T_g`, from `win[l]` = `I(c−5..c+11)` (only the
/// first eleven bytes are read), into `out[l]` (its first eight at most):
/// exactly `interior_edge` of each.
#[target_feature(enable = "sse2")]
#[inline]
fn points8(win: &[[u8; 16]; LANES], cols: &[u32; LANES], out: &mut [EdgePoint]) {
    let v = win.map(|w| load(&w));
    // Transpose: p[j] lane l = I(c_l − 5 + j), j = 0..=11, 16 bits.
    let a = |x: usize, hi: bool| {
        if hi {
            _mm_unpackhi_epi8(v[x], v[x + 1])
        } else {
            _mm_unpacklo_epi8(v[x], v[x + 1])
        }
    };
    let (a0, a2, a4, a6) = (a(0, false), a(2, false), a(4, false), a(6, false));
    let (h0, h2, h4, h6) = (a(0, true), a(2, true), a(4, true), a(6, true));
    // j = 0..=3, 4..=7, 8..=11 of lanes 0..=3 and 4..=7 (32-bit groups).
    let b = [
        (_mm_unpacklo_epi16(a0, a2), _mm_unpacklo_epi16(a4, a6)),
        (_mm_unpackhi_epi16(a0, a2), _mm_unpackhi_epi16(a4, a6)),
        (_mm_unpacklo_epi16(h0, h2), _mm_unpacklo_epi16(h4, h6)),
    ];
    let zero = _mm_setzero_si128();
    let mut p = [zero; 12];
    for (q, (x, y)) in b.iter().enumerate() {
        // Two j's per vector: bytes 0..8 are j, bytes 8..16 are j + 1.
        let (c0, c1) = (_mm_unpacklo_epi32(*x, *y), _mm_unpackhi_epi32(*x, *y));
        for (r, c) in [c0, c1].into_iter().enumerate() {
            let j = 4 * q + 2 * r;
            // Bytes 0..8 (j) and 8..16 (j + 1), widened to 16 bits.
            p[j] = _mm_unpacklo_epi8(c, zero);
            p[j + 1] = _mm_unpackhi_epi8(c, zero);
        }
    }
    // i(j) = I(c − 3 + j) = p[j + 2], as `interior_edge`.
    let i = |j: usize| p[j + 2];
    let g0 = _mm_sub_epi16(i(4), i(2));
    let neg = _mm_srai_epi16(g0, 15);
    let sg = |g: __m128i| _mm_sub_epi16(_mm_xor_si128(g, neg), neg);
    let ac = sg(g0);
    let al = sg(_mm_sub_epi16(i(3), i(1)));
    let ar = sg(_mm_sub_epi16(i(5), i(3)));
    let gl = sg(_mm_sub_epi16(i(2), i(0)));
    let gr = sg(_mm_sub_epi16(i(6), i(4)));
    // The window g(p−1..=p+2), p = c where ar > al, else c − 1.
    let m = _mm_cmpgt_epi16(ar, al);
    let s0 = pick(m, al, gl);
    let s1 = pick(m, ac, al);
    let s2 = pick(m, ar, ac);
    let s3 = pick(m, gr, ar);
    let den = _mm_add_epi16(_mm_add_epi16(s0, s1), _mm_add_epi16(s2, s3));
    let t = _mm_add_epi16(_mm_sub_epi16(s2, s0), _mm_add_epi16(s3, s3));
    // Centroid: floor_div_f32(2·SUBPIXEL·t + (SUBPIXEL + 1)·den, 2·den).
    let q = div_trunc(t, den, (2 * SUBPIXEL as i16, SUBPIXEL as i16 + 1), (0, 2));
    let q = _mm_min_epi16(_mm_max_epi16(q, zero), _mm_set1_epi16(2 * SUBPIXEL as i16));
    let shift = _mm_andnot_si128(m, _mm_set1_epi16(-SUBPIXEL as i16));
    let centroid = _mm_add_epi16(_mm_sub_epi16(q, _mm_set1_epi16(SUBPIXEL as i16 / 2)), shift);
    // Lanes with a degenerate window (`2·den <= ac`) take the parabola
    // through ac and its neighbours (rare: computed only when needed).
    let regular = _mm_cmpgt_epi16(_mm_add_epi16(den, den), ac);
    let delta = if _mm_movemask_epi8(regular) != 0xFFFF {
        let den2 = _mm_sub_epi16(_mm_add_epi16(al, ar), _mm_add_epi16(ac, ac));
        let q2 = div_trunc(
            _mm_sub_epi16(al, ar),
            den2,
            (SUBPIXEL as i16 / 2, 0),
            (0, 1),
        );
        let lim = _mm_set1_epi16(SUBPIXEL as i16 / 2);
        let q2 = _mm_min_epi16(_mm_max_epi16(q2, _mm_sub_epi16(zero, lim)), lim);
        pick(regular, centroid, q2)
    } else {
        centroid
    };
    // Side means of I(c−5..=c−2) and I(c+2..=c+5), rounded.
    let two = _mm_set1_epi16(2);
    let side = |j: usize| {
        let s = _mm_add_epi16(
            _mm_add_epi16(p[j], p[j + 1]),
            _mm_add_epi16(p[j + 2], p[j + 3]),
        );
        _mm_srli_epi16(_mm_add_epi16(s, two), 2)
    };
    let (delta, ac, neg) = (lanes(delta), lanes(ac), lanes(neg));
    let (left, right) = (lanes(side(0)), lanes(side(7)));
    for (l, e) in out.iter_mut().enumerate().take(LANES) {
        *e = EdgePoint {
            u_fx: (cols[l] as i32)
                .wrapping_mul(SUBPIXEL)
                .wrapping_add(delta[l] as i32),
            contrast: ac[l] as u16,
            sides: [left[l] as u8, right[l] as u8],
            polarity: if neg[l] != 0 {
                Polarity::Falling
            } else {
                Polarity::Rising
            },
        };
    }
}

/// The scalar twin of the centroid's vector division: `floor(x / d)`
/// clamped to `0..=2·SUBPIXEL` as `f32` division and truncation, for `x =
/// 2·SUBPIXEL·t + (SUBPIXEL + 1)·den` and `d = 2·den` (`1 <= den <=
/// 1020`, `|t| <= 1020`, so `|x| < 2^20`). Exact: `x` and `d` are exact
/// in `f32`; where the exact quotient `r` lies in `0..513` (elsewhere
/// the clamp decides, and rounding is monotonic), a non-integer `r` lies
/// at least `1/d >= 1/2040` below the next integer, more than the
/// division's rounding error (half an ulp of a number below 2^10, at most
/// 2^−14), so the rounded quotient truncates to `floor(r)`.
#[cfg(test)]
pub(super) fn floor_div_f32(x: i32, d: i32) -> i32 {
    ((x as f32 / d as f32) as i32).clamp(0, 2 * SUBPIXEL)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vector division is the exact floor for every centroid
    /// denominator, at both sides of every multiple (the only places a
    /// rounding error could show) and across the clamp's ends.
    #[test]
    fn floor_div_f32_matches_integer_division() {
        for den in (1..=1020i32).step_by(if cfg!(miri) { 101 } else { 1 }) {
            let d = 2 * den;
            for t in [-1020, -600, -1, 0, 1, 255, 700, 1020] {
                let x = 2 * SUBPIXEL * t + (SUBPIXEL + 1) * den;
                assert_eq!(floor_div_f32(x, d), x.div_euclid(d).clamp(0, 2 * SUBPIXEL));
            }
            for k in -2..=2 * SUBPIXEL + 2 {
                for x in [k * d - 1, k * d, k * d + 1, k * d + d - 1] {
                    assert_eq!(
                        floor_div_f32(x, d),
                        x.div_euclid(d).clamp(0, 2 * SUBPIXEL),
                        "x {x} d {d}"
                    );
                }
            }
        }
    }
}

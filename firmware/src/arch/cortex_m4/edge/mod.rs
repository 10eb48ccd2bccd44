//! The Cortex-M4F edge scan (ARMv7E-M DSP instructions), exactly
//! [`EdgeScanner`](super::EdgeScanner)'s points in the same order.
//!
//! On the board each DSP instruction is one `asm!` line; on hosts (tests
//! only) every helper has a portable twin with the instruction's lane
//! semantics (ARM Architecture Reference Manual, ARMv7-M, A7.7), so the
//! same scan is checked against the reference scanner on the host, and on
//! the board by the QEMU tests and the benchmark's self-check.
//!
//! Per row: columns 1..=4 as one word; then sixteen columns per step while
//! the bytes `I(u−5..u+21)` exist (the threshold test of four words in an
//! assembly loop, 30 instructions per sixteen flat pixels); a flagged word
//! gets the local-maximum test of its four columns at once ([`maxima4x`]),
//! and each edge point the sub-pixel centroid and side means from five word
//! loads ([`point`]); on the board the loop, the word tests, the points and
//! their stores are one block of assembly (`Flat::run_m4`). The columns
//! within five pixels of the row's ends use the same word code on virtual
//! bytes past the ends ([`left_end`], [`right_end`]); rows too short for
//! those take the plain code ([`border`]).

#[cfg(glance_m4)]
mod asm;
pub(crate) mod dsp;

use crate::edge::{edge_at_fast_with, edge_at_with, subpixel_body, EdgePoint, Polarity, SUBPIXEL};
#[cfg(glance_m4)]
use asm::point_m4;
use dsp::{lanes_over, maxima4, maxima4x, smlad, smuad, smultb, smusd, ssub16, usada8, word_at};

/// Bytes of a group of [`GROUP`] columns: `I(o..o+GROUP_BYTES)` for the
/// columns `o + 5 .. o + 5 + GROUP` (the point code reads five pixels
/// either side).
const GROUP_BYTES: usize = GROUP + 10;

/// Columns per group of the flat-run loop.
const GROUP: usize = 16;

/// Threshold lanes of a group's four words (columns `4h .. 4h + 4` of it
/// in word `h`).
type Lanes = [u32; 4];

/// The interior groups of a row not yet examined: group `o` (a byte
/// offset, a multiple of [`GROUP`] up to `last`, with `last +
/// GROUP_BYTES <= row.len()`) is the columns `o + 5 .. o + 5 + GROUP`,
/// whose bytes `I(o..o+GROUP_BYTES)` exist. `p` is `base + o + 4 − GROUP`
/// of the group before the next one to examine (`base` = the row's
/// address); only `Flat::run_m4` changes it, in steps of [`GROUP`] and
/// never past `end` = `base + last + 4`.
struct Flat<'r> {
    row: &'r [u8],
    #[cfg(glance_m4)]
    p: usize,
    #[cfg(glance_m4)]
    end: usize,
    #[cfg(not(glance_m4))]
    o: usize,
    last: usize,
}

impl<'r> Flat<'r> {
    /// The groups of `row`, or `None` if it has fewer than
    /// [`GROUP_BYTES`] bytes.
    fn new(row: &'r [u8]) -> Option<Self> {
        let last = row.len().checked_sub(GROUP_BYTES)? / GROUP * GROUP;
        #[cfg(glance_m4)]
        {
            let base = row.as_ptr() as usize;
            Some(Flat {
                row,
                p: (base + 4).wrapping_sub(GROUP),
                end: base + last + 4,
                last,
            })
        }
        #[cfg(not(glance_m4))]
        {
            Some(Flat { row, o: 0, last })
        }
    }

    /// The next group with a column `|g| >= T_g` (`tm` = `T_g − 1` per
    /// lane), as its offset `o` and its four words' threshold lanes
    /// ([`lanes_over`]), or `None` when none is left (hosts; the Cortex-M4F
    /// runs `Flat::run_m4` instead).
    #[cfg(not(glance_m4))]
    #[inline(always)]
    fn next(&mut self, tm: u32) -> Option<(usize, Lanes)> {
        while self.o <= self.last {
            let o = self.o;
            self.o += GROUP;
            let w = self.row.get(o..)?.first_chunk::<GROUP_BYTES>()?;
            let x: Lanes = core::array::from_fn(|h| {
                lanes_over(word_at(w, 4 * h + 4), word_at(w, 4 * h + 6), tm)
            });
            if x.iter().any(|&x| x != 0) {
                return Some((o, x));
            }
        }
        None
    }
}

/// The edge point at interior column `u` (`5 <= u <= len−6`), which
/// [`maxima4`] found, with `w[k..k+11]` = `I(u−5..=u+5)` (`k + 11 <=
/// N`): exactly [`interior_edge`](super::interior_edge)'s point.
///
/// The gradients `g(u−2..=u+2)` as signed halfword pairs from three word
/// loads: `g1 = [g(u−2), g(u)]`, `g2 = [g(u−1), g(u+1)]`, `g3 = [g(u),
/// g(u+2)]` (`SSUB16` of the even and odd bytes). The polarity is a
/// halfword pair `ones = ±[1, 1]`, so `SMUAD`/`SMLAD`/`SMUSD`/`SMULTB`
/// with it give the signed sums and values; the centroid window `[s0, s1,
/// s2, s3]` is `a = [s0, s2]`, `b = [s1, s3]` = `(g2, g3)` (`p = u`) or
/// `(g1, g2)` (`p = u − 1`). The rounded floor division `floor((2·num +
/// den) / (2·den))` is one `SDIV` of the numerator offset by `128·2·den`,
/// which makes it non-negative wherever the clamp does not apply. The
/// side means are `USADA8` (against zero, plus 2) of the words `I(u−5..u−2)` and
/// `I(u+2..u+5)`.
#[inline(always)]
pub(crate) fn point<const N: usize>(w: &[u8; N], k: usize, u: usize) -> EdgePoint {
    point_sides(w, k, u, word_at(w, k), word_at(w, k + 7))
}

/// [`point`] with the side words given: `left` = `I(u−5..=u−2)` and
/// `right` = `I(u+2..=u+5)` as little-endian words (the row ends take
/// them from a buffer with the row's end pixel repeated, see
/// [`left_end`]).
#[inline(always)]
fn point_sides<const N: usize>(
    w: &[u8; N],
    k: usize,
    u: usize,
    left: u32,
    right: u32,
) -> EdgePoint {
    const EVEN: u32 = 0x00ff_00ff;
    let wa = word_at(w, k + 2); // I(u−3..=u)
    let wb = word_at(w, k + 4); // I(u−1..=u+2)
    let eb = wb & EVEN;
    let g1 = ssub16(eb, wa & EVEN);
    let g2 = ssub16((wb >> 8) & EVEN, (wa >> 8) & EVEN);
    // ±1 in both halfwords: the sign of g(u), the high half of g1.
    let ones = ((g1 as i32 >> 31) as u32) | 0x0001_0001;
    // |g(u)| (1..=255: u is an edge point).
    let ac = smultb(g1, ones) as u16;
    // sign·(g(u−1) − g(u+1)) = al − ar; below 0: the right one is larger.
    let lr = smusd(g2, ones);
    let (a, b, p) = if lr < 0 {
        (g2, ssub16(word_at(w, k + 6) & EVEN, eb), u)
    } else {
        (g1, g2, u - 1)
    };
    let den = smlad(b, ones, smuad(a, ones));
    let d = 2 * den;
    let u_fx = if d > i32::from(ac) {
        // x + 256·den with x = 2·num + den, num = (s2 − s0 + 2·s3)·256;
        // d > ac >= 0, so the division neither traps nor overflows.
        let x = 257 * den + (smultb(b, ones) << 10) - (smusd(a, ones) << 9);
        let q = x.checked_div(d).unwrap_or(0).clamp(0, 2 * SUBPIXEL);
        p as i32 * SUBPIXEL + q - SUBPIXEL / 2
    } else {
        // Degenerate window: the parabola through al, ac, ar (al + ar =
        // smuad(g2, ones), al − ar = lr).
        let den = smuad(g2, ones) - 2 * i32::from(ac);
        let q = (lr * (SUBPIXEL / 2)).checked_div(den).unwrap_or(0);
        u as i32 * SUBPIXEL + q.clamp(-SUBPIXEL / 2, SUBPIXEL / 2)
    };
    // Rounded means (sum + 2) / 4, at most 255.
    let side = |x: u32| usada8(x, 0, 2) >> 2;
    let sides = (side(left) | side(right) << 8) as u16;
    EdgePoint {
        u_fx,
        contrast: ac,
        sides: sides.to_le_bytes(),
        polarity: if g1 >> 31 != 0 {
            Polarity::Falling
        } else {
            Polarity::Rising
        },
    }
}

/// Where [`scan_row`] stores: the caller's buffer, how many points it
/// holds (`len <= buf.len()`) and how many did not fit.
struct Sink<'a> {
    buf: &'a mut [EdgePoint],
    len: usize,
    dropped: u32,
    /// The address of the last slot from which 16 points still fit in
    /// `buf` (0 if it has fewer than 16 slots), for `Flat::run_m4`.
    #[cfg(glance_m4)]
    room: usize,
}

impl<'a> Sink<'a> {
    fn new(buf: &'a mut [EdgePoint]) -> Self {
        Sink {
            #[cfg(glance_m4)]
            room: (buf.as_ptr() as usize)
                .wrapping_add(core::mem::size_of_val(buf))
                .saturating_sub(GROUP * core::mem::size_of::<EdgePoint>()),
            buf,
            len: 0,
            dropped: 0,
        }
    }

    #[inline(always)]
    fn push(&mut self, e: EdgePoint) {
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = e;
                self.len += 1;
            }
            None => self.dropped = self.dropped.saturating_add(1),
        }
    }

    #[inline(always)]
    fn push_some(&mut self, e: Option<EdgePoint>) {
        if let Some(e) = e {
            self.push(e);
        }
    }
}

/// Lowest non-zero byte lane of `m` (`m != 0`), and `m` without it.
#[inline(always)]
fn next_lane(m: u32) -> (usize, u32) {
    let tz = m.trailing_zeros();
    ((tz / 8) as usize, m & !(0xff << (tz & 24)))
}

/// The edge points among the four columns `c..c+4`, `c = u + H` (`H` a
/// multiple of 4 below [`GROUP`]), of the group at `u` whose bytes are
/// `w` = `I(u−5..u+5+GROUP)`.
#[inline(always)]
fn word<const H: usize>(w: &[u8; GROUP_BYTES], u: usize, x: u32, tm: u32, sink: &mut Sink) {
    // Words at I(c−2..), I(c−1..), I(c..), I(c+1..), I(c+2..).
    let mut m = maxima4x(
        word_at(w, H + 3),
        word_at(w, H + 4),
        word_at(w, H + 5),
        word_at(w, H + 6),
        word_at(w, H + 7),
        x,
        tm,
    );
    while m != 0 {
        // A non-zero byte per lane.
        let (lane, rest) = next_lane(m);
        m = rest;
        // `% GROUP`: lets the compiler see k + 11 <= GROUP_BYTES (no
        // bounds checks).
        let k = (H + lane) % GROUP;
        #[cfg(glance_m4)]
        sink.push(point_m4(w, k, u + k));
        #[cfg(not(glance_m4))]
        sink.push(point(w, k, u + k));
    }
}

/// What the flagged groups need: the row, `T_g − 1` per lane and the sink.
struct Ctx<'r, 'o> {
    row: &'r [u8],
    tm: u32,
    sink: Sink<'o>,
}

/// The edge points of the group at byte offset `o` (columns `o + 5 ..
/// o + 5 + GROUP`, bytes `I(o..o+GROUP_BYTES)`) whose words' threshold
/// lanes are `x`.
#[inline(always)]
fn group(ctx: &mut Ctx, o: usize, x: Lanes) {
    let Some(w) = ctx
        .row
        .get(o..)
        .and_then(|s| s.first_chunk::<GROUP_BYTES>())
    else {
        return;
    };
    let u = o + 5;
    if x[0] != 0 {
        word::<0>(w, u, x[0], ctx.tm, &mut ctx.sink);
    }
    if x[1] != 0 {
        word::<4>(w, u, x[1], ctx.tm, &mut ctx.sink);
    }
    if x[2] != 0 {
        word::<8>(w, u, x[2], ctx.tm, &mut ctx.sink);
    }
    if x[3] != 0 {
        word::<12>(w, u, x[3], ctx.tm, &mut ctx.sink);
    }
}

/// Shortest row whose columns 1..=4 [`left_end`] takes.
const LEFT_MIN: usize = 12;

/// Bytes of [`right_end`]'s buffer: `V(n−28..n+4)`.
const RIGHT_BYTES: usize = 32;

/// Four bytes of `w` from `i` as a little-endian word, 0 past its end (no
/// panic; the callers stay inside).
#[inline(always)]
fn word_get<const N: usize>(w: &[u8; N], i: usize) -> u32 {
    w.get(i..)
        .and_then(|s| s.first_chunk::<4>())
        .map_or(0, |b| u32::from_le_bytes(*b))
}

/// Little-endian words as bytes.
#[inline(always)]
fn bytes_of<const W: usize, const N: usize>(words: [u32; W]) -> [u8; N] {
    let mut b = [0u8; N];
    for (c, x) in b.chunks_exact_mut(4).zip(words) {
        c.copy_from_slice(&x.to_le_bytes());
    }
    b
}

/// The edge points among columns 1..=4 of a row of at least [`LEFT_MIN`]
/// pixels (`false`, nothing pushed, for a shorter one), from the row's
/// *virtual* bytes: `V(k) = I(k)` inside the row, and before it the first
/// two pixels in turn, `V(−j) = I(j mod 2)`. Then every gradient `V(k+1)
/// − V(k−1)` at a column `k <= 0` is 0, which is what
/// [`EdgeScanner`](super::EdgeScanner) takes outside columns `1..=n−2`, so
/// [`maxima4`] and [`point`] (local-maximum test and centroid window)
/// apply unchanged to `V(−4..12)`. The left side means clamp the columns
/// to the row instead (`I(0)` repeated), which is a second buffer
/// `R(−4..4)`. [`right_end`] does the same at the other end.
#[inline(always)]
fn left_end(row: &[u8], tp: u32, sink: &mut Sink) -> bool {
    let Some(r) = row.first_chunk::<LEFT_MIN>() else {
        return false;
    };
    let w0 = word_at(r, 0);
    // V(−4..0) = I(0), I(1), I(0), I(1); R(−4..0) = I(0) four times.
    let vb: [u8; 16] = bytes_of([
        (w0 & 0xffff) * 0x0001_0001,
        w0,
        word_at(r, 4),
        word_at(r, 8),
    ]);
    let rb: [u8; 8] = bytes_of([(w0 & 0xff) * 0x0101_0101, w0]);
    // Column c = 1 is V index 5: the words V(c−2..), .., V(c+2..).
    let mut m = maxima4(
        word_at(&vb, 3),
        word_at(&vb, 4),
        word_at(&vb, 5),
        word_at(&vb, 6),
        word_at(&vb, 7),
        tp,
    );
    while m != 0 {
        let lane = (m.trailing_zeros() / 8) as usize % 4;
        m &= m - 1;
        // Column u = 1 + lane, its bytes V(u−5..=u+5) at vb[lane..].
        sink.push(point_sides(
            &vb,
            lane,
            1 + lane,
            word_at(&rb, lane),
            word_at(&vb, lane + 7),
        ));
    }
    true
}

/// The edge points among the last columns `c0..=n−2` of a row of `n >=
/// RIGHT_BYTES − 4` pixels (`c0 >= n − 20`; `false`, nothing pushed,
/// otherwise), four columns per step, from the virtual bytes `V(n−28..n+4)`
/// with, after the row, its last two pixels in turn (`V(n−1+j) =
/// I(n−1−(j mod 2))`, so every gradient at a column `>= n−1` is 0; see
/// [`left_end`]) and the right side means from `R(n−4..n+4)` (`I(n−1)`
/// repeated) where they reach past the row.
#[inline(always)]
fn right_end(row: &[u8], c0: usize, tm: u32, tp: u32, sink: &mut Sink) -> bool {
    let n = row.len();
    let Some(r) = n
        .checked_sub(RIGHT_BYTES - 4)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<{ RIGHT_BYTES - 4 }>())
    else {
        return false;
    };
    if c0 + 20 < n {
        return false;
    }
    let at = |i: usize| word_at(r, i);
    let last = at(24); // I(n−4..n)
                       // V(n..n+4) = I(n−2), I(n−1), I(n−2), I(n−1); R(n..n+4) = I(n−1) ×4.
    let vb: [u8; RIGHT_BYTES] = bytes_of([
        at(0),
        at(4),
        at(8),
        at(12),
        at(16),
        at(20),
        last,
        (last >> 16) * 0x0001_0001,
    ]);
    let rb: [u8; 8] = bytes_of([last, (last >> 24) * 0x0101_0101]);
    let vw = |i: usize| word_get(&vb, i);
    let mut c = c0;
    while c + 1 < n {
        // V index of column c (8..=26).
        let i = c + RIGHT_BYTES - 4 - n;
        if lanes_over(vw(i - 1), vw(i + 1), tm) != 0 {
            let mut m = maxima4(vw(i - 2), vw(i - 1), vw(i), vw(i + 1), vw(i + 2), tp);
            while m != 0 {
                let lane = (m.trailing_zeros() / 8) as usize;
                m &= m - 1;
                // Column u <= n − 2 (the virtual gradients after it are 0),
                // its bytes V(u−5..=u+5) at vb[k..], k <= 21.
                let u = c + lane;
                let k = (i + lane - 5).min(RIGHT_BYTES - 11);
                let right = match (u + 6).checked_sub(n) {
                    // R(u+2..=u+5) at rb[j..], j <= 4.
                    Some(j) => word_get(&rb, j),
                    None => word_at(&vb, k + 7),
                };
                sink.push(point_sides(&vb, k, u, word_at(&vb, k), right));
            }
        }
        c += 4;
    }
    true
}

/// [`edge_at`](super::edge_at) for the columns near the row's ends, this
/// scan's own copy (the reference scanner's stays generic; this one is
/// specialised by the compiler to the board's row length).
#[inline(never)]
fn border(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_with(row, u, subpixel_body)
}

/// [`edge_at_fast_with`](super::edge_at_fast_with) with [`border`]: the edge point
/// at column `u` (`|g(u)| >= T_g`) if it is a local maximum.
#[inline(always)]
fn edge_near_end(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_fast_with(row, u, border)
}

/// [`scan_row`](super::scan_row) on the Cortex-M4F.
pub(crate) fn scan_row(row: &[u8], t_g: u8, out: &mut [EdgePoint]) -> (usize, u32) {
    let n = row.len();
    let mut sink = Sink::new(out);
    let t1 = t_g.max(1) - 1;
    let tm = u32::from(t1) * 0x0101_0101;
    let tp = tm + 0x0101_0101; // T_g per lane (<= 255)
                               // The lanes of the word test of columns c..c+4 from I(c−1..c+5).
    let test = |c: usize| {
        c.checked_sub(1)
            .and_then(|s| row.get(s..))
            .and_then(|s| s.first_chunk::<6>())
            .map(|v| lanes_over(word_at(v, 0), word_at(v, 2), tm))
    };
    let Some(mut x) = test(1) else {
        // Fewer than six pixels: one column at a time.
        let (t, span) = (i32::from(t1) + 1, 2 * u32::from(t1));
        for u in 1..n.saturating_sub(1) {
            if let (Some(&a), Some(&b)) = (row.get(u - 1), row.get(u + 1)) {
                if crate::edge::passes(a, b, t, span) {
                    sink.push_some(border(row, u));
                }
            }
        }
        return (sink.len, sink.dropped);
    };
    // Columns 1..=4 (not interior).
    if x != 0 && !left_end(row, tp, &mut sink) {
        while x != 0 {
            let (lane, rest) = next_lane(x);
            x = rest;
            sink.push_some(border(row, 1 + lane));
        }
    }
    // Interior columns sixteen per step (the group at byte offset o:
    // columns o + 5 ..): the flat runs and the flagged groups in
    // `Flat::run_m4` (hosts: `Flat::next` and `group`).
    let mut ctx = Ctx { row, tm, sink };
    let mut u = 5;
    if let Some(mut flat) = Flat::new(row) {
        #[cfg(glance_m4)]
        while let Some((o, x)) = flat.run_m4(tm, &mut ctx.sink) {
            group(&mut ctx, o, x);
        }
        #[cfg(not(glance_m4))]
        while let Some((o, x)) = flat.next(tm) {
            group(&mut ctx, o, x);
        }
        u = flat.last + 5 + GROUP;
    }
    let mut sink = ctx.sink;
    if right_end(row, u, tm, tp, &mut sink) {
        return (sink.len, sink.dropped);
    }
    // Shorter rows: the last columns four per step, then the last word (columns
    // n−5..=n−2) for those of them not yet examined.
    while let Some(mut x) = test(u) {
        while x != 0 {
            let (lane, rest) = next_lane(x);
            x = rest;
            sink.push_some(edge_near_end(row, u + lane));
        }
        u += 4;
    }
    if u + 1 < n {
        // n >= 6 and u >= n − 4 here, so 1 <= c < u.
        let c = n - 5;
        if let Some(x) = test(c) {
            let mut x = x & (u32::MAX << (8 * (u - c).min(3)));
            while x != 0 {
                let (lane, rest) = next_lane(x);
                x = rest;
                sink.push_some(edge_near_end(row, c + lane));
            }
        }
    }
    (sink.len, sink.dropped)
}

//! The column index of a frame's right segments: each left segment meets
//! only the right segments its disparity range and rows allow.

use crate::arch::fmax_num;
use crate::config::Config;
use crate::edge::Polarity;
use crate::segment::Segment;

/// Column range `[min, max]` of a segment's fitted line over its rows, px
/// (the fit is affine in `v`, so its extremes are at the end rows).
fn column_span(s: &Segment) -> (f32, f32) {
    let a = s.u_at(s.v_top as f32);
    let b = s.u_at(s.v_bot as f32);
    if a <= b {
        (a, b)
    } else {
        (b, a)
    }
}

/// Right segments sorted by their leftmost column, so that the candidates
/// of a left segment are found by binary search rather than by testing
/// every right segment (the matching step was `O(left × right)`). The
/// short ones (at most [`BAND_ROWS`] rows) are sorted band by band of
/// their first row, so that a left segment looks only at the bands whose
/// short segments can share a row with it, and at the long ones.
///
/// The window of left segment `l`, with column span `[a_l, b_l]`, holds
/// every right segment whose span `[a_r, b_r]` can give a disparity in
/// `[d_min, d_max]`: `b_r >= a_l − d_max − 1` and `a_r <= b_l − d_min + 1`
/// (1 px of slack against rounding), of the same polarity, covering at
/// least one of its rows. It is an exact pre-filter: a right segment
/// outside it fails the polarity, overlap or disparity gate of
/// [`candidate`](super::candidate), so the
/// mixtures are the same as with the full scan, and the window is given
/// in increasing right index so that ties keep the same order. Right
/// segments with a non-finite span cannot pass a finite disparity gate
/// and are left out; with a non-finite `d_min` or `d_max` the window is
/// every right segment.
///
/// Unbanded (the boards' case), a table of column buckets per polarity
/// (in the window scratch's words beyond its bit set) gives a window's
/// first and last entry without a binary search; the window is the same.
///
/// Memory: eighteen bytes per right segment slot (`18 S`).
#[derive(Clone, Debug)]
pub struct ColumnIndex<const S: usize> {
    /// Indexed right segments by group (0: long, or all when not banded;
    /// `1 + band` for the short ones), polarity, then increasing `a_r`:
    /// each entry is `group << 49 | falling << 48 | key(a_r) << 16 |
    /// index` ([`entry`]), with `key` the order-preserving map of an `f32`
    /// to a `u32`, so one integer sort orders them (ties by index) and one
    /// binary search per group finds a column.
    order: [u64; S],
    /// Per right index: `b_r` and the rows, for the window's tests.
    spans: [Span; S],
    /// Entries of `order` in use.
    len: usize,
    /// Right segments indexed (the length of the slice given to `build`).
    rights: usize,
    /// Largest `b_r − a_r` over the indexed long and short segments, px.
    max_extent: [f32; 2],
    /// The short segments are sorted by band (else all are in group 0).
    banded: bool,
    /// Unbanded: the entries of the rising polarity (they come first).
    rising: usize,
    /// Unbanded: the column buckets of [`starts`](Self::starts), their
    /// count (0: none), first column and width, px.
    pub(super) buckets: usize,
    bucket_x0: f32,
    bucket_px: f32,
    /// Scratch: the window being read, a bit set over right indices
    /// (bit `i % 16` of word `i / 16`; all clear between windows), in the
    /// first `S / 16` words; after them, when unbanded, per polarity and
    /// bucket edge `x0 + c · px` the entries of that polarity whose
    /// `a_r` is below it (so that a window finds its first and last entry
    /// without a binary search).
    window: [u16; S],
}

/// What the window needs of a right segment without reading it.
#[derive(Clone, Copy, Debug)]
struct Span {
    /// Rightmost column of the fit over the segment's rows, px.
    b: f32,
    /// First and last row.
    v_top: u16,
    v_bot: u16,
}

/// An entry of [`ColumnIndex::order`]: group (bits 49..), polarity (bit
/// 48), column key (bits 16..48), right index (bits 0..16).
fn entry(group: u16, polarity: Polarity, key: u32, index: u16) -> u64 {
    (group as u64) << 49
        | ((polarity == Polarity::Falling) as u64) << 48
        | (key as u64) << 16
        | index as u64
}

/// Rows of a band of [`ColumnIndex`]: a right segment of at most this many
/// rows is indexed in the band of its first row (group `1 + v_top /
/// BAND_ROWS`), a longer one in group 0.
pub const BAND_ROWS: u16 = 64;

/// Mean window length, in right segments, above which [`ColumnIndex`]
/// sorts the short segments by band.
pub const BANDED_WINDOW: f32 = 64.0;

/// The [`ColumnIndex`] group of a right segment over rows `v_top..=v_bot`.
fn group(v_top: u16, v_bot: u16) -> u16 {
    if v_bot.saturating_sub(v_top) < BAND_ROWS {
        1 + v_top / BAND_ROWS
    } else {
        0
    }
}

/// Order-preserving map of a finite `f32` to a `u32` (`a < b` ⇔
/// `key(a) < key(b)`; `-0.0` sorts just before `0.0`).
fn key(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

impl<const S: usize> Default for ColumnIndex<S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize> ColumnIndex<S> {
    /// An empty index (`const`, all zero: fits `.bss`).
    pub const fn new() -> Self {
        Self {
            order: [0; S],
            spans: [Span {
                b: 0.0,
                v_top: 0,
                v_bot: 0,
            }; S],
            len: 0,
            rights: 0,
            max_extent: [0.0; 2],
            banded: false,
            rising: 0,
            buckets: 0,
            bucket_x0: 0.0,
            bucket_px: 0.0,
            window: [0; S],
        }
    }

    /// Index `rights` (at most `S` of them, and at most `u16::MAX`;
    /// the rest are left out of every window, as they have no slot) for
    /// the disparity range of `cfg` in `width`-pixel rows. The short
    /// segments are sorted by band only when a window would otherwise hold
    /// many of them (more than [`BANDED_WINDOW`] on average, NaN ranges
    /// never): each band costs a window two more binary searches. Either
    /// way a window holds the same segments.
    pub fn build(&mut self, cfg: &Config, width: usize, rights: &[Segment]) {
        let n = rights.len().min(S).min(u16::MAX as usize);
        self.rights = n;
        // Segments of one polarity (about half) within a window's reach of
        // a column, for segments spread over the `width`-pixel rows.
        let th = &cfg.thresholds;
        let reach = th.d_max - th.d_min + 2.0;
        let per_window = 0.5 * n as f32 * reach / width.max(1) as f32;
        self.build_sorted(rights, per_window > BANDED_WINDOW);
    }

    /// Lend the index's sorted entries as scratch memory (`S` words):
    /// whoever writes them must [`clear`](Self::clear) or
    /// [`build`](Self::build) the index before its next window.
    pub fn lend(&mut self) -> &mut [u64] {
        &mut self.order
    }

    /// Empty the index: every window is empty until the next
    /// [`build`](Self::build).
    pub fn clear(&mut self) {
        self.len = 0;
        self.rights = 0;
        self.rising = 0;
        self.buckets = 0;
    }

    /// [`build`](Self::build) with the banding chosen (tests force both).
    pub(super) fn build_sorted(&mut self, rights: &[Segment], banded: bool) {
        let n = self.rights;
        self.len = 0;
        self.max_extent = [0.0; 2];
        self.banded = banded;
        for (i, r) in rights.iter().take(n).enumerate() {
            let (a, b) = column_span(r);
            if !(a.is_finite() && b.is_finite()) {
                continue;
            }
            if let (Some(slot), Some(span)) = (self.order.get_mut(self.len), self.spans.get_mut(i))
            {
                *span = Span {
                    b,
                    v_top: r.v_top,
                    v_bot: r.v_bot,
                };
                let g = if self.banded {
                    group(r.v_top, r.v_bot)
                } else {
                    0
                };
                *slot = entry(g, r.polarity, key(a), i as u16);
                self.len += 1;
                let m = &mut self.max_extent[(g > 0) as usize];
                *m = fmax_num(*m, b - a); // b − a finite
            }
        }
        if let Some(order) = self.order.get_mut(..self.len) {
            order.sort_unstable();
        }
        self.starts();
    }

    /// Words of `window` that hold the bit set.
    const BIT_WORDS: usize = S.div_ceil(16);

    /// Fill the bucket table of an unbanded index (none when banded, or
    /// without room for at least two buckets).
    fn starts(&mut self) {
        self.buckets = 0;
        if self.banded || self.len == 0 {
            return;
        }
        let order = self.order.get(..self.len).unwrap_or(&[]);
        let falling = |e: u64| (e >> 48) & 1 == 1;
        self.rising = order.partition_point(|&e| !falling(e));
        let per = (S.saturating_sub(Self::BIT_WORDS) / 2).min(u16::MAX as usize);
        if per < 3 || self.len > u16::MAX as usize {
            return;
        }
        let nb = per - 1;
        // The columns of the entries' `a_r` (from their keys: the first
        // and last of each polarity).
        let unkey = |k: u32| {
            f32::from_bits(if k & 0x8000_0000 != 0 {
                k & 0x7FFF_FFFF
            } else {
                !k
            })
        };
        let a_of = |e: u64| unkey((e >> 16) as u32);
        let ends = [
            order.first(),
            order.get(self.rising.wrapping_sub(1)),
            order.get(self.rising),
            order.last(),
        ];
        let (mut x0, mut x1) = (f32::INFINITY, f32::NEG_INFINITY);
        for e in ends.into_iter().flatten() {
            x0 = x0.min(a_of(*e));
            x1 = x1.max(a_of(*e));
        }
        let px = (x1 + 1.0 - x0) / nb as f32;
        // The edges `x0 + c · px` and a window's bucket `(x − x0) / px` are
        // then exact to far less than the bucket of slack.
        let magnitude = libm::fabsf(x0) + libm::fabsf(x1) + 1.0;
        if !(px.is_finite() && px >= magnitude * (1.0 / 1_048_576.0)) {
            return;
        }
        self.bucket_x0 = x0;
        self.bucket_px = px;
        // Per polarity, the entries below each edge (a merge of the sorted
        // entries with the increasing edges).
        for (p, part) in [(0, 0..self.rising), (1, self.rising..self.len)] {
            let entries = order.get(part).unwrap_or(&[]);
            let mut below = 0usize;
            for c in 0..per {
                let edge = key(x0 + c as f32 * px);
                while entries
                    .get(below)
                    .is_some_and(|&e| ((e >> 16) as u32) < edge)
                {
                    below += 1;
                }
                if c == nb {
                    // The last edge is past every entry (whatever the
                    // rounding of `x0 + nb · px`).
                    below = entries.len();
                }
                if let Some(slot) = self.window.get_mut(Self::BIT_WORDS + p * per + c) {
                    *slot = below as u16;
                }
            }
        }
        self.buckets = nb;
    }

    /// Entries of polarity `p` below the bucket edge at or below `x`
    /// (`down`), or at or above it (else), with one bucket of slack
    /// against rounding: a lower bound, or an upper bound, of those whose
    /// `a_r < x`.
    #[inline(always)]
    fn bucket_count(&self, p: usize, x: f32, down: bool) -> usize {
        let nb = self.buckets;
        let t = (x - self.bucket_x0) / self.bucket_px;
        let c = if down {
            // floor − 1, at least 0.
            if t >= 1.0 {
                ((t as usize).saturating_sub(1)).min(nb)
            } else {
                0
            }
        } else if t >= 0.0 {
            // floor + 2, at most `nb` (the last edge is past every entry).
            ((t as usize).saturating_add(2)).min(nb)
        } else {
            1.min(nb)
        };
        self.window
            .get(Self::BIT_WORDS + p * (nb + 1) + c)
            .map_or(0, |&n| n as usize)
    }

    /// The right indices that can be candidates of `l` (see the type's
    /// docs), in increasing order. `rights` must be the slice given to
    /// [`build`](Self::build).
    pub fn window(&mut self, cfg: &Config, l: &Segment, rights: &[Segment]) -> Window<'_> {
        let th = &cfg.thresholds;
        let n = self.rights.min(rights.len());
        let mut first_word = usize::MAX;
        let mut last_word = 0;
        let mut mark = |bits: &mut [u16; S], i: usize| {
            if let Some(w) = bits.get_mut(i / 16) {
                *w |= 1 << (i % 16);
                first_word = first_word.min(i / 16);
                last_word = last_word.max(i / 16);
            }
        };
        if !(th.d_min.is_finite() && th.d_max.is_finite()) {
            for i in 0..n {
                mark(&mut self.window, i);
            }
        } else {
            let (a_l, b_l) = column_span(l);
            let lo = a_l - th.d_max - 1.0; // b_r must reach this
            let hi = b_l - th.d_min + 1.0; // a_r must not pass this
            if lo.is_finite() && hi.is_finite() {
                let order = self.order.get(..self.len).unwrap_or(&[]);
                // The long segments, then the bands whose short segments
                // (first row in `v_top − BAND_ROWS + 1 ..= v_bot`) can
                // share a row with `l`.
                let bands = if self.banded {
                    l.v_top.saturating_sub(BAND_ROWS - 1) / BAND_ROWS..=l.v_bot / BAND_ROWS
                } else {
                    #[allow(clippy::reversed_empty_ranges)]
                    {
                        1..=0
                    }
                };
                if self.buckets > 0 {
                    // Unbanded: one group, its entries of `l`'s polarity
                    // from the bucket table.
                    let p = (l.polarity == Polarity::Falling) as usize;
                    let base = if p == 1 { self.rising } else { 0 };
                    let extent = self.max_extent[0];
                    let first = base + self.bucket_count(p, lo - extent, true);
                    let end = base + self.bucket_count(p, hi, false);
                    let hi_key = key(hi);
                    for &e in order.get(first..end.max(first)).unwrap_or(&[]) {
                        let i = (e & 0xffff) as usize;
                        if ((e >> 16) as u32) <= hi_key
                            && self.spans.get(i).is_some_and(|sp| {
                                sp.b >= lo && sp.v_top <= l.v_bot && sp.v_bot >= l.v_top
                            })
                        {
                            mark(&mut self.window, i);
                        }
                    }
                    return Window::over(&mut self.window, first_word, last_word);
                }
                let groups = core::iter::once(0).chain(bands.map(|b| b + 1));
                for g in groups {
                    let extent = self.max_extent[(g > 0) as usize];
                    let start_at = entry(g, l.polarity, key(lo - extent), 0);
                    let end_at = entry(g, l.polarity, key(hi), u16::MAX);
                    let first = order.partition_point(|&e| e < start_at);
                    let end = order.partition_point(|&e| e <= end_at);
                    for &e in order.get(first..end.max(first)).unwrap_or(&[]) {
                        let i = (e & 0xffff) as usize;
                        // The disparity and row-overlap gates' necessary
                        // parts.
                        if self.spans.get(i).is_some_and(|sp| {
                            sp.b >= lo && sp.v_top <= l.v_bot && sp.v_bot >= l.v_top
                        }) {
                            mark(&mut self.window, i);
                        }
                    }
                }
            }
        }
        Window::over(&mut self.window, first_word, last_word)
    }
}

/// The right indices of a [`ColumnIndex::window`], in increasing order
/// (a bit set over the right indices, cleared as it is read and when it
/// is dropped, so the next window starts empty).
pub struct Window<'a> {
    bits: &'a mut [u16],
    pos: usize,
    end: usize,
}

impl<'a> Window<'a> {
    /// The window over `bits`' words `first_word..=last_word` (none when
    /// `first_word` is `usize::MAX`: nothing was marked).
    fn over(bits: &'a mut [u16], first_word: usize, last_word: usize) -> Self {
        let (pos, end) = if first_word == usize::MAX {
            (0, 0)
        } else {
            (first_word, last_word + 1)
        };
        Window { bits, pos, end }
    }
}

impl Iterator for Window<'_> {
    type Item = usize;
    fn next(&mut self) -> Option<usize> {
        while self.pos < self.end {
            let w = self.bits.get_mut(self.pos)?;
            if *w != 0 {
                let b = w.trailing_zeros() as usize;
                *w &= *w - 1;
                return Some(self.pos * 16 + b);
            }
            self.pos += 1;
        }
        None
    }
}

impl Drop for Window<'_> {
    fn drop(&mut self) {
        for w in self.bits.get_mut(self.pos..self.end).unwrap_or(&mut []) {
            *w = 0;
        }
    }
}

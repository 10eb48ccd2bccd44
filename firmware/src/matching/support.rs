//! Neighbourhood support between the mixtures of one frame ([`Support`]):
//! the record of the mixtures, the traces that rebuild them, and the
//! relaxed weights applied to them. The relaxation itself is in `relax`.

mod relax;

use super::{LentCandidates, Mixture};
use crate::config::Config;
use crate::segment::Segment;
use crate::MAX_HYPOTHESES;
use relax::{quantize_weight, Pair};

/// Most relaxation steps of [`Support`] (a larger
/// [`Thresholds::support_iterations`](crate::Thresholds::support_iterations)
/// acts as this).
pub const MAX_SUPPORT_ITERATIONS: u8 = 16;

/// Fixed-point scale of a stored weight (`u16`, `1` = 1/65535).
const WEIGHT_ONE: f32 = 65535.0;
/// Fixed-point scale of a stored disparity, steps per pixel (`u16`:
/// 0 = no hypothesis, disparities up to 4095.9 px).
const DISPARITY_STEPS: f32 = 16.0;

/// Neighbourhood support between the mixtures of one frame (figural
/// continuity, after Pollard, Mayhew & Frisby's PMF): the left segments
/// near one another mostly lie on the same surface, so a hypothesis whose
/// disparity agrees with the hypotheses of the nearby left segments is
/// more likely the true match than one that agrees with none.
///
/// **Relaxation step.** With `w_i(h)` the weight of hypothesis `h` (disparity
/// `d`) of left segment `i`, and `j` every other left segment within
/// `support_gap` rows of `i`'s rows and within `support_radius` px of its
/// column (`Δu = u_i(v_m) − u_j(v_m)` at `v_m`, the middle of their shared
/// rows, or of the gap between them):
/// `w_i(h) ← w_i(h) · (1 + β Σ_j max { w_j(h') : h' compatible with h })`,
/// then renormalised over `i`'s hypotheses, `β` =
/// [`Thresholds::support`](crate::Thresholds::support). `h'` (disparity
/// `d'`) is compatible with `h` when the disparity gradient is within the
/// limit `g` = `support_dg`: `|d − d'| <= g · max(|Δu − (d − d')/2|, 1)`
/// (the separation in the cyclopean image, at least 1 px, so collinear
/// pieces of one edge must agree within `g` px). All segments are updated
/// from the previous step's weights (Jacobi order: the result does not
/// depend on the order of the segments), `support_iterations` times.
///
/// **Use.** [`record`](Self::record) every mixture of the frame,
/// [`relax`](Self::relax), then [`apply`](Self::apply) the relaxed weights
/// to the same mixtures (recomputed: the matcher is deterministic, so
/// hypothesis `k` of a mixture is the recorded one). The support changes
/// weights and their order, never the hypotheses themselves, so recall is
/// unchanged. To recompute a mixture cheaply, trace its first match
/// ([`begin_trace`](Self::begin_trace), [`match_segment_traced`](super::match_segment_traced) calling
/// [`trace`](Self::trace), [`end_trace`](Self::end_trace)) and rebuild it
/// from the [`replay`](Self::replay) with [`match_segment_replay`](super::match_segment_replay) (only
/// the right segments that changed it; the same mixture).
///
/// **Cost.** [`relax`](Self::relax) finds each segment's neighbours once
/// per frame (the left segments sorted by `u_mean`, a window of them per
/// segment, the row and column tests), with the `K × K` compatibility of
/// their hypotheses as a bit mask; each step is then a weighted maximum
/// and sum over that list, `O(iterations · pairs · K)`. Neighbours that do
/// not fit in the pool (`S` of them, at most 255 per segment) are searched
/// again at every step, with the same result. Memory: disparities and two
/// buffers of weights in 16-bit fixed point, the order, the neighbour pool
/// (4 bytes a neighbour) and counts, and the trace store (`S` entries of
/// 2 bytes, per traced mixture its index, candidate count, change count
/// and changes; mixtures beyond it are matched again in full): `33 S`
/// bytes (3.1 KiB for the 96-segment QVGA core).
/// Weights are stored at least 1/65535, so a relaxed weight stays in
/// `(0, 1]`.
#[derive(Clone, Debug)]
pub struct Support<const S: usize> {
    /// Disparity of each recorded hypothesis, 1/16 px (0: no hypothesis).
    disparity: [[u16; MAX_HYPOTHESES]; S],
    /// Weights, 1/65535: buffer `current` holds the latest step.
    weight: [[[u16; MAX_HYPOTHESES]; S]; 2],
    /// Which buffer of `weight` is the latest (0 or 1).
    current: usize,
    /// Left segments recorded (one past the largest recorded index).
    len: usize,
    /// Scratch of [`relax`](Self::relax): the recorded left segments'
    /// indices by increasing `u_mean` (so each segment meets only those
    /// whose column can be within the radius).
    order: [u16; S],
    /// Largest `reach` of the recorded left segments, px.
    reach_max: f32,
    /// Scratch of [`relax`](Self::relax): the neighbours of the left
    /// segments, found once per frame (the tests and the compatibility of
    /// the hypotheses do not change between steps), segment after segment
    /// in the order a step visits them.
    pairs: [Pair; S],
    /// How many of `pairs` are each segment's neighbours (they follow the
    /// previous segment's).
    pair_count: [u8; S],
    /// Segments `0..cached` have their neighbours in `pairs`; the later ones
    /// (the pool was full) are stepped by searching their neighbours again,
    /// with the same result.
    pub(super) cached: usize,
    /// The first pass's trace of each mixture, for
    /// [`replay`](Self::replay): per recorded segment `[i, candidates,
    /// count]` then the `count` right indices that changed it, segment
    /// after segment while they fit.
    replay: [u16; S],
    /// Entries of `replay` in use.
    replay_len: usize,
    /// Where [`replay`](Self::replay) reads next.
    replay_at: usize,
    /// Head of the trace being made.
    trace_head: usize,
    /// End of the last complete trace.
    replay_done: usize,
    /// The segment being traced does not fit in `replay` (nor any later).
    replay_full: bool,
}

impl<const S: usize> Default for Support<S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize> Support<S> {
    /// Empty (cheap and `const`, all bytes zero).
    pub const fn new() -> Self {
        Self {
            disparity: [[0; MAX_HYPOTHESES]; S],
            weight: [[[0; MAX_HYPOTHESES]; S]; 2],
            current: 0,
            len: 0,
            order: [0; S],
            reach_max: 0.0,
            pairs: [Pair { j: 0, mask: 0 }; S],
            pair_count: [0; S],
            cached: 0,
            replay: [0; S],
            replay_len: 0,
            replay_at: 0,
            trace_head: 0,
            replay_done: 0,
            replay_full: false,
        }
    }

    /// Whether the thresholds turn the support on (`β > 0`, finite, and
    /// at least one step).
    pub fn enabled(cfg: &Config) -> bool {
        let th = &cfg.thresholds;
        th.support > 0.0 && th.support.is_finite() && th.support_iterations > 0
    }

    /// Lend the support's memory, while it is off, as a store of the
    /// uniqueness pass's candidates ([`LentCandidates`]: `4 S` of them, of
    /// `S` left segments). Nothing recorded survives: the support must be
    /// [`clear`](Self::clear)ed before it is used again (as a frame with
    /// it on does first).
    pub fn lend(&mut self) -> LentCandidates<'_> {
        self.len = 0;
        self.replay_len = 0;
        self.replay_done = 0;
        LentCandidates::new(
            &mut self.order,
            self.disparity.as_flattened_mut(),
            self.weight.as_flattened_mut().as_flattened_mut(),
        )
    }

    /// Forget the recorded mixtures (start of a frame).
    pub fn clear(&mut self) {
        self.len = 0;
        self.current = 0;
        self.replay_len = 0;
        self.replay_at = 0;
        self.trace_head = 0;
        self.replay_done = 0;
        self.replay_full = false;
    }

    /// Start the trace of the mixture of left segment `i` (then
    /// [`trace`](Self::trace) each change, then
    /// [`end_trace`](Self::end_trace)).
    pub fn begin_trace(&mut self, i: usize) {
        let at = self.replay_len;
        match (u16::try_from(i), self.replay.get_mut(at..at + 3)) {
            (Ok(i), Some(head)) if !self.replay_full => {
                head.copy_from_slice(&[i, 0, 0]);
                self.trace_head = at;
                self.replay_len += 3;
            }
            _ => self.replay_full = true,
        }
    }

    /// Trace one right segment that changed the mixture being traced
    /// (from [`match_segment_traced`](super::match_segment_traced)).
    pub fn trace(&mut self, ri: usize) {
        if self.replay_full {
            return;
        }
        match (u16::try_from(ri), self.replay.get_mut(self.replay_len)) {
            (Ok(ri), Some(slot)) => {
                *slot = ri;
                self.replay_len += 1;
            }
            _ => self.replay_full = true,
        }
    }

    /// End the trace of the mixture `m` begun with
    /// [`begin_trace`](Self::begin_trace).
    pub fn end_trace(&mut self, m: &Mixture) {
        if self.replay_full {
            return;
        }
        let head = self.trace_head;
        let count = self.replay_len.saturating_sub(head + 3);
        match (
            u16::try_from(count),
            self.replay.get_mut(head + 1..head + 3),
        ) {
            (Ok(c), Some(h)) => {
                h.copy_from_slice(&[m.candidates, c]);
                self.replay_done = self.replay_len;
            }
            _ => self.replay_full = true,
        }
    }

    /// The complete trace of the mixture of left segment `i`: its
    /// candidate count and the right segments that changed it (for
    /// [`match_segment_replay`](super::match_segment_replay)); `None` when it was not traced or did not
    /// fit. Traces are read in the order they were made.
    pub fn replay(&mut self, i: usize) -> Option<(u16, &[u16])> {
        let at = self.replay_at;
        let head = self.replay.get(at..at + 3)?;
        let (seg, candidates, count) = (*head.first()?, *head.get(1)?, *head.get(2)?);
        let end = at + 3 + count as usize;
        if seg as usize != i || end > self.replay_done {
            return None;
        }
        self.replay_at = end;
        Some((candidates, self.replay.get(at + 3..end)?))
    }

    /// Record the mixture of left segment `i` (its hypotheses' disparities
    /// and weights). Indices beyond the capacity `S` are ignored (their
    /// mixtures get no support and give none).
    pub fn record(&mut self, i: usize, m: &Mixture) {
        let (Some(ds), Some(ws)) = (
            self.disparity.get_mut(i),
            self.weight.get_mut(0).and_then(|b| b.get_mut(i)),
        ) else {
            return;
        };
        *ds = [0; MAX_HYPOTHESES];
        *ws = [0; MAX_HYPOTHESES];
        for ((d, w), h) in ds.iter_mut().zip(ws.iter_mut()).zip(m.hypotheses.iter()) {
            // `as` saturates (NaN to 0); a positive disparity is at least 1.
            *d = ((h.image.disparity() * DISPARITY_STEPS) as u16).max(1);
            *w = quantize_weight(h.weight);
        }
        // Left segments recorded out of order leave empty slots between.
        for k in self.len..i {
            if let (Some(d), Some(w)) = (
                self.disparity.get_mut(k),
                self.weight.get_mut(0).and_then(|b| b.get_mut(k)),
            ) {
                *d = [0; MAX_HYPOTHESES];
                *w = [0; MAX_HYPOTHESES];
            }
        }
        self.len = self.len.max(i + 1);
        self.current = 0;
    }

    /// Run the relaxation (type docs) over the recorded mixtures, with the
    /// left segments `lefts` of the frame (index `i` = mixture `i`).
    pub fn relax(&mut self, cfg: &Config, lefts: &[Segment]) {
        self.relax_with(cfg, lefts, S, &mut []);
    }

    /// [`relax`](Self::relax) with more room for neighbours: `extra`
    /// (memory the caller does not need meanwhile, two neighbours a word)
    /// holds those that do not fit the `S` of the pool. The same weights;
    /// fewer segments search their neighbours at every step. True if it
    /// wrote to `extra`.
    pub fn relax_lent(&mut self, cfg: &Config, lefts: &[Segment], extra: &mut [u64]) -> bool {
        self.relax_with(cfg, lefts, usize::MAX, extra)
    }

    /// Every mixture of the first pass was traced whole (so the second
    /// pass replays all of them and needs no [`ColumnIndex`](super::ColumnIndex)).
    pub fn traced_all(&self) -> bool {
        !self.replay_full
    }

    /// Give mixture `m` of left segment `i` its relaxed weights: weight
    /// `k` is the relaxed weight of recorded hypothesis `k` (renormalised),
    /// each score is scaled with its weight (so `w = s / Σ s` still holds),
    /// and the hypotheses are put back in descending score order (stable).
    /// A mixture that does not match the record (another hypothesis count)
    /// or an index beyond the record is left as it is.
    pub fn apply(&self, i: usize, m: &mut Mixture) {
        if i >= self.len {
            return;
        }
        let (Some(ds), Some(ws)) = (
            self.disparity.get(i),
            self.weight.get(self.current & 1).and_then(|b| b.get(i)),
        ) else {
            return;
        };
        let recorded = ds.iter().take_while(|&&q| q > 0).count();
        if recorded != m.hypotheses.len() || recorded == 0 {
            return;
        }
        let total_w: f32 = ws.iter().take(recorded).map(|&w| w as f32).sum();
        let total_s: f32 = m.hypotheses.iter().map(|h| h.image.score).sum();
        if total_w <= 0.0 {
            return;
        }
        for (h, &w) in m.hypotheses.iter_mut().zip(ws.iter()) {
            h.weight = w as f32 / total_w;
            if total_s > 0.0 && total_s.is_finite() {
                h.image.score = h.weight * total_s;
            }
        }
        m.drop_weightless();
        // Insertion sort, descending weight, stable (at most K entries).
        let hs = &mut m.hypotheses;
        for a in 1..hs.len() {
            let mut b = a;
            while b > 0 {
                let (Some(x), Some(y)) = (hs.get(b - 1), hs.get(b)) else {
                    break;
                };
                if x.weight >= y.weight {
                    break;
                }
                hs.swap(b - 1, b);
                b -= 1;
            }
        }
    }
}

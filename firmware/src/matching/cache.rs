//! The uniqueness pass (each right segment's best score from any left
//! segment) and the stores that keep the candidates it finds for the
//! matching pass: [`CandidateCache`] and [`LentCandidates`].

use super::score::{candidate, Candidate, Scorer};
use super::ColumnIndex;
use crate::config::Config;
use crate::segment::Segment;

/// For every right segment, the best score any left segment gives it
/// (0 when it is nobody's candidate), into `best` (one slot per right
/// segment; extra right segments are ignored). The uniqueness term of
/// [`match_segment_unique`](super::match_segment_unique) divides by it.
pub fn best_left_scores(cfg: &Config, lefts: &[Segment], rights: &[Segment], best: &mut [f32]) {
    for b in best.iter_mut() {
        *b = 0.0;
    }
    for l in lefts {
        score_into_best(cfg, l, rights, 0..rights.len(), best);
    }
}

/// [`best_left_scores`] over the windows of a built [`ColumnIndex`]:
/// the same result, without testing pairs whose disparity cannot be in
/// range.
pub fn best_left_scores_indexed<const S: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
) {
    best_left_scores_kept(
        cfg,
        lefts,
        rights,
        index,
        best,
        &mut CandidateCache::<0>::new(),
    );
}

/// [`best_left_scores_indexed`] that also keeps every candidate it finds
/// in `cache` (while it fits), so that the matching pass can take them
/// from there ([`CandidateCache::take`]) instead of testing the pairs again.
pub fn best_left_scores_kept<const S: usize, const P: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
    cache: &mut CandidateCache<P>,
) {
    best_left_scores_into(cfg, lefts, rights, index, best, cache);
}

/// [`best_left_scores_kept`] into the compact store the support lends
/// while it is off ([`Support::lend`](super::Support::lend)).
pub fn best_left_scores_lent<const S: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
    cache: &mut LentCandidates<'_>,
) {
    best_left_scores_into(cfg, lefts, rights, index, best, cache);
}

/// Where the uniqueness pass keeps the candidates it finds, left segment
/// after left segment ([`CandidateCache`], [`LentCandidates`]).
pub(super) trait Keep {
    /// Forget everything (a new frame).
    fn clear(&mut self);
    /// Start keeping the next left segment's candidates.
    fn begin(&mut self);
    /// Keep candidate `c` of right segment `ri` (or give up, on this left
    /// segment and every later one).
    fn push(&mut self, ri: usize, c: Candidate);
    /// The current left segment's candidates are all found.
    fn end(&mut self);
}

impl<const P: usize> Keep for CandidateCache<P> {
    fn clear(&mut self) {
        CandidateCache::clear(self);
    }
    #[inline(always)]
    fn begin(&mut self) {
        CandidateCache::begin(self);
    }
    #[inline(always)]
    fn push(&mut self, ri: usize, c: Candidate) {
        CandidateCache::push(self, ri, c);
    }
    #[inline(always)]
    fn end(&mut self) {
        CandidateCache::end(self);
    }
}

fn best_left_scores_into<const S: usize>(
    cfg: &Config,
    lefts: &[Segment],
    rights: &[Segment],
    index: &mut ColumnIndex<S>,
    best: &mut [f32],
    cache: &mut impl Keep,
) {
    for b in best.iter_mut() {
        *b = 0.0;
    }
    cache.clear();
    let scorer = Scorer::new(cfg);
    for l in lefts {
        cache.begin();
        for ri in index.window(cfg, l, rights) {
            let Some(r) = rights.get(ri) else {
                continue;
            };
            if let Ok(c) = scorer.candidate(l, r) {
                if let Some(b) = best.get_mut(ri) {
                    if c.score > *b {
                        *b = c.score;
                    }
                }
                cache.push(ri, c);
            }
        }
        cache.end();
    }
}

/// The candidates of a frame's left segments as the uniqueness pass
/// ([`best_left_scores_kept`]) found them, for the matching pass: per
/// left segment, in order, a header slot (its number of candidates) and
/// its candidates (right index and [`Candidate`], in increasing right
/// index), while they fit in the `P` slots. From the first left segment
/// that does not fit on, nothing is kept and those are matched over their
/// [`ColumnIndex::window`] again: the same candidates, so the same
/// mixtures. With `P = 0` (the boards' instances) nothing is ever kept.
///
/// Memory: 24 bytes per slot (`24 P`).
#[derive(Clone, Debug)]
pub struct CandidateCache<const P: usize> {
    /// Per slot: a right index, or a header's candidate count.
    right: [u16; P],
    /// Per slot: the candidate (unused in a header slot).
    candidate: [Candidate; P],
    /// Slots in use.
    len: u16,
    /// Left segments `0..complete` are kept whole.
    complete: u16,
    /// The header slot of the left segment being kept ([`NONE`] if it is
    /// not kept).
    head: u16,
    /// The next slot [`take`](Self::take) reads, and the left segment it
    /// belongs to ([`NONE`]: out of order, nothing more to take).
    read: u16,
    next_left: u16,
    /// A left segment did not fit: no later one is kept.
    full: bool,
}

/// No slot (a [`CandidateCache`] index field).
const NONE: u16 = u16::MAX;

impl<const P: usize> Default for CandidateCache<P> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const P: usize> CandidateCache<P> {
    const CHECK: () = assert!(P < NONE as usize, "at most 65534 slots");

    /// An empty cache (`const`; with `P = 0` twelve bytes).
    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let _ = Self::CHECK;
        Self {
            right: [0; P],
            candidate: [Candidate::EMPTY; P],
            len: 0,
            complete: 0,
            head: 0,
            read: 0,
            next_left: 0,
            full: false,
        }
    }

    /// Forget everything (a new frame).
    pub fn clear(&mut self) {
        self.len = 0;
        self.complete = 0;
        self.head = NONE;
        self.read = 0;
        self.next_left = 0;
        self.full = P == 0;
    }

    /// Start keeping the next left segment's candidates.
    fn begin(&mut self) {
        self.head = NONE;
        if self.full || self.len as usize >= P {
            self.full = true;
            return;
        }
        self.head = self.len;
        self.len += 1;
    }

    /// Keep candidate `c` of right segment `ri` for the current left
    /// segment (or give up on it, and on every later one, when full).
    fn push(&mut self, ri: usize, c: Candidate) {
        if self.head == NONE {
            return;
        }
        let at = self.len as usize;
        match (
            u16::try_from(ri),
            self.right.get_mut(at),
            self.candidate.get_mut(at),
        ) {
            (Ok(r), Some(slot_r), Some(slot_c)) => {
                *slot_r = r;
                *slot_c = c;
                self.len += 1;
            }
            _ => {
                self.len = self.head;
                self.head = NONE;
                self.full = true;
            }
        }
    }

    /// The current left segment's candidates are all kept.
    fn end(&mut self) {
        let head = core::mem::replace(&mut self.head, NONE);
        if head == NONE {
            return;
        }
        let count = self.len - head - 1;
        match self.right.get_mut(head as usize) {
            Some(slot) if self.complete < NONE - 1 => {
                *slot = count;
                self.complete += 1;
            }
            _ => {
                self.len = head;
                self.full = true;
            }
        }
    }

    /// Read the kept candidates again from the first left segment (the
    /// support's second matching pass).
    pub fn rewind(&mut self) {
        self.read = 0;
        self.next_left = 0;
    }

    /// The kept candidates of left segment `li`, or `None` if it was not
    /// kept. The left segments must be taken in order from 0 (after a
    /// [`clear`](Self::clear) or a [`rewind`](Self::rewind)), each once, as
    /// a matching pass visits them; any other order gets `None` from there
    /// on.
    pub fn take(&mut self, li: usize) -> Option<Kept<'_>> {
        if li != self.next_left as usize || li >= self.complete as usize {
            self.next_left = NONE;
            return None;
        }
        let first = self.read as usize + 1;
        let end = first + *self.right.get(self.read as usize)? as usize;
        let right = self.right.get(first..end)?;
        let candidate = self.candidate.get(first..end)?;
        self.read = end as u16;
        self.next_left += 1;
        Some(Kept { right, candidate })
    }
}

/// The kept candidates of one left segment ([`CandidateCache::take`]).
#[derive(Clone, Copy, Debug)]
pub struct Kept<'a> {
    /// Right indices, increasing.
    right: &'a [u16],
    /// Their candidates.
    candidate: &'a [Candidate],
}

impl<'a> Kept<'a> {
    /// All of them (right index, candidate), in increasing right index:
    /// what [`match_segment_traced`](super::match_segment_traced) finds in the window.
    pub fn all(self) -> impl Iterator<Item = (usize, Candidate)> + 'a {
        self.right
            .iter()
            .zip(self.candidate)
            .map(|(&ri, &c)| (ri as usize, c))
    }

    /// Those of the right segments `changes`, in that order: what
    /// [`match_segment_replay`](super::match_segment_replay) finds for a trace (a right segment without
    /// a kept candidate has none, and is left out as the replay leaves it).
    pub fn only(self, changes: &'a [u16]) -> impl Iterator<Item = (usize, Candidate)> + 'a {
        changes.iter().filter_map(move |&ri| {
            let k = self.right.binary_search(&ri).ok()?;
            Some((ri as usize, *self.candidate.get(k)?))
        })
    }
}

/// The candidates of a frame's left segments as the uniqueness pass
/// ([`best_left_scores_lent`]) found them, for the matching pass, in
/// memory the neighbourhood support lends while it is off
/// ([`Support::lend`](super::Support::lend)): per candidate only its right index and score
/// (the rest is cheap to compute again, [`Candidate::rebuild`]), per left
/// segment their count, while they fit. As with [`CandidateCache`], from
/// the first left segment that does not fit on nothing is kept, and those
/// are matched over their [`ColumnIndex::window`] again: the same
/// candidates, so the same mixtures.
///
/// Capacity: `min(right.len(), score.len() / 2)` candidates (each score
/// is two `u16` halves) of `counts.len()` left segments; `4 S` candidates
/// of `S` left segments in a `Support<S>`'s memory.
#[derive(Debug)]
pub struct LentCandidates<'a> {
    /// Per kept left segment, its number of candidates.
    counts: &'a mut [u16],
    /// Per slot, the right index of a candidate.
    right: &'a mut [u16],
    /// Per slot `k`, the score's bits: high half at `2k`, low at `2k + 1`.
    score: &'a mut [u16],
    /// Slots in use.
    len: usize,
    /// The first slot of the left segment being kept.
    start: usize,
    /// Left segments `0..complete` are kept whole.
    complete: usize,
    /// A left segment did not fit: no later one is kept.
    full: bool,
    /// The next slot [`take`](Self::take) reads, and the left segment it
    /// belongs to (`usize::MAX`: out of order, nothing more to take).
    read: usize,
    next_left: usize,
}

impl<'a> LentCandidates<'a> {
    /// An empty store over the given memory (its contents are ignored).
    pub fn new(counts: &'a mut [u16], right: &'a mut [u16], score: &'a mut [u16]) -> Self {
        Self {
            counts,
            right,
            score,
            len: 0,
            start: 0,
            complete: 0,
            full: false,
            read: 0,
            next_left: 0,
        }
    }

    /// Candidate slots.
    pub fn capacity(&self) -> usize {
        self.right.len().min(self.score.len() / 2)
    }

    /// Left segments kept whole.
    pub fn kept(&self) -> usize {
        self.complete
    }

    /// The kept candidates of left segment `li` (right index and score, in
    /// increasing right index), or `None` if it was not kept. In order
    /// from 0, each once, as for [`CandidateCache::take`].
    pub fn take(&mut self, li: usize) -> Option<impl Iterator<Item = (usize, f32)> + '_> {
        if li != self.next_left || li >= self.complete {
            self.next_left = usize::MAX;
            return None;
        }
        let first = self.read;
        let end = first + *self.counts.get(li)? as usize;
        let right = self.right.get(first..end)?;
        let score = self.score.get(2 * first..2 * end)?;
        self.read = end;
        self.next_left += 1;
        Some(right.iter().zip(score.chunks_exact(2)).map(|(&ri, s)| {
            let bits = (*s.first().unwrap_or(&0) as u32) << 16 | *s.get(1).unwrap_or(&0) as u32;
            (ri as usize, f32::from_bits(bits))
        }))
    }
}

impl Keep for LentCandidates<'_> {
    fn clear(&mut self) {
        self.len = 0;
        self.start = 0;
        self.complete = 0;
        self.full = self.capacity() == 0;
        self.read = 0;
        self.next_left = 0;
    }

    #[inline(always)]
    fn begin(&mut self) {
        self.start = self.len;
    }

    #[inline(always)]
    fn push(&mut self, ri: usize, c: Candidate) {
        if self.full {
            return;
        }
        let at = self.len;
        let bits = c.score.to_bits();
        match (
            u16::try_from(ri),
            self.right.get_mut(at),
            self.score.get_mut(2 * at..2 * at + 2),
        ) {
            (Ok(r), Some(slot_r), Some(slot_s)) => {
                *slot_r = r;
                slot_s.copy_from_slice(&[(bits >> 16) as u16, bits as u16]);
                self.len += 1;
            }
            _ => {
                self.len = self.start;
                self.full = true;
            }
        }
    }

    #[inline(always)]
    fn end(&mut self) {
        if self.full {
            return;
        }
        let count = self.len - self.start;
        match (u16::try_from(count), self.counts.get_mut(self.complete)) {
            (Ok(c), Some(slot)) => {
                *slot = c;
                self.complete += 1;
            }
            _ => {
                self.len = self.start;
                self.full = true;
            }
        }
    }
}

fn score_into_best(
    cfg: &Config,
    l: &Segment,
    rights: &[Segment],
    indices: impl Iterator<Item = usize>,
    best: &mut [f32],
) {
    for ri in indices {
        let (Some(r), Some(b)) = (rights.get(ri), best.get_mut(ri)) else {
            continue;
        };
        if let Ok(c) = candidate(cfg, l, r) {
            if c.score > *b {
                *b = c.score;
            }
        }
    }
}

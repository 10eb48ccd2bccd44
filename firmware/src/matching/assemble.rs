//! Mixture assembly: the matcher proper (the `K` best candidates of a left
//! segment, merged pieces, weights `w = s / Σ_kept s`) and its entry
//! points over all right segments, a [`ColumnIndex`] window, kept
//! candidates or a trace's replay.

use super::score::{column_vars, triangulate, Candidate, Scorer};
use super::{ColumnIndex, Hypothesis, ImageMatch, Mixture, SegmentGeometry};
use crate::config::Config;
use crate::segment::Segment;
use crate::MAX_HYPOTHESES;

/// Add the score of a further piece `r` (index `ri`, overlap ratio `rho`,
/// score `score`) of the right edge of kept hypothesis `j`; if the piece
/// overlaps more, its geometry replaces the hypothesis'. Keeps `kept`
/// sorted by descending score.
#[allow(clippy::too_many_arguments)]
fn merge_piece(
    cfg: &Config,
    kept: &mut heapless::Vec<Hypothesis, MAX_HYPOTHESES>,
    j: usize,
    l: &Segment,
    r: &Segment,
    ri: usize,
    v_m: f32,
    rho: f32,
    score: f32,
) {
    let Some(h) = kept.get_mut(j) else {
        return;
    };
    let total = h.image.score + score;
    if rho > h.image.rho {
        let (ul, ur) = (l.u_at(v_m), r.u_at(v_m));
        let (var_l, var_r) = column_vars(cfg, l, r, v_m);
        if let Some((mean, cov)) = triangulate(cfg, ul, ur, var_l, var_r) {
            h.mean = mean;
            h.cov = cov;
            h.image = ImageMatch {
                right: ri.min(u16::MAX as usize) as u16,
                v_m,
                u_left: ul,
                u_right: ur,
                var_left: var_l,
                var_right: var_r,
                rho,
                score: total,
            };
        }
    }
    h.image.score = total;
    // Bubble up to keep the order.
    let mut i = j;
    while i > 0 {
        let (Some(a), Some(b)) = (kept.get(i - 1), kept.get(i)) else {
            break;
        };
        if a.image.score >= b.image.score {
            break;
        }
        kept.swap(i - 1, i);
        i -= 1;
    }
}

/// Build the mixture of left segment `l` against all right segments.
pub fn match_segment(cfg: &Config, index: u16, l: &Segment, rights: &[Segment]) -> Mixture {
    match_segment_unique(cfg, index, l, rights, &[])
}

/// [`match_segment`] with the uniqueness term: with `best[j]` the best
/// score right segment `j` gets from any left segment
/// ([`best_left_scores`](super::best_left_scores)), a candidate's score is multiplied by
/// `(s / best[j])^γ`, `γ` = [`Thresholds::uniqueness`](crate::Thresholds::uniqueness):
/// a right edge that another left edge matches better is less likely this
/// one's twin (each edge has at most one twin). Right segments without a
/// slot in `best`, and `γ = 0`, get no term.
pub fn match_segment_unique(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    best: &[f32],
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_over(
        cfg,
        index,
        l,
        rights,
        0..rights.len(),
        best,
        &mut |_| {},
        &mut m,
    );
    m
}

/// [`match_segment_unique`] over the window of a built [`ColumnIndex`]:
/// the same mixture, without testing right segments whose disparity
/// cannot be in range.
pub fn match_segment_indexed<const S: usize>(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    columns: &mut ColumnIndex<S>,
    best: &[f32],
) -> Mixture {
    match_segment_traced(cfg, index, l, rights, columns, best, &mut |_| {})
}

/// [`match_segment_indexed`] that also calls `changed(ri)`, in order, for
/// every right segment `ri` that changed the mixture being built (a kept
/// hypothesis or a piece merged into one). Matching only those right
/// segments, in that order ([`match_segment_replay`]), builds the same
/// hypotheses: the other candidates left the state of the matcher as it
/// was, so leaving them out changes nothing after them either.
#[allow(clippy::too_many_arguments)]
pub fn match_segment_traced<const S: usize>(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    columns: &mut ColumnIndex<S>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_segment_traced_into(cfg, index, l, rights, columns, best, changed, &mut m);
    m
}

/// [`match_segment_traced`] into `out` (its previous content replaced;
/// the core's way, without a copy of the mixture).
#[allow(clippy::too_many_arguments)]
pub fn match_segment_traced_into<const S: usize>(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    columns: &mut ColumnIndex<S>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
    out: &mut Mixture,
) {
    let window = columns.window(cfg, l, rights);
    match_over(cfg, index, l, rights, window, best, changed, out);
}

/// The mixture of `l` into `out` from the candidates a store kept for it
/// (`kept`: a [`CandidateCache`](super::CandidateCache)'s, or rebuilt
/// from the support's lent memory) when there are, else over the window of
/// `columns` ([`match_segment_traced_into`]): the same mixture either way.
#[allow(clippy::too_many_arguments)]
pub(crate) fn match_segment_kept_into<const S: usize>(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    kept: Option<impl Iterator<Item = (usize, Candidate)>>,
    columns: &mut ColumnIndex<S>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
    out: &mut Mixture,
) {
    match kept {
        Some(found) => match_segment_found_into(cfg, index, l, rights, found, best, changed, out),
        None => match_segment_traced_into(cfg, index, l, rights, columns, best, changed, out),
    }
}

/// The mixture of [`match_segment_traced`] again, from the right segments
/// it reported (`changes`) and its candidate count `candidates`.
pub fn match_segment_replay(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    best: &[f32],
    changes: &[u16],
    candidates: u16,
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_segment_replay_into(cfg, index, l, rights, best, changes, candidates, &mut m);
    m
}

/// [`match_segment_replay`] into `out` (its previous content replaced).
#[allow(clippy::too_many_arguments)]
pub fn match_segment_replay_into(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    best: &[f32],
    changes: &[u16],
    candidates: u16,
    out: &mut Mixture,
) {
    let indices = changes.iter().map(|&ri| ri as usize);
    match_over(cfg, index, l, rights, indices, best, &mut |_| {}, out);
    out.candidates = candidates;
}

/// [`match_segment_found_into`] over the right indices `indices`
/// (increasing), each tested by [`candidate`](super::candidate).
#[allow(clippy::too_many_arguments)]
fn match_over(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    indices: impl Iterator<Item = usize>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
    out: &mut Mixture,
) {
    let scorer = Scorer::new(cfg);
    let found = indices.filter_map(|ri| {
        let c = scorer.candidate(l, rights.get(ri)?).ok()?;
        Some((ri, c))
    });
    match_segment_found_into(cfg, index, l, rights, found, best, changed, out);
}

/// The matcher proper: the mixture of left segment `l` from its
/// candidates `found` (right index and [`Candidate`], in increasing right
/// index), calling `changed(ri)` for every right segment that changed the
/// kept hypotheses. [`match_segment_traced`] gives it the candidates of
/// its window; the candidates a [`CandidateCache`](super::CandidateCache) kept give the same
/// mixture without testing a pair.
pub fn match_segment_found(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    found: impl Iterator<Item = (usize, Candidate)>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
) -> Mixture {
    let mut m = Mixture::EMPTY;
    match_segment_found_into(cfg, index, l, rights, found, best, changed, &mut m);
    m
}

/// [`match_segment_found`] into `out` (its previous content replaced).
#[allow(clippy::too_many_arguments)]
pub fn match_segment_found_into(
    cfg: &Config,
    index: u16,
    l: &Segment,
    rights: &[Segment],
    found: impl Iterator<Item = (usize, Candidate)>,
    best: &[f32],
    changed: &mut impl FnMut(usize),
    out: &mut Mixture,
) {
    let th = &cfg.thresholds;
    let k_keep = th.k_clamped();
    out.index = index;
    out.geometry = SegmentGeometry::from(l);
    out.hypotheses.clear();
    let kept = &mut out.hypotheses;
    let mut candidates: u16 = 0;
    for (ri, c) in found {
        let Some(r) = rights.get(ri) else {
            continue;
        };
        let Candidate {
            v_m,
            u_left: ul,
            u_right: ur,
            rho,
            score,
        } = c;
        let mut score = score;
        if th.uniqueness > 0.0 {
            if let Some(&b) = best.get(ri) {
                if b > 0.0 && score < b {
                    // `powf(x, 1)` is `x` for every `x` that is not NaN
                    // (`libm`'s first special case), and `score / b` is
                    // not NaN here (`0 <= score < b`).
                    let x = score / b;
                    score *= if th.uniqueness == 1.0 {
                        x
                    } else {
                        libm::powf(x, th.uniqueness)
                    };
                }
            }
        }
        let d = ul - ur;
        candidates = candidates.saturating_add(1);
        // Another piece of an already kept right edge: add its score.
        let merge_d = th.merge_d;
        if merge_d > 0.0 {
            if let Some(j) = kept
                .iter()
                .position(|h| libm::fabsf(h.image.disparity() - d) <= merge_d)
            {
                merge_piece(cfg, kept, j, l, r, ri, v_m, rho, score);
                changed(ri);
                continue;
            }
        }
        // Insert into the sorted top-K (descending score, stable).
        let pos = kept
            .iter()
            .position(|h| h.image.score < score)
            .unwrap_or(kept.len());
        if pos >= k_keep {
            continue;
        }
        let (var_l, var_r) = column_vars(cfg, l, r, v_m);
        let Some((mean, cov)) = triangulate(cfg, ul, ur, var_l, var_r) else {
            continue;
        };
        let h = Hypothesis {
            weight: 0.0,
            mean,
            cov,
            image: ImageMatch {
                right: ri.min(u16::MAX as usize) as u16,
                v_m,
                u_left: ul,
                u_right: ur,
                var_left: var_l,
                var_right: var_r,
                rho,
                score,
            },
        };
        if kept.len() >= k_keep {
            kept.pop();
        }
        // `insert`, without its `memmove` call: at the end, then moved
        // down to `pos` (at most K − 1 swaps).
        if kept.push(h).is_err() {
            // Unreachable: a slot was freed above.
            continue;
        }
        let mut j = kept.len() - 1;
        while j > pos {
            kept.swap(j - 1, j);
            j -= 1;
        }
        changed(ri);
    }
    let total: f32 = kept.iter().map(|h| h.image.score).sum();
    let uniform = 1.0 / kept.len().max(1) as f32;
    for h in kept.iter_mut() {
        h.weight = if total > 0.0 {
            h.image.score / total
        } else {
            uniform
        };
    }
    out.drop_weightless();
    out.candidates = candidates;
}

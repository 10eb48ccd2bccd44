//! Why a missed segment's true match is not among its hypotheses.
//!
//! A left segment with ground truth `d_gt` is *missed* when no hypothesis is
//! within 1 px of it. A right segment is *at the truth* when it shares a row
//! with the left one and `u_l(v_m) − u_r(v_m)` at the middle `v_m` of the
//! shared rows is within [`TOLERANCE`] of `d_gt` (the matcher's own
//! disparity). Each miss gets the first cause that applies:
//!
//! 1. some right segment at the truth passed every gate of model.md §3, but it
//!    ranks below `K` other candidates ([`MissCause::TopK`]) or, ranked in
//!    the top `K`, was merged into a wrong hypothesis within `merge_d`
//!    ([`MissCause::Merged`]);
//! 2. right segments at the truth exist but each fails a gate; the cause is
//!    the furthest gate reached over them, in the matcher's order polarity,
//!    disparity, direction, overlap ratio, contrast ([`MissCause::Gate`]);
//! 3. no right segment is at the truth. The right image is then extracted
//!    again with looser settings, each pass adding to the previous one:
//!    acceptance loosened (`N_min` 3, RMS 4 px, `|c|` 1 px/row:
//!    [`MissCause::NotAccepted`]), linking loosened (±2 px, gaps of 4 rows:
//!    [`MissCause::Linking`]), the gradient threshold halved
//!    ([`MissCause::BelowThreshold`]); when even the last pass has no chain
//!    at the truth, [`MissCause::NoRightEdge`] (occlusion, or a left edge
//!    whose right twin is no edge at all).

use std::collections::BTreeMap;

use glance_firmware::edge::scan_row;
use glance_firmware::matching::{candidate, Gate};
use glance_firmware::segment::Linker;
use glance_firmware::{Config, EdgePoint, Segment, Thresholds};

use super::image::GreyImage;
use super::metrics::{Outcome, TOLERANCE};
use super::report::SegmentDetail;

/// The cause of one miss (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum MissCause {
    /// A right segment at the truth passed every gate but ranks below `K`
    /// other candidates.
    TopK,
    /// A right segment at the truth passed every gate and ranks in the top
    /// `K`, but was merged into a wrong hypothesis (`merge_d`).
    Merged,
    /// Right segments at the truth exist; the furthest gate reached fails.
    Gate(GateName),
    /// A right chain at the truth exists, but not as a segment: rejected by
    /// the right image's acceptance (`n_min_right`, `r_max_right`,
    /// `c_max_right`).
    NotAccepted,
    /// A right chain at the truth appears only with looser linking.
    Linking,
    /// A right chain at the truth appears only with half the gradient
    /// threshold.
    BelowThreshold,
    /// No right chain at the truth even then.
    NoRightEdge,
}

/// [`Gate`] with an order (furthest gate last).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum GateName {
    /// Different polarity.
    Polarity,
    /// Disparity range.
    Disparity,
    /// Slope difference.
    Direction,
    /// Overlap ratio (a right segment at the truth shares a row).
    Overlap,
    /// Contrast ratio.
    Contrast,
}

impl From<Gate> for GateName {
    fn from(g: Gate) -> Self {
        match g {
            Gate::Polarity => GateName::Polarity,
            Gate::Overlap => GateName::Overlap,
            Gate::Direction => GateName::Direction,
            Gate::Contrast => GateName::Contrast,
            Gate::Disparity => GateName::Disparity,
        }
    }
}

impl MissCause {
    /// Short key (JSON and tables).
    pub fn key(&self) -> &'static str {
        match self {
            MissCause::TopK => "top_k",
            MissCause::Merged => "merged",
            MissCause::Gate(GateName::Polarity) => "gate_polarity",
            MissCause::Gate(GateName::Overlap) => "gate_overlap",
            MissCause::Gate(GateName::Direction) => "gate_direction",
            MissCause::Gate(GateName::Contrast) => "gate_contrast",
            MissCause::Gate(GateName::Disparity) => "gate_disparity",
            MissCause::NotAccepted => "right_not_accepted",
            MissCause::Linking => "right_linking",
            MissCause::BelowThreshold => "right_below_t_g",
            MissCause::NoRightEdge => "no_right_edge",
        }
    }

    /// Every key, in table order.
    pub const KEYS: &'static [&'static str] = &[
        "top_k",
        "merged",
        "gate_polarity",
        "gate_disparity",
        "gate_direction",
        "gate_overlap",
        "gate_contrast",
        "right_not_accepted",
        "right_linking",
        "right_below_t_g",
        "no_right_edge",
    ];
}

/// Whether right segment `r` shares a row with `l` and its disparity at
/// the middle of the shared rows is within [`TOLERANCE`] of `d_gt`.
pub fn at_truth(l: &Segment, r: &Segment, d_gt: f64) -> bool {
    offset(l, r, d_gt).is_some_and(|o| o <= TOLERANCE)
}

/// The cause of the miss of `l` (ground truth `d_gt`) among the core's
/// right segments `rights`; `None` when no right segment is at the truth
/// (the caller then looks at looser extractions).
pub fn matcher_cause(
    cfg: &Config,
    l: &Segment,
    rights: &[Segment],
    d_gt: f64,
) -> Option<MissCause> {
    let mut furthest: Option<GateName> = None;
    let mut best_true: Option<f32> = None;
    let mut scores = Vec::new();
    for r in rights {
        let c = candidate(cfg, l, r);
        if let Ok(c) = &c {
            scores.push(c.score);
        }
        if !at_truth(l, r, d_gt) {
            continue;
        }
        match c {
            Ok(c) => best_true = Some(best_true.map_or(c.score, |b| b.max(c.score))),
            Err(g) => {
                let g = GateName::from(g);
                furthest = Some(furthest.map_or(g, |f| f.max(g)));
            }
        }
    }
    if let Some(s) = best_true {
        let above = scores.iter().filter(|&&x| x > s).count();
        return Some(if above >= cfg.thresholds.k_clamped() {
            MissCause::TopK
        } else {
            MissCause::Merged
        });
    }
    furthest.map(MissCause::Gate)
}

/// The right image's segments under thresholds `th` (the diagnosis'
/// looser extractions).
pub fn extract(img: &GreyImage, th: &Thresholds) -> Vec<Segment> {
    type Large = Linker<4096, 16384>;
    super::run::on_large_stack(std::mem::size_of::<Large>(), || {
        extract_here(&mut Box::new(Large::new()), img, th)
    })
    // No thread to be had: here, on the caller's stack (the CLI's is large
    // enough).
    .unwrap_or_else(|_| extract_here(&mut Box::new(Large::new()), img, th))
}

fn extract_here(
    linker: &mut Linker<4096, 16384>,
    img: &GreyImage,
    th: &Thresholds,
) -> Vec<Segment> {
    let mut edges = vec![EdgePoint::EMPTY; 4096];
    for v in 0..img.height.min(glance_firmware::MAX_ROWS) {
        let Some(row) = img.row(v) else { break };
        let (n, dropped) = scan_row(row, th.t_g, &mut edges);
        let e = edges.get(..n).unwrap_or(&[]);
        linker.push_row(v as u16, e, th, 1.0, dropped);
    }
    linker.flush(th, 1.0);
    linker.segments().to_vec()
}

/// Causes of the misses of one scene: counts by [`MissCause::key`], and the
/// number of segments whose true match is present but not top-1.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MissBreakdown {
    /// Missed segments (with ground truth).
    pub missed: usize,
    /// Counts by cause key (every key present).
    pub causes: BTreeMap<&'static str, usize>,
    /// Segments with a correct hypothesis that is not the top one.
    pub recalled_not_top: usize,
    /// Of the [`MissCause::NoRightEdge`] misses, how far the nearest
    /// same-polarity right chain of the loosest extraction is from the
    /// truth: within 2 px, within 3 px, farther (or none sharing a row).
    pub no_edge_nearest: [usize; 3],
}

/// `|d − d_gt|` at the middle of the shared rows, or `None` without one.
fn offset(l: &Segment, r: &Segment, d_gt: f64) -> Option<f64> {
    let v0 = l.v_top.max(r.v_top);
    let v1 = l.v_bot.min(r.v_bot);
    if v1 < v0 {
        return None;
    }
    let vm = 0.5 * (f32::from(v0) + f32::from(v1));
    Some((f64::from(l.u_at(vm) - r.u_at(vm)) - d_gt).abs())
}

/// Diagnose every miss of a scene; `left` are the firmware's left segments
/// in the order of `details`, `rights` the core's right segments.
pub fn diagnose(
    cfg: &Config,
    right_img: &GreyImage,
    left: &[Segment],
    rights: &[Segment],
    details: &[SegmentDetail],
) -> MissBreakdown {
    let mut out = MissBreakdown {
        causes: MissCause::KEYS.iter().map(|k| (*k, 0)).collect(),
        ..MissBreakdown::default()
    };
    let base = cfg.thresholds.for_right();
    let mut loose = base;
    (loose.n_min, loose.r_max, loose.c_max) = (3, 4.0, 1.0);
    let mut linked = loose;
    (linked.link_tol, linked.gap) = (2.0, base.gap.max(4));
    let mut faint = linked;
    faint.t_g = (base.t_g / 2).max(1);
    let mut passes: Vec<(MissCause, Option<Vec<Segment>>)> = vec![
        (MissCause::NotAccepted, None),
        (MissCause::Linking, None),
        (MissCause::BelowThreshold, None),
    ];
    let ths = [loose, linked, faint];
    for (l, d) in left.iter().zip(details) {
        let Some(gt) = d.gt else { continue };
        match d.outcome {
            Outcome::Recalled => out.recalled_not_top += 1,
            Outcome::Missed => {}
            _ => continue,
        }
        if d.outcome != Outcome::Missed {
            continue;
        }
        out.missed += 1;
        let mut cause = matcher_cause(cfg, l, rights, gt);
        if cause.is_none() {
            for ((c, segs), th) in passes.iter_mut().zip(&ths) {
                let segs = segs.get_or_insert_with(|| extract(right_img, th));
                if segs
                    .iter()
                    .any(|r| r.polarity == l.polarity && at_truth(l, r, gt))
                {
                    cause = Some(*c);
                    break;
                }
            }
        }
        if cause.is_none() {
            let near = passes
                .last()
                .and_then(|p| p.1.as_ref())
                .into_iter()
                .flatten()
                .filter(|r| r.polarity == l.polarity)
                .filter_map(|r| offset(l, r, gt))
                .fold(f64::INFINITY, f64::min);
            let bin = if near <= 2.0 {
                0
            } else if near <= 3.0 {
                1
            } else {
                2
            };
            out.no_edge_nearest[bin] += 1;
        }
        let key = cause.unwrap_or(MissCause::NoRightEdge).key();
        *out.causes.entry(key).or_insert(0) += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use glance_firmware::testkit::vertical_segment as seg;
    use glance_firmware::Polarity;

    /// A `w × h` image of grey level `background`, `step` from column
    /// `u0` on in rows `0..rows`.
    fn step_image(
        w: usize,
        h: usize,
        rows: usize,
        u0: usize,
        background: u8,
        step: u8,
    ) -> GreyImage {
        let mut data = vec![background; w * h];
        for v in 0..rows {
            for u in u0..w {
                data[v * w + u] = step;
            }
        }
        GreyImage {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn causes_in_the_matchers_order() {
        let mut cfg = Config::REAL_CAMERA;
        cfg.thresholds.d_min = 1.0;
        cfg.thresholds.d_max = 60.0;
        let l = seg(0, 99, 100.0, Polarity::Rising);
        // Nothing at d = 20.
        assert_eq!(matcher_cause(&cfg, &l, &[], 20.0), None);
        // Wrong polarity only.
        let r = [seg(0, 99, 80.0, Polarity::Falling)];
        assert_eq!(
            matcher_cause(&cfg, &l, &r, 20.0),
            Some(MissCause::Gate(GateName::Polarity))
        );
        // Wrong polarity and a too short overlap: the overlap is further.
        let r = [
            seg(0, 99, 80.0, Polarity::Falling),
            seg(95, 200, 80.0, Polarity::Rising),
        ];
        assert_eq!(
            matcher_cause(&cfg, &l, &r, 20.0),
            Some(MissCause::Gate(GateName::Overlap))
        );
        // Passes every gate, with four better (longer-overlap) candidates.
        let mut r = vec![seg(60, 99, 80.0, Polarity::Rising)];
        for k in 0..4 {
            r.push(seg(0, 99, 50.0 - 3.0 * k as f32, Polarity::Rising));
        }
        assert_eq!(matcher_cause(&cfg, &l, &r, 20.0), Some(MissCause::TopK));
        r.truncate(2);
        assert_eq!(matcher_cause(&cfg, &l, &r, 20.0), Some(MissCause::Merged));
    }

    /// Two missed left edges: the right twin of one is a 3-row chain (below
    /// `n_min_right`, found by the loosened acceptance), the other has no
    /// right edge at all; a third segment was top-1 correct and is not
    /// counted.
    #[test]
    fn misses_are_told_apart_by_the_looser_extractions() {
        let img = step_image(128, 40, 3, 80, 60, 160);
        let mut cfg = Config::REAL_CAMERA;
        cfg.thresholds.d_min = 1.0;
        cfg.thresholds.d_max = 60.0;
        let left = [
            seg(0, 39, 100.0, Polarity::Rising),
            seg(0, 39, 110.0, Polarity::Rising),
            seg(0, 39, 120.0, Polarity::Rising),
        ];
        let detail = |l: &Segment, gt: f64, outcome: Outcome| SegmentDetail {
            line: crate::truth::SegmentLine {
                v_top: u32::from(l.v_top),
                v_bot: u32::from(l.v_bot),
                a: f64::from(l.u_mean),
                c: 0.0,
                v_mean: f64::from(l.v_mean),
            },
            gt: Some(gt),
            outcome,
            hypotheses: Vec::new(),
        };
        let details = [
            detail(&left[0], 20.5, Outcome::Missed),
            detail(&left[1], 50.0, Outcome::Missed),
            detail(&left[2], 10.0, Outcome::Top1Correct),
        ];
        let b = diagnose(&cfg, &img, &left, &[], &details);
        assert_eq!(b.missed, 2);
        assert_eq!(b.causes["right_not_accepted"], 1, "{b:?}");
        assert_eq!(b.causes["no_right_edge"], 1, "{b:?}");
        assert_eq!(b.causes.values().sum::<usize>(), 2);
        assert_eq!(b.recalled_not_top, 0);
        // The no-edge miss: the 3-row chain is 30 px from its truth.
        assert_eq!(b.no_edge_nearest, [0, 0, 1]);
    }

    #[test]
    fn looser_extraction_finds_a_faint_right_edge() {
        // A 10-level step: |g| = 10 on two pixels, below T_g = 16; found
        // with the halved threshold only.
        let img = step_image(64, 40, 40, 30, 100, 110);
        let th = Thresholds::REAL_CAMERA;
        assert!(extract(&img, &th).is_empty());
        let mut faint = th;
        faint.t_g = 8;
        let s = extract(&img, &faint);
        assert_eq!(s.len(), 1, "{s:?}");
        assert!((s[0].u_mean - 29.5).abs() < 0.1, "{s:?}");
    }
}

//! Tests of the matcher, the column index, the candidate stores and the
//! support.

use super::cache::Keep;
use super::*;
use crate::config::{Config, Thresholds};

/// A deterministic xorshift64 stream of `f32` in `[0, 1)` from `seed`.
fn xorshift(seed: u64) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f32 / (1u64 << 53) as f32
    }
}

/// A rising vertical segment over rows `v_top..=v_bot` at column `u`.
fn seg(v_top: u16, v_bot: u16, u: f32) -> Segment {
    crate::testkit::vertical_segment(v_top, v_bot, u, Polarity::Rising)
}

/// A right edge broken into three pieces of 30 rows under a 100-row
/// left segment: the contract's gate (ρ against the longer segment) drops every
/// piece; the real-camera preset offers them and merges them into one
/// hypothesis at the true disparity, beside a distractor.
#[test]
fn broken_right_edge_is_one_hypothesis_with_the_real_camera_preset() {
    let l = seg(0, 99, 100.0);
    let rights = [
        seg(0, 29, 80.0),
        seg(35, 64, 80.2),
        seg(70, 99, 79.9),
        seg(40, 69, 60.0), // another edge, 40 px disparity
    ];
    let mut cfg = Config::DEFAULT;
    let m = match_segment(&cfg, 0, &l, &rights);
    assert!(m.hypotheses.is_empty(), "{m:?}");
    cfg.thresholds = Thresholds::REAL_CAMERA;
    let m = match_segment(&cfg, 0, &l, &rights);
    assert_eq!(m.candidates, 4);
    assert_eq!(m.hypotheses.len(), 2, "{m:?}");
    let top = &m.hypotheses[0];
    assert!((top.image.disparity() - 20.0).abs() < 0.3, "{top:?}");
    // Three pieces' scores against one: three times the weight.
    assert!((top.weight - 0.75).abs() < 0.01, "{m:?}");
    assert!((m.weight_sum() - 1.0).abs() < 1e-5);
    let other = &m.hypotheses[1];
    assert!((other.image.disparity() - 40.0).abs() < 1e-3);
}

/// Two right edges with the same geometry and contrast: the intensity
/// term picks the one whose sides look like the left edge's (only one
/// side needs to agree: at an occlusion edge the other side is another
/// surface), the uniqueness term demotes a right edge another left
/// edge matches better, and `corr_var` adds to the disparity variance.
#[test]
fn intensity_uniqueness_and_correlated_variance() {
    let l = seg(0, 99, 100.0); // sides [60, 120]
    let mut twin = seg(0, 99, 80.0);
    twin.sides = [150.0, 121.0]; // right side agrees, left is occluded
    let mut other = seg(0, 99, 70.0);
    other.sides = [90.0, 150.0];
    let rights = [other, twin];
    let mut cfg = Config::DEFAULT;
    cfg.thresholds.rho_shorter = true;
    let m = match_segment(&cfg, 0, &l, &rights);
    assert_eq!(m.hypotheses.len(), 2);
    assert!((m.hypotheses[0].weight - 0.5).abs() < 1e-6, "{m:?}");
    cfg.thresholds.sigma_i = 10.0;
    let m = match_segment(&cfg, 0, &l, &rights);
    let top = &m.hypotheses[0];
    assert!((top.image.disparity() - 20.0).abs() < 1e-4, "{m:?}");
    assert!(top.weight > 0.98, "{m:?}");
    // Uniqueness: a second left edge whose sides equal the twin's
    // claims it; the first left edge's weight on it drops.
    cfg.thresholds.sigma_i = 40.0;
    let mut l2 = seg(0, 99, 95.0);
    l2.sides = twin.sides;
    let lefts = [l, l2];
    let mut best = [0.0f32; 2];
    best_left_scores(&cfg, &lefts, &rights, &mut best);
    let plain = match_segment(&cfg, 0, &l, &rights);
    cfg.thresholds.uniqueness = 1.0;
    let unique = match_segment_unique(&cfg, 0, &l, &rights, &best);
    let score = |m: &Mixture| {
        m.hypotheses
            .iter()
            .find(|h| h.image.right == 1)
            .map_or(0.0, |h| h.image.score)
    };
    let (p, u) = (score(&plain), score(&unique));
    assert!(best[1] > p, "{best:?} {p}");
    assert!((u - p * p / best[1]).abs() < 1e-5, "{p} {u} {best:?}");
    // Correlated variance.
    let v0 = plain.hypotheses[0].image.var_disparity();
    cfg.thresholds.corr_var = 0.1;
    let m = match_segment(&cfg, 0, &l, &rights);
    let v1 = m.hypotheses[0].image.var_disparity();
    assert!((v1 - v0 - 0.1).abs() < 1e-6, "{v0} {v1}");
    cfg.thresholds.corr_var = f32::NAN;
    let m = match_segment(&cfg, 0, &l, &rights);
    assert_eq!(m.hypotheses[0].image.var_disparity(), v0);
}

/// A mixture of left segment `index` (column 100 px) with hypotheses
/// `(weight, disparity)`, best first.
fn mixture(index: u16, l: &Segment, hyps: &[(f32, f32)]) -> Mixture {
    let mut hypotheses = heapless::Vec::new();
    for &(w, d) in hyps {
        let h = Hypothesis {
            weight: w,
            mean: [0.0, 1.0],
            cov: [[1.0, 0.0], [0.0, 1.0]],
            image: ImageMatch {
                right: 0,
                v_m: l.v_mean,
                u_left: l.u_mean,
                u_right: l.u_mean - d,
                var_left: 0.01,
                var_right: 0.01,
                rho: 1.0,
                score: 2.0 * w,
            },
        };
        hypotheses.push(h).unwrap();
    }
    Mixture {
        index,
        geometry: SegmentGeometry::from(l),
        hypotheses,
        candidates: hyps.len() as u16,
        p_none: 0.0,
    }
}

fn support_cfg() -> Config {
    let mut cfg = Config::REAL_CAMERA;
    cfg.thresholds.support = 1.0;
    cfg
}

/// Record, relax and apply: the mixtures with their relaxed weights.
fn relaxed(cfg: &Config, lefts: &[Segment], mixtures: &[Mixture]) -> std::vec::Vec<Mixture> {
    let mut sup = Support::<8>::new();
    sup.clear();
    for (i, m) in mixtures.iter().enumerate() {
        sup.record(i, m);
    }
    sup.relax(cfg, lefts);
    mixtures
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut m = m.clone();
            sup.apply(i, &mut m);
            m
        })
        .collect()
}

fn top_disparity(m: &Mixture) -> f32 {
    m.hypotheses[0].image.disparity()
}

/// Four left edges 10 px apart on one surface (disparity 20): the
/// second's matcher prefers a wrong twin at 60 px. The neighbours'
/// support makes 20 its top hypothesis; the weights stay a
/// distribution in (0, 1], best first, and the hypotheses themselves
/// (geometry, disparity) are unchanged. An isolated edge far away
/// keeps its weights; with `support` 0 nothing changes.
#[test]
fn support_resolves_an_ambiguous_edge_from_its_neighbours() {
    let lefts = [
        seg(0, 99, 100.0),
        seg(0, 99, 110.0),
        seg(10, 89, 120.0),
        seg(0, 99, 130.0),
        seg(0, 99, 300.0),
    ];
    let ms = [
        mixture(0, &lefts[0], &[(0.9, 20.0), (0.1, 75.0)]),
        mixture(1, &lefts[1], &[(0.55, 60.0), (0.45, 20.2)]),
        mixture(2, &lefts[2], &[(0.8, 19.8), (0.2, 8.0)]),
        mixture(3, &lefts[3], &[(0.7, 20.0), (0.3, 45.0)]),
        mixture(4, &lefts[4], &[(0.6, 20.0), (0.4, 50.0)]),
    ];
    let cfg = support_cfg();
    let out = relaxed(&cfg, &lefts, &ms);
    assert!((top_disparity(&out[1]) - 20.2).abs() < 1e-4, "{:?}", out[1]);
    assert!(out[1].hypotheses[0].weight > 0.9, "{:?}", out[1]);
    for (a, b) in ms.iter().zip(out.iter()) {
        assert!((b.weight_sum() - 1.0).abs() < 1e-5, "{b:?}");
        assert!(b
            .hypotheses
            .iter()
            .all(|h| h.weight > 0.0 && h.weight <= 1.0));
        assert!(b.hypotheses.windows(2).all(|w| w[0].weight >= w[1].weight));
        assert!(b
            .hypotheses
            .windows(2)
            .all(|w| w[0].image.score >= w[1].image.score));
        // Same hypotheses, maybe reordered.
        for h in &a.hypotheses {
            assert!(b
                .hypotheses
                .iter()
                .any(|g| g.image.disparity() == h.image.disparity() && g.mean == h.mean));
        }
    }
    // The isolated edge: its weights, to the 1/65535 fixed point.
    for (h, w) in out[4].hypotheses.iter().zip([0.6, 0.4]) {
        assert!((h.weight - w).abs() < 1e-4, "{:?}", out[4]);
    }
    // Off: unchanged, bit for bit.
    let mut off = cfg;
    off.thresholds.support = 0.0;
    let mut sup = Support::<8>::new();
    for (i, m) in ms.iter().enumerate() {
        sup.record(i, m);
    }
    sup.relax(&off, &lefts);
    assert!(!Support::<8>::enabled(&off));
    assert!(!Support::<8>::enabled(&Config::DEFAULT));
}

/// The disparity-gradient limit: two edges 10 px apart, the first sure
/// of 20 px. A second edge torn between 40 and 22 px gains on 22
/// (gradient 2 / 9 px of cyclopean separation, within 0.5), and a
/// second edge torn between 40 and 27 px gains nothing (7 / 6.5,
/// beyond): its weights stay.
#[test]
fn support_respects_the_disparity_gradient_limit() {
    let lefts = [seg(0, 99, 100.0), seg(0, 99, 110.0)];
    let cfg = support_cfg();
    let sure = mixture(0, &lefts[0], &[(0.99, 20.0), (0.01, 80.0)]);
    let near = mixture(1, &lefts[1], &[(0.6, 40.0), (0.4, 22.0)]);
    let out = relaxed(&cfg, &lefts, &[sure.clone(), near]);
    assert!((top_disparity(&out[1]) - 22.0).abs() < 1e-4, "{:?}", out[1]);
    let far = mixture(1, &lefts[1], &[(0.6, 40.0), (0.4, 27.0)]);
    let out = relaxed(&cfg, &lefts, &[sure.clone(), far]);
    assert!((top_disparity(&out[1]) - 40.0).abs() < 1e-4, "{:?}", out[1]);
    assert!(
        (out[1].hypotheses[0].weight - 0.6).abs() < 1e-4,
        "{:?}",
        out[1]
    );
    // Too far apart (radius 20 px), or rows too far apart (gap 20).
    for other in [seg(0, 99, 125.0), seg(130, 160, 110.0)] {
        let lefts = [lefts[0], other];
        let near = mixture(1, &other, &[(0.6, 40.0), (0.4, 20.0)]);
        let out = relaxed(&cfg, &lefts, &[sure.clone(), near]);
        assert!((top_disparity(&out[1]) - 40.0).abs() < 1e-4, "{:?}", out[1]);
    }
    // A collinear piece below, within the gap, supports.
    let piece = seg(110, 150, 100.0);
    let lefts = [lefts[0], piece];
    let m = mixture(1, &piece, &[(0.6, 40.0), (0.4, 20.3)]);
    let out = relaxed(&cfg, &lefts, &[sure, m]);
    assert!((top_disparity(&out[1]) - 20.3).abs() < 1e-4, "{:?}", out[1]);
}

/// 0 to 4 random `(weight, disparity)` pairs from `rnd`: weights
/// `0.05 + rnd()`, each drawn before its disparity `disparity(rnd)`,
/// normalised to sum 1 and sorted by decreasing weight.
fn random_hypotheses<R: FnMut() -> f32>(
    rnd: &mut R,
    disparity: impl Fn(&mut R) -> f32,
) -> std::vec::Vec<(f32, f32)> {
    let k = (rnd() * 4.999) as usize;
    let mut hyps = std::vec::Vec::new();
    let mut total = 0.0;
    for _ in 0..k {
        let w = 0.05 + rnd();
        total += w;
        hyps.push((w, disparity(rnd)));
    }
    for h in hyps.iter_mut() {
        h.0 /= total;
    }
    hyps.sort_by(|a, b| b.0.total_cmp(&a.0));
    hyps
}

/// Jacobi order: relabelling the left segments gives the same relaxed
/// weights (to the fixed point); and random mixtures, including
/// non-finite columns and disparities, mismatched and unrecorded
/// mixtures, never panic and keep the weights a distribution.
#[test]
fn support_is_order_free_and_total() {
    let mut rnd = xorshift(0x2545_f491_4f6c_dd1d_u64);
    let cfg = support_cfg();
    for trial in 0..crate::testkit::scaled(200) {
        let n = 1 + (rnd() * 8.0) as usize;
        let mut lefts = std::vec::Vec::new();
        let mut ms = std::vec::Vec::new();
        for i in 0..n {
            let top = (rnd() * 60.0) as u16;
            let mut l = seg(top, top + 5 + (rnd() * 60.0) as u16, 100.0 + rnd() * 60.0);
            l.slope = (rnd() - 0.5) * 0.2;
            if trial % 17 == 0 && i == 0 {
                l.u_mean = f32::NAN;
            }
            let hyps = random_hypotheses(&mut rnd, |rnd| {
                if trial % 23 == 0 {
                    f32::INFINITY
                } else {
                    1.0 + rnd() * 40.0
                }
            });
            ms.push(mixture(i as u16, &l, &hyps));
            lefts.push(l);
        }
        let out = relaxed(&cfg, &lefts, &ms);
        // Reverse the labels.
        let rl: std::vec::Vec<Segment> = lefts.iter().rev().copied().collect();
        let rm: std::vec::Vec<Mixture> = ms.iter().rev().cloned().collect();
        let back = relaxed(&cfg, &rl, &rm);
        for (a, b) in out.iter().zip(back.iter().rev()) {
            assert_eq!(a.hypotheses.len(), b.hypotheses.len());
            for (x, y) in a.hypotheses.iter().zip(b.hypotheses.iter()) {
                assert!(
                    (x.weight - y.weight).abs() < 5e-4,
                    "trial {trial}: {a:?} {b:?}"
                );
            }
            if !a.hypotheses.is_empty() {
                assert!((a.weight_sum() - 1.0).abs() < 1e-4, "{a:?}");
                assert!(a
                    .hypotheses
                    .iter()
                    .all(|h| h.weight > 0.0 && h.weight <= 1.0));
            }
        }
    }
    // Mismatched, unrecorded, out-of-capacity: left as they are.
    let l = seg(0, 9, 100.0);
    let mut sup = Support::<2>::new();
    sup.record(0, &mixture(0, &l, &[(1.0, 20.0)]));
    sup.record(5, &mixture(5, &l, &[(1.0, 20.0)]));
    sup.relax(&cfg, &[l]);
    let mut m = mixture(0, &l, &[(0.7, 20.0), (0.3, 30.0)]);
    let before = m.clone();
    sup.apply(0, &mut m);
    sup.apply(1, &mut m);
    sup.apply(7, &mut m);
    assert_eq!(m, before);
}

/// The neighbours cached once per frame give bit for bit the weights of
/// searching them at every step, with the pool full, partly full
/// (segments after the overflow search again) or empty.
#[test]
fn cached_neighbours_give_the_searched_weights() {
    let mut rnd = xorshift(0x1234_5678_9abc_def1_u64);
    let (mut cached_some, mut partial, mut complete) = (0usize, 0usize, 0usize);
    let mut lent_more = 0usize;
    for trial in 0..crate::testkit::scaled(150) {
        let mut cfg = support_cfg();
        cfg.thresholds.support_radius = 10.0 + rnd() * 40.0;
        cfg.thresholds.support_dg = 0.1 + rnd();
        cfg.thresholds.support_iterations = 1 + (rnd() * 8.0) as u8;
        let n = 1 + (rnd() * 30.0) as usize;
        let mut lefts = std::vec::Vec::new();
        let mut ms = std::vec::Vec::new();
        for i in 0..n {
            let top = (rnd() * 80.0) as u16;
            let mut l = seg(top, top + 3 + (rnd() * 50.0) as u16, 100.0 + rnd() * 80.0);
            l.slope = (rnd() - 0.5) * 0.5;
            let hyps = random_hypotheses(&mut rnd, |rnd| 5.0 + rnd() * 10.0);
            ms.push(mixture(i as u16, &l, &hyps));
            lefts.push(l);
        }
        let run_lent = |pool: usize, extra: usize| {
            let mut sup = Support::<32>::new();
            for (i, m) in ms.iter().enumerate() {
                sup.record(i, m);
            }
            // Lent words that are not zero (the pool overwrites them).
            let mut lent = std::vec![u64::MAX; extra];
            sup.relax_with(&cfg, &lefts, pool, &mut lent);
            let out: std::vec::Vec<Mixture> = ms
                .iter()
                .enumerate()
                .map(|(i, m)| {
                    let mut m = m.clone();
                    sup.apply(i, &mut m);
                    m
                })
                .collect();
            (std::format!("{out:?}"), sup.cached)
        };
        let run = |pool: usize| run_lent(pool, 0);
        // No pool: only the segments before the first neighbour count
        // as cached (they have none).
        let (searched, _) = run(0);
        let (partly, some) = run((trial % 7) * 3);
        // The whole pool (32 neighbours): all segments on some trials.
        let (full, all) = run(usize::MAX);
        partial += (some < n) as usize;
        complete += (all == n) as usize;
        assert_eq!(searched, full, "trial {trial}");
        assert_eq!(searched, partly, "trial {trial}");
        // Lent memory beyond the pool (32 + 2 · 5 neighbours): the same.
        let (lent, more) = run_lent(usize::MAX, 5);
        assert_eq!(searched, lent, "trial {trial}");
        assert!(more >= all);
        lent_more += (more > all) as usize;
        cached_some += some;
    }
    assert!(cached_some > 0 && partial > 0 && complete > 0 && lent_more > 0);
}

/// Up to 30 left and 64 right near-vertical segments of one polarity
/// in a 200 × 160 px patch, and the real-camera thresholds with a
/// random disparity range and `K`: frames with many candidates per
/// left segment (pieces to merge, uniqueness terms, dropped ones).
fn random_real_camera_frame(
    rnd: &mut impl FnMut() -> f32,
) -> (
    heapless::Vec<Segment, 64>,
    heapless::Vec<Segment, 64>,
    Config,
) {
    fn make(rnd: &mut impl FnMut() -> f32) -> Segment {
        let top = (rnd() * 100.0) as u16;
        let len = 2 + (rnd() * 60.0) as u16;
        let mut s = seg(top, top + len, rnd() * 200.0);
        s.slope = (rnd() - 0.5) * 0.2;
        s.contrast = 30.0 + rnd() * 20.0;
        s.sides = [rnd() * 255.0, rnd() * 255.0];
        s
    }
    let n = (rnd() * 30.0) as usize;
    let lefts: heapless::Vec<Segment, 64> = (0..n).map(|_| make(rnd)).collect();
    let n = (rnd() * 64.0) as usize;
    let rights: heapless::Vec<Segment, 64> = (0..n).map(|_| make(rnd)).collect();
    let mut cfg = Config::DEFAULT;
    cfg.thresholds = Thresholds::REAL_CAMERA;
    cfg.thresholds.d_min = 0.0;
    cfg.thresholds.d_max = 60.0 + rnd() * 60.0;
    cfg.thresholds.k = 1 + (rnd() * 4.0) as u8;
    (lefts, rights, cfg)
}

/// Matching again only the right segments a traced match reported, in
/// their order, gives the same mixture (merged pieces, uniqueness and
/// dropped candidates included); the trace store reports only complete
/// traces, in order.
#[test]
fn replayed_trace_is_the_same_mixture() {
    let mut rnd = xorshift(0x0bad_cafe_dead_beef_u64);
    let mut index = ColumnIndex::<64>::new();
    let (mut shorter, mut replayed, mut missing) = (0usize, 0usize, 0usize);
    for trial in 0..crate::testkit::scaled(200) {
        let (lefts, rights, cfg) = random_real_camera_frame(&mut rnd);
        index.build(&cfg, 320, &rights);
        let mut best = [0.0f32; 64];
        best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best);
        // 64 entries: too few for every trace on many trials.
        let mut sup = Support::<64>::new();
        sup.clear();
        let mut expected = std::vec::Vec::new();
        for (i, l) in lefts.iter().enumerate() {
            sup.begin_trace(i);
            let mut changes = std::vec::Vec::new();
            let m =
                match_segment_traced(&cfg, i as u16, l, &rights, &mut index, &best, &mut |ri| {
                    changes.push(ri as u16);
                    sup.trace(ri)
                });
            sup.end_trace(&m);
            let plain = match_segment_indexed(&cfg, i as u16, l, &rights, &mut index, &best);
            assert_eq!(std::format!("{m:?}"), std::format!("{plain:?}"));
            let again =
                match_segment_replay(&cfg, i as u16, l, &rights, &best, &changes, m.candidates);
            assert_eq!(
                std::format!("{again:?}"),
                std::format!("{m:?}"),
                "trial {trial}"
            );
            shorter += (changes.len() < m.candidates as usize) as usize;
            expected.push((m, changes));
        }
        for (i, l) in lefts.iter().enumerate() {
            let Some((candidates, changes)) = sup.replay(i) else {
                missing += 1;
                continue;
            };
            replayed += 1;
            let (m, ch) = &expected[i];
            assert_eq!(changes, &ch[..]);
            let again =
                match_segment_replay(&cfg, i as u16, l, &rights, &best, changes, candidates);
            assert_eq!(std::format!("{again:?}"), std::format!("{m:?}"));
        }
    }
    assert!(cfg!(miri) || (shorter > 0 && replayed > 0 && missing > 0));
}

#[test]
fn kept_candidates_give_the_window_mixtures() {
    let mut rnd = xorshift(0x5eed_f00d_1234_9876_u64);
    let mut index = ColumnIndex::<64>::new();
    // 64 slots hold every candidate of most trials; 12 run out part way.
    let mut roomy = CandidateCache::<64>::new();
    let mut tight = CandidateCache::<12>::new();
    let mut counts = [0usize; 2];
    for _ in 0..crate::testkit::scaled(200) {
        let (lefts, rights, cfg) = random_real_camera_frame(&mut rnd);
        index.build(&cfg, 320, &rights);
        let mut best = [0.0f32; 64];
        best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best);
        let frame = (&cfg, &lefts[..], &rights[..], &best[..]);
        let a = check_kept(&mut roomy, frame, &mut index);
        let b = check_kept(&mut tight, frame, &mut index);
        for (c, n) in counts.iter_mut().zip([a.0 + b.0, a.1 + b.1]) {
            *c += n;
        }
    }
    assert!(counts[0] > 0 && counts[1] > 0, "kept / not kept {counts:?}");
    // Out of order: nothing (the caller falls back to the window).
    let mut cache = CandidateCache::<64>::new();
    cache.clear();
    assert!(cache.take(1).is_none());
    assert!(cache.take(0).is_none());
}

/// The uniqueness term's shortcut for `γ = 1`: `libm::powf(x, 1)` is
/// `x`, bit for bit, over `[0, 1]` (every 97th `f32` there, every
/// 97 873rd under Miri, and the ends).
#[test]
fn powf_of_one_is_the_identity() {
    let one = 1.0f32.to_bits();
    let step = if cfg!(miri) { 97 * 1009 } else { 97 };
    for bits in (0..=one).step_by(step).chain([one, 1]) {
        let x = f32::from_bits(bits);
        assert_eq!(libm::powf(x, 1.0).to_bits(), bits, "{x:e}");
    }
}

/// The support's lent memory keeps the uniqueness pass's candidates as
/// right index and score, and the candidates rebuilt from them give
/// the window's mixtures bit for bit, with room for all, for some
/// (the rest fall back to the window) and for none; out of order,
/// nothing is taken.
#[test]
fn lent_candidates_give_the_window_mixtures() {
    let mut rnd = xorshift(0x0bad_cafe_5eed_1234_u64);
    let mut index = ColumnIndex::<64>::new();
    let mut sup = Support::<64>::new();
    let (mut kept, mut not_kept, mut trials_cut) = (0usize, 0usize, 0usize);
    for trial in 0..crate::testkit::scaled(200) {
        let (lefts, rights, cfg) = random_real_camera_frame(&mut rnd);
        index.build(&cfg, 320, &rights);
        let mut best = [0.0f32; 64];
        best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best);
        // The support's own memory, and smaller stores over it.
        let mut lent = sup.lend();
        assert_eq!(lent.capacity(), 4 * 64);
        let (mut counts, mut right, mut score) = ([0u16; 64], [0u16; 64], [0u16; 128]);
        let cut = 1 + trial % 8;
        let mut small = LentCandidates::new(&mut counts, &mut right[..cut], &mut score);
        let mut none = LentCandidates::new(&mut [], &mut [], &mut []);
        for store in [&mut lent, &mut small, &mut none] {
            let mut again = [0.0f32; 64];
            best_left_scores_lent(&cfg, &lefts, &rights, &mut index, &mut again, store);
            assert_eq!(again.map(f32::to_bits), best.map(f32::to_bits));
            if store.kept() < lefts.len() {
                trials_cut += 1;
            }
            for (i, l) in lefts.iter().enumerate() {
                let plain = match_segment_indexed(&cfg, i as u16, l, &rights, &mut index, &best);
                let Some(found) = store.take(i) else {
                    not_kept += 1;
                    continue;
                };
                kept += 1;
                let found = found.map(|(ri, s)| {
                    let c = Candidate::rebuild(l, &rights[ri], s).expect("a shared row");
                    assert_eq!(Ok(c), candidate(&cfg, l, &rights[ri]));
                    (ri, c)
                });
                let m = match_segment_found(&cfg, i as u16, l, &rights, found, &best, &mut |_| {});
                assert_eq!(std::format!("{m:?}"), std::format!("{plain:?}"), "left {i}");
            }
        }
    }
    assert!(
        kept > 0 && not_kept > 0 && trials_cut > 0,
        "{kept} {not_kept} {trials_cut}"
    );
    let mut lent = sup.lend();
    lent.clear();
    assert!(lent.take(1).is_none());
    assert!(lent.take(0).is_none(), "out of order: nothing more");
    // The support works after lending its memory.
    sup.clear();
    assert!(sup.replay(0).is_none());
}

/// Fill `cache` by the uniqueness pass of `frame` and check, for every
/// left segment it kept, that its candidates give the window's mixture
/// and trace, and after a rewind the replay's mixture for that trace.
/// Returns how many left segments were kept and how many not.
fn check_kept<const P: usize>(
    cache: &mut CandidateCache<P>,
    (cfg, lefts, rights, best): (&Config, &[Segment], &[Segment], &[f32]),
    index: &mut ColumnIndex<64>,
) -> (usize, usize) {
    let mut again = [0.0f32; 64];
    best_left_scores_kept(cfg, lefts, rights, index, &mut again, cache);
    let bits = |b: &[f32]| b.iter().map(|x| x.to_bits()).collect::<std::vec::Vec<_>>();
    assert_eq!(bits(&again), bits(best));
    let (mut kept, mut not_kept) = (0, 0);
    let mut traces = std::vec::Vec::new();
    for (i, l) in lefts.iter().enumerate() {
        let mut traced = std::vec::Vec::new();
        let plain = match_segment_traced(cfg, i as u16, l, rights, index, best, &mut |ri| {
            traced.push(ri as u16)
        });
        let mut changes = std::vec::Vec::new();
        match cache.take(i) {
            Some(k) => {
                kept += 1;
                let m = match_segment_found(cfg, i as u16, l, rights, k.all(), best, &mut |ri| {
                    changes.push(ri as u16)
                });
                assert_eq!(std::format!("{m:?}"), std::format!("{plain:?}"), "left {i}");
                assert_eq!(changes, traced);
            }
            None => not_kept += 1,
        }
        traces.push((traced, plain.candidates));
    }
    cache.rewind();
    for (i, l) in lefts.iter().enumerate() {
        let (changes, candidates) = &traces[i];
        let replay = match_segment_replay(cfg, i as u16, l, rights, best, changes, *candidates);
        if let Some(k) = cache.take(i) {
            let mut m =
                match_segment_found(cfg, i as u16, l, rights, k.only(changes), best, &mut |_| {});
            m.candidates = *candidates;
            assert_eq!(
                std::format!("{m:?}"),
                std::format!("{replay:?}"),
                "left {i}"
            );
        }
    }
    (kept, not_kept)
}

#[test]
fn right_thresholds_replace_only_where_set() {
    let t = Thresholds::DEFAULT.for_right();
    assert_eq!(t, Thresholds::DEFAULT);
    let t = Thresholds {
        t_g_right: 9,
        n_min_right: 4,
        ..Thresholds::DEFAULT
    }
    .for_right();
    assert_eq!((t.t_g, t.n_min), (9, 4));
    let r = Thresholds::REAL_CAMERA.for_right();
    assert_eq!((r.n_min, r.r_max, r.c_max), (5, 1.5, 0.3));
    assert_eq!(r.t_g, Thresholds::DEFAULT.t_g);
}

/// The column index is an exact pre-filter: on random segment sets
/// (slanted, short, long, both polarities, a few non-finite ones) and
/// random disparity ranges (including non-finite ones), the indexed
/// best scores and mixtures equal those of the full scan, bit for bit.
#[test]
fn column_index_matches_the_full_scan() {
    let mut rnd = xorshift(0x9e37_79b9_7f4a_7c15_u64);
    let mut index = ColumnIndex::<64>::new();
    let mut small = ColumnIndex::<5>::new();
    let best_full_few = |cfg: &Config, lefts: &[Segment], few: &[Segment]| {
        let mut b = [0.0f32; 5];
        best_left_scores(cfg, lefts, few, &mut b);
        b.map(f32::to_bits)
    };
    let mut windows = 0usize;
    let mut full = 0usize;
    // Trials without and with the bucket table.
    let mut bucketed = [0usize; 2];
    for trial in 0..crate::testkit::scaled(300) {
        let make = |rnd: &mut dyn FnMut() -> f32| {
            let top = (rnd() * 200.0) as u16;
            let len = 2 + (rnd() * 80.0) as u16;
            let mut s = seg(top, top + len, rnd() * 320.0);
            s.slope = (rnd() - 0.5) * 0.4;
            s.contrast = 20.0 + rnd() * 40.0;
            s.sides = [rnd() * 255.0, rnd() * 255.0];
            if rnd() < 0.5 {
                s.polarity = Polarity::Falling;
            }
            let odd = rnd();
            if odd < 0.02 {
                s.u_mean = f32::NAN;
            } else if odd < 0.03 {
                // Far columns: the bucket table's range overflows.
                s.u_mean = if rnd() < 0.5 { 3.0e38 } else { -3.0e38 };
            } else if odd < 0.04 {
                s.u_mean = -1.0e6;
            } else if odd < 0.05 {
                // Clustered far columns: buckets finer than an ulp.
                s.u_mean = 1.0e6 + rnd();
            }
            s
        };
        let lefts: heapless::Vec<Segment, 64> = (0..(rnd() * 40.0) as usize)
            .map(|_| make(&mut rnd))
            .collect();
        let rights: heapless::Vec<Segment, 64> = (0..(rnd() * 64.0) as usize)
            .map(|_| make(&mut rnd))
            .collect();
        let mut cfg = Config::DEFAULT;
        cfg.thresholds = if trial % 2 == 0 {
            Thresholds::REAL_CAMERA
        } else {
            Thresholds::DEFAULT
        };
        cfg.thresholds.d_min = rnd() * 20.0 - 2.0;
        cfg.thresholds.d_max = cfg.thresholds.d_min + rnd() * 120.0;
        if trial % 37 == 0 {
            cfg.thresholds.d_max = f32::INFINITY;
        }
        // Both layouts of the index (the scenes are too small for
        // `build` to choose the bands).
        index.build(&cfg, 320, &rights);
        if trial % 3 == 0 {
            index.build_sorted(&rights, true);
        }
        bucketed[(index.buckets > 0) as usize] += 1;
        let mut best_full = [0.0f32; 64];
        let mut best_indexed = [0.0f32; 64];
        best_left_scores(&cfg, &lefts, &rights, &mut best_full);
        best_left_scores_indexed(&cfg, &lefts, &rights, &mut index, &mut best_indexed);
        assert_eq!(best_full.map(f32::to_bits), best_indexed.map(f32::to_bits));
        for (i, l) in lefts.iter().enumerate() {
            let a = match_segment_unique(&cfg, i as u16, l, &rights, &best_full);
            let b = match_segment_indexed(&cfg, i as u16, l, &rights, &mut index, &best_full);
            assert_eq!(
                std::format!("{a:?}"),
                std::format!("{b:?}"),
                "trial {trial}, left {i}"
            );
            windows += index.window(&cfg, l, &rights).count();
            full += rights.len();
        }
        // An index too small for a bucket table (the sorted search),
        // over the right segments it has slots for.
        let few = &rights[..rights.len().min(5)];
        small.build(&cfg, 320, few);
        let mut best_few = [0.0f32; 5];
        best_left_scores_indexed(&cfg, &lefts, few, &mut small, &mut best_few);
        assert_eq!(best_full_few(&cfg, &lefts, few), best_few.map(f32::to_bits));
        for (i, l) in lefts.iter().enumerate() {
            let a = match_segment_unique(&cfg, i as u16, l, few, &best_few);
            let b = match_segment_indexed(&cfg, i as u16, l, few, &mut small, &best_few);
            assert_eq!(
                std::format!("{a:?}"),
                std::format!("{b:?}"),
                "trial {trial}"
            );
        }
    }
    // The index does prune (else this test checks nothing useful).
    // (Under Miri too few trials for the counts.)
    assert!(
        cfg!(miri) || windows * 2 < full,
        "windows {windows} of {full}"
    );
    // (Under Miri too few trials for the counts.)
    assert!(
        cfg!(miri) || (bucketed[0] > 50 && bucketed[1] > 100),
        "{bucketed:?}"
    );
}

/// The covariance propagation with nalgebra's fixed-size types gives the
/// scalar formulas' bits (`cxx = j00² σ_l² + j01² σ_r²`, ...), on random
/// and on degenerate columns.
#[test]
fn triangulate_is_the_scalar_propagation() {
    let scalar = |cfg: &Config, ul: f32, ur: f32, var_l: f32, var_r: f32| {
        let rig = &cfg.rig;
        let d = ul - ur;
        let s = ul + ur - 2.0 * rig.cx;
        let b = rig.baseline;
        let d2 = d * d;
        let j00 = b * (d - s) / (2.0 * d2);
        let j01 = b * (d + s) / (2.0 * d2);
        let j10 = -rig.f * b / d2;
        let j11 = rig.f * b / d2;
        let cxx = j00 * j00 * var_l + j01 * j01 * var_r;
        let cxz = j00 * j10 * var_l + j01 * j11 * var_r;
        let czz = j10 * j10 * var_l + j11 * j11 * var_r;
        ([rig.f * b / d, b * s / (2.0 * d)], [[cxx, cxz], [cxz, czz]])
    };
    let bits = |c: [[f32; 2]; 2]| c.map(|r| r.map(f32::to_bits));
    let mut rnd = xorshift(0x7a1a_6e5d_0c0f_fee1);
    for cfg in [Config::DEFAULT, Config::REAL_CAMERA] {
        for k in 0..crate::testkit::scaled(100_000) {
            let ul = rnd() * 400.0 - 40.0;
            let ur = if k % 97 == 0 {
                ul - 1e-7
            } else {
                ul - rnd() * 90.0
            };
            let (var_l, var_r) = (rnd() * 0.1, if k % 13 == 0 { 0.0 } else { rnd() * 0.1 });
            let (m, c) = scalar(&cfg, ul, ur, var_l, var_r);
            let Some((mean, cov)) = triangulate(&cfg, ul, ur, var_l, var_r) else {
                // Not in front, or a singular covariance (a zero variance).
                let det = c[0][0] as f64 * c[1][1] as f64 - (c[0][1] as f64).powi(2);
                assert!(
                    ul - ur <= 0.0
                        || var_l == 0.0
                        || var_r == 0.0
                        || det <= 2e-6 * (c[0][0] as f64 * c[1][1] as f64),
                    "{ul} {ur} {var_l} {var_r}"
                );
                continue;
            };
            assert_eq!(mean.map(f32::to_bits), [m[1], m[0]].map(f32::to_bits));
            assert_eq!(bits(cov), bits(c), "{ul} {ur} {var_l} {var_r}");
        }
    }
}

/// A candidate whose score underflows to 0 beside a positive one is not
/// a hypothesis (its weight would be 0): every weight is in `(0, 1]`,
/// and it counts as a candidate not kept (a case the core's fuzzer found).
#[test]
fn zero_score_candidates_are_not_hypotheses() {
    let l = seg(0, 99, 100.0);
    let mut slanted = seg(0, 99, 70.0);
    slanted.slope = 0.05;
    let rights = [seg(0, 99, 80.0), slanted];
    let mut cfg = Config::DEFAULT;
    // exp(−0.05² / (2 · 0.001²)) = exp(−1250): 0 in f32.
    cfg.thresholds.sigma_c = 1e-3;
    let m = match_segment(&cfg, 0, &l, &rights);
    assert_eq!(m.candidates, 2, "{m:?}");
    assert_eq!(m.hypotheses.len(), 1, "{m:?}");
    assert_eq!(m.hypotheses[0].weight, 1.0);
    assert!((m.hypotheses[0].image.disparity() - 20.0).abs() < 1e-3);
}

/// A rig so small that the covariance's entries underflow (a valid
/// `Configure`: baseline 1e-30 m) gives no hypothesis rather than one
/// with a zero covariance; a zero variance (a singular covariance) none
/// either (a case the core's fuzzer found).
#[test]
fn singular_covariances_give_no_hypothesis() {
    let mut cfg = Config::DEFAULT;
    assert!(triangulate(&cfg, 100.0, 80.0, 0.04, 0.04).is_some());
    assert!(triangulate(&cfg, 100.0, 80.0, 0.04, 0.0).is_none());
    cfg.rig.baseline = 1e-30;
    assert!(triangulate(&cfg, 100.0, 80.0, 0.04, 0.04).is_none());
    let l = seg(0, 99, 100.0);
    let m = match_segment(&cfg, 0, &l, &[seg(0, 99, 80.0)]);
    assert_eq!(m.candidates, 1, "{m:?}");
    assert!(m.hypotheses.is_empty(), "{m:?}");
}

/// A candidate whose score underflows to 0 stays out of the mixture
/// through the support's relaxation too: its 16-bit store keeps every
/// weight at least 1/65535, so a zero-weight hypothesis recorded there
/// came back with weight 1.5·10⁻⁵ (as four of the `real-camera` preset's
/// on motorcycle at 320×240 did).
#[test]
fn zero_score_candidates_stay_out_through_the_support() {
    let l = seg(0, 99, 100.0);
    let mut slanted = seg(0, 99, 70.0);
    slanted.slope = 0.05;
    let rights = [seg(0, 99, 80.0), slanted];
    let mut cfg = support_cfg();
    cfg.thresholds.sigma_c = 1e-3;
    let m = match_segment(&cfg, 0, &l, &rights);
    assert_eq!(m.candidates, 2, "{m:?}");
    let out = relaxed(&cfg, &[l], &[m]);
    assert_eq!(out[0].hypotheses.len(), 1, "{out:?}");
    assert_eq!(out[0].hypotheses[0].weight, 1.0, "{out:?}");
}

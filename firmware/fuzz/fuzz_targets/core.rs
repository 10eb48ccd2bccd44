//! Fuzz the firmware core: arbitrary row pairs under an arbitrary *valid*
//! `Configure` (one the firmware accepts). Checked beyond "no panic":
//!
//! 1. every mixture's weights sum to 1 within 1e-3, each weight is in
//!    (0, 1], each mean finite, each covariance symmetric (bit for bit)
//!    and positive definite;
//! 2. the overflow counters account for every finished chain and every
//!    dropped segment: per camera `chains = segments kept + segments
//!    dropped + rejected (short, slanted, residual)`, and, when the small
//!    core dropped no edge point and no chain, its segments are the first
//!    ones of a core with room for all, and `kept + dropped` is that
//!    core's count;
//! 3. portable path == fast path: every edge scan of this host
//!    (`testkit::paths::Scanner`: the reference, the portable
//!    word-parallel scan, the Cortex-M4F scan on its portable twins, the
//!    SSE2 scan on x86-64) gives the same points and drop count on every
//!    row; the core with a candidate cache gives the same mixtures as the
//!    one without; and both give the mixtures of the plain matcher
//!    (`match_segment_unique` over all right segments, the uniqueness
//!    pass `best_left_scores`, the support's `record`/`relax`/`apply`)
//!    on the core's own segments.
//!
//! Input: a `Configure` (`testkit::configure::configuration`), one byte
//! of row repetition (each row pair is pushed `1..=16` times, so the
//! fuzzer's rows make vertical segments), then row pairs of `W` bytes.
#![no_main]

use glance_firmware::matching::{best_left_scores, match_segment_unique, Support};
use glance_firmware::testkit::configure::configuration;
use glance_firmware::testkit::paths::Scanner;
use glance_firmware::{Config, EdgePoint, FnSink, Mixture, Segment, StereoCore, Summary};
use libfuzzer_sys::fuzz_target;

/// Row width, pixels: enough for the sixteen-column steps of the scans
/// and their row ends.
const W: usize = 48;
/// Chains (and edge points per row) of the small core: overflows happen.
const C: usize = 8;
/// Segments per camera of the small core.
const S: usize = 6;
/// A core with room for everything these rows can make.
type Roomy = StereoCore<W, 256, 1024>;

fn collect<const C: usize, const S: usize, const P: usize>(
    core: &mut StereoCore<W, C, S, P>,
    rows: &[(&[u8], &[u8])],
) -> (Vec<Mixture>, Summary) {
    core.begin(7);
    for (l, r) in rows {
        core.push_rows(l, r).expect("rows of the core's width");
    }
    let mut out = Vec::new();
    let summary = core.finish(&mut FnSink(|m: &Mixture| {
        out.push(m.clone());
        Ok::<(), ()>(())
    }));
    (out, summary)
}

fn check_mixture(m: &Mixture) {
    if m.hypotheses.is_empty() {
        return;
    }
    let sum = m.weight_sum();
    assert!((sum - 1.0).abs() <= 1e-3, "weights sum to {sum}: {m:?}");
    for h in &m.hypotheses {
        assert!(h.weight > 0.0 && h.weight <= 1.0 + 1e-6, "weight {h:?}");
        assert!(h.mean.iter().all(|x| x.is_finite()), "mean {h:?}");
        let [[xx, xz], [zx, zz]] = h.cov;
        assert_eq!(xz.to_bits(), zx.to_bits(), "asymmetric covariance {h:?}");
        let (xx, xz, zz) = (xx as f64, xz as f64, zz as f64);
        assert!(
            xx > 0.0 && zz > 0.0 && xx * zz - xz * xz > 0.0 && (xx * zz).is_finite(),
            "covariance not positive definite: {h:?}"
        );
    }
}

fn accounting(s: &Summary) {
    let c = &s.counters;
    for (side, l, kept) in [
        ("left", &c.left, s.segments_left),
        ("right", &c.right, s.segments_right),
    ] {
        let finished = kept as u64
            + l.segment_overflow as u64
            + l.rejected_short as u64
            + l.rejected_slanted as u64
            + l.rejected_residual as u64;
        assert_eq!(
            l.chains as u64, finished,
            "{side}: chains not accounted for: {c:?}"
        );
    }
}

/// The plain matcher's mixtures of the core's frame.
fn reference(cfg: &Config, lefts: &[Segment], rights: &[Segment]) -> Vec<Mixture> {
    let mut best = [0.0f32; S];
    let best: &[f32] = if cfg.thresholds.uniqueness > 0.0 {
        best_left_scores(cfg, lefts, rights, &mut best);
        &best
    } else {
        &[]
    };
    let mut ms: Vec<Mixture> = lefts
        .iter()
        .enumerate()
        .map(|(i, l)| match_segment_unique(cfg, i as u16, l, rights, best))
        .collect();
    if Support::<S>::enabled(cfg) {
        let mut support = Box::new(Support::<S>::new());
        support.clear();
        for (i, m) in ms.iter().enumerate() {
            support.record(i, m);
        }
        support.relax(cfg, lefts);
        for (i, m) in ms.iter_mut().enumerate() {
            support.apply(i, m);
        }
    }
    ms
}

fuzz_target!(|data: &[u8]| {
    let mut data = data;
    let wire = configuration(&mut data);
    let mut cfg = Config::DEFAULT;
    if cfg.apply(&wire).is_err() {
        return; // only valid configurations
    }
    let rep = data.first().map_or(1, |b| (b % 16) as usize + 1);
    let data = data.get(1..).unwrap_or(&[]);
    let pairs: Vec<(&[u8], &[u8])> = data
        .chunks_exact(2 * W)
        .take(16)
        .map(|p| p.split_at(W))
        .collect();
    let rows: Vec<(&[u8], &[u8])> = pairs
        .iter()
        .flat_map(|p| std::iter::repeat_n(*p, rep))
        .collect();

    // Every scan of every row, at the core's capacity and with room.
    let th = cfg.thresholds;
    let tr = th.for_right();
    for (l, r) in &pairs {
        for (row, t) in [(l, th.t_g), (r, tr.t_g)] {
            for cap in [C, 64] {
                let mut want = [EdgePoint::EMPTY; 64];
                let (n, d) = Scanner::Reference.scan(row, t, &mut want[..cap]);
                for s in Scanner::ALL {
                    let mut got = [EdgePoint::EMPTY; 64];
                    let (gn, gd) = s.scan(row, t, &mut got[..cap]);
                    assert_eq!((gn, gd), (n, d), "{s:?} t_g {t} capacity {cap}");
                    assert_eq!(got[..gn], want[..n], "{s:?} t_g {t} capacity {cap}");
                }
            }
        }
    }

    let mut small = Box::new(StereoCore::<W, C, S>::new(cfg));
    let (mixtures, summary) = collect(&mut small, &rows);
    let mut cached = Box::new(StereoCore::<W, C, S, { 4 * S }>::new(cfg));
    let (cached_mixtures, cached_summary) = collect(&mut cached, &rows);
    let mut roomy = Box::new(Roomy::new(cfg));
    let (_, roomy_summary) = collect(&mut roomy, &rows);

    for m in &mixtures {
        check_mixture(m);
    }
    assert_eq!(summary.mixtures as usize, mixtures.len());
    assert_eq!(summary.segments_left as usize, mixtures.len());
    accounting(&summary);
    accounting(&roomy_summary);

    // The candidate cache changes nothing.
    assert_eq!(format!("{mixtures:?}"), format!("{cached_mixtures:?}"));
    assert_eq!(summary, cached_summary);

    // The plain matcher on the core's own segments.
    let want = reference(&cfg, small.left_segments(), small.right_segments());
    assert_eq!(
        format!("{mixtures:?}"),
        format!("{want:?}"),
        "core vs plain matcher"
    );

    // Every dropped segment is counted: against a core with room for all.
    if roomy_summary.counters.overflows() > 0 {
        return; // no reference for these rows
    }
    let c = &summary.counters;
    for (side, lc, mine, all) in [
        (
            "left",
            &c.left,
            small.left_segments(),
            roomy.left_segments(),
        ),
        (
            "right",
            &c.right,
            small.right_segments(),
            roomy.right_segments(),
        ),
    ] {
        if lc.edges_dropped == 0 && lc.chain_overflow == 0 {
            assert_eq!(
                mine.len() + lc.segment_overflow as usize,
                all.len(),
                "{side}: segments kept + dropped != segments found"
            );
            assert_eq!(
                format!("{mine:?}"),
                format!("{:?}", &all[..mine.len()]),
                "{side}"
            );
        }
    }
});

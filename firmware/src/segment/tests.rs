//! Tests of the linker and the chain fit.

use super::*;
use std::vec::Vec;

use super::fit::Chain;
use crate::config::Thresholds;
use crate::edge::{EdgePoint, Polarity};
use crate::testkit::SplitMix64;

/// `SplitMix64` with a bounded draw.
struct Mix(SplitMix64);

impl Mix {
    fn below(&mut self, n: u64) -> u64 {
        self.0.next_u64() % n
    }
}

/// Rows of edge points (increasing column): a few near-vertical lines
/// with broken stretches, plus texture points of either polarity.
fn rows(seed: u64, n_rows: usize) -> Vec<Vec<EdgePoint>> {
    let mut r = Mix(SplitMix64::new(seed));
    let lines: Vec<(i32, i32, Polarity)> = (0..12)
        .map(|k| {
            let pol = if r.below(2) == 0 {
                Polarity::Rising
            } else {
                Polarity::Falling
            };
            (k * 2_600 + 900, r.below(40) as i32 - 20, pol)
        })
        .collect();
    (0..n_rows)
        .map(|v| {
            let mut row: Vec<EdgePoint> = Vec::new();
            for &(u0, du, pol) in &lines {
                if r.below(8) != 0 {
                    row.push(EdgePoint {
                        u_fx: u0 + du * v as i32 + r.below(200) as i32 - 100,
                        contrast: 20 + r.below(200) as u16,
                        polarity: pol,
                        sides: [r.below(256) as u8, r.below(256) as u8],
                    });
                }
            }
            for _ in 0..r.below(30) {
                row.push(EdgePoint {
                    u_fx: r.below(32_000) as i32,
                    contrast: 1 + r.below(255) as u16,
                    polarity: if r.below(2) == 0 {
                        Polarity::Rising
                    } else {
                        Polarity::Falling
                    },
                    sides: [r.below(256) as u8, r.below(256) as u8],
                });
            }
            row.sort_by_key(|e| e.u_fx);
            row
        })
        .collect()
}

/// Segments (rows relative to the first row `v0`, `v̄` left out) and
/// counters of one linker fed `rows` from row `v0` on.
fn link<const C: usize, const S: usize>(
    rows: &[Vec<EdgePoint>],
    v0: u16,
) -> (Vec<Segment>, LinkCounters) {
    let mut th = Thresholds::DEFAULT;
    th.n_min = 4;
    let mut l: Linker<C, S> = Linker::new();
    for (k, row) in rows.iter().enumerate() {
        l.push_row(v0 + k as u16, row, &th, 0.01, 0);
    }
    l.flush(&th, 0.01);
    let segs = l
        .segments()
        .iter()
        .map(|s| Segment {
            v_top: s.v_top - v0,
            v_bot: s.v_bot - v0,
            v_mean: 0.0,
            ..*s
        })
        .collect();
    (segs, l.counters())
}

#[test]
fn fit_moments_in_i64_are_the_exact_ones() {
    // The i64 moments, where given, equal the i128 ones: at the bounds
    // of `moments_i64` and at random sums below and above them.
    let mut r = SplitMix64::new(11);
    const B: u64 = 1 << 46;
    let pick = |r: &mut SplitMix64, lim: u64| match r.next_u64() % 4 {
        0 => lim - 1,
        1 => lim,
        2 => r.next_u64() % lim,
        _ => r.next_u64() >> (r.next_u64() % 64),
    };
    let mut given = 0;
    for _ in 0..crate::testkit::scaled(100_000) {
        let sign = |r: &mut SplitMix64, x: u64| {
            if r.next_u64() % 2 == 0 {
                x as i64
            } else {
                (x as i64).wrapping_neg()
            }
        };
        let c = Chain {
            n: pick(&mut r, 1 << 16) as u32,
            svv: pick(&mut r, B),
            suv: {
                let x = pick(&mut r, B);
                sign(&mut r, x)
            },
            suu: pick(&mut r, B) as i64,
            sv: pick(&mut r, 1 << 31) as u32,
            su: {
                let x = pick(&mut r, 1 << 31);
                sign(&mut r, x)
            },
            ..Chain::EMPTY
        };
        let Some((a, b, cc)) = c.moments_i64() else {
            continue;
        };
        given += 1;
        let ni = c.n as i128;
        let (sv, su) = (c.sv as i128, c.su as i128);
        assert_eq!(a as i128, ni * c.svv as i128 - sv * sv, "{c:?}");
        assert_eq!(b as i128, ni * c.suv as i128 - su * sv, "{c:?}");
        assert_eq!(cc as i128, ni * c.suu as i128 - su * su, "{c:?}");
    }
    assert!(given > crate::testkit::scaled(100_000) / 100, "{given}");
}

#[test]
fn rows_beyond_max_rows_link_as_rows_below() {
    // From row 0 the host walk decides from the entries' tags; beyond
    // MAX_ROWS it reads the chains: both must link alike, with ample
    // and with exhausted capacities.
    for seed in 0..4 {
        let rows = rows(seed, 300);
        let low = link::<1024, 256>(&rows, 0);
        let high = link::<1024, 256>(&rows, MAX_ROWS as u16 + 100);
        assert!(low.0.len() > 5, "seed {seed}: {} segments", low.0.len());
        assert_eq!(low, high, "seed {seed}");
        let low = link::<24, 8>(&rows, 0);
        let high = link::<24, 8>(&rows, MAX_ROWS as u16 + 100);
        assert!(low.1.chain_overflow > 0 && low.1.segment_overflow > 0);
        assert_eq!(low, high, "seed {seed}, small capacities");
    }
}

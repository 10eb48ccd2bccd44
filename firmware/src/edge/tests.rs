//! Tests of the edge scanners: the reference, the portable word-parallel
//! scan and the Cortex-M4F scan (its portable twins on hosts).

use super::scan::mask16;
use super::*;
use crate::arch::cortex_m4;
use crate::testkit::{scaled, step_row, SplitMix64};

#[test]
fn finds_ideal_step_exactly() {
    let mut row = [0u8; 64];
    for phase in 0..16 {
        let u_edge = 30.0 + phase as f32 / 16.0 - 0.5;
        step_row(&mut row, u_edge, 40.0, 200.0, 0.0, &mut SplitMix64::new(1));
        let e: heapless::Vec<EdgePoint, 8> = EdgeScanner::new(&row, 16).collect();
        assert_eq!(e.len(), 1, "phase {phase}: {e:?}");
        assert_eq!(e[0].polarity, Polarity::Rising);
        assert!((e[0].u() - u_edge).abs() < 0.02, "{} vs {u_edge}", e[0].u());
    }
    step_row(&mut row, 20.3, 200.0, 40.0, 0.0, &mut SplitMix64::new(1));
    let e: heapless::Vec<EdgePoint, 8> = EdgeScanner::new(&row, 16).collect();
    assert_eq!(e.len(), 1);
    assert_eq!(e[0].polarity, Polarity::Falling);
    assert!(e[0].contrast >= 150);
}

/// The word-parallel scanner finds exactly what the plain iterator
/// finds, on random, stepped, saturated and flat rows, at thresholds
/// 0..=255, and counts what does not fit.
#[test]
fn scan_row_matches_reference_scanner() {
    let mut rng = SplitMix64::new(77);
    let mut out = [EdgePoint::EMPTY; 400];
    for case in 0..scaled(3000) {
        let n = (rng.next_u64() % 330) as usize;
        let mut buf = [0u8; 330];
        let row = &mut buf[..n];
        let kind = case % 4;
        let mut level = rng.range(0.0, 255.0);
        for p in row.iter_mut() {
            *p = match kind {
                0 => rng.next_u64() as u8,
                1 => {
                    if rng.uniform() < 0.05 {
                        level = rng.range(0.0, 255.0);
                    }
                    (level + 3.0 * rng.gauss()).clamp(0.0, 255.0) as u8
                }
                2 => {
                    if rng.next_u64() & 1 == 0 {
                        0
                    } else {
                        255
                    }
                }
                _ => 100 + (rng.next_u64() % 5) as u8,
            };
        }
        let t = if case % 7 == 0 {
            (rng.next_u64() % 256) as u8
        } else {
            [1u8, 2, 3, 8, 15, 16, 17, 40][case % 8]
        };
        let want: std::vec::Vec<EdgePoint> = EdgeScanner::new(row, t).collect();
        // Capacities below, at and between the x86-64 batches of eight.
        let cap = match case % 10 {
            0 => 3,
            5 => case % 19,
            _ => out.len(),
        };
        for scanner in ["m4", "portable", "host"] {
            let (len, dropped) = match scanner {
                "m4" => cortex_m4::edge::scan_row(row, t, &mut out[..cap]),
                "portable" => scan_row_wide(row, t, &mut out[..cap], true),
                _ => scan_row_wide(row, t, &mut out[..cap], false),
            };
            assert_eq!(
                &out[..len],
                &want[..len.min(want.len())],
                "case {case} t {t} {scanner}"
            );
            assert_eq!(len + dropped as usize, want.len(), "case {case}");
        }
    }
}

/// The word-parallel threshold tests flag exactly the columns with
/// `|g| >= T_g`.
#[test]
fn lane_tests_are_exact() {
    let mut rng = SplitMix64::new(78);
    for case in 0..scaled(20_000) {
        let mut lo = [0u8; 16];
        let mut hi = [0u8; 16];
        let spread = [2u64, 8, 20, 256][case % 4];
        let base = (rng.next_u64() % 200) as u8;
        for p in lo.iter_mut().chain(hi.iter_mut()) {
            *p = base.saturating_add((rng.next_u64() % spread) as u8);
        }
        let t = [1u8, 2, 5, 16, 17, 40, 200, 255][case % 8];
        let (tt, span) = (t as i32, (2 * t as i32 - 2) as u32);
        let want = |k: usize| passes(lo[k], hi[k], tt, span);
        let w = cortex_m4::edge::dsp::word_at(&lo, 4);
        let x = cortex_m4::edge::dsp::word_at(&hi, 4);
        let lanes = cortex_m4::edge::dsp::lanes_over(w, x, splat(t - 1));
        for k in 0..4 {
            assert_eq!(lanes >> (8 * k) & 0xff != 0, want(4 + k), "case {case}");
        }
        let m = mask16(&lo, &hi, t - 1);
        for k in 0..16 {
            assert_eq!(m >> k & 1 != 0, want(k), "case {case} lane {k}");
        }
        // maxima16 on a 22-byte chunk: exactly the interior edge points.
        let mut w = [0u8; 22];
        for (i, p) in w.iter_mut().enumerate() {
            *p = if i < 16 { lo[i] } else { hi[i - 16] };
        }
        let m = maxima16::<true>(&w, t - 1);
        assert_eq!(m, maxima16::<false>(&w, t - 1));
        for k in 0..16 {
            let c = k + 3;
            let want = passes(w[c - 1], w[c + 1], tt, span) && edge_at(&w, c).is_some();
            assert_eq!(m >> k & 1 != 0, want, "case {case} maxima lane {k}");
        }
        // maxima4 (the Cortex-M4F word test): columns c0..c0+4 of the
        // same chunk, one bit (bit 7) per lane.
        for c0 in [2usize, 6, 10, 14] {
            let at = |i: usize| cortex_m4::edge::dsp::word_at(&w, i);
            let m = cortex_m4::edge::dsp::maxima4(
                at(c0 - 2),
                at(c0 - 1),
                at(c0),
                at(c0 + 1),
                at(c0 + 2),
                splat(t),
            );
            assert_eq!(m & !0x8080_8080, 0, "case {case}");
            // maxima4x (the same test given the threshold lanes): a
            // non-zero byte exactly at maxima4's lanes.
            let tm = splat(t - 1);
            let x = cortex_m4::edge::dsp::lanes_over(at(c0 - 1), at(c0 + 1), tm);
            let mx = cortex_m4::edge::dsp::maxima4x(
                at(c0 - 2),
                at(c0 - 1),
                at(c0),
                at(c0 + 1),
                at(c0 + 2),
                x,
                tm,
            );
            for k in 0..4 {
                assert_eq!(
                    mx >> (8 * k) & 0xff != 0,
                    m >> (8 * k + 7) & 1 != 0,
                    "case {case} maxima4x column {}",
                    c0 + k
                );
            }
            for k in 0..4 {
                let c = c0 + k;
                let want = passes(w[c - 1], w[c + 1], tt, span) && edge_at(&w, c).is_some();
                assert_eq!(
                    m >> (8 * k + 7) & 1 != 0,
                    want,
                    "case {case} maxima4 column {c}"
                );
            }
        }
    }
}

/// The portable twins of the DSP instructions (which the Cortex-M4F
/// scan runs as `asm!`) on hand-computed operands, from the ARMv7-M
/// manual's definitions (the board's self-check in `cargo xtask bench
/// firmware` compares the instructions themselves with the reference
/// scanner).
#[test]
fn dsp_twins_follow_the_instruction_definitions() {
    use cortex_m4::edge::dsp::*;
    // Byte lanes, lane 0 first: [10, 200, 0, 255] ⊖ [20, 100, 5, 0].
    assert_eq!(uqsub8(0xff00_c80a, 0x0005_6414), 0xff00_6400);
    // a >= b per lane (unsigned): lanes 1 and 3 take x, 0 and 2 take y.
    assert_eq!(
        sel_ge(0xff00_c80a, 0x0005_6414, 0x4433_2211, 0x8877_6655),
        0x4477_2255
    );
    assert_eq!(
        sel_ge2(0x0101_0101, 0x0100_0200, 1, 2, 3, 4),
        (
            sel_ge(0x0101_0101, 0x0100_0200, 1, 2),
            sel_ge(0x0101_0101, 0x0100_0200, 3, 4)
        )
    );
    // Halfwords [lo, hi]: [3, −2] − [5, 7] = [−2, −9].
    let h = |lo: i16, hi: i16| (lo as u16 as u32) | ((hi as u16 as u32) << 16);
    assert_eq!(ssub16(h(3, -2), h(5, 7)), h(-2, -9));
    assert_eq!(smuad(h(3, -2), h(5, 7)), 15 - 14);
    assert_eq!(smlad(h(3, -2), h(5, 7), 100), 101);
    assert_eq!(smusd(h(3, -2), h(5, 7)), 15 + 14);
    assert_eq!(smultb(h(3, -2), h(5, 7)), -10);
    assert_eq!(usada8(0xff00_c80a, 0x0005_6414, 2), 2 + 10 + 100 + 5 + 255);
    assert_eq!(lanes_over(0x0000_0010, 0x0000_0020, splat(15)), 1);
}

/// The reciprocal floor division of the centroid equals the integer
/// one (`div_euclid`, then the clamp) at every divisor `d = 2..=2040` and
/// at both sides of every multiple `k·d` in the reachable numerator
/// range (plus random numerators): since a correctly rounded division
/// is monotone in the numerator, these are the only candidates for a
/// difference.
#[test]
fn floor_div_matches_integer_division() {
    let int = |x: i32, d: i32| x.div_euclid(d).clamp(-SUBPIXEL / 2, 3 * SUBPIXEL / 2);
    let x_max = 2 * 4 * 255 * SUBPIXEL + 1020;
    let mut checked = 0u64;
    for den in (1..=DEN_MAX as i32).step_by(3000 / scaled(3000)) {
        let d = 2 * den;
        // x = k·d − 1 and k·d from below the clamp's low end to above
        // the high end, and the whole numerator range's ends.
        let k_lo = -SUBPIXEL / 2 - 2;
        let k_hi = 3 * SUBPIXEL / 2 + 2;
        for k in k_lo..=k_hi {
            for x in [k * d - 1, k * d, k * d + 1] {
                assert_eq!(floor_div_mul(x, den), int(x, d), "x {x} d {d}");
                checked += 1;
            }
        }
        for x in [-x_max, x_max, 0, 1, -1] {
            assert_eq!(floor_div_mul(x, den), int(x, d), "x {x} d {d}");
        }
    }
    let mut rng = SplitMix64::new(79);
    for _ in 0..scaled(200_000) {
        let den = 1 + (rng.next_u64() % DEN_MAX as u64) as i32;
        let d = 2 * den;
        let x = (rng.next_u64() % (2 * x_max as u64 + 1)) as i32 - x_max;
        assert_eq!(floor_div_mul(x, den), int(x, d), "x {x} d {d}");
    }
    // (Fewer denominators under Miri: the sweep's step.)
    assert!(checked > 1_500_000 / (3000 / scaled(3000)) as u64);
}

/// The Cortex-M4F scan's row ends (`cortex_m4::edge::left_end` for rows of at least
/// 12 pixels, `cortex_m4::edge::right_end` for at least 28, the plain `edge_at`
/// below): every length 0..=72 around both limits, with edges, plateaus,
/// opposite-polarity neighbours and saturated pixels packed into the
/// first and last six columns (where the virtual bytes past the row
/// and the clamped side means are used), at thresholds across 0..=255.
#[test]
fn m4_row_ends_match_reference_scanner() {
    let mut rng = SplitMix64::new(80);
    let mut out = [EdgePoint::EMPTY; 80];
    let mut points = 0usize;
    for n in 0..=72usize {
        for case in 0..scaled(60) {
            let mut buf = [0u8; 72];
            let row = &mut buf[..n];
            for (i, p) in row.iter_mut().enumerate() {
                let end = i < 6 || i + 6 >= n;
                *p = match case % 5 {
                    0 => rng.next_u64() as u8,
                    1 if end => [0u8, 255][(rng.next_u64() & 1) as usize],
                    2 if end => [10u8, 10, 200, 200, 10, 90][(i + case) % 6],
                    3 if end => (rng.next_u64() % 48) as u8 + 100,
                    _ => 100 + (rng.next_u64() % 3) as u8,
                };
            }
            let t = [0u8, 1, 2, 3, 16, 40, 128, 255][case % 8];
            let want: std::vec::Vec<EdgePoint> = EdgeScanner::new(row, t).collect();
            let cap = if case % 6 == 5 { case % 4 } else { out.len() };
            let (len, dropped) = cortex_m4::edge::scan_row(row, t, &mut out[..cap]);
            assert_eq!(
                &out[..len],
                &want[..len.min(want.len())],
                "n {n} case {case}"
            );
            assert_eq!(len + dropped as usize, want.len(), "n {n} case {case}");
            points += want.len();
        }
    }
    assert!(
        points > if cfg!(miri) { 100 } else { 10_000 },
        "{points} points"
    );
}

#[test]
fn threshold_boundary() {
    // |g| = 16 exactly passes T_g = 16, 15 does not.
    let row = [0u8, 0, 0, 16, 16, 16];
    assert_eq!(EdgeScanner::new(&row, 16).count(), 1);
    assert_eq!(EdgeScanner::new(&row, 17).count(), 0);
    let row = [100u8, 100, 100, 84, 84, 84];
    assert_eq!(EdgeScanner::new(&row, 16).count(), 1);
    assert_eq!(EdgeScanner::new(&[], 16).count(), 0);
    assert_eq!(EdgeScanner::new(&[1, 200], 16).count(), 0);
    assert_eq!(EdgeScanner::new(&[0, 255, 0], 0).count(), 0);
}

/// Measures [`SIGMA_E2`]: noise-free, area-sampled step edges at random
/// sub-pixel positions and contrasts, 8-bit rounding; the mean squared
/// error of the detected column.
#[test]
#[cfg_attr(miri, ignore = "statistical: 20 000 synthetic edges")]
fn sigma_e2_measured_on_synthetic_edges() {
    let mut rng = SplitMix64::new(0x005e_ede2);
    let mut row = [0u8; 48];
    let (mut sum2, mut sum, mut count) = (0.0f64, 0.0f64, 0u32);
    for _ in 0..20_000 {
        let u_edge = 20.0 + rng.uniform();
        let lo = 10.0 + 40.0 * rng.uniform();
        let contrast = 24.0 + 176.0 * rng.uniform();
        let (a, b) = if rng.uniform() < 0.5 {
            (lo, lo + contrast)
        } else {
            (lo + contrast, lo)
        };
        step_row(&mut row, u_edge, a, b, 0.0, &mut rng);
        let mut it = EdgeScanner::new(&row, 16);
        let Some(e) = it.next() else {
            panic!("edge lost")
        };
        assert!(it.next().is_none());
        let err = (e.u() - u_edge) as f64;
        sum += err;
        sum2 += err * err;
        count += 1;
    }
    let mse = sum2 / count as f64;
    let bias = sum / count as f64;
    std::println!("sigma_e2 measured: {mse:.3e} px^2 (bias {bias:.2e} px)");
    assert!(bias.abs() < 0.01);
    let documented = SIGMA_E2 as f64;
    assert!(
        (mse - documented).abs() <= 0.3 * documented,
        "measured {mse:.3e} vs documented {documented:.3e}"
    );
}

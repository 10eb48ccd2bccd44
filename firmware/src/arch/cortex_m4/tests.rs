//! The Cortex-M4 helpers against their portable forms and definitions.

use super::fmath::{floor_div_clamped, fmax, fmax_num, i64_to_f32, u64_to_f32};
use super::thumb_imm;
use crate::testkit::{scaled, SplitMix64};

#[test]
fn thumb_immediates_are_the_encodable_ones() {
    // The Thumb-2 modified immediates without the replicated patterns:
    // 0..=255, and 1bcdefgh shifted left by 1..=24.
    let mut all = std::collections::BTreeSet::new();
    all.extend(0..256usize);
    for m in 128..256usize {
        for s in 1..=24 {
            all.insert(m << s);
        }
    }
    for x in (0..(1usize << 20)).step_by((1 << 20) / scaled(1 << 20)) {
        assert_eq!(thumb_imm(x), all.contains(&x), "{x}");
    }
    for &x in &all {
        assert!(thumb_imm(x), "{x}");
    }
    assert!(thumb_imm(96) && thumb_imm(1 << 15) && !thumb_imm(257) && !thumb_imm(1000 + 1));
}

#[test]
fn u64_to_f32_rounds_as_the_cast() {
    let mut r = SplitMix64::new(7);
    let check = |x: u64| {
        assert_eq!(u64_to_f32(x).to_bits(), (x as f32).to_bits(), "{x:#x}");
        let y = x as i64;
        assert_eq!(i64_to_f32(y).to_bits(), (y as f32).to_bits(), "{y}");
    };
    for k in 0..64 {
        let p = 1u64 << k;
        // Powers of two, their neighbours, and the ties around every
        // rounding position (25 significant bits, then more).
        for d in [0, 1, 2, 3] {
            check(p.wrapping_add(d));
            check(p.wrapping_sub(d));
        }
        for t in 0..40 {
            let tie = p | p.checked_shr(24 + t).unwrap_or(0);
            check(tie);
            check(tie.wrapping_add(1));
            check(tie.wrapping_sub(1));
            check(tie | 1);
        }
    }
    for _ in 0..scaled(200_000) {
        let x = r.next_u64();
        check(x);
        check(x >> (x % 64));
        check(x & 0xffff_ff80_0000_0000);
        check((x & 0xffff_ff80_0000_0000) | 1 << (x % 39));
    }
    check(u64::MAX);
    check(i64::MIN as u64);
    check(i64::MAX as u64);
}

/// The Cortex-M4 `fmax` is `libm::fmaxf` (`y` when `x` is NaN or smaller)
/// and the portable `f32::max` but for the order of `-0` and `+0`;
/// `fmax_num` is `fmax` for a `y` that is not NaN.
#[test]
fn fmax_forms_agree() {
    let mut r = SplitMix64::new(13);
    let specials = [
        0.0f32,
        -0.0,
        1.0,
        -1.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        f32::MIN_POSITIVE,
    ];
    let check = |x: f32, y: f32| {
        let m = fmax(x, y);
        let p = crate::arch::fmax(x, y);
        assert!(
            m.to_bits() == libm::fmaxf(x, y).to_bits() || (m.is_nan() && y.is_nan()),
            "{x} {y}"
        );
        assert!(m == p || (m.is_nan() && p.is_nan()), "{x} {y}");
        if !y.is_nan() {
            assert_eq!(fmax_num(x, y).to_bits(), m.to_bits(), "{x} {y}");
            assert_eq!(crate::arch::fmax_num(x, y), p, "{x} {y}");
        }
    };
    for &x in &specials {
        for &y in &specials {
            check(x, y);
        }
    }
    for _ in 0..scaled(100_000) {
        let x = f32::from_bits(r.next_u64() as u32);
        let y = f32::from_bits(r.next_u64() as u32);
        check(x, y);
    }
}

/// The Cortex-M4 centroid division equals the portable reciprocal one
/// over the centroid's whole operand range.
#[test]
fn floor_div_forms_agree() {
    let x_max = 2 * 4 * 255 * crate::edge::SUBPIXEL + 1020;
    let mut r = SplitMix64::new(17);
    for den in (1..=1020).step_by(3000 / scaled(3000)) {
        for x in [-x_max, x_max, 0, 1, -1, den, -den, 2 * den - 1] {
            assert_eq!(
                floor_div_clamped(x, den),
                crate::edge::floor_div_mul(x, den),
                "{x} {den}"
            );
        }
    }
    for _ in 0..scaled(200_000) {
        let den = 1 + (r.next_u64() % 1020) as i32;
        let x = (r.next_u64() % (2 * x_max as u64 + 1)) as i32 - x_max;
        assert_eq!(
            floor_div_clamped(x, den),
            crate::edge::floor_div_mul(x, den),
            "{x} {den}"
        );
    }
}

//! A cheaper form of the `libm` function the encoders call most (public
//! for the firmware's use), equal to `libm`'s bit for bit (tested over
//! every `f32`): the output must not depend on which form ran, on the
//! board or on the host.
//!
//! - [`roundf`]: `libm::roundf`'s formula with the truncation done by a
//!   conversion to `i32` and back.
//!
//! The square root of the hypothesis encoder is the caller's
//! ([`WireHypothesis::encode_unweighted_with`](crate::WireHypothesis::encode_unweighted_with)):
//! the firmware passes its Cortex-M4F `VSQRT`, everything else `libm::sqrtf`
//! (both correctly rounded, so the same value).

/// `libm::trunc` of an `f32`: toward zero, keeping the sign of zero;
/// `|x| >= 2^23` (already integral), infinities and NaN unchanged.
#[inline(always)]
fn truncf(x: f32) -> f32 {
    if x.abs() < 8_388_608.0 {
        // Exact: |x| < 2^23 fits an i32, and the integer part converts
        // back exactly; the sign is put back for -0.
        f32::from_bits((x as i32 as f32).to_bits() | (x.to_bits() & 0x8000_0000))
    } else {
        x
    }
}

/// Round to nearest, ties away from zero: `libm::roundf`, which is
/// `trunc(x + copysign(0.5 − ε/4, x))`.
#[inline(always)]
pub fn roundf(x: f32) -> f32 {
    let half = f32::from_bits((0.5 - 0.25 * f32::EPSILON).to_bits() | (x.to_bits() & 0x8000_0000));
    truncf(x + half)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every `step`-th f32 bit pattern from `first` (wrapping once).
    fn patterns(first: u32, step: u32) -> impl Iterator<Item = f32> {
        (0..=u32::MAX / step).map(move |i| f32::from_bits(first.wrapping_add(i.wrapping_mul(step))))
    }

    fn same(a: f32, b: f32) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// All 2³² patterns in release builds (`round_is_libm_round_everywhere`, seconds); every 61st here.
    fn check_round(step: u32) {
        for x in patterns(0, step) {
            assert!(
                same(roundf(x), libm::roundf(x)),
                "{x:e} ({:#010x})",
                x.to_bits()
            );
            assert!(
                same(truncf(x), libm::truncf(x)),
                "{x:e} ({:#010x})",
                x.to_bits()
            );
        }
    }

    #[test]
    fn round_is_libm_round() {
        check_round(crate::testkit::stride(61) as u32);
        // Ties and their neighbours, and the edges of the fast path.
        for k in (-70_000i32..70_000).step_by(crate::testkit::stride(1)) {
            for x in [k as f32 + 0.5, k as f32 - 0.5, k as f32] {
                for y in [
                    x,
                    f32::from_bits(x.to_bits() + 1),
                    f32::from_bits(x.to_bits().saturating_sub(1)),
                ] {
                    assert!(same(roundf(y), libm::roundf(y)), "{y:e}");
                }
            }
        }
        for b in [
            0x4b00_0000u32,
            0xcb00_0000,
            0x7f80_0000,
            0xff80_0000,
            0x7fc0_0000,
            0,
            0x8000_0000,
        ] {
            for d in 0..4 {
                for x in [f32::from_bits(b + d), f32::from_bits(b.wrapping_sub(d))] {
                    assert!(same(roundf(x), libm::roundf(x)), "{x:e}");
                }
            }
        }
    }

    #[test]
    #[cfg_attr(
        debug_assertions,
        ignore = "every f32: seconds in --release (as `cargo xtask test` runs it), minutes in a debug build"
    )]
    fn round_is_libm_round_everywhere() {
        check_round(1);
    }
}

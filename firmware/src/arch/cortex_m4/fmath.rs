//! Arithmetic helpers in the forms the Cortex-M4F runs cheaply, each the
//! same value as its portable form in `arch` (tested on hosts).

/// Square root, correctly rounded (as `libm::sqrtf`): the FPU's
/// `VSQRT.F32`, five instructions instead of about 110.
#[cfg(glance_m4)]
#[inline(always)]
#[allow(unsafe_code)]
pub(crate) fn sqrtf(x: f32) -> f32 {
    let y: u32;
    // SAFETY: register-only: S0 is saved in `saved` and restored (the
    // Rust target names no single-precision-only FPU feature that would
    // let S registers be operands), no memory, no stack; VSQRT changes
    // only the FPSCR's cumulative exception bits, which nothing reads.
    unsafe {
        core::arch::asm!(
            "vmov {saved}, s0",
            "vmov s0, {x}",
            "vsqrt.f32 s0, s0",
            "vmov {y}, s0",
            "vmov s0, {saved}",
            x = in(reg) x.to_bits(),
            y = lateout(reg) y,
            saved = out(reg) _,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    f32::from_bits(y)
}

/// `f32::max`. On the Cortex-M4 that is a call of `libm`'s `fmaxf` (`y`
/// when `x` is NaN or smaller, else `x`), done here inline; the portable
/// form stays `x.max(y)` (the same value but for the order of `-0` and
/// `+0`, which the matcher never compares: its differences of equal
/// values are `+0`).
#[inline(always)]
pub(crate) fn fmax(x: f32, y: f32) -> f32 {
    if x.is_nan() || x < y {
        y
    } else {
        x
    }
}

/// [`fmax`] for a `y` that is not NaN, in one comparison (`x >= y` is
/// false exactly when `x` is NaN or smaller).
#[inline(always)]
pub(crate) fn fmax_num(x: f32, y: f32) -> f32 {
    if x >= y {
        x
    } else {
        y
    }
}

/// `x as f32` (the same correctly rounded value), by hardware conversions
/// from `u32` ([`u64_to_f32`]; the Cortex-M4 converts an `i64` in
/// software).
#[inline(always)]
pub(crate) fn i64_to_f32(x: i64) -> f32 {
    match i32::try_from(x) {
        Ok(y) => y as f32,
        Err(_) => {
            let m = u64_to_f32(x.unsigned_abs());
            if x < 0 {
                -m
            } else {
                m
            }
        }
    }
}

/// `x as f32`, correctly rounded (to nearest, ties to even), from one
/// `u32` conversion: the 32 bits from `x`'s leading one, with bit 0 set if
/// any bit below them is (so the rounding sees them), converted, then
/// scaled by a power of two (exact). `u32 as f32` is one `VCVT`.
#[inline(always)]
pub(crate) fn u64_to_f32(x: u64) -> f32 {
    let hi = (x >> 32) as u32;
    if hi == 0 {
        return x as u32 as f32;
    }
    let s = hi.leading_zeros();
    let m = x << s;
    let top = (m >> 32) as u32 | (m as u32 != 0) as u32;
    // 2^(32 − s), 1 <= 32 − s <= 32: a normal f32.
    let scale = f32::from_bits((127 + 32 - s) << 23);
    top as f32 * scale
}

/// `floor(x / (2·den))` clamped to `−SUBPIXEL/2 ..= 3·SUBPIXEL/2`: the
/// edge centroid's rounded division, one `SDIV` here (the portable form
/// multiplies by a reciprocal, `edge::floor_div_mul`).
#[inline(always)]
pub(crate) fn floor_div_clamped(x: i32, den: i32) -> i32 {
    use crate::edge::SUBPIXEL;
    x.div_euclid(2 * den).clamp(-SUBPIXEL / 2, 3 * SUBPIXEL / 2)
}

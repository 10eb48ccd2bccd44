//! Target-specific code: every `asm!` block and every Cortex-M4-only path
//! of the crate (`cortex_m4`, compiled under the cfg alias `glance_m4`
//! that `build.rs` defines for `thumbv7em-none-eabihf`), and the x86-64
//! SSE2 edge scan ([`x86_64`]). The portable code elsewhere in the crate
//! is the reference: every faster path here gives the same bits, and the
//! tests compare them (on hosts the Cortex-M4 paths run as their portable
//! twins; on the board the QEMU tests and the benchmark's self-check run
//! the instructions).
//!
//! The few arithmetic helpers with a Cortex-M4 form are chosen here, once:
//! [`fmax`], [`fmax_num`], [`i64_to_f32`], [`sqrtf`].

#[cfg(any(test, feature = "testkit", glance_m4))]
pub(crate) mod cortex_m4;
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
pub(crate) mod x86_64;

#[cfg(glance_m4)]
pub(crate) use cortex_m4::fmath::{fmax, fmax_num, i64_to_f32, sqrtf};

/// `√x`, correctly rounded (IEEE 754): `libm::sqrtf` here, the FPU's
/// `VSQRT.F32` on the Cortex-M4F (also correctly rounded, so the same
/// value).
#[cfg(not(glance_m4))]
#[inline(always)]
pub(crate) fn sqrtf(x: f32) -> f32 {
    libm::sqrtf(x)
}

/// `f32::max` (the Cortex-M4 form differs only in the order of `-0` and
/// `+0`, see `cortex_m4::fmath::fmax`).
#[cfg(not(glance_m4))]
#[inline(always)]
pub(crate) fn fmax(x: f32, y: f32) -> f32 {
    x.max(y)
}

/// [`fmax`] for a `y` that is not NaN.
#[cfg(not(glance_m4))]
#[inline(always)]
pub(crate) fn fmax_num(x: f32, y: f32) -> f32 {
    x.max(y)
}

/// `x as f32` (one instruction on the host).
#[cfg(not(glance_m4))]
#[inline(always)]
pub(crate) fn i64_to_f32(x: i64) -> f32 {
    x as f32
}

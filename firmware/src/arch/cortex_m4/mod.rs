//! The Cortex-M4F (ARMv7E-M with single-precision FPU) paths: the edge
//! scan with the DSP instructions ([`edge`]), the linker's row walk
//! (`link`, board only), and the arithmetic helpers whose plain Rust form
//! costs more there ([`fmath`]).
//!
//! On hosts this module is compiled for the tests (and the edge scan for
//! the `testkit` feature's `testkit::paths`), without its assembly: the edge scan runs with portable twins of the DSP
//! instructions, and the helpers are compared with their portable forms.

pub(crate) mod edge;
#[cfg(any(test, glance_m4))]
pub(crate) mod fmath;
#[cfg(glance_m4)]
pub(crate) mod link;
#[cfg(test)]
mod tests;

/// Whether `x` is a Thumb-2 modified immediate that `CMP` takes (an 8-bit
/// value, or one with its top bit set shifted left by at most 24; the
/// replicated byte patterns are not needed here). Tested on hosts.
#[cfg_attr(not(glance_m4), allow(dead_code))]
pub(crate) const fn thumb_imm(x: usize) -> bool {
    if x < 256 {
        return true;
    }
    let mut s = 0;
    while s <= 24 {
        let m = x >> s;
        if m >= 128 && m < 256 && m << s == x {
            return true;
        }
        s += 1;
    }
    false
}

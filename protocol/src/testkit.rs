//! Test sizes that Miri (the interpreter that checks for undefined
//! behaviour, some hundred times slower than native code) can finish:
//! `cargo xtask miri` runs these tests with fewer cases.

/// The number of cases of a randomised or exhaustive test: `n`, or
/// `n / 100` (at least 2) under Miri.
pub const fn scaled(n: usize) -> usize {
    if cfg!(miri) {
        if n / 100 > 2 {
            n / 100
        } else {
            2
        }
    } else {
        n
    }
}

/// The step of a sweep over bit patterns: `step`, or `step · 1009` (a
/// prime, so the sweep still lands on every residue class it did) under
/// Miri.
pub const fn stride(step: usize) -> usize {
    if cfg!(miri) {
        step * 1009
    } else {
        step
    }
}

/// Cases of a `proptest!` block: `n`, or 4 under Miri.
pub const fn cases(n: u32) -> u32 {
    if cfg!(miri) {
        4
    } else {
        n
    }
}

//! The ARMv7E-M DSP instructions of the Cortex-M4F edge scan: one `asm!`
//! line each on the board, a portable twin with the instruction's lane
//! semantics elsewhere (ARM Architecture Reference Manual, ARMv7-M,
//! A7.7), and the word tests built from them.

/// Four bytes `w[i..i+4]` as a little-endian word (one unaligned load).
#[inline(always)]
pub(crate) fn word_at<const N: usize>(w: &[u8; N], i: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&w[i..i + 4]);
    u32::from_le_bytes(b)
}

/// One DSP instruction `INSN r, a, b[, c]` (`asm!`; register operands
/// only): `dsp!("usub8", a, b)`, `dsp!("smlad", a, b, c)`.
#[cfg(glance_m4)]
macro_rules! dsp {
    ($insn:literal, $a:expr, $($op:ident = $x:expr),+) => {{
        let r: u32;
        // SAFETY: one register-to-register DSP instruction: no memory, no
        // stack; defined for every input. It may set the GE or Q flags,
        // which no code here reads across it (not `preserves_flags`).
        unsafe {
            core::arch::asm!(
                concat!($insn, " {r}, {a}", $(", {", stringify!($op), "}"),+),
                r = lateout(reg) r,
                a = in(reg) $a,
                $($op = in(reg) $x,)+
                options(pure, nomem, nostack)
            );
        }
        r
    }};
    ($insn:literal, $a:expr, $b:expr) => {
        dsp!($insn, $a, b = $b)
    };
    ($insn:literal, $a:expr, $b:expr, $c:expr) => {
        dsp!($insn, $a, b = $b, c = $c)
    };
}

/// Byte lanes of `a` and `b` combined by `f` (the portable twins).
#[cfg(not(glance_m4))]
fn bytes(a: u32, b: u32, f: impl Fn(u8, u8, usize) -> u8) -> u32 {
    let (a, b) = (a.to_le_bytes(), b.to_le_bytes());
    u32::from_le_bytes(core::array::from_fn(|k| f(a[k], b[k], k)))
}

/// Signed halfwords `[lo, hi]` of a word (the portable twins).
#[cfg(not(glance_m4))]
fn halves(a: u32) -> [i32; 2] {
    [a as i16 as i32, (a >> 16) as i16 as i32]
}

/// One DSP instruction as a function: `INSN` by [`dsp!`] on the board,
/// the portable twin `$twin` (its lane semantics) elsewhere.
macro_rules! dsp_fn {
    ($($(#[$doc:meta])* $name:ident = $insn:literal ($($arg:ident: $ty:ty),+) -> $ret:ty $twin:block)+) => {$(
        $(#[$doc])*
        #[inline(always)]
        #[cfg_attr(glance_m4, allow(unsafe_code))]
        pub(crate) fn $name($($arg: $ty),+) -> $ret {
            #[cfg(glance_m4)]
            #[allow(clippy::unnecessary_cast)]
            {
                dsp!($insn, $($arg),+) as $ret
            }
            #[cfg(not(glance_m4))]
            $twin
        }
    )+};
}

dsp_fn! {
    /// `UQSUB8`: per byte lane `a − b` saturated at 0.
    uqsub8 = "uqsub8" (a: u32, b: u32) -> u32 {
        bytes(a, b, |x, y, _| x.saturating_sub(y))
    }

    /// `UQADD8`: per byte lane `a + b` saturated at 255.
    uqadd8 = "uqadd8" (a: u32, b: u32) -> u32 {
        bytes(a, b, |x, y, _| x.saturating_add(y))
    }

    /// `SSUB16`: per signed halfword `a − b` (wrapping; the operands here are
    /// bytes, so it never wraps).
    ssub16 = "ssub16" (a: u32, b: u32) -> u32 {
        let ([a0, a1], [b0, b1]) = (halves(a), halves(b));
        (a0.wrapping_sub(b0) as u16 as u32) | ((a1.wrapping_sub(b1) as u16 as u32) << 16)
    }

    /// `SMUAD`: `a.lo·b.lo + a.hi·b.hi` (signed halfwords; wrapping, which
    /// the operands here never reach).
    smuad = "smuad" (a: u32, b: u32) -> i32 {
        let ([a0, a1], [b0, b1]) = (halves(a), halves(b));
        (a0 * b0).wrapping_add(a1 * b1)
    }

    /// `SMLAD`: `acc + a.lo·b.lo + a.hi·b.hi` (signed halfwords; wrapping).
    smlad = "smlad" (a: u32, b: u32, acc: i32) -> i32 {
        acc.wrapping_add(smuad(a, b))
    }

    /// `SMUSD`: `a.lo·b.lo − a.hi·b.hi` (signed halfwords).
    smusd = "smusd" (a: u32, b: u32) -> i32 {
        let ([a0, a1], [b0, b1]) = (halves(a), halves(b));
        (a0 * b0).wrapping_sub(a1 * b1)
    }

    /// `USADA8`: `acc` plus the sum of the four byte lanes' `|a − b|`.
    usada8 = "usada8" (a: u32, b: u32, acc: u32) -> u32 {
        let (a, b) = (a.to_le_bytes(), b.to_le_bytes());
        (0..4).fold(acc, |s, k| s.wrapping_add(a[k].abs_diff(b[k]) as u32))
    }

    /// `SMULTB`: `a.hi · b.lo` (signed halfwords).
    smultb = "smultb" (a: u32, b: u32) -> i32 {
        halves(a)[1] * halves(b)[0]
    }
}

/// `USUB8` then `SEL`: per byte lane `a >= b` (unsigned) `? x : y`.
#[inline(always)]
#[cfg_attr(glance_m4, allow(unsafe_code))]
pub(crate) fn sel_ge(a: u32, b: u32, x: u32, y: u32) -> u32 {
    #[cfg(glance_m4)]
    {
        let r: u32;
        // SAFETY: two register-only DSP instructions (`USUB8` sets the GE
        // flags that `SEL` reads; the scratch `t` is an early-clobber
        // output, so it never overwrites `x` or `y` before `SEL` reads
        // them): no memory, no stack; defined for every input.
        unsafe {
            core::arch::asm!(
                "usub8 {t}, {a}, {b}",
                "sel {r}, {x}, {y}",
                t = out(reg) _,
                r = lateout(reg) r,
                a = in(reg) a,
                b = in(reg) b,
                x = in(reg) x,
                y = in(reg) y,
                options(pure, nomem, nostack)
            );
        }
        r
    }
    #[cfg(not(glance_m4))]
    {
        let (x, y) = (x.to_le_bytes(), y.to_le_bytes());
        bytes(a, b, |p, q, k| if p >= q { x[k] } else { y[k] })
    }
}

/// `USUB8` then two `SEL`: per byte lane `a >= b ? x1 : y1` and
/// `a >= b ? x2 : y2` (one flag-setting subtraction for both).
#[inline(always)]
#[cfg_attr(glance_m4, allow(unsafe_code))]
pub(crate) fn sel_ge2(a: u32, b: u32, x1: u32, y1: u32, x2: u32, y2: u32) -> (u32, u32) {
    #[cfg(glance_m4)]
    {
        let (r1, r2): (u32, u32);
        // SAFETY: three register-only DSP instructions (`USUB8` sets the
        // GE flags both `SEL` read; `t` and `r1` are early-clobber
        // outputs, so neither overwrites an input still to be read): no
        // memory, no stack; defined for every input.
        unsafe {
            core::arch::asm!(
                "usub8 {t}, {a}, {b}",
                "sel {r1}, {x1}, {y1}",
                "sel {r2}, {x2}, {y2}",
                t = out(reg) _,
                r1 = out(reg) r1,
                r2 = lateout(reg) r2,
                a = in(reg) a,
                b = in(reg) b,
                x1 = in(reg) x1,
                y1 = in(reg) y1,
                x2 = in(reg) x2,
                y2 = in(reg) y2,
                options(pure, nomem, nostack)
            );
        }
        (r1, r2)
    }
    #[cfg(not(glance_m4))]
    {
        (sel_ge(a, b, x1, y1), sel_ge(a, b, x2, y2))
    }
}

/// Non-zero byte lanes where `|B − A| > t1` per lane (`A`, `B` four bytes
/// each), exactly: `|B − A| = (B ⊖ A) | (A ⊖ B)` with saturating `⊖`
/// (one of the two is 0), then `⊖ t1`.
#[inline(always)]
pub(crate) fn lanes_over(a: u32, b: u32, t1: u32) -> u32 {
    uqsub8(uqsub8(b, a) | uqsub8(a, b), t1)
}

/// Lane bits of [`maxima4`]: bit 7 of each byte lane.
const LANE_BITS: u32 = 0x8080_8080;

/// Bit 7 of byte lane `k` set where interior column `c + k` (`k < 4`) is
/// an edge point (`|g| >= T_g`, `tp` = `T_g` in every lane, and a local
/// maximum in the sense of [`EdgeScanner`](super::EdgeScanner)), from the
/// words `wm2 = I(c−2..)`, `a = I(c−1..)`, `w0 = I(c..)`, `b = I(c+1..)`,
/// `w2 = I(c+2..)`; no other bit set. With `P = max(g, 0)` and `N =
/// max(−g, 0)` per column (saturating byte differences) and the neighbours'
/// same-sign magnitudes `left`, `right` (`P` where `g(c) >= 0`, else `N`: a
/// neighbour of the other sign is 0, which the signed test also passes),
/// a point is `|g| >= T_g`, `|g| >= right` and not `left >= |g|`.
#[inline(always)]
pub(crate) fn maxima4(wm2: u32, a: u32, w0: u32, b: u32, w2: u32, tp: u32) -> u32 {
    let ac = uqsub8(b, a) | uqsub8(a, b);
    let (left, right) = neighbours(wm2, a, w0, b, w2);
    let z = sel_ge(ac, tp, LANE_BITS, 0);
    let z = sel_ge(ac, right, z, 0);
    sel_ge(left, ac, 0, z)
}

/// The same-sign neighbour magnitudes `(left, right)` of [`maxima4`]'s
/// columns: per byte lane, `P` or `N` of the column left and right of each
/// (`P` where the column's own `g >= 0`, from `b − a`'s GE flags).
#[inline(always)]
fn neighbours(wm2: u32, a: u32, w0: u32, b: u32, w2: u32) -> (u32, u32) {
    sel_ge2(
        b,
        a,
        uqsub8(w0, wm2),
        uqsub8(wm2, w0),
        uqsub8(w2, w0),
        uqsub8(w0, w2),
    )
}

/// [`maxima4`] for a word whose threshold lanes `x` =
/// [`lanes_over`]`(a, b, tm)` are known (the flat-run loop has them; `tm`
/// = `T_g − 1` per lane): a byte lane is non-zero exactly where that
/// column is an edge point (its value is otherwise arbitrary). `|g| =
/// x + tm` wherever `x != 0` (one `UQADD8` instead of three instructions),
/// and `x` itself is the threshold test, so no lane constant is needed.
#[inline(always)]
pub(crate) fn maxima4x(wm2: u32, a: u32, w0: u32, b: u32, w2: u32, x: u32, tm: u32) -> u32 {
    let ac = uqadd8(x, tm);
    let (left, right) = neighbours(wm2, a, w0, b, w2);
    let z = sel_ge(ac, right, x, 0);
    sel_ge(left, ac, 0, z)
}

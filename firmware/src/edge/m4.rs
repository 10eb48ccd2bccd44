//! The Cortex-M4F edge scan (ARMv7E-M DSP instructions), exactly
//! [`EdgeScanner`](super::EdgeScanner)'s points in the same order.
//!
//! On the board each DSP instruction is one `asm!` line; on hosts (tests
//! only) every helper has a portable twin with the instruction's lane
//! semantics (ARM Architecture Reference Manual, ARMv7-M, A7.7), so the
//! same scan is checked against the reference scanner on the host, and on
//! the board by the QEMU tests and the benchmark's self-check.
//!
//! Per row: columns 1..=4 as one word; then sixteen columns per step while
//! the bytes `I(u−5..u+21)` exist (the threshold test of four words in an
//! assembly loop, 30 instructions per sixteen flat pixels); a flagged word
//! gets the local-maximum test of its four columns at once ([`maxima4x`]),
//! and each edge point the sub-pixel centroid and side means from five word
//! loads ([`point`]); on the board the loop, the word tests, the points and
//! their stores are one block of assembly (`Flat::run_m4`). The columns
//! within five pixels of the row's ends use the same word code on virtual
//! bytes past the ends ([`left_end`], [`right_end`]); rows too short for
//! those take the plain code ([`border`]).

use super::{edge_at_fast_with, edge_at_with, subpixel_body, EdgePoint, Polarity, SUBPIXEL};

/// Four bytes `w[i..i+4]` as a little-endian word (one unaligned load).
#[inline(always)]
pub(super) fn word_at<const N: usize>(w: &[u8; N], i: usize) -> u32 {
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
        pub(super) fn $name($($arg: $ty),+) -> $ret {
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
pub(super) fn sel_ge(a: u32, b: u32, x: u32, y: u32) -> u32 {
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
pub(super) fn sel_ge2(a: u32, b: u32, x1: u32, y1: u32, x2: u32, y2: u32) -> (u32, u32) {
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
pub(super) fn lanes_over(a: u32, b: u32, t1: u32) -> u32 {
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
pub(super) fn maxima4(wm2: u32, a: u32, w0: u32, b: u32, w2: u32, tp: u32) -> u32 {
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
pub(super) fn maxima4x(wm2: u32, a: u32, w0: u32, b: u32, w2: u32, x: u32, tm: u32) -> u32 {
    let ac = uqadd8(x, tm);
    let (left, right) = neighbours(wm2, a, w0, b, w2);
    let z = sel_ge(ac, right, x, 0);
    sel_ge(left, ac, 0, z)
}

/// Bytes of a group of [`GROUP`] columns: `I(o..o+GROUP_BYTES)` for the
/// columns `o + 5 .. o + 5 + GROUP` (the point code reads five pixels
/// either side).
const GROUP_BYTES: usize = GROUP + 10;

/// Columns per group of the flat-run loop.
const GROUP: usize = 16;

/// Threshold lanes of a group's four words (columns `4h .. 4h + 4` of it
/// in word `h`).
type Lanes = [u32; 4];

/// The interior groups of a row not yet examined: group `o` (a byte
/// offset, a multiple of [`GROUP`] up to `last`, with `last +
/// GROUP_BYTES <= row.len()`) is the columns `o + 5 .. o + 5 + GROUP`,
/// whose bytes `I(o..o+GROUP_BYTES)` exist. `p` is `base + o + 4 − GROUP`
/// of the group before the next one to examine (`base` = the row's
/// address); only `Flat::run_m4` changes it, in steps of [`GROUP`] and
/// never past `end` = `base + last + 4`.
struct Flat<'r> {
    row: &'r [u8],
    #[cfg(glance_m4)]
    p: usize,
    #[cfg(glance_m4)]
    end: usize,
    #[cfg(not(glance_m4))]
    o: usize,
    last: usize,
}

impl<'r> Flat<'r> {
    /// The groups of `row`, or `None` if it has fewer than
    /// [`GROUP_BYTES`] bytes.
    fn new(row: &'r [u8]) -> Option<Self> {
        let last = row.len().checked_sub(GROUP_BYTES)? / GROUP * GROUP;
        #[cfg(glance_m4)]
        {
            let base = row.as_ptr() as usize;
            Some(Flat {
                row,
                p: (base + 4).wrapping_sub(GROUP),
                end: base + last + 4,
                last,
            })
        }
        #[cfg(not(glance_m4))]
        {
            Some(Flat { row, o: 0, last })
        }
    }

    /// The next group with a column `|g| >= T_g` (`tm` = `T_g − 1` per
    /// lane), as its offset `o` and its four words' threshold lanes
    /// ([`lanes_over`]), or `None` when none is left (hosts; the Cortex-M4F
    /// runs `Flat::run_m4` instead).
    #[cfg(not(glance_m4))]
    #[inline(always)]
    fn next(&mut self, tm: u32) -> Option<(usize, Lanes)> {
        while self.o <= self.last {
            let o = self.o;
            self.o += GROUP;
            let w = self.row.get(o..)?.first_chunk::<GROUP_BYTES>()?;
            let x: Lanes = core::array::from_fn(|h| {
                lanes_over(word_at(w, 4 * h + 4), word_at(w, 4 * h + 6), tm)
            });
            if x.iter().any(|&x| x != 0) {
                return Some((o, x));
            }
        }
        None
    }
}

/// Assembly text shared by [`point_m4`] and [`lane_m4!`] (register names
/// as parameters): the centroid of a window from its sum `$t` (`2·den`
/// after it) and the gradient pairs `$a`, `$b` (`$wa` scratch, `$one` =
/// ±[1, 1]), floor-divided and clamped to `0..=512`, into `$x` (1/256 px).
#[cfg(glance_m4)]
#[rustfmt::skip]
macro_rules! centroid_clamp_m4 {
    ($x:literal, $t:literal, $wa:literal, $a:literal, $b:literal, $one:literal) => {
        concat!(
            "add ", $x, ", ", $t, ", ", $t, ", lsl #8\n",
            "smultb ", $wa, ", ", $a, ", ", $one, "\n",
            "add ", $x, ", ", $x, ", ", $wa, ", lsl #10\n",
            "smusd ", $wa, ", ", $b, ", ", $one, "\n",
            "sub ", $x, ", ", $x, ", ", $wa, ", lsl #9\n",
            "lsl ", $t, ", ", $t, ", #1\n",
            "sdiv ", $x, ", ", $x, ", ", $t, "\n",
            "bic ", $x, ", ", $x, ", ", $x, ", asr #31\n",
            "cmp ", $x, ", #512\n",
            "it gt\n",
            "movgt ", $x, ", #512\n",
        )
    };
}

/// Assembly text shared by [`point_m4`] and [`lane_m4!`]: a degenerate
/// window's parabola, `(al − ar)·128 / (al + ar − 2ac)` from the gradient
/// pair `$g` and the contrast `$ac`, clamped to ±128, into `$x` (`$t`
/// scratch).
#[cfg(glance_m4)]
#[rustfmt::skip]
macro_rules! parabola_clamp_m4 {
    ($x:literal, $t:literal, $g:literal, $ac:literal, $one:literal) => {
        concat!(
            "smusd ", $x, ", ", $g, ", ", $one, "\n",
            "lsl ", $x, ", ", $x, ", #7\n",
            "smuad ", $t, ", ", $g, ", ", $one, "\n",
            "sub ", $t, ", ", $t, ", ", $ac, ", lsl #1\n",
            "sdiv ", $x, ", ", $x, ", ", $t, "\n",
            "cmn ", $x, ", #128\n",
            "it lt\n",
            "mvnlt ", $x, ", #127\n",
            "cmp ", $x, ", #128\n",
            "it gt\n",
            "movgt ", $x, ", #128\n",
        )
    };
}

/// Assembly text shared by [`point_m4`] and [`lane_m4!`]: the side means
/// `(sum + 2) / 4` of the four bytes at `p + $off` and at `p + $off + 7`,
/// packed with the contrast `$ac` as `ac | left << 16 | right << 24` into
/// `$wa` (`$wb`, `$z`, `$two` scratch).
#[cfg(glance_m4)]
#[rustfmt::skip]
macro_rules! side_means_m4 {
    ($wa:literal, $wb:literal, $z:literal, $two:literal, $ac:literal, $off:expr) => {
        concat!(
            "ldr ", $wa, ", [{p}, #(", $off, ")]\n",
            "ldr ", $wb, ", [{p}, #(", $off, " + 7)]\n",
            "mov ", $z, ", #0\n",
            "mov ", $two, ", #2\n",
            "usada8 ", $wa, ", ", $wa, ", ", $z, ", ", $two, "\n",
            "usada8 ", $wb, ", ", $wb, ", ", $z, ", ", $two, "\n",
            "lsr ", $wa, ", ", $wa, ", #2\n",
            "bic ", $wb, ", ", $wb, ", #3\n",
            "orr ", $wa, ", ", $wa, ", ", $wb, ", lsl #6\n",
            "orr ", $wa, ", ", $ac, ", ", $wa, ", lsl #16\n",
        )
    };
}

/// The template of one flagged word of `Flat::run_m4` (inline assembly
/// text, Cortex-M4F): word `H` (0, 4, 8, 12) of the flagged group at `p`,
/// its lanes at `sc[H / 4]`. [`maxima4x`] on the words at `p + H − 1 ..
/// p + H + 3` gives one bit per edge point; then [`lane_m4!`] for each of
/// its four lanes. `$hl` is the label prefix (`H / 4 + 3`: labels `39`,
/// `49`, ... end the word; its lanes' labels are `$hl` `J + 1` `k`).
#[cfg(glance_m4)]
#[rustfmt::skip]
macro_rules! word_m4 {
    ($h:literal, $hl:literal) => {
        concat!(
            "ldr {r2}, [{s}, #(", $h, ")]\n",
            "cmp {r2}, #0\n",
            "beq ", $hl, "9f\n",
            "ldr {r6}, [{p}, #(", $h, ")]\n",
            "ldr {r7}, [{p}, #(", $h, " + 2)]\n",
            "usub8 {r6}, {r7}, {r6}\n",
            "ldr {r6}, [{p}, #(", $h, " + 1)]\n",
            "ldr {r7}, [{p}, #(", $h, " - 1)]\n",
            "uqsub8 {r4}, {r6}, {r7}\n",
            "uqsub8 {r7}, {r7}, {r6}\n",
            "sel {r4}, {r4}, {r7}\n",
            "ldr {r7}, [{p}, #(", $h, " + 3)]\n",
            "uqsub8 {r5}, {r7}, {r6}\n",
            "uqsub8 {r7}, {r6}, {r7}\n",
            "sel {r5}, {r5}, {r7}\n",
            "ldr {r1}, [{s}, #20]\n",
            "uqadd8 {r6}, {r2}, {r1}\n",
            "mov {r7}, #0\n",
            "usub8 {r5}, {r6}, {r5}\n",
            "sel {r5}, {r2}, {r7}\n",
            "usub8 {r4}, {r4}, {r6}\n",
            "sel {r0}, {r7}, {r5}\n",
            "cmp {r0}, #0\n",
            "beq ", $hl, "9f\n",
            lane_m4!($h, 0, $hl, 1),
            lane_m4!($h, 1, $hl, 2),
            lane_m4!($h, 2, $hl, 3),
            lane_m4!($h, 3, $hl, 4),
            $hl, "9:\n",
        )
    };
}

/// The template of one lane `J` of word `H` in `Flat::run_m4`: if the
/// lane's bit in `{r0}` is set, [`point_m4`]'s code for the column whose
/// bytes start at `p + D`, `D = H − 4 + J` (the assembler folds the
/// offsets, and `D · 256` into the column constant), stored at `{out}`.
/// Labels: `…1` the right-hand centroid window, `…2` a degenerate window
/// (the parabola), `…3` the side means and the store; `…9` skips the lane.
#[cfg(glance_m4)]
#[rustfmt::skip]
macro_rules! lane_m4 {
    ($h:literal, $j:literal, $hl:literal, $jl:literal) => {
        concat!(
            "tst {r0}, #(0xff << (8 * ", $j, "))\n",
            "beq ", $hl, $jl, "9f\n",
            "ldr {r2}, [{p}, #(", $h, " - 4 + ", $j, " + 2)]\n",
            "ldr {r3}, [{p}, #(", $h, " - 4 + ", $j, " + 4)]\n",
            "uxtb16 {r4}, {r3}, ror #8\n",
            "uxtb16 {r3}, {r3}\n",
            "uxtb16 {r5}, {r2}, ror #8\n",
            "ssub16 {r5}, {r4}, {r5}\n",
            "uxtb16 {r2}, {r2}\n",
            "ssub16 {r2}, {r3}, {r2}\n",
            "mov {r4}, #0x10001\n",
            "orr {r4}, {r4}, {r2}, asr #31\n",
            "lsr {r1}, {r4}, #31\n",
            "strb {r1}, [{out}, #{po}]\n",
            "smultb {r1}, {r2}, {r4}\n",
            "smusd {r6}, {r5}, {r4}\n",
            "cmp {r6}, #0\n",
            "bmi ", $hl, $jl, "1f\n",
            "smuad {r7}, {r2}, {r4}\n",
            "smlad {r7}, {r5}, {r4}, {r7}\n",
            "cmp {r1}, {r7}, lsl #1\n",
            "bge ", $hl, $jl, "2f\n",
            centroid_m4!("{r3}", "{r5}", "{r2}", $h, $j, 0),
            "b ", $hl, $jl, "3f\n",
            $hl, $jl, "1:\n",
            "ldr {r2}, [{p}, #(", $h, " - 4 + ", $j, " + 6)]\n",
            "uxtb16 {r2}, {r2}\n",
            "ssub16 {r3}, {r2}, {r3}\n",
            "smuad {r7}, {r5}, {r4}\n",
            "smlad {r7}, {r3}, {r4}, {r7}\n",
            "cmp {r1}, {r7}, lsl #1\n",
            "bge ", $hl, $jl, "2f\n",
            centroid_m4!("{r2}", "{r3}", "{r5}", $h, $j, 256),
            "b ", $hl, $jl, "3f\n",
            $hl, $jl, "2:\n",
            parabola_clamp_m4!("{r6}", "{r7}", "{r5}", "{r1}", "{r4}"),
            "ldr {r7}, [{s}, #24]\n",
            "add {r6}, {r6}, {p}, lsl #8\n",
            "add {r6}, {r6}, {r7}\n",
            "add {r6}, {r6}, #((", $h, " - 4 + ", $j, ") * 256 + 384)\n",
            $hl, $jl, "3:\n",
            side_means_m4!("{r2}", "{r3}", "{r4}", "{r5}", "{r1}", concat!($h, " - 4 + ", $j)),
            "strd {r6}, {r2}, [{out}]\n",
            "add {out}, {out}, #{size}\n",
            $hl, $jl, "9:\n",
        )
    };
}

/// The template of one centroid window of [`lane_m4!`]: from the window sum
/// `{r7}` and the gradient pairs `$a`, `$b` (with `$t` as scratch), the
/// clamped sub-pixel centroid and then the column in 1/256 px into `{r6}`,
/// `$add` / 256 px right of the lane's column `D = H − 4 + J`.
#[cfg(glance_m4)]
#[rustfmt::skip]
macro_rules! centroid_m4 {
    ($t:literal, $a:literal, $b:literal, $h:literal, $j:literal, $add:literal) => {
        concat!(
            centroid_clamp_m4!("{r6}", "{r7}", $t, $a, $b, "{r4}"),
            "ldr {r7}, [{s}, #24]\n",
            "add {r6}, {r6}, {p}, lsl #8\n",
            "add {r6}, {r6}, {r7}\n",
            "add {r6}, {r6}, #((", $h, " - 4 + ", $j, ") * 256 + ", $add, ")\n",
        )
    };
}

#[cfg(glance_m4)]
impl Flat<'_> {
    /// The flat runs *and* the flagged groups of the row on the Cortex-M4F,
    /// in one block of inline assembly: the loop of `Flat::next` (30
    /// instructions per 16 columns: eight word loads, sixteen
    /// `UQSUB8`/`ORR`, the test and the loop); at a
    /// flagged group, each flagged word's [`maxima4x`] and each edge
    /// point's [`point`] (as [`point_m4`]), stored into `sink` in column
    /// order; then on with the loop. It returns `None` at the row's last
    /// group, or a flagged group (its offset and threshold lanes, as
    /// `Flat::next`) for the caller when fewer than 16 slots are free,
    /// after the points before it. About 10 instructions per flagged group
    /// (the lanes to a scratch array and back), 21 per flagged word, 2 per
    /// lane of a word with points (the four lanes are unrolled, so a point
    /// needs no lane arithmetic) and about 50 per edge point.
    #[inline(always)]
    #[allow(unsafe_code)]
    fn run_m4(&mut self, tm: u32, sink: &mut Sink) -> Option<(usize, Lanes)> {
        if self.p >= self.end {
            return None;
        }
        // The first free slot (`len <= buf.len()`).
        let out0 = sink.buf.as_mut_ptr().wrapping_add(sink.len);
        let base = self.row.as_ptr() as usize;
        // [x0, x1, x2, x3, end, tm, kfx, room]; kfx = 896 − 256·base
        // (wrapping): u_fx = 256·(q + 5 − base) + centroid − 384 for the
        // point whose bytes start at q = address of I(u−5).
        let mut sc: [u32; 8] = [
            0,
            0,
            0,
            0,
            self.end as u32,
            tm,
            896u32.wrapping_sub((base as u32).wrapping_mul(256)),
            sink.room as u32,
        ];
        let mut out = out0;
        let slow: u32;
        // Layout of the block: the flat loop (label 1, bound check at 9);
        // at a flagged group (2) the lanes go to sc[0..4] and the capacity
        // is checked (slow exit 7); then one block per word H = 0, 4, 8, 12
        // (labels 3x, 4x, 5x, 6x): its lanes from sc, `maxima4x` on the
        // words at p + H − 1 .. p + H + 3, and four lane blocks j = 0..=3
        // (labels (h+3)(j+1)k), each `point_m4`'s code for the column whose
        // bytes start at p + D, D = H − 4 + j, with D·256 folded into the
        // column constant; the same code in all sixteen, only the offsets
        // differ, so it is written once: the templates `word_m4!` and
        // `lane_m4!`, whose offsets the assembler folds. Registers: r0 = the flat loop's bound, then the word's
        // lanes m; r1 = T_g − 1, then |g|; r2..r5 the lanes, then the
        // gradients and the sign word; r6, r7 scratch, the column and the
        // window sum; r8 the exit status (1 = slow).
        // SAFETY: with `p = base + o + 4 − 16` for the group `o` before the
        // next one (see `Flat`: `p < end` checked above, both are `base + 4`
        // modulo 16), the flat loop reads the words at q + {0, 2, .., 14}
        // for q = p + 16, p + 32, .., at most `end` = `base + last + 4`,
        // i.e. bytes 4 .. 22 of groups up to `last`. At a flagged group o (p = base + o + 4) the
        // word tests read p + H − 1 .. p + H + 7 and the points p + lane + H
        // − 4 .. + 11 (lane <= 3, H <= 12), all within I(o..o+26), which
        // `row` holds (`last + 26 <= row.len()`). It writes `sc` (8 words,
        // its own array) and the points into `sink.buf` from its first free
        // slot `out0`: before a flagged group it checks `out <= room`, so the
        // group's at most 16 points (one per column) fit in `sink.buf`
        // (`room` = its end minus 16 slots, or 0 if it has fewer); a point is one `STRD` of bytes 0..8 (`u_fx`, `contrast`,
        // `sides`) at `out`, a slot, hence 4-byte aligned as `STRD` needs,
        // and one `STRB` of the polarity (0 or 1) at its offset (`layout`,
        // checked at compile time), then `out` advances by one slot. Unaligned word and halfword accesses are
        // allowed on the Cortex-M4 for normal memory. No stack; it sets the
        // condition and GE flags (not `preserves_flags`), and the `SEL`s
        // read the GE flags of the `USUB8` before them (`UQSUB8`/`UQADD8` do
        // not change them). Both `SDIV` divisors are non-zero (see
        // `point_m4`: `2·den > ac >= 1`, and `al − 2ac + ar < 0` at a local
        // maximum, which `maxima4x` established), so neither traps even
        // with `CCR.DIV_0_TRP` set.
        unsafe {
            core::arch::asm!(
                "ldr {r0}, [{s}, #16]",
                "ldr {r1}, [{s}, #20]",
                "mov {r8}, #0",
                "b 9f",
                "1:",
                "ldr {r6}, [{p}, #16]!",
                "ldr {r7}, [{p}, #2]",
                "uqsub8 {r2}, {r7}, {r6}",
                "uqsub8 {r6}, {r6}, {r7}",
                "orr {r6}, {r6}, {r2}",
                "uqsub8 {r2}, {r6}, {r1}",
                "ldr {r6}, [{p}, #4]",
                "ldr {r7}, [{p}, #6]",
                "uqsub8 {r3}, {r7}, {r6}",
                "uqsub8 {r6}, {r6}, {r7}",
                "orr {r6}, {r6}, {r3}",
                "uqsub8 {r3}, {r6}, {r1}",
                "ldr {r6}, [{p}, #8]",
                "ldr {r7}, [{p}, #10]",
                "uqsub8 {r4}, {r7}, {r6}",
                "uqsub8 {r6}, {r6}, {r7}",
                "orr {r6}, {r6}, {r4}",
                "uqsub8 {r4}, {r6}, {r1}",
                "ldr {r6}, [{p}, #12]",
                "ldr {r7}, [{p}, #14]",
                "uqsub8 {r5}, {r7}, {r6}",
                "uqsub8 {r6}, {r6}, {r7}",
                "orr {r6}, {r6}, {r5}",
                "uqsub8 {r5}, {r6}, {r1}",
                "orr {r6}, {r2}, {r3}",
                "orr {r7}, {r4}, {r5}",
                "orrs {r6}, {r6}, {r7}",
                "bne 2f",
                "9:",
                "cmp {p}, {r0}",
                "blo 1b",
                "b 8f",
                "2:",
                "str {r2}, [{s}, #0]",
                "str {r3}, [{s}, #4]",
                "str {r4}, [{s}, #8]",
                "str {r5}, [{s}, #12]",
                "ldr {r6}, [{s}, #28]",
                "cmp {out}, {r6}",
                "bhi 7f",
                word_m4!(0, 3),
                word_m4!(4, 4),
                word_m4!(8, 5),
                word_m4!(12, 6),
                "ldr {r0}, [{s}, #16]",
                "ldr {r1}, [{s}, #20]",
                "b 9b",
                "7:",
                "mov {r8}, #1",
                "8:",

                p = inout(reg) self.p,
                s = in(reg) sc.as_mut_ptr(),
                out = inout(reg) out,
                r0 = out(reg) _,
                r1 = out(reg) _,
                r2 = out(reg) _,
                r3 = out(reg) _,
                r4 = out(reg) _,
                r5 = out(reg) _,
                r6 = out(reg) _,
                r7 = out(reg) _,
                r8 = out(reg) slow,
                po = const layout::POLARITY,
                size = const layout::SIZE,
                options(nostack)
            );
        }
        sink.len += (out as usize).wrapping_sub(out0 as usize) / layout::SIZE;
        if slow == 0 {
            return None;
        }
        let o = self.p.wrapping_sub(base + 4).min(self.last);
        Some((o, [sc[0], sc[1], sc[2], sc[3]]))
    }
}

/// Byte offsets and size of [`EdgePoint`] for the assembly's stores
/// (checked below: `polarity` is one byte, `Rising` = 0, `Falling` = 1).
#[cfg(glance_m4)]
mod layout {
    use super::{EdgePoint, Polarity};
    use core::mem::{offset_of, size_of};
    pub const U_FX: usize = offset_of!(EdgePoint, u_fx);
    pub const CONTRAST: usize = offset_of!(EdgePoint, contrast);
    pub const SIDES: usize = offset_of!(EdgePoint, sides);
    pub const POLARITY: usize = offset_of!(EdgePoint, polarity);
    pub const SIZE: usize = size_of::<EdgePoint>();
    #[allow(unsafe_code)]
    const _: () = {
        // SAFETY: `transmute` checks at compile time that `Polarity` is one
        // byte; every byte is a valid `u8`.
        let (r, f) = unsafe {
            (
                core::mem::transmute::<Polarity, u8>(Polarity::Rising),
                core::mem::transmute::<Polarity, u8>(Polarity::Falling),
            )
        };
        assert!(r == 0 && f == 1);
        // `STRD` of u_fx and contrast | sides << 16 (`EdgePoint` is
        // `repr(C)`, 4-byte aligned).
        assert!(U_FX == 0 && CONTRAST == 4 && SIDES == 6);
        assert!(core::mem::align_of::<EdgePoint>() == 4);
        assert!(U_FX + 4 <= SIZE && CONTRAST + 2 <= SIZE && SIDES + 2 <= SIZE);
        assert!(POLARITY < SIZE && SIZE < 256);
    };
}

/// The edge point at interior column `u` (`5 <= u <= len−6`), which
/// [`maxima4`] found, with `w[k..k+11]` = `I(u−5..=u+5)` (`k + 11 <=
/// N`): exactly [`interior_edge`](super::interior_edge)'s point.
///
/// The gradients `g(u−2..=u+2)` as signed halfword pairs from three word
/// loads: `g1 = [g(u−2), g(u)]`, `g2 = [g(u−1), g(u+1)]`, `g3 = [g(u),
/// g(u+2)]` (`SSUB16` of the even and odd bytes). The polarity is a
/// halfword pair `ones = ±[1, 1]`, so `SMUAD`/`SMLAD`/`SMUSD`/`SMULTB`
/// with it give the signed sums and values; the centroid window `[s0, s1,
/// s2, s3]` is `a = [s0, s2]`, `b = [s1, s3]` = `(g2, g3)` (`p = u`) or
/// `(g1, g2)` (`p = u − 1`). The rounded floor division `floor((2·num +
/// den) / (2·den))` is one `SDIV` of the numerator offset by `128·2·den`,
/// which makes it non-negative wherever the clamp does not apply. The
/// side means are `USADA8` (against zero, plus 2) of the words `I(u−5..u−2)` and
/// `I(u+2..u+5)`.
#[inline(always)]
pub(super) fn point<const N: usize>(w: &[u8; N], k: usize, u: usize) -> EdgePoint {
    point_sides(w, k, u, word_at(w, k), word_at(w, k + 7))
}

/// [`point`] on the Cortex-M4F: the same arithmetic as one block of inline
/// assembly (the portable [`point`] is its twin, tested against the
/// reference on hosts; on the board the benchmark's self-check and the
/// QEMU tests compare this one with `EdgeScanner`), about 45 instructions
/// with no spill. `w[k..k+11]` = `I(u−5..=u+5)`.
#[cfg(glance_m4)]
#[inline(always)]
#[allow(unsafe_code)]
fn point_m4<const N: usize>(w: &[u8; N], k: usize, u: usize) -> EdgePoint {
    let Some(b) = w.get(k..).and_then(|s| s.first_chunk::<11>()) else {
        return point(w, k, u);
    };
    // `acs` = ac | sides << 16 (the two halfwords stored next to each other
    // where the layout allows it).
    let (u_fx, sign, acs): (i32, u32, u32);
    // SAFETY: reads the words at p + {0, 2, 4, 6, 7} with `p` = `b`'s
    // address, i.e. bytes 0..11 of `b` (11 bytes, borrowed for the whole
    // block); unaligned word loads are allowed on the Cortex-M4 for normal
    // memory. Registers only otherwise, no stack; it sets the condition and
    // GE flags (not `preserves_flags`). Both `SDIV` divisors are non-zero:
    // `2·den > ac >= 1` on the centroid paths, and the parabola's `al − 2ac
    // + ar < 0` because `u` is a local maximum (`ac > al`, `ac >= ar`, which
    // [`maxima4`] established), so neither traps even with
    // `CCR.DIV_0_TRP` set. Every output is an early-clobber register.
    unsafe {
        core::arch::asm!(
            // g1 = [g(u−2), g(u)], g2 = [g(u−1), g(u+1)]; wb = the even
            // bytes [I(u−1), I(u+1)].
            "ldr {wa}, [{p}, #2]",
            "ldr {wb}, [{p}, #4]",
            "uxtb16 {t}, {wb}, ror #8",
            "uxtb16 {wb}, {wb}",
            "uxtb16 {g2}, {wa}, ror #8",
            "ssub16 {g2}, {t}, {g2}",
            "uxtb16 {wa}, {wa}",
            "ssub16 {g1}, {wb}, {wa}",
            // one = ±[1, 1] (the sign of g(u)); ac = |g(u)|; x = al − ar.
            "mov {one}, #0x10001",
            "orr {one}, {one}, {g1}, asr #31",
            "smultb {ac}, {g1}, {one}",
            "smusd {x}, {g2}, {one}",
            "cmp {x}, #0",
            "bmi 2f",
            // p = u − 1: window a = g1, b = g2.
            "smuad {t}, {g1}, {one}",
            "smlad {t}, {g2}, {one}, {t}",
            "cmp {ac}, {t}, lsl #1",
            "bge 4f",
            centroid_clamp_m4!("{x}", "{t}", "{wa}", "{g2}", "{g1}", "{one}"),
            "add {x}, {x}, {u}, lsl #8",
            "sub {x}, {x}, #384",
            "b 5f",
            // p = u: window a = g2, b = g3 = [g(u), g(u+2)] (into wb).
            "2:",
            "ldr {wa}, [{p}, #6]",
            "uxtb16 {wa}, {wa}",
            "ssub16 {wb}, {wa}, {wb}",
            "smuad {t}, {g2}, {one}",
            "smlad {t}, {wb}, {one}, {t}",
            "cmp {ac}, {t}, lsl #1",
            "bge 4f",
            centroid_clamp_m4!("{x}", "{t}", "{wa}", "{wb}", "{g2}", "{one}"),
            "add {x}, {x}, {u}, lsl #8",
            "sub {x}, {x}, #128",
            "b 5f",
            // Degenerate window: the parabola, (al − ar)·128 / (al + ar −
            // 2ac) clamped to ±128.
            "4:",
            parabola_clamp_m4!("{x}", "{t}", "{g2}", "{ac}", "{one}"),
            "add {x}, {x}, {u}, lsl #8",
            // Side means (sum + 2) / 4 of I(u−5..=u−2) and I(u+2..=u+5).
            "5:",
            side_means_m4!("{wa}", "{wb}", "{g1}", "{g2}", "{ac}", "0"),
            p = in(reg) b.as_ptr(),
            u = in(reg) u,
            wa = out(reg) acs,
            wb = out(reg) _,
            t = out(reg) _,
            g1 = out(reg) _,
            g2 = out(reg) _,
            one = out(reg) sign,
            ac = out(reg) _,
            x = out(reg) u_fx,
            options(pure, readonly, nostack)
        );
    }
    EdgePoint {
        u_fx,
        contrast: acs as u16,
        sides: ((acs >> 16) as u16).to_le_bytes(),
        polarity: if sign >> 31 != 0 {
            Polarity::Falling
        } else {
            Polarity::Rising
        },
    }
}

/// [`point`] with the side words given: `left` = `I(u−5..=u−2)` and
/// `right` = `I(u+2..=u+5)` as little-endian words (the row ends take
/// them from a buffer with the row's end pixel repeated, see
/// [`left_end`]).
#[inline(always)]
fn point_sides<const N: usize>(
    w: &[u8; N],
    k: usize,
    u: usize,
    left: u32,
    right: u32,
) -> EdgePoint {
    const EVEN: u32 = 0x00ff_00ff;
    let wa = word_at(w, k + 2); // I(u−3..=u)
    let wb = word_at(w, k + 4); // I(u−1..=u+2)
    let eb = wb & EVEN;
    let g1 = ssub16(eb, wa & EVEN);
    let g2 = ssub16((wb >> 8) & EVEN, (wa >> 8) & EVEN);
    // ±1 in both halfwords: the sign of g(u), the high half of g1.
    let ones = ((g1 as i32 >> 31) as u32) | 0x0001_0001;
    // |g(u)| (1..=255: u is an edge point).
    let ac = smultb(g1, ones) as u16;
    // sign·(g(u−1) − g(u+1)) = al − ar; below 0: the right one is larger.
    let lr = smusd(g2, ones);
    let (a, b, p) = if lr < 0 {
        (g2, ssub16(word_at(w, k + 6) & EVEN, eb), u)
    } else {
        (g1, g2, u - 1)
    };
    let den = smlad(b, ones, smuad(a, ones));
    let d = 2 * den;
    let u_fx = if d > i32::from(ac) {
        // x + 256·den with x = 2·num + den, num = (s2 − s0 + 2·s3)·256;
        // d > ac >= 0, so the division neither traps nor overflows.
        let x = 257 * den + (smultb(b, ones) << 10) - (smusd(a, ones) << 9);
        let q = x.checked_div(d).unwrap_or(0).clamp(0, 2 * SUBPIXEL);
        p as i32 * SUBPIXEL + q - SUBPIXEL / 2
    } else {
        // Degenerate window: the parabola through al, ac, ar (al + ar =
        // smuad(g2, ones), al − ar = lr).
        let den = smuad(g2, ones) - 2 * i32::from(ac);
        let q = (lr * (SUBPIXEL / 2)).checked_div(den).unwrap_or(0);
        u as i32 * SUBPIXEL + q.clamp(-SUBPIXEL / 2, SUBPIXEL / 2)
    };
    // Rounded means (sum + 2) / 4, at most 255.
    let side = |x: u32| usada8(x, 0, 2) >> 2;
    let sides = (side(left) | side(right) << 8) as u16;
    EdgePoint {
        u_fx,
        contrast: ac,
        sides: sides.to_le_bytes(),
        polarity: if g1 >> 31 != 0 {
            Polarity::Falling
        } else {
            Polarity::Rising
        },
    }
}

/// Where [`scan_row`] stores: the caller's buffer, how many points it
/// holds (`len <= buf.len()`) and how many did not fit.
struct Sink<'a> {
    buf: &'a mut [EdgePoint],
    len: usize,
    dropped: u32,
    /// The address of the last slot from which 16 points still fit in
    /// `buf` (0 if it has fewer than 16 slots), for `Flat::run_m4`.
    #[cfg(glance_m4)]
    room: usize,
}

impl<'a> Sink<'a> {
    fn new(buf: &'a mut [EdgePoint]) -> Self {
        Sink {
            #[cfg(glance_m4)]
            room: (buf.as_ptr() as usize)
                .wrapping_add(core::mem::size_of_val(buf))
                .saturating_sub(GROUP * core::mem::size_of::<EdgePoint>()),
            buf,
            len: 0,
            dropped: 0,
        }
    }

    #[inline(always)]
    fn push(&mut self, e: EdgePoint) {
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = e;
                self.len += 1;
            }
            None => self.dropped = self.dropped.saturating_add(1),
        }
    }

    #[inline(always)]
    fn push_some(&mut self, e: Option<EdgePoint>) {
        if let Some(e) = e {
            self.push(e);
        }
    }
}

/// Lowest non-zero byte lane of `m` (`m != 0`), and `m` without it.
#[inline(always)]
fn next_lane(m: u32) -> (usize, u32) {
    let tz = m.trailing_zeros();
    ((tz / 8) as usize, m & !(0xff << (tz & 24)))
}

/// The edge points among the four columns `c..c+4`, `c = u + H` (`H` a
/// multiple of 4 below [`GROUP`]), of the group at `u` whose bytes are
/// `w` = `I(u−5..u+5+GROUP)`.
#[inline(always)]
fn word<const H: usize>(w: &[u8; GROUP_BYTES], u: usize, x: u32, tm: u32, sink: &mut Sink) {
    // Words at I(c−2..), I(c−1..), I(c..), I(c+1..), I(c+2..).
    let mut m = maxima4x(
        word_at(w, H + 3),
        word_at(w, H + 4),
        word_at(w, H + 5),
        word_at(w, H + 6),
        word_at(w, H + 7),
        x,
        tm,
    );
    while m != 0 {
        // A non-zero byte per lane.
        let (lane, rest) = next_lane(m);
        m = rest;
        // `% GROUP`: lets the compiler see k + 11 <= GROUP_BYTES (no
        // bounds checks).
        let k = (H + lane) % GROUP;
        #[cfg(glance_m4)]
        sink.push(point_m4(w, k, u + k));
        #[cfg(not(glance_m4))]
        sink.push(point(w, k, u + k));
    }
}

/// What the flagged groups need: the row, `T_g − 1` per lane and the sink.
struct Ctx<'r, 'o> {
    row: &'r [u8],
    tm: u32,
    sink: Sink<'o>,
}

/// The edge points of the group at byte offset `o` (columns `o + 5 ..
/// o + 5 + GROUP`, bytes `I(o..o+GROUP_BYTES)`) whose words' threshold
/// lanes are `x`.
#[inline(always)]
fn group(ctx: &mut Ctx, o: usize, x: Lanes) {
    let Some(w) = ctx
        .row
        .get(o..)
        .and_then(|s| s.first_chunk::<GROUP_BYTES>())
    else {
        return;
    };
    let u = o + 5;
    if x[0] != 0 {
        word::<0>(w, u, x[0], ctx.tm, &mut ctx.sink);
    }
    if x[1] != 0 {
        word::<4>(w, u, x[1], ctx.tm, &mut ctx.sink);
    }
    if x[2] != 0 {
        word::<8>(w, u, x[2], ctx.tm, &mut ctx.sink);
    }
    if x[3] != 0 {
        word::<12>(w, u, x[3], ctx.tm, &mut ctx.sink);
    }
}

/// Shortest row whose columns 1..=4 [`left_end`] takes.
const LEFT_MIN: usize = 12;

/// Bytes of [`right_end`]'s buffer: `V(n−28..n+4)`.
const RIGHT_BYTES: usize = 32;

/// Four bytes of `w` from `i` as a little-endian word, 0 past its end (no
/// panic; the callers stay inside).
#[inline(always)]
fn word_get<const N: usize>(w: &[u8; N], i: usize) -> u32 {
    w.get(i..)
        .and_then(|s| s.first_chunk::<4>())
        .map_or(0, |b| u32::from_le_bytes(*b))
}

/// Little-endian words as bytes.
#[inline(always)]
fn bytes_of<const W: usize, const N: usize>(words: [u32; W]) -> [u8; N] {
    let mut b = [0u8; N];
    for (c, x) in b.chunks_exact_mut(4).zip(words) {
        c.copy_from_slice(&x.to_le_bytes());
    }
    b
}

/// The edge points among columns 1..=4 of a row of at least [`LEFT_MIN`]
/// pixels (`false`, nothing pushed, for a shorter one), from the row's
/// *virtual* bytes: `V(k) = I(k)` inside the row, and before it the first
/// two pixels in turn, `V(−j) = I(j mod 2)`. Then every gradient `V(k+1)
/// − V(k−1)` at a column `k <= 0` is 0, which is what
/// [`EdgeScanner`](super::EdgeScanner) takes outside columns `1..=n−2`, so
/// [`maxima4`] and [`point`] (local-maximum test and centroid window)
/// apply unchanged to `V(−4..12)`. The left side means clamp the columns
/// to the row instead (`I(0)` repeated), which is a second buffer
/// `R(−4..4)`. [`right_end`] does the same at the other end.
#[inline(always)]
fn left_end(row: &[u8], tp: u32, sink: &mut Sink) -> bool {
    let Some(r) = row.first_chunk::<LEFT_MIN>() else {
        return false;
    };
    let w0 = word_at(r, 0);
    // V(−4..0) = I(0), I(1), I(0), I(1); R(−4..0) = I(0) four times.
    let vb: [u8; 16] = bytes_of([
        (w0 & 0xffff) * 0x0001_0001,
        w0,
        word_at(r, 4),
        word_at(r, 8),
    ]);
    let rb: [u8; 8] = bytes_of([(w0 & 0xff) * 0x0101_0101, w0]);
    // Column c = 1 is V index 5: the words V(c−2..), .., V(c+2..).
    let mut m = maxima4(
        word_at(&vb, 3),
        word_at(&vb, 4),
        word_at(&vb, 5),
        word_at(&vb, 6),
        word_at(&vb, 7),
        tp,
    );
    while m != 0 {
        let lane = (m.trailing_zeros() / 8) as usize % 4;
        m &= m - 1;
        // Column u = 1 + lane, its bytes V(u−5..=u+5) at vb[lane..].
        sink.push(point_sides(
            &vb,
            lane,
            1 + lane,
            word_at(&rb, lane),
            word_at(&vb, lane + 7),
        ));
    }
    true
}

/// The edge points among the last columns `c0..=n−2` of a row of `n >=
/// RIGHT_BYTES − 4` pixels (`c0 >= n − 20`; `false`, nothing pushed,
/// otherwise), four columns per step, from the virtual bytes `V(n−28..n+4)`
/// with, after the row, its last two pixels in turn (`V(n−1+j) =
/// I(n−1−(j mod 2))`, so every gradient at a column `>= n−1` is 0; see
/// [`left_end`]) and the right side means from `R(n−4..n+4)` (`I(n−1)`
/// repeated) where they reach past the row.
#[inline(always)]
fn right_end(row: &[u8], c0: usize, tm: u32, tp: u32, sink: &mut Sink) -> bool {
    let n = row.len();
    let Some(r) = n
        .checked_sub(RIGHT_BYTES - 4)
        .and_then(|s| row.get(s..))
        .and_then(|s| s.first_chunk::<{ RIGHT_BYTES - 4 }>())
    else {
        return false;
    };
    if c0 + 20 < n {
        return false;
    }
    let at = |i: usize| word_at(r, i);
    let last = at(24); // I(n−4..n)
                       // V(n..n+4) = I(n−2), I(n−1), I(n−2), I(n−1); R(n..n+4) = I(n−1) ×4.
    let vb: [u8; RIGHT_BYTES] = bytes_of([
        at(0),
        at(4),
        at(8),
        at(12),
        at(16),
        at(20),
        last,
        (last >> 16) * 0x0001_0001,
    ]);
    let rb: [u8; 8] = bytes_of([last, (last >> 24) * 0x0101_0101]);
    let vw = |i: usize| word_get(&vb, i);
    let mut c = c0;
    while c + 1 < n {
        // V index of column c (8..=26).
        let i = c + RIGHT_BYTES - 4 - n;
        if lanes_over(vw(i - 1), vw(i + 1), tm) != 0 {
            let mut m = maxima4(vw(i - 2), vw(i - 1), vw(i), vw(i + 1), vw(i + 2), tp);
            while m != 0 {
                let lane = (m.trailing_zeros() / 8) as usize;
                m &= m - 1;
                // Column u <= n − 2 (the virtual gradients after it are 0),
                // its bytes V(u−5..=u+5) at vb[k..], k <= 21.
                let u = c + lane;
                let k = (i + lane - 5).min(RIGHT_BYTES - 11);
                let right = match (u + 6).checked_sub(n) {
                    // R(u+2..=u+5) at rb[j..], j <= 4.
                    Some(j) => word_get(&rb, j),
                    None => word_at(&vb, k + 7),
                };
                sink.push(point_sides(&vb, k, u, word_at(&vb, k), right));
            }
        }
        c += 4;
    }
    true
}

/// [`edge_at`](super::edge_at) for the columns near the row's ends, this
/// scan's own copy (the reference scanner's stays generic; this one is
/// specialised by the compiler to the board's row length).
#[inline(never)]
fn border(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_with(row, u, subpixel_body)
}

/// [`edge_at_fast_with`](super::edge_at_fast_with) with [`border`]: the edge point
/// at column `u` (`|g(u)| >= T_g`) if it is a local maximum.
#[inline(always)]
fn edge_near_end(row: &[u8], u: usize) -> Option<EdgePoint> {
    edge_at_fast_with(row, u, border)
}

/// [`scan_row`](super::scan_row) on the Cortex-M4F.
pub(super) fn scan_row(row: &[u8], t_g: u8, out: &mut [EdgePoint]) -> (usize, u32) {
    let n = row.len();
    let mut sink = Sink::new(out);
    let t1 = t_g.max(1) - 1;
    let tm = u32::from(t1) * 0x0101_0101;
    let tp = tm + 0x0101_0101; // T_g per lane (<= 255)
                               // The lanes of the word test of columns c..c+4 from I(c−1..c+5).
    let test = |c: usize| {
        c.checked_sub(1)
            .and_then(|s| row.get(s..))
            .and_then(|s| s.first_chunk::<6>())
            .map(|v| lanes_over(word_at(v, 0), word_at(v, 2), tm))
    };
    let Some(mut x) = test(1) else {
        // Fewer than six pixels: one column at a time.
        let (t, span) = (i32::from(t1) + 1, 2 * u32::from(t1));
        for u in 1..n.saturating_sub(1) {
            if let (Some(&a), Some(&b)) = (row.get(u - 1), row.get(u + 1)) {
                if super::passes(a, b, t, span) {
                    sink.push_some(border(row, u));
                }
            }
        }
        return (sink.len, sink.dropped);
    };
    // Columns 1..=4 (not interior).
    if x != 0 && !left_end(row, tp, &mut sink) {
        while x != 0 {
            let (lane, rest) = next_lane(x);
            x = rest;
            sink.push_some(border(row, 1 + lane));
        }
    }
    // Interior columns sixteen per step (the group at byte offset o:
    // columns o + 5 ..): the flat runs and the flagged groups in
    // `Flat::run_m4` (hosts: `Flat::next` and `group`).
    let mut ctx = Ctx { row, tm, sink };
    let mut u = 5;
    if let Some(mut flat) = Flat::new(row) {
        #[cfg(glance_m4)]
        while let Some((o, x)) = flat.run_m4(tm, &mut ctx.sink) {
            group(&mut ctx, o, x);
        }
        #[cfg(not(glance_m4))]
        while let Some((o, x)) = flat.next(tm) {
            group(&mut ctx, o, x);
        }
        u = flat.last + 5 + GROUP;
    }
    let mut sink = ctx.sink;
    if right_end(row, u, tm, tp, &mut sink) {
        return (sink.len, sink.dropped);
    }
    // Shorter rows: the last columns four per step, then the last word (columns
    // n−5..=n−2) for those of them not yet examined.
    while let Some(mut x) = test(u) {
        while x != 0 {
            let (lane, rest) = next_lane(x);
            x = rest;
            sink.push_some(edge_near_end(row, u + lane));
        }
        u += 4;
    }
    if u + 1 < n {
        // n >= 6 and u >= n − 4 here, so 1 <= c < u.
        let c = n - 5;
        if let Some(x) = test(c) {
            let mut x = x & (u32::MAX << (8 * (u - c).min(3)));
            while x != 0 {
                let (lane, rest) = next_lane(x);
                x = rest;
                sink.push_some(edge_near_end(row, c + lane));
            }
        }
    }
    (sink.len, sink.dropped)
}

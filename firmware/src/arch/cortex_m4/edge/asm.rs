//! The Cortex-M4F edge scan's assembly: the flat-run loop with the
//! flagged groups' points (`Flat::run_m4`) and one point's sub-pixel
//! centroid and side means ([`point_m4`]), with the templates they share.

use super::{point, Flat, Lanes, Sink};
use crate::edge::{EdgePoint, Polarity};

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
    pub(super) fn run_m4(&mut self, tm: u32, sink: &mut Sink) -> Option<(usize, Lanes)> {
        if self.p >= self.end {
            return None;
        }
        // The first free slot (`len <= buf.len()`).
        let out0 = sink.buf.as_mut_ptr().wrapping_add(sink.len);
        let base = self.row.as_ptr() as usize;
        // kfx = 896 − 256·base (wrapping): u_fx = 256·(q + 5 − base) +
        // centroid − 384 for the point whose bytes start at q = address of
        // I(u−5).
        let mut sc = Scratch {
            lanes: [0; 4],
            end: self.end as u32,
            tm,
            kfx: 896u32.wrapping_sub((base as u32).wrapping_mul(256)),
            room: sink.room as u32,
        };
        let mut out = out0;
        let slow: u32;
        // Layout of the block: the flat loop (label 1, bound check at 9);
        // at a flagged group (2) the lanes go to sc.lanes and the capacity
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
        // its own `Scratch`) and the points into `sink.buf` from its first free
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
                s = in(reg) core::ptr::from_mut(&mut sc),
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
        Some((o, sc.lanes))
    }
}

/// The scratch words of `Flat::run_m4`'s block, at the byte offsets its
/// assembly loads and stores (`[{s}, #N]`, checked below): the flagged
/// group's four threshold lanes (0, 4, 8, 12; word `H` of a group at
/// `#H`), the flat loop's bound (16), `T_g − 1` per lane (20), the column
/// constant `kfx` (24) and the last slot with room for a group's points
/// (28).
#[repr(C)]
struct Scratch {
    lanes: Lanes,
    end: u32,
    tm: u32,
    kfx: u32,
    room: u32,
}

const _: () = {
    use core::mem::{offset_of, size_of};
    assert!(offset_of!(Scratch, lanes) == 0 && size_of::<Lanes>() == 16);
    assert!(offset_of!(Scratch, end) == 16 && offset_of!(Scratch, tm) == 20);
    assert!(offset_of!(Scratch, kfx) == 24 && offset_of!(Scratch, room) == 28);
    assert!(size_of::<Scratch>() == 32);
};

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

/// [`point`] on the Cortex-M4F: the same arithmetic as one block of inline
/// assembly (the portable [`point`] is its twin, tested against the
/// reference on hosts; on the board the benchmark's self-check and the
/// QEMU tests compare this one with `EdgeScanner`), about 45 instructions
/// with no spill. `w[k..k+11]` = `I(u−5..=u+5)`.
#[cfg(glance_m4)]
#[inline(always)]
#[allow(unsafe_code)]
pub(super) fn point_m4<const N: usize>(w: &[u8; N], k: usize, u: usize) -> EdgePoint {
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

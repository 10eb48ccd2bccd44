//! [`walk_m4`]: the Cortex-M4 linker's row walk as one block of inline
//! assembly, and the templates of its repeated parts.

use super::{finish_long, Walk};
use crate::arch::cortex_m4::thumb_imm;
use crate::edge::EdgePoint;

/// `walk_m4`'s carry run as assembly lines, for its two copies (before a
/// point's window and after the row's last point): label `$append` appends
/// the entry in `r8`, `r9` at `q` and moves on; label `$test` takes the
/// next entry while it is left of `lo` (`r12`; `$mid` once it is known to
/// be, with the entry in `r8`, `r9`), going to `$done` at the
/// window (or the list's end: the sentinel's key is above every `lo`), to
/// `$finish` for a chain to finish, to `$exit` for one `carry_one` must
/// take (a slot out of range, a full list). An entry whose new key is
/// below `last` is inserted in order (labels 55 to 57, with three words
/// pushed on the stack). It keeps `r11` (the point's column) and uses
/// `r1`, `r8`, `r9`.
#[cfg(glance_m4)]
macro_rules! carry_run_asm {
    ($append:literal, $test:literal, $done:literal, $finish:literal, $exit:literal, $mid:literal) => {
        concat!(
            $append,
            ":\n",
            "strd r8, r9, [r2], #8\n",
            "mov r3, r8\n",
            "adds r0, r0, #8\n",
            $test,
            ":\n",
            "ldrd r8, r9, [r0]\n",
            "cmp r8, r12\n",
            "bge ",
            $done,
            "\n",
            $mid,
            ":\n",
            "cmp r9, r5\n",
            "blo ",
            $finish,
            "\n",
            "ubfx r1, r9, #0, #15\n",
            "cmp r1, #{n}\n",
            "bhs ",
            $exit,
            "\n",
            "ldr r8, [r4, r1, lsl #2]\n",
            "cmp r8, r3\n",
            "blt 55f\n",
            "ldr r1, [lr, #24]\n",
            "cmp r2, r1\n",
            "blo ",
            $append,
            "b\n",
            "b ",
            $exit,
            "\n",
            // The new key is below `last`: the stable insertion moves the
            // entries with a larger key up by one (from `q` down to `qb`),
            // as `insert_sorted!` does; `last` stays.
            "55:\n",
            "ldr r1, [lr, #24]\n",
            "cmp r2, r1\n",
            "bhs ",
            $exit,
            "\n",
            "push {{r3, r5, r12}}\n",
            "ldr r12, [lr, #80]\n",
            "mov r1, r2\n",
            "56:\n",
            "cmp r1, r12\n",
            "bls 57f\n",
            "ldrd r3, r5, [r1, #-8]\n",
            "cmp r3, r8\n",
            "ble 57f\n",
            "strd r3, r5, [r1]\n",
            "subs r1, r1, #8\n",
            "b 56b\n",
            "57:\n",
            "strd r8, r9, [r1]\n",
            "pop {{r3, r5, r12}}\n",
            "adds r2, r2, #8\n",
            "adds r0, r0, #8\n",
            "b ",
            $test,
            "b\n",
        )
    };
}

/// `walk_m4`'s finish of a short chain (`r9` = its entry's `idx`; uses
/// `r1`, `r8`, `r9`) as
/// assembly lines, for its two carry runs: at label `$label`, the chain
/// (slot in range, `n < n_min`, room on the free stack; else to label
/// `13` for `carry_one`) is counted as finished and short, its slot
/// pushed on the free stack, and the walk goes on at `$back`.
#[cfg(glance_m4)]
macro_rules! short_finish_asm {
    ($label:literal, $back:literal) => {
        concat!(
            $label,
            ":\n",
            "ubfx r1, r9, #0, #15\n",
            "cmp r1, #{n}\n",
            "bhs 13b\n",
            "ldr r8, [lr, #40]\n",
            "add r8, r8, r1, lsl #6\n",
            "ldr r8, [r8, #32]\n",
            "ldr r9, [lr, #76]\n",
            "cmp r8, r9\n",
            "bhs 58f\n",
            "ldr r8, [lr, #68]\n",
            "ldr r9, [r8]\n",
            "cmp r9, #{n}\n",
            "bhs 13b\n",
            "ldr r8, [lr, #64]\n",
            "strh r1, [r8, r9, lsl #1]\n",
            "adds r9, r9, #1\n",
            "ldr r8, [lr, #68]\n",
            "str r9, [r8]\n",
            "ldr r8, [lr, #56]\n",
            "ldr r9, [r8]\n",
            "adds r9, r9, #1\n",
            "it cs\n",
            "mvncs r9, #0\n",
            "str r9, [r8]\n",
            "ldr r8, [lr, #60]\n",
            "ldr r9, [r8]\n",
            "adds r9, r9, #1\n",
            "it cs\n",
            "mvncs r9, #0\n",
            "str r9, [r8]\n",
            "adds r0, r0, #8\n",
            "b ",
            $back,
            "\n",
            // A long chain (slot r1): `finish_long(ctx, slot)`, with `p`,
            // `q`, `last` kept in `w` and `r12`, `lr` on the stack (the
            // callee keeps r4, r5, r8..r11).
            "58:\n",
            "str r0, [lr, #88]\n",
            "strd r2, r3, [lr, #8]\n",
            "push {{r12, lr}}\n",
            "ldr r0, [lr, #84]\n",
            "bl {finish}\n",
            "pop {{r12, lr}}\n",
            "ldr r0, [lr, #88]\n",
            "ldrd r2, r3, [lr, #8]\n",
            "adds r0, r0, #8\n",
            "b ",
            $back,
            "\n",
        )
    };
}

/// [`link_row_m4`]'s walk from the point `w.e` on, one block of assembly.
///
/// Per point at column `u`, the carry run (17 instructions per entry):
/// while the next entry `*p` has a key below `u − tol` (the sentinel at
/// `pe` ends it), its slot `s` is below `n`, and either its chain is to be
/// finished (`idx < thr`) and is short (`n < n_min`; 32 instructions: the
/// two counters and the free stack, as `Store::finish`), or `q < qe`:
/// finish it, or insert `(u_last[s], idx)` into the next row's list
/// (stable; an append at `q` if the new key is at least `last`, else
/// entries move up as in `insert_sorted!`). A chain to finish that is not
/// short is finished by a call of [`finish_long`] (`BL`, about 10
/// instructions around it). An entry left of the window for another
/// reason (a full free stack or list) returns 1 (for [`carry_one`]).
/// Then the window (15 instructions per entry in it): the nearest entry
/// from `p` on with key at most `u + tol` whose chain is free for the
/// point (`x = idx ^ e_cmp`, `e_cmp = v_tag | falling << 15`, has bit 15
/// set, the same polarity, and bits 16..32 not all clear, last row not
/// `v`), the first on ties. If there is one, its tag becomes `slot |
/// m4_tag(v, polarity)`, `u_last[slot] = u`, and the point is added to
/// chain `slot` as the portable `Chain::add` does (about 38 instructions,
/// `LDM`/`STM` of the sums); if `slot >= n` the entry's address is
/// returned instead. If there is none, a chain starts as `Store::alloc`
/// and `Chain::start` do (about 45 instructions) when a slot is free and
/// the entry `(u, slot | m4_tag(v, polarity))` can be appended to the
/// next row's list; else returns 0 (for `link_row_m4`). After the last
/// point the same carry run with `lo = i32::MAX`, then returns 2. `w.p`,
/// `w.q`, `w.last` and `w.e` follow.
#[cfg(glance_m4)]
#[allow(unsafe_code)]
#[inline(never)]
pub(super) fn walk_m4<const C: usize, const S: usize>(w: &mut Walk) -> usize {
    let res: usize;
    // SAFETY: `w` is `repr(C)` (the offsets checked above) and set up by
    // `link_row_m4` from its slices and `Store`'s fields just before the
    // block: `p .. pe` are entries of the row's list, `q .. qe` the free
    // part of the next row's array (different arrays, both moved only by
    // whole entries within them), `e .. e_end` the row's points,
    // `u_last`, `chains` and `free` arrays of `n` (= `C`) elements, the
    // other pointers single fields; the row's list has one more entry at
    // `pe`, the sentinel (`List`, `SENTINEL`), and `qb .. qe` is the whole
    // next row's array. The block reads entries of the row's list only up
    // to `pe` (a carry run and a window scan stop at the sentinel's key,
    // `i32::MAX`, or at `pe` if the window's end is `i32::MAX`), writes
    // `[q, q + 8)` only while `q < qe` (an insertion moves entries of
    // `qb .. q` up by one, reading `[c − 8, c)` only for `c > qb`), reads a
    // point (`u_fx`, `contrast`, `polarity`, `sides` at their
    // `offset_of!`) only while `e < e_end`, reads or writes `u_last[s]`,
    // chain `s` (64 bytes, `repr(C)`, offsets checked at `Chain`) and
    // `free[f]` only for `s < n`, `f < n`. It writes the entries it
    // appends, the tag of the entry it picks, the chains it adds to or
    // starts and their `u_last` elements, the two counters, `free`,
    // `free_len`, `fresh`, and `w.p`, `w.q`, `w.last`, `w.e`; nothing
    // else, but for its call of `finish_long` (AAPCS, stack aligned as at
    // the block's entry, r4..r11 kept by the callee), which writes what
    // `Store::finish` writes (the segments, counters and free stack, by
    // the same raw pointers: `w` holds `p`, `q`, `last` meanwhile). It
    // pushes three words on the stack (an insertion) or two (the call)
    // and pops them; it sets the condition flags (and GE, by `UQSUB16`).
    unsafe {
        core::arch::asm!(
            "ldr r0, [lr, #88]",
            "ldr r10, [lr, #48]",
            "b 10f",
            // The window from p on: r12 = hi, r5 = e_cmp, r4 = best
            // distance, r3 = best, r2 = the scan.
            // The scan stops at the first key above hi: at the sentinel at
            // the latest, unless hi = i32::MAX (then the scan at 22 bounds
            // it by the list's end, r1).
            "14:",
            "strd r2, r3, [lr, #8]",
            "59:",
            "ldr r12, [lr, #32]",
            "add r12, r11, r12",
            "ldrb r5, [r10, #{op}]",
            "ldr r5, [lr, r5, lsl #2]",
            "mvn r4, #0x80000000",
            "movs r3, #0",
            "mov r2, r0",
            "cmp r12, r4",
            "bne 16f",
            "ldr r1, [lr, #92]",
            "b 23f",
            "15:",
            "adds r2, r2, #8",
            "16:",
            "ldrd r8, r9, [r2]",
            "cmp r8, r12",
            "bgt 17f",
            "subs r8, r8, r11",
            "it mi",
            "rsbmi r8, r8, #0",
            "cmp r8, r4",
            "bge 15b",
            "eor r9, r9, r5",
            "lsrs r9, r9, #16",
            "itt hi",
            "movhi r3, r2",
            "movhi r4, r8",
            "b 15b",
            "17:",
            "cmp r3, #0",
            "beq 18f",
            // Add the point to the chain of entry r3: its slot r9.
            "ldr r9, [r3, #4]",
            "ubfx r9, r9, #0, #15",
            "cmp r9, #{n}",
            "bhs 19f",
            "eor r5, r5, #0x8000",
            "orr r5, r5, r9",
            "str r5, [r3, #4]",
            "ldr r8, [lr, #20]",
            "str r11, [r8, r9, lsl #2]",
            "ldr r8, [lr, #40]",
            "add r3, r8, r9, lsl #6",
            // r2 = du, r4 = dv (v − v_first, saturated), then the sums:
            // svv, su at 0 and suv, suu at 16 (four words each), n, sv,
            // sk, si at 32 (five words).
            "ldr r8, [r3, #52]",
            "sub r2, r11, r8",
            "ldrh r8, [r3, #56]",
            "ldr r9, [lr, #44]",
            "uqsub16 r4, r9, r8",
            "strh r9, [r3, #58]",
            "ldm r3!, {{r5, r8, r9, r11}}",
            "umlal r5, r8, r4, r4",
            "adds r9, r9, r2",
            "adc r11, r11, r2, asr #31",
            "stmdb r3, {{r5, r8, r9, r11}}",
            "ldm r3!, {{r5, r8, r9, r11}}",
            "smlal r5, r8, r2, r4",
            "smlal r9, r11, r2, r2",
            "stmdb r3, {{r5, r8, r9, r11}}",
            "ldm r3, {{r5, r8, r9, r11, r12}}",
            "adds r5, r5, #1",
            "add r8, r8, r4",
            // The point's contrast and sides, one word (checked below).
            "ldr r4, [r10, #{oc}]",
            "uxtah r9, r9, r4",
            "uxtab r11, r11, r4, ror #16",
            "add r12, r12, r4, lsr #24",
            "stm r3, {{r5, r8, r9, r11, r12}}",
            "add r10, r10, #{pe}",
            // Next point (after an add, without a branch).
            "10:",
            "ldr r8, [lr, #52]",
            "cmp r10, r8",
            "bhs 30f",
            "ldr r11, [r10, #{ou}]",
            "ldr r12, [lr, #32]",
            "sub r12, r11, r12",
            // No entry to carry: the window (q and last stay in `w`).
            "ldrd r8, r9, [r0]",
            "cmp r8, r12",
            "bge 59b",
            "ldrd r2, r3, [lr, #8]",
            "ldrd r5, r4, [lr, #16]",
            "b 60f",
            // The carry run to lo = r12.
            carry_run_asm!("11", "12", "14b", "20f", "13f", "60"),
            // An entry left of the window for `carry_one`.
            "13:",
            "strd r2, r3, [lr, #8]",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "movs r0, #1",
            "b 40f",
            // No chain: start one in slot r4 (the free stack's top, else
            // the first never used) if it can be appended to the next
            // row's list; else `link_row_m4` starts it.
            "18:",
            "ldrd r2, r3, [lr, #8]",
            "cmp r11, r3",
            "blt 28f",
            "ldr r8, [lr, #24]",
            "cmp r2, r8",
            "bhs 28f",
            "ldr r8, [lr, #68]",
            "ldr r9, [r8]",
            "subs r9, r9, #1",
            "blo 25f",
            "cmp r9, #{n}",
            "bhs 28f",
            "ldr r4, [lr, #64]",
            "ldrh r4, [r4, r9, lsl #1]",
            "cmp r4, #{n}",
            "bhs 28f",
            "str r9, [r8]",
            "b 26f",
            "25:",
            "ldr r8, [lr, #72]",
            "ldr r4, [r8]",
            "cmp r4, #{n}",
            "bhs 28f",
            "adds r9, r4, #1",
            "str r9, [r8]",
            "26:",
            "ldr r8, [lr, #40]",
            "add r8, r8, r4, lsl #6",
            "movs r9, #0",
            "movs r12, #0",
            "strd r9, r12, [r8]",
            "strd r9, r12, [r8, #8]",
            "strd r9, r12, [r8, #16]",
            "strd r9, r12, [r8, #24]",
            "movs r9, #1",
            "strd r9, r12, [r8, #32]",
            "ldrh r9, [r10, #{oc}]",
            "ldrb r12, [r10, #{os0}]",
            "strd r9, r12, [r8, #40]",
            "ldrb r9, [r10, #{os1}]",
            "strd r9, r11, [r8, #48]",
            // v_first = v_last = v, the polarity (and zero padding).
            "ldr r9, [lr, #44]",
            "orr r9, r9, r9, lsl #16",
            "ldrb r12, [r10, #{op}]",
            "strd r9, r12, [r8, #56]",
            "ldr r8, [lr, #20]",
            "str r11, [r8, r4, lsl #2]",
            "eor r5, r5, #0x8000",
            "orr r5, r5, r4",
            "strd r11, r5, [r2], #8",
            "strd r2, r11, [lr, #8]",
            "add r10, r10, #{pe}",
            "b 10b",
            "28:",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "movs r0, #0",
            "b 40f",
            // A chain to finish (r9 = its entry's idx): a short one here,
            // then back to the run at 12; else for `carry_one`.
            short_finish_asm!("20", "12b"),
            // A chain to finish (r9 = its entry's idx): a short one here,
            // then back to the run at 32; else for `carry_one`.
            short_finish_asm!("21", "32f"),
            // A slot out of range: the entry to `link_row_m4`.
            "19:",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "mov r0, r3",
            "b 40f",
            // The window scan of 15 with hi = i32::MAX, to the list's end.
            "22:",
            "adds r2, r2, #8",
            "23:",
            "cmp r2, r1",
            "bhs 17b",
            "ldrd r8, r9, [r2]",
            "cmp r8, r12",
            "bgt 17b",
            "subs r8, r8, r11",
            "it mi",
            "rsbmi r8, r8, #0",
            "cmp r8, r4",
            "bge 22b",
            "eor r9, r9, r5",
            "lsrs r9, r9, #16",
            "itt hi",
            "movhi r3, r2",
            "movhi r4, r8",
            "b 22b",
            // After the last point: the carry run to i32::MAX.
            "30:",
            "ldrd r2, r3, [lr, #8]",
            "ldrd r5, r4, [lr, #16]",
            "mvn r12, #0x80000000",
            "b 32f",
            carry_run_asm!("31", "32", "34f", "21b", "13b", "62"),
            "34:",
            "strd r2, r3, [lr, #8]",
            "str r0, [lr, #88]",
            "str r10, [lr, #48]",
            "movs r0, #2",
            "40:",
            ou = const core::mem::offset_of!(EdgePoint, u_fx),
            oc = const core::mem::offset_of!(EdgePoint, contrast),
            op = const core::mem::offset_of!(EdgePoint, polarity),
            os0 = const core::mem::offset_of!(EdgePoint, sides),
            os1 = const core::mem::offset_of!(EdgePoint, sides) + 1,
            pe = const core::mem::size_of::<EdgePoint>(),
            finish = sym finish_long::<C, S>,
            n = const {
                assert!(thumb_imm(C), "walk_m4 compares with C as an immediate");
                C
            },
            in("lr") w as *mut Walk,
            lateout("r0") res,
            out("r1") _,
            out("r2") _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
            out("r8") _,
            out("r9") _,
            out("r10") _,
            out("r11") _,
            out("r12") _,
            // `finish_long` is an AAPCS function: everything it may change
            // (r0..r3, r12, lr, s0..s15, d16..d31 where they exist) is
            // clobbered (r0..r3 and r12 are also outputs above; lr is the
            // input `w`, which the block saves around the call).
            clobber_abi("C"),
        );
    }
    res
}

//! Guest instructions and *estimated* Cortex-M4 cycles per function, from a
//! QEMU `-d in_asm,exec,nochain` trace of the mps2-an386 board.
//!
//! QEMU counts instructions exactly (`-icount`) but models no cycles. This
//! module prices every executed instruction with the Cortex-M4 Technical
//! Reference Manual's table (r0p1, §3.3.1 "Table of processor
//! instructions", zero wait states) and so estimates what the same code
//! takes on an STM32F4 whose code runs without flash stalls (in the ART
//! accelerator's cache, or from RAM):
//!
//! | instructions | cycles |
//! |---|---|
//! | data processing, multiplies and multiply-accumulates (`MUL`, `MLA`, `UMLAL`, `SMLAD`, ...), DSP, bit fields, `IT` | 1 |
//! | single load or store (`LDR`, `STRB`, `LDREX`, ...) | 2, or 1 right after another single load or store (address and data phases pipeline) |
//! | `LDRD`/`STRD` | 3 |
//! | `LDM`, `STM`, `PUSH`, `POP`, `VLDM`, `VSTM`, `VPUSH`, `VPOP` | 1 + N (N registers; a `d` register is two) |
//! | `SDIV`, `UDIV` | 2 to 12 (early termination on the operands' sizes) |
//! | branch taken, or any write to `pc` (`B`, `BL`, `BX`, `CBZ`, `POP {.., pc}`, `LDR pc`, ...) | + P, the pipeline refill, 1 to 3 |
//! | `TBB`, `TBH` | 2 + P |
//! | `VDIV`, `VSQRT` | 14 |
//! | `VMLA`, `VMLS`, `VFMA`, ... (chained floating-point multiply-accumulate) | 3 |
//! | other floating point (`VADD`, `VMUL`, `VMOV`, `VCVT`, `VLDR` 2) | 1 |
//!
//! Whether a block's final branch was taken is read from the trace: the
//! next executed block starts somewhere else than the fall-through
//! address. The unknowns (P, the division's length, whether neighbouring
//! loads really pipeline) are bracketed by three [`Timing`]s: [`LOW`],
//! [`NOMINAL`] and [`HIGH`]. Not modelled: flash wait states outside the
//! ART cache, bus contention (DCMI DMA), interrupts.

use std::collections::HashMap;
use std::io::BufRead;

/// The unknown parts of the Cortex-M4 timing, one estimate's choice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Pipeline refill after a taken branch, cycles (the TRM's P, 1..=3).
    pub refill: u32,
    /// `SDIV`/`UDIV`, cycles (2..=12).
    pub divide: u32,
    /// Whether a single load/store right after another takes 1 cycle.
    pub pipelined_loads: bool,
}

/// Every unknown at its cheapest.
pub const LOW: Timing = Timing {
    refill: 1,
    divide: 2,
    pipelined_loads: true,
};
/// The middle of each range (a taken branch costs 3 cycles in all, a
/// division 7).
pub const NOMINAL: Timing = Timing {
    refill: 2,
    divide: 7,
    pipelined_loads: true,
};
/// Every unknown at its dearest.
pub const HIGH: Timing = Timing {
    refill: 3,
    divide: 12,
    pipelined_loads: false,
};
/// The three estimates, in this order.
pub const TIMINGS: [Timing; 3] = [LOW, NOMINAL, HIGH];

/// What one instruction costs, before the taken-branch refill.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Cost {
    /// A fixed number of cycles.
    Fixed(u32),
    /// A single load or store (2, or 1 when pipelined behind another).
    SingleLoadStore,
    /// `SDIV`/`UDIV`.
    Divide,
}

/// How an instruction changes the flow.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Flow {
    /// Falls through.
    Next,
    /// A conditional branch (`B<cond>`, `CBZ`, `CBNZ`): refill only when taken.
    MayBranch,
    /// Always writes `pc` (`B`, `BL`, `BX`, `POP {pc}`, `TBB`, ...): always a refill.
    Branch,
}

/// The condition-code suffixes of ARMv7-M mnemonics.
const CONDITIONS: [&str; 16] = [
    "eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le",
];

/// The registers in a `{r4, r5, lr}` list (a range `r4-r7` counts each; a
/// `d` register counts two words).
fn register_count(operands: &str) -> u32 {
    let Some(list) = operands
        .split_once('{')
        .and_then(|(_, r)| r.split_once('}'))
        .map(|(l, _)| l)
    else {
        return 1;
    };
    let mut n = 0;
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let words = if item.starts_with('d') { 2 } else { 1 };
        let count = match item.split_once('-') {
            Some((a, b)) => {
                let num = |s: &str| {
                    s.trim_start_matches(|c: char| c.is_ascii_alphabetic())
                        .parse::<u32>()
                        .ok()
                };
                match (num(a), num(b)) {
                    (Some(x), Some(y)) if y >= x => y - x + 1,
                    _ => 1,
                }
            }
            None => 1,
        };
        n += words * count;
    }
    n.max(1)
}

/// Whether the first operand (the destination) is `pc`.
fn writes_pc(operands: &str) -> bool {
    operands.trim_start().starts_with("pc")
}

/// The mnemonic without a trailing condition code, when what is left is
/// one of `bases` (so `bics` stays `bics` and `bls` becomes `b`).
fn strip_condition<'a>(m: &'a str, bases: &[&str]) -> &'a str {
    if bases.contains(&m) {
        return m;
    }
    for c in CONDITIONS {
        if let Some(base) = m.strip_suffix(c) {
            if bases.contains(&base) {
                return base;
            }
        }
    }
    m
}

/// The cost and flow of one instruction, from QEMU's disassembly.
fn classify(mnemonic: &str, operands: &str) -> (Cost, Flow) {
    let m = mnemonic.to_ascii_lowercase();
    let m = m.trim_end_matches(".w").trim_end_matches(".n");
    let b = strip_condition(m, &["b", "bl", "blx", "bx", "cbz", "cbnz"]);
    match b {
        "b" if m == "b" => return (Cost::Fixed(1), Flow::Branch),
        "b" => return (Cost::Fixed(1), Flow::MayBranch),
        "bl" | "blx" | "bx" => return (Cost::Fixed(1), Flow::Branch),
        "cbz" | "cbnz" => return (Cost::Fixed(1), Flow::MayBranch),
        _ => {}
    }
    let list = |base: u32| {
        // `pc` is always last in a register list.
        let flow = if operands.contains("pc}") {
            Flow::Branch
        } else {
            Flow::Next
        };
        (Cost::Fixed(base + register_count(operands)), flow)
    };
    if m.starts_with("tbb") || m.starts_with("tbh") {
        return (Cost::Fixed(2), Flow::Branch);
    }
    if let Some(v) = m.strip_prefix('v') {
        return match v {
            _ if v.starts_with("div") || v.starts_with("sqrt") => (Cost::Fixed(14), Flow::Next),
            _ if ["mla", "mls", "nmla", "nmls", "fma", "fms", "fnma", "fnms"]
                .iter()
                .any(|p| v.starts_with(p)) =>
            {
                (Cost::Fixed(3), Flow::Next)
            }
            _ if v.starts_with("ldr") || v.starts_with("str") => (Cost::Fixed(2), Flow::Next),
            _ if ["ldm", "stm", "push", "pop"]
                .iter()
                .any(|p| v.starts_with(p)) =>
            {
                list(1)
            }
            _ => (Cost::Fixed(1), Flow::Next),
        };
    }
    if m.starts_with("sdiv") || m.starts_with("udiv") {
        return (Cost::Divide, Flow::Next);
    }
    if ["ldm", "stm", "push", "pop"]
        .iter()
        .any(|p| m.starts_with(p))
    {
        return list(1);
    }
    if m.starts_with("ldrd") || m.starts_with("strd") || m.starts_with("ldrexd") {
        return (Cost::Fixed(3), Flow::Next);
    }
    if m.starts_with("ldr") || m.starts_with("str") {
        let flow = if m.starts_with("ldr") && writes_pc(operands) {
            Flow::Branch
        } else {
            Flow::Next
        };
        return (Cost::SingleLoadStore, flow);
    }
    if (m.starts_with("mov") || m.starts_with("add")) && writes_pc(operands) {
        return (Cost::Fixed(1), Flow::Branch);
    }
    (Cost::Fixed(1), Flow::Next)
}

/// One translated block: where it ends and what it costs.
#[derive(Clone, Debug)]
struct Block {
    symbol: usize,
    instructions: u64,
    /// Cycles per execution under each of [`TIMINGS`], without the
    /// refill of a taken final branch.
    cycles: [u64; 3],
    /// The address after the block's last instruction.
    end: u32,
    /// How the block's last instruction leaves it.
    flow: Flow,
}

/// Instructions and estimated cycles of one function.
#[derive(Clone, Debug, PartialEq)]
pub struct SymbolCost {
    /// The name QEMU gives (mangled).
    pub name: String,
    /// Guest instructions executed.
    pub instructions: u64,
    /// Estimated cycles under [`LOW`], [`NOMINAL`] and [`HIGH`].
    pub cycles: [u64; 3],
}

/// Parse one disassembly line `0x000000c4:  480e       ldr      r0, [pc, #0x38]`
/// into (address, size in bytes, mnemonic, operands).
fn parse_instruction(line: &str) -> Option<(u32, u32, &str, &str)> {
    let rest = line.strip_prefix("0x")?;
    let addr = u32::from_str_radix(rest.get(..8)?, 16).ok()?;
    let mut tail = rest.get(9..)?.trim_start();
    let mut size = 0;
    // One or two halfwords of raw encoding.
    for _ in 0..2 {
        let word = tail.get(..4)?;
        let after = tail.get(4..).unwrap_or("");
        if word.chars().all(|c| c.is_ascii_hexdigit()) && after.starts_with(' ') {
            size += 2;
            tail = after.trim_start();
        } else {
            break;
        }
    }
    if size == 0 {
        return None;
    }
    let (mnemonic, operands) = tail.split_once(char::is_whitespace).unwrap_or((tail, ""));
    Some((addr, size, mnemonic, operands.trim()))
}

/// Per function, largest instruction count first, from the trace `log`.
pub fn profile(log: impl BufRead) -> Vec<SymbolCost> {
    let mut names: Vec<String> = Vec::new();
    let mut name_ix: HashMap<String, usize> = HashMap::new();
    let mut blocks: HashMap<u32, Block> = HashMap::new();
    // Executions and taken final branches per block start.
    let mut runs: HashMap<u32, (u64, u64)> = HashMap::new();
    // The block being read from `in_asm`: its start, symbol and state.
    let mut reading: Option<(Option<u32>, Block, bool)> = None;
    let mut previous: Option<u32> = None;
    for line in log.lines().map_while(Result::ok) {
        if let Some(name) = line.strip_prefix("IN:") {
            let name = name.trim().to_string();
            let symbol = *name_ix.entry(name.clone()).or_insert_with(|| {
                names.push(name);
                names.len() - 1
            });
            let block = Block {
                symbol,
                instructions: 0,
                cycles: [0; 3],
                end: 0,
                flow: Flow::Next,
            };
            reading = Some((None, block, false));
            continue;
        }
        if let Some((start, block, after_load_store)) = reading.as_mut() {
            if let Some((addr, size, mnemonic, operands)) = parse_instruction(&line) {
                let (cost, flow) = classify(mnemonic, operands);
                for (c, t) in block.cycles.iter_mut().zip(TIMINGS) {
                    *c += u64::from(match cost {
                        Cost::Fixed(n) => n,
                        Cost::Divide => t.divide,
                        Cost::SingleLoadStore if t.pipelined_loads && *after_load_store => 1,
                        Cost::SingleLoadStore => 2,
                    });
                }
                *after_load_store = cost == Cost::SingleLoadStore;
                start.get_or_insert(addr);
                block.instructions += 1;
                block.end = addr.wrapping_add(size);
                block.flow = flow;
                continue;
            }
            if let (Some(pc), Some((_, block, _))) = (*start, reading.take()) {
                blocks.insert(pc, block);
            }
        }
        if let Some(rest) = line.strip_prefix("Trace ") {
            // Trace 0: 0xHOST [flags/PC/flags/flags] symbol
            let Some(pc) = rest
                .split_once('[')
                .and_then(|(_, f)| f.split('/').nth(1))
                .and_then(|p| u32::from_str_radix(p, 16).ok())
            else {
                continue;
            };
            if let Some(prev) = previous.and_then(|p| blocks.get(&p).map(|b| (p, b))) {
                let (p, b) = prev;
                let taken = match b.flow {
                    Flow::Next => false,
                    Flow::MayBranch => pc != b.end,
                    Flow::Branch => true,
                };
                if taken {
                    runs.entry(p).or_default().1 += 1;
                }
            }
            runs.entry(pc).or_default().0 += 1;
            previous = Some(pc);
        }
    }
    let mut by: Vec<SymbolCost> = names
        .iter()
        .map(|n| SymbolCost {
            name: n.clone(),
            instructions: 0,
            cycles: [0; 3],
        })
        .collect();
    for (pc, (execs, taken)) in runs {
        let Some(b) = blocks.get(&pc) else { continue };
        let s = &mut by[b.symbol];
        s.instructions += execs * b.instructions;
        for ((c, base), t) in s.cycles.iter_mut().zip(b.cycles).zip(TIMINGS) {
            *c += execs * base + taken * u64::from(t.refill);
        }
    }
    by.retain(|s| s.instructions > 0);
    by.sort_by_key(|s| std::cmp::Reverse(s.instructions));
    by
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instructions_are_priced_by_the_trm_table() {
        assert_eq!(classify("adds", "r0, #1"), (Cost::Fixed(1), Flow::Next));
        assert_eq!(
            classify("umlal", "r0, r1, r2, r3"),
            (Cost::Fixed(1), Flow::Next)
        );
        assert_eq!(
            classify("ldr", "r0, [pc, #0x38]"),
            (Cost::SingleLoadStore, Flow::Next)
        );
        assert_eq!(
            classify("ldr.w", "pc, [sp], #4"),
            (Cost::SingleLoadStore, Flow::Branch)
        );
        assert_eq!(
            classify("strb", "r0, [r1]"),
            (Cost::SingleLoadStore, Flow::Next)
        );
        assert_eq!(
            classify("ldrd", "r0, r1, [r2]"),
            (Cost::Fixed(3), Flow::Next)
        );
        assert_eq!(
            classify("push", "{r4, r5, r6, r7, lr}"),
            (Cost::Fixed(6), Flow::Next)
        );
        assert_eq!(
            classify("pop", "{r4, r5, r7, pc}"),
            (Cost::Fixed(5), Flow::Branch)
        );
        assert_eq!(
            classify("ldm.w", "r0, {r2-r5}"),
            (Cost::Fixed(5), Flow::Next)
        );
        assert_eq!(classify("vpush", "{d8, d9}"), (Cost::Fixed(5), Flow::Next));
        assert_eq!(classify("sdiv", "r0, r1, r2"), (Cost::Divide, Flow::Next));
        assert_eq!(
            classify("vsqrt.f32", "s0, s0"),
            (Cost::Fixed(14), Flow::Next)
        );
        assert_eq!(
            classify("vmla.f32", "s0, s1, s2"),
            (Cost::Fixed(3), Flow::Next)
        );
        assert_eq!(classify("vldr", "s0, [r0]"), (Cost::Fixed(2), Flow::Next));
        assert_eq!(
            classify("vadd.f32", "s0, s1, s2"),
            (Cost::Fixed(1), Flow::Next)
        );
        assert_eq!(classify("tbb", "[pc, r0]"), (Cost::Fixed(2), Flow::Branch));
        assert_eq!(classify("mov", "pc, lr"), (Cost::Fixed(1), Flow::Branch));
    }

    #[test]
    fn branches_are_told_from_look_alikes() {
        for b in ["b", "b.w", "bl", "blx", "bx"] {
            assert_eq!(classify(b, "#0x10").1, Flow::Branch, "{b}");
        }
        for b in [
            "beq", "bne", "bls", "blt", "ble", "bhi", "bhs", "bcs", "cbz", "cbnz", "bgt.w",
        ] {
            assert_eq!(classify(b, "#0x10").1, Flow::MayBranch, "{b}");
        }
        for m in ["bic", "bics", "bfi", "bfc", "lsls", "blsr"] {
            assert_eq!(classify(m, "r0, r1").1, Flow::Next, "{m}");
        }
    }

    #[test]
    fn qemu_disassembly_lines_are_parsed() {
        assert_eq!(
            parse_instruction("0x000000c4:  480e       ldr      r0, [pc, #0x38]"),
            Some((0xc4, 2, "ldr", "r0, [pc, #0x38]"))
        );
        assert_eq!(
            parse_instruction("0x000000c0:  f012 f8d5  bl       #0x1226e"),
            Some((0xc0, 4, "bl", "#0x1226e"))
        );
        assert_eq!(parse_instruction("Trace 0: 0x7f [0/c0/0/0] Reset"), None);
    }

    /// A loop of 3 iterations (`subs; bne`), then a load pair and a return:
    /// the taken branches, the pipelined load and the refills are priced.
    #[test]
    fn a_traced_loop_is_priced() {
        let log = "\
IN: f
0x00000100:  3801       subs     r0, #1
0x00000102:  d1fd       bne      #0x100

Trace 0: 0x1 [0/00000100/0/0] f
Trace 0: 0x1 [0/00000100/0/0] f
Trace 0: 0x1 [0/00000100/0/0] f
----------------
IN: f
0x00000104:  6808       ldr      r0, [r1]
0x00000106:  684a       ldr      r2, [r1, #4]
0x00000108:  4770       bx       lr

Trace 0: 0x2 [0/00000104/0/0] f
----------------
IN: g
0x00000200:  2000       movs     r0, #0

Trace 0: 0x3 [0/00000200/0/0] g
";
        let p = profile(log.as_bytes());
        let f = p.iter().find(|s| s.name == "f").expect("f");
        assert_eq!(f.instructions, 3 * 2 + 3);
        // Loop: 3 × 2 cycles + 2 taken `bne` refills (the third falls
        // through to 0x104); then 2 + 1 (pipelined) or 2 + 2, `bx` 1, and
        // its refill (always taken).
        assert_eq!(f.cycles[0], 6 + 2 + (2 + 1 + 1) + 1);
        assert_eq!(f.cycles[1], 6 + 2 * 2 + (2 + 1 + 1) + 2);
        assert_eq!(f.cycles[2], 6 + 2 * 3 + (2 + 2 + 1) + 3);
        let g = p.iter().find(|s| s.name == "g").expect("g");
        assert_eq!((g.instructions, g.cycles), (1, [1, 1, 1]));
    }
}

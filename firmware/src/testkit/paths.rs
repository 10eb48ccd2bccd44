//! Every edge scan this host can run, by name, for the tests and fuzzers
//! that check the fast paths against the portable reference
//! ([`EdgeScanner`]): the portable word-parallel scan, the Cortex-M4F scan
//! run on its portable twins of the DSP instructions, and the scan the
//! core runs here ([`scan_row`]: SSE2 on x86-64).

use crate::edge::{scan_row, EdgePoint, EdgeScanner};

/// One of the edge scans.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scanner {
    /// [`EdgeScanner`], one column at a time: the reference.
    Reference,
    /// The portable word-parallel scan (sixteen columns per step).
    Portable,
    /// The Cortex-M4F scan with the portable twins of its DSP instructions.
    CortexM4Twin,
    /// The scan the core runs on this host ([`scan_row`]).
    Host,
}

impl Scanner {
    /// Every scan, the reference first.
    pub const ALL: [Scanner; 4] = [
        Scanner::Reference,
        Scanner::Portable,
        Scanner::CortexM4Twin,
        Scanner::Host,
    ];

    /// The edge points of `row` at threshold `t_g` into `out`: how many
    /// were stored and how many did not fit (as [`scan_row`]).
    pub fn scan(self, row: &[u8], t_g: u8, out: &mut [EdgePoint]) -> (usize, u32) {
        match self {
            Scanner::Reference => {
                let (mut len, mut dropped) = (0usize, 0u32);
                for e in EdgeScanner::new(row, t_g) {
                    match out.get_mut(len) {
                        Some(slot) => {
                            *slot = e;
                            len += 1;
                        }
                        None => dropped = dropped.saturating_add(1),
                    }
                }
                (len, dropped)
            }
            Scanner::Portable => crate::edge::scan_row_portable(row, t_g, out),
            Scanner::CortexM4Twin => crate::arch::cortex_m4::edge::scan_row(row, t_g, out),
            Scanner::Host => scan_row(row, t_g, out),
        }
    }
}

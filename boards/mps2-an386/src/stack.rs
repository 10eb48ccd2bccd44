//! Stack high-water mark: at boot the free stack below the current stack
//! pointer is painted with a pattern; [`used`] finds the deepest word that
//! was overwritten since.

use core::ptr::{read_volatile, write_volatile};

/// Bytes of stack painted and watched.
pub const WATCHED: usize = 32 * 1024;
const PATTERN: u32 = 0x5AC3_5AC3;
/// Bytes right below the stack pointer at paint time left unpainted (the
/// painting function's own frame).
const MARGIN: usize = 256;

static mut TOP: usize = 0;

/// Paint the stack. Call first thing in `main`, with interrupts off.
pub fn paint() {
    let sp = cortex_m::register::msp::read() as usize;
    // SAFETY: `TOP` is written once here, before anything reads it.
    unsafe { TOP = sp };
    let lo = sp.saturating_sub(WATCHED);
    let mut p = lo & !3;
    while p < sp - MARGIN {
        // SAFETY: free RAM below the stack pointer: no live object is there
        // (no heap; statics lie at the bottom of RAM far below).
        unsafe { write_volatile(p as *mut u32, PATTERN) };
        p += 4;
    }
}

/// Bytes of stack used below the stack pointer at paint time, at most
/// [`WATCHED`].
pub fn used() -> usize {
    // SAFETY: read after `paint` wrote it.
    let sp = unsafe { TOP };
    let lo = sp.saturating_sub(WATCHED) & !3;
    let mut p = lo;
    while p < sp - MARGIN {
        // SAFETY: reading the painted region.
        if unsafe { read_volatile(p as *const u32) } != PATTERN {
            break;
        }
        p += 4;
    }
    sp - p
}

//! The defmt global logger: the binary defmt stream goes out on UART1
//! (0x4000_5000), a channel separate from the protocol link on UART0.
//!
//! Run QEMU with a second `-serial` (for example
//! `-serial pty -serial file:target/defmt.bin`) and decode the file with the
//! ELF: `defmt-print -e <ELF> < target/defmt.bin` or, as `cargo xtask qemu`
//! and the QEMU test do, with the `defmt-decoder` crate. Which levels are
//! compiled in is chosen by `DEFMT_LOG` at build time (boards/.cargo/config.toml
//! sets `info`).

use core::sync::atomic::{AtomicBool, Ordering};

use crate::uart::{Uart, UART1_BASE};

#[defmt::global_logger]
struct Logger;

static TAKEN: AtomicBool = AtomicBool::new(false);
static mut RESTORE: critical_section::RestoreState = critical_section::RestoreState::invalid();
static mut ENCODER: defmt::Encoder = defmt::Encoder::new();
static mut UART: Option<Uart> = None;

/// Set up UART1 for the log. Call once, before the first log line (lines
/// logged before are dropped).
pub fn init() {
    // SAFETY: UART1 is used only by this logger; `init` runs once at boot
    // before interrupts are enabled, so nothing else touches `UART`.
    critical_section::with(|_| unsafe {
        *core::ptr::addr_of_mut!(UART) = Some(Uart::new(UART1_BASE, 16, None));
    });
}

fn emit(bytes: &[u8]) {
    // SAFETY: called only between `acquire` and `release`, inside the
    // critical section that the logger holds.
    if let Some(uart) = unsafe { (*core::ptr::addr_of_mut!(UART)).as_mut() } {
        for &b in bytes {
            uart.write_byte(b);
        }
    }
}

// SAFETY: `acquire`/`release` bracket every frame in a critical section and
// refuse re-entry, as `defmt::Logger` requires.
unsafe impl defmt::Logger for Logger {
    fn acquire() {
        // SAFETY: released in `release`.
        let restore = unsafe { critical_section::acquire() };
        if TAKEN.load(Ordering::Relaxed) {
            panic!("defmt logger taken reentrantly");
        }
        TAKEN.store(true, Ordering::Relaxed);
        // SAFETY: inside the critical section just taken.
        unsafe {
            RESTORE = restore;
            (*core::ptr::addr_of_mut!(ENCODER)).start_frame(emit);
        }
    }

    unsafe fn flush() {}

    unsafe fn release() {
        // SAFETY: `acquire` holds the critical section.
        unsafe {
            (*core::ptr::addr_of_mut!(ENCODER)).end_frame(emit);
            TAKEN.store(false, Ordering::Relaxed);
            critical_section::release(RESTORE);
        }
    }

    unsafe fn write(bytes: &[u8]) {
        // SAFETY: `acquire` holds the critical section.
        unsafe { (*core::ptr::addr_of_mut!(ENCODER)).write(bytes, emit) }
    }
}

//! CMSDK APB timer 0 (0x4000_0000) as a free-running instruction counter.
//!
//! The timer is a 32-bit down-counter clocked by the board's 25 MHz APB
//! clock. Under QEMU with `-icount shift=0` every guest instruction advances
//! virtual time by exactly 2^0 = 1 ns, so one timer tick is 40 instructions
//! (1e9 ns/s / 25e6 ticks/s). The benchmark checks this conversion against
//! a calibration loop of known length (`bench::calibrate`). Cortex-M4's
//! DWT `CYCCNT` is not modelled by QEMU 7.2 (it reads 0), and SysTick
//! shares the same 25 MHz clock, so this timer is the finest counter there
//! is. The counter wraps after 2^32 ticks (172 s of virtual time).

use core::ptr::{read_volatile, write_volatile};

const BASE: usize = 0x4000_0000;
const CTRL: usize = 0x0;
const VALUE: usize = 0x4;
const RELOAD: usize = 0x8;

/// The running timer.
pub struct Ticks(());

impl Ticks {
    /// Start timer 0 free-running from `u32::MAX`.
    ///
    /// # Safety
    /// Nothing else may drive CMSDK timer 0.
    pub unsafe fn start() -> Self {
        // SAFETY: the timer's registers, owned by this value.
        unsafe {
            write_volatile((BASE + CTRL) as *mut u32, 0);
            write_volatile((BASE + RELOAD) as *mut u32, u32::MAX);
            write_volatile((BASE + VALUE) as *mut u32, u32::MAX);
            write_volatile((BASE + CTRL) as *mut u32, 1);
        }
        Ticks(())
    }

    /// Ticks elapsed since `start` (wrapping), an up-counter.
    #[inline(always)]
    pub fn now(&self) -> u32 {
        read_ticks()
    }

    /// The timer as the link's capture [`Clock`](glance_board_link::Clock):
    /// 25 MHz ticks (40 instructions each under `-icount shift=0`; without
    /// `-icount`, QEMU's virtual time follows the host's clock).
    pub fn clock(&self) -> glance_board_link::Clock {
        glance_board_link::Clock {
            now: read_ticks,
            hz: 25_000_000,
        }
    }
}

/// The up-counting tick count (needs a started [`Ticks`] to mean anything).
#[inline(always)]
fn read_ticks() -> u32 {
    // SAFETY: reading the timer's value register has no side effect.
    let v = unsafe { read_volatile((BASE + VALUE) as *const u32) };
    u32::MAX - v
}

//! CMSDK APB UART driver (the UARTs of QEMU's mps2-an386 board).
//!
//! Register map (ARM CMSDK, DDI 0479), offsets from the UART base:
//!
//! | offset | name     | use here                                          |
//! |--------|----------|---------------------------------------------------|
//! | 0x000  | DATA     | write: transmit one byte; read: the received byte |
//! | 0x004  | STATE    | bit 0 TX full, bit 1 RX full, bit 3 RX overrun (write 1 to clear) |
//! | 0x008  | CTRL     | bit 0 TX enable, bit 1 RX enable, bit 3 RX interrupt enable |
//! | 0x00C  | INTSTATUS / INTCLEAR | write 1s to clear interrupt flags     |
//! | 0x010  | BAUDDIV  | baud-rate divider, must be at least 16            |
//!
//! UART0 (0x4000_4000) is the serial link to the host and carries protocol
//! frames; UART1 (0x4000_5000) carries the defmt log stream (see `log.rs`).
//!
//! [`Uart`] implements `embedded_io::{Read, Write, ReadReady, WriteReady}`.
//! `read` blocks until at least one byte has arrived; while waiting the core
//! sleeps in `WFI`: the RX interrupt is enabled in the UART and the NVIC,
//! but the board keeps PRIMASK set (interrupts masked) for its whole life,
//! so a pending interrupt only wakes the core and is cleared here, never
//! taken. That keeps an idle QEMU from spinning a host CPU.

use core::ptr::{read_volatile, write_volatile};

const DATA: usize = 0x000;
const STATE: usize = 0x004;
const CTRL: usize = 0x008;
const INTCLEAR: usize = 0x00C;
const BAUDDIV: usize = 0x010;

const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;
const STATE_RX_OVERRUN: u32 = 1 << 3;
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_RX_EN: u32 = 1 << 1;
const CTRL_RX_INT_EN: u32 = 1 << 3;
const INT_RX: u32 = 1 << 1;

/// Base address of UART0 (the host link).
pub const UART0_BASE: usize = 0x4000_4000;
/// Base address of UART1 (the defmt log channel).
pub const UART1_BASE: usize = 0x4000_5000;
/// NVIC interrupt number of UART0's receive interrupt on mps2-an386.
pub const UART0_RX_IRQ: u16 = 0;

/// The smallest divider the CMSDK UART accepts.
pub const MIN_BAUDDIV: u32 = 16;

/// Errors of the UART.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UartError {
    /// A received byte was overwritten before it was read (bytes were lost).
    Overrun,
}

impl core::fmt::Display for UartError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("UART receive overrun: bytes were lost")
    }
}

impl core::error::Error for UartError {}

impl embedded_io::Error for UartError {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}

/// One CMSDK APB UART.
pub struct Uart {
    base: usize,
    rx_irq: Option<u16>,
}

/// An NVIC interrupt number for `cortex_m::peripheral::NVIC`.
#[derive(Clone, Copy)]
struct Irq(u16);

// SAFETY: the numbers used are the board's real interrupt lines.
unsafe impl cortex_m::interrupt::InterruptNumber for Irq {
    fn number(self) -> u16 {
        self.0
    }
}

impl Uart {
    /// Set up the UART at `base` with divider `bauddiv` (raised to
    /// [`MIN_BAUDDIV`] if smaller), transmitter and receiver enabled.
    /// With `rx_irq`, the receive interrupt line is enabled in the NVIC so
    /// that a blocked `read` can sleep in `WFI`.
    ///
    /// # Safety
    /// `base` must be the address of a CMSDK APB UART that nothing else
    /// drives.
    pub unsafe fn new(base: usize, bauddiv: u32, rx_irq: Option<u16>) -> Self {
        let uart = Uart { base, rx_irq };
        uart.reg_write(CTRL, 0);
        uart.reg_write(BAUDDIV, bauddiv.max(MIN_BAUDDIV));
        uart.reg_write(STATE, STATE_RX_OVERRUN);
        let mut ctrl = CTRL_TX_EN | CTRL_RX_EN;
        if let Some(irq) = rx_irq {
            ctrl |= CTRL_RX_INT_EN;
            // SAFETY: the interrupt is only ever pended to wake `WFI` and
            // never taken (reads mask interrupts around `WFI`), so enabling
            // it cannot break a critical section.
            unsafe { cortex_m::peripheral::NVIC::unmask(Irq(irq)) };
        }
        uart.reg_write(CTRL, ctrl);
        uart
    }

    fn reg_read(&self, off: usize) -> u32 {
        // SAFETY: `base` is a CMSDK UART (contract of `new`), `off` one of
        // its registers.
        unsafe { read_volatile((self.base + off) as *const u32) }
    }

    fn reg_write(&self, off: usize, v: u32) {
        // SAFETY: as in `reg_read`.
        unsafe { write_volatile((self.base + off) as *mut u32, v) }
    }

    /// Transmit one byte, waiting while the transmit buffer is full.
    pub fn write_byte(&mut self, b: u8) {
        while self.reg_read(STATE) & STATE_TX_FULL != 0 {}
        self.reg_write(DATA, u32::from(b));
    }

    /// The received byte, if one is waiting.
    pub fn try_read_byte(&mut self) -> Result<Option<u8>, UartError> {
        let state = self.reg_read(STATE);
        if state & STATE_RX_OVERRUN != 0 {
            self.reg_write(STATE, STATE_RX_OVERRUN);
            return Err(UartError::Overrun);
        }
        if state & STATE_RX_FULL != 0 {
            Ok(Some((self.reg_read(DATA) & 0xFF) as u8))
        } else {
            Ok(None)
        }
    }

    /// Sleep until a byte has arrived (or return at once if one has).
    fn wait_rx(&mut self) {
        let Some(irq) = self.rx_irq else {
            return;
        };
        cortex_m::interrupt::free(|_| {
            if self.reg_read(STATE) & STATE_RX_FULL == 0 {
                // A pending enabled interrupt wakes WFI even while PRIMASK
                // masks it.
                cortex_m::asm::wfi();
            }
            self.reg_write(INTCLEAR, INT_RX);
            cortex_m::peripheral::NVIC::unpend(Irq(irq));
        });
    }
}

impl embedded_io::ErrorType for Uart {
    type Error = UartError;
}

impl embedded_io::Read for Uart {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, UartError> {
        if buf.is_empty() {
            return Ok(0);
        }
        let mut n = 0;
        loop {
            match self.try_read_byte()? {
                Some(b) => {
                    if let Some(slot) = buf.get_mut(n) {
                        *slot = b;
                    }
                    n += 1;
                    if n == buf.len() {
                        return Ok(n);
                    }
                }
                None if n > 0 => return Ok(n),
                None => self.wait_rx(),
            }
        }
    }
}

impl embedded_io::ReadReady for Uart {
    fn read_ready(&mut self) -> Result<bool, UartError> {
        Ok(self.reg_read(STATE) & STATE_RX_FULL != 0)
    }
}

impl embedded_io::Write for Uart {
    fn write(&mut self, buf: &[u8]) -> Result<usize, UartError> {
        for &b in buf {
            self.write_byte(b);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), UartError> {
        while self.reg_read(STATE) & STATE_TX_FULL != 0 {}
        Ok(())
    }
}

impl embedded_io::WriteReady for Uart {
    fn write_ready(&mut self) -> Result<bool, UartError> {
        Ok(self.reg_read(STATE) & STATE_TX_FULL == 0)
    }
}

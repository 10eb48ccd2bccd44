//! `embedded-io` 0.7 over the HAL's USART (the HAL implements embedded-io
//! 0.6 and the nb traits; the firmware and protocol crates use 0.7).

use stm32f4xx_hal::{
    pac::USART2,
    serial::{Rx, Tx},
};

/// USART errors: framing, noise, overrun or parity on reception.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub struct UsartError;

impl core::fmt::Display for UsartError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("USART reception error (framing, noise, parity or overrun)")
    }
}

impl core::error::Error for UsartError {}

impl embedded_io::Error for UsartError {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}

/// USART2 (the ST-LINK virtual COM port on NUCLEO-F446RE).
pub struct Usart {
    /// Transmit half.
    pub tx: Tx<USART2>,
    /// Receive half.
    pub rx: Rx<USART2>,
}

impl embedded_io::ErrorType for Usart {
    type Error = UsartError;
}

impl embedded_io::Read for Usart {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, UsartError> {
        use embedded_hal_nb::serial::Read as _;
        let mut n = 0;
        while n < buf.len() {
            match self.rx.read() {
                Ok(b) => {
                    if let Some(slot) = buf.get_mut(n) {
                        *slot = b;
                    }
                    n += 1;
                }
                Err(nb::Error::WouldBlock) if n > 0 => break,
                Err(nb::Error::WouldBlock) => {}
                Err(nb::Error::Other(_)) => return Err(UsartError),
            }
        }
        Ok(n)
    }
}

impl embedded_io::Write for Usart {
    fn write(&mut self, buf: &[u8]) -> Result<usize, UsartError> {
        use embedded_hal_nb::serial::Write as _;
        for &b in buf {
            nb::block!(self.tx.write(b)).map_err(|_| UsartError)?;
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), UsartError> {
        use embedded_hal_nb::serial::Write as _;
        nb::block!(self.tx.flush()).map_err(|_| UsartError)
    }
}

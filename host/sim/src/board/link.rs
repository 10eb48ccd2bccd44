//! The simulated board's wire: an `embedded_io` link over the master side
//! of a pseudo-terminal, for [`glance_board_link::Board::serve`], that
//! injects [`Faults`] into what the board sends and taps it first
//! ([`BoardStats`]).
//!
//! Outgoing bytes are collected up to each frame's `0x00` delimiter; the
//! whole frame is decoded (the tap), then sent byte by byte through the
//! fault generator, in order, so the fault pattern depends only on the
//! bytes sent and the seed. A reset makes every later read and write fail
//! with [`SimLinkError::Reset`] until the board has been power-cycled
//! ([`SimLink::power_cycled`]); a pulled cable closes the pty, loses what
//! the board writes meanwhile, and opens a new one behind the same path
//! when the board next reads after `reopen_after`. Setting the stop flag
//! makes the next read fail with [`SimLinkError::Stopped`].

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use glance_model::rng::SeededRng;
use glance_protocol::{decode_frame, encode_frame, BoardMessage, ErrorCode, MAX_FRAME_LEN};

use super::pty::Pty;
use super::{lock, EmulatorConfig, Faults, SentMixture, Shared};

/// Why the board's link failed.
#[derive(Debug)]
pub(crate) enum SimLinkError {
    /// The board resets (a fault the wire injects).
    Reset,
    /// The simulated board is shutting down.
    Stopped,
    /// The pseudo-terminal failed.
    Pty(std::io::ErrorKind),
}

impl core::fmt::Display for SimLinkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SimLinkError::Reset => f.write_str("the board resets"),
            SimLinkError::Stopped => f.write_str("the simulated board stops"),
            SimLinkError::Pty(k) => write!(f, "pseudo-terminal: {k}"),
        }
    }
}

impl core::error::Error for SimLinkError {}

impl embedded_io::Error for SimLinkError {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}

/// What the wire is doing.
enum Wire {
    /// Carrying bytes.
    Up,
    /// The board resets: nothing goes through until it has restarted.
    Resetting,
    /// The cable is pulled until this instant.
    Pulled(Instant),
}

/// Which fault interrupts a capture.
#[derive(Clone, Copy, PartialEq)]
enum Interrupt {
    Reset,
    Pull,
}

/// The link the simulated board serves.
pub(crate) struct SimLink {
    pty: Option<Pty>,
    path: PathBuf,
    shared: Arc<Shared>,
    faults: Faults,
    rng: SeededRng,
    protocol_version: u16,
    wire: Wire,
    /// Bytes of the frame being written, up to its delimiter.
    frame: Vec<u8>,
    /// The capture being sent: sequence number, camera frame, mixtures
    /// sent so far, and the fault that interrupts it.
    capture: Option<(u16, u32, u32, Option<Interrupt>)>,
}

impl SimLink {
    pub(crate) fn new(
        pty: Pty,
        path: PathBuf,
        config: &EmulatorConfig,
        shared: Arc<Shared>,
    ) -> Self {
        Self {
            pty: Some(pty),
            path,
            shared,
            faults: config.faults.clone(),
            rng: SeededRng::new(config.faults.seed),
            protocol_version: config.protocol_version,
            wire: Wire::Up,
            frame: Vec::with_capacity(MAX_FRAME_LEN),
            capture: None,
        }
    }

    /// The board has restarted after a reset: the wire carries bytes again.
    pub(crate) fn power_cycled(&mut self) {
        self.wire = Wire::Up;
        self.frame.clear();
        self.capture = None;
    }

    fn stopping(&self) -> bool {
        self.shared.stop.load(Ordering::Relaxed)
    }

    /// Plug the cable in again: a new pty behind the same path.
    fn replug(&mut self) -> Result<(), SimLinkError> {
        let pty = Pty::open().map_err(|e| SimLinkError::Pty(e.kind()))?;
        link_path(&pty.slave_path, &self.path).map_err(|e| SimLinkError::Pty(e.kind()))?;
        self.pty = Some(pty);
        self.wire = Wire::Up;
        Ok(())
    }

    /// A complete outgoing frame (with its delimiter): tap, faults, send.
    fn send_frame(&mut self) -> Result<(), SimLinkError> {
        let mut bytes = std::mem::take(&mut self.frame);
        let message = if bytes.len() > 1 {
            let mut body = bytes[..bytes.len() - 1].to_vec();
            decode_frame::<BoardMessage>(&mut body).ok()
        } else {
            None // a lone delimiter: the connection preamble
        };
        let mut interrupt_after = None;
        if let Some(frame) = &message {
            match &frame.message {
                BoardMessage::Hello(h) if h.protocol_version != self.protocol_version => {
                    let mut hello = h.clone();
                    hello.protocol_version = self.protocol_version;
                    let mut buf = [0u8; MAX_FRAME_LEN];
                    if let Ok(b) = encode_frame(frame.seq, &BoardMessage::Hello(hello), &mut buf) {
                        bytes = b.to_vec();
                    }
                }
                BoardMessage::ObservationBegin(b) => {
                    let f = &self.faults;
                    let interrupt = if f.reset_at_capture == Some(b.frame_id) {
                        Some(Interrupt::Reset)
                    } else if f.close_at_capture == Some(b.frame_id) {
                        Some(Interrupt::Pull)
                    } else {
                        None
                    };
                    self.capture = Some((b.seq, b.frame_id, 0, interrupt));
                }
                BoardMessage::Mixture(m) => {
                    if let Some((seq, frame_id, sent, interrupt)) = &mut self.capture {
                        lock(&self.shared.stats).mixtures.push(SentMixture {
                            capture_seq: *seq,
                            frame_id: *frame_id,
                            mixture: m.clone(),
                        });
                        *sent += 1;
                        interrupt_after = interrupt.take();
                    }
                }
                BoardMessage::ObservationEnd(_) => {
                    if let Some((_, _, _, Some(i))) = self.capture.take() {
                        // No mixture to interrupt after: the end is lost.
                        return self.interrupt(i);
                    }
                }
                BoardMessage::Error(e) if e.code == ErrorCode::FRAME => {
                    lock(&self.shared.stats).host_frames_bad += 1;
                }
                _ => {}
            }
        }
        // Counted before the bytes leave: a host that has read the frame
        // must never see it uncounted.
        if message.is_some() {
            lock(&self.shared.stats).frames_sent += 1;
        }
        let damaged = self.inject(&bytes)?;
        if message.is_some() && damaged {
            lock(&self.shared.stats).frames_damaged += 1;
        }
        match interrupt_after {
            Some(i) => self.interrupt(i),
            None => Ok(()),
        }
    }

    /// Reset the board or pull the cable, now.
    fn interrupt(&mut self, what: Interrupt) -> Result<(), SimLinkError> {
        let mut s = lock(&self.shared.stats);
        match what {
            Interrupt::Reset => {
                s.resets_injected += 1;
                self.wire = Wire::Resetting;
            }
            Interrupt::Pull => {
                s.closes_injected += 1;
                // The host sees the device vanish.
                self.pty = None;
                let _ = std::fs::remove_file(&self.path);
                self.wire = Wire::Pulled(Instant::now() + self.faults.reopen_after);
            }
        }
        Ok(())
    }

    /// Send bytes through the fault generator; `true` if any was damaged.
    fn inject(&mut self, bytes: &[u8]) -> Result<bool, SimLinkError> {
        let (corrupt, drop_rate) = (self.faults.corrupt_rate, self.faults.drop_rate);
        let mut out = Vec::with_capacity(bytes.len());
        let (mut corrupted, mut dropped) = (0u64, 0u64);
        for &b in bytes {
            if drop_rate > 0.0 && self.rng.next_f64() < drop_rate {
                dropped += 1;
                continue;
            }
            if corrupt > 0.0 && self.rng.next_f64() < corrupt {
                let x = (self.rng.next_u64() % 255) as u8 + 1;
                out.push(b ^ x);
                corrupted += 1;
                continue;
            }
            out.push(b);
        }
        {
            let mut s = lock(&self.shared.stats);
            s.bytes_sent += bytes.len() as u64;
            s.bytes_corrupted += corrupted;
            s.bytes_dropped += dropped;
        }
        // A host that is gone makes writes fail or block only until the
        // pty buffer is full; a failed write is a lost frame, as on a wire.
        if let Some(pty) = self.pty.as_mut() {
            let _ = pty.master.write_all(&out);
        }
        Ok(corrupted + dropped > 0)
    }
}

impl embedded_io::ErrorType for SimLink {
    type Error = SimLinkError;
}

impl embedded_io::Read for SimLink {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, SimLinkError> {
        loop {
            if self.stopping() {
                return Err(SimLinkError::Stopped);
            }
            match self.wire {
                Wire::Resetting => return Err(SimLinkError::Reset),
                Wire::Pulled(until) if Instant::now() < until => {
                    std::thread::sleep(Duration::from_millis(10));
                    continue;
                }
                Wire::Pulled(_) => self.replug()?,
                Wire::Up => {}
            }
            let Some(pty) = self.pty.as_mut() else {
                return Err(SimLinkError::Pty(std::io::ErrorKind::NotConnected));
            };
            match pty.wait_readable(Duration::from_millis(20)) {
                Ok(true) => {}
                Ok(false) => continue,
                Err(e) => return Err(SimLinkError::Pty(e.kind())),
            }
            match pty.master.read(buf) {
                Ok(0) => continue,
                Ok(n) => return Ok(n),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                // EIO: no process has the slave open (cannot happen while
                // the pty holds it, but do not spin if it does).
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

impl embedded_io::Write for SimLink {
    fn write(&mut self, buf: &[u8]) -> Result<usize, SimLinkError> {
        match self.wire {
            Wire::Resetting => return Err(SimLinkError::Reset),
            // Nobody at the other end: the bytes are lost.
            Wire::Pulled(_) => return Ok(buf.len()),
            Wire::Up => {}
        }
        for &b in buf {
            self.frame.push(b);
            if b == 0 {
                self.send_frame()?;
                if !matches!(self.wire, Wire::Up) {
                    // Interrupted in the middle of this write: the rest is
                    // not sent.
                    break;
                }
            }
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> Result<(), SimLinkError> {
        Ok(())
    }
}

/// Point `path` at `target` atomically (create a new link, rename over).
pub(crate) fn link_path(target: &Path, path: &Path) -> std::io::Result<()> {
    let tmp = path.with_extension("new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)?;
    std::fs::rename(&tmp, path)
}

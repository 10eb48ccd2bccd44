//! The board side of the glance serial link, shared by every board.
//!
//! [`Board::serve`] is the request loop: it reads host frames from any
//! `embedded_io::Read + Write` link, answers `Identify`/`Reset` with
//! `Hello`, `Ping` with `Pong`, applies `Configure`, and for `Capture` pulls
//! one stereo frame from a [`Camera`] row by row through the firmware core
//! and streams `ObservationBegin`, one `Mixture` per matched left segment,
//! and `ObservationEnd`. The conversions to wire types and the frame sink
//! are the firmware's (`glance_firmware::wire`).
//!
//! The loop never panics on link data: bad frames are answered with an
//! `Error` frame (`ErrorCode::FRAME`) and counted; camera failures end the
//! capture with `Error` (`ErrorCode::CAMERA`) and an `ObservationEnd`.
//! It does not depend on any MCU: the simulated board runs this same loop
//! on the host (over a pseudo-terminal), and the tests below run it over an
//! in-memory link.
#![no_std]
#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
#![warn(missing_docs)]

use glance_firmware::{wire, Config, StereoCore};
use glance_protocol::{
    BoardMessage, ErrorCode, ErrorReport, FirmwareVersion, FrameDecoder, FrameEncoder, Hello,
    HostMessage, ObservationBegin, Pong, CONNECTION_PREAMBLE, MAX_FRAME_LEN,
};

macro_rules! info {
    ($($t:tt)*) => {{
        #[cfg(feature = "defmt")]
        defmt::info!($($t)*);
    }};
}
macro_rules! warn {
    ($($t:tt)*) => {{
        #[cfg(feature = "defmt")]
        defmt::warn!($($t)*);
    }};
}

/// A camera controller that delivers stereo frames row by row.
pub trait Camera<const W: usize> {
    /// The controller's error.
    type Error;
    /// Start a frame; returns the controller's frame number.
    fn start_frame(&mut self) -> Result<u32, Self::Error>;
    /// The next row pair of the frame, top to bottom, into `left` and
    /// `right`; its row index, or `None` after the last row.
    fn next_row(
        &mut self,
        left: &mut [u8; W],
        right: &mut [u8; W],
    ) -> Result<Option<u16>, Self::Error>;
}

/// What a board says about itself in `Hello` (the rig comes from the
/// core's configuration).
#[derive(Clone, Copy, Debug)]
pub struct BoardInfo<'a> {
    /// Board name (at most `MAX_BOARD_NAME` bytes; longer names are cut).
    pub name: &'a str,
}

/// The firmware version of this crate.
pub const FIRMWARE_VERSION: FirmwareVersion = FirmwareVersion {
    major: 0,
    minor: 1,
    patch: 0,
};

/// A free-running up-counter that times the core's work on each capture:
/// the Cortex-M4's cycle counter (`DWT.CYCCNT`) on silicon, a timer
/// elsewhere.
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    /// The counter now (it may wrap; differences are taken wrapping).
    pub now: fn() -> u32,
    /// Counts per second (the core clock for `DWT.CYCCNT`).
    pub hz: u32,
}

/// How long the last capture's core work took, in [`Clock`] counts.
///
/// With a line-locked camera (rows arriving by DMA into two line buffers,
/// as on the STM32F4), `worst_row_pair` must fit in one camera line time,
/// or lines are lost: it, not the mean, bounds the frame rate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CaptureTiming {
    /// Row pairs pushed through the core.
    pub row_pairs: u32,
    /// All `push_rows` calls together (edge scan and linking), saturating.
    pub rows: u32,
    /// The longest single `push_rows` call.
    pub worst_row_pair: u32,
    /// `finish`: matching, encoding and writing the mixtures to the link
    /// (which blocks while the UART drains, so this includes sending).
    pub finish_and_send: u32,
}

/// A board's link: the firmware core, the frame encoder and decoder.
pub struct Board<'c, const W: usize, const C: usize, const S: usize> {
    core: &'c mut StereoCore<W, C, S>,
    info: BoardInfo<'c>,
    enc: FrameEncoder,
    dec: FrameDecoder<HostMessage>,
    buf: [u8; MAX_FRAME_LEN],
    connected: bool,
    frames_rejected: u32,
    clock: Option<Clock>,
    last_timing: Option<CaptureTiming>,
}

/// Why [`Board::serve`] returned: the link itself failed.
#[derive(Debug)]
pub struct LinkError<E>(pub E);

impl<'c, const W: usize, const C: usize, const S: usize> Board<'c, W, C, S> {
    /// A board around `core` (which the board keeps in a `static`).
    pub fn new(core: &'c mut StereoCore<W, C, S>, info: BoardInfo<'c>) -> Self {
        Board {
            core,
            info,
            enc: FrameEncoder::new(),
            dec: FrameDecoder::new(),
            buf: [0; MAX_FRAME_LEN],
            connected: false,
            frames_rejected: 0,
            clock: None,
            last_timing: None,
        }
    }

    /// Time every capture's core work with `clock` (logged at `info` and
    /// kept in [`Board::last_timing`]).
    pub fn with_clock(mut self, clock: Clock) -> Self {
        self.clock = Some(clock);
        self
    }

    /// The timing of the last capture (`None` without a [`Clock`] or
    /// before the first capture).
    pub fn last_timing(&self) -> Option<CaptureTiming> {
        self.last_timing
    }

    /// Host frames rejected so far (bad CRC, malformed, unknown tag, ...).
    pub fn frames_rejected(&self) -> u32 {
        self.frames_rejected
    }

    /// The configuration in force (what the last accepted `Configure` or
    /// `Reset` set).
    pub fn config(&self) -> &Config {
        self.core.config()
    }

    /// The `Hello` of this board with its current configuration.
    pub fn hello(&self) -> Hello {
        self.core.hello(self.info.name, FIRMWARE_VERSION)
    }

    /// Serve the host forever (returns only if the link fails). Waits for
    /// the host's first byte before sending anything: bytes sent before the
    /// host opens its end may be lost.
    pub fn serve<L, Cam>(&mut self, link: &mut L, camera: &mut Cam) -> LinkError<L::Error>
    where
        L: embedded_io::Read + embedded_io::Write,
        Cam: Camera<W>,
    {
        let mut rx = [0u8; 64];
        loop {
            let n = match link.read(&mut rx) {
                Ok(n) => n,
                Err(e) => return LinkError(e),
            };
            if !self.connected && n > 0 {
                self.connected = true;
                info!("host connected");
                if let Err(e) = link.write_all(&CONNECTION_PREAMBLE) {
                    return LinkError(e);
                }
            }
            let mut k = 0;
            while let Some(&byte) = rx.get(k).filter(|_| k < n) {
                k += 1;
                let Some(result) = self.dec.feed_byte(byte) else {
                    continue;
                };
                let r = match result {
                    Ok(frame) => self.handle(frame.message, link, camera),
                    Err(e) => {
                        self.frames_rejected = self.frames_rejected.saturating_add(1);
                        warn!("host frame rejected (code {=u8})", e.code());
                        self.send(
                            link,
                            &BoardMessage::Error(ErrorReport {
                                code: ErrorCode::FRAME,
                                detail: u32::from(e.code()),
                            }),
                        )
                    }
                };
                if let Err(e) = r {
                    return LinkError(e);
                }
            }
        }
    }

    fn send<L: embedded_io::Write>(
        &mut self,
        link: &mut L,
        msg: &BoardMessage,
    ) -> Result<(), L::Error> {
        match self.enc.encode(msg, &mut self.buf) {
            Ok(bytes) => link.write_all(bytes),
            // Every message fits MAX_FRAME_LEN (protocol tests); should one
            // not, it is dropped rather than sent corrupt.
            Err(_) => Ok(()),
        }
    }

    fn handle<L, Cam>(
        &mut self,
        msg: HostMessage,
        link: &mut L,
        camera: &mut Cam,
    ) -> Result<(), L::Error>
    where
        L: embedded_io::Read + embedded_io::Write,
        Cam: Camera<W>,
    {
        match msg {
            HostMessage::Identify => {
                info!("identify");
                let hello = self.hello();
                self.send(link, &BoardMessage::Hello(hello))
            }
            HostMessage::Reset => {
                info!("reset");
                self.core.set_config(Config::DEFAULT);
                let hello = self.hello();
                self.send(link, &BoardMessage::Hello(hello))
            }
            HostMessage::Ping { nonce } => self.send(link, &BoardMessage::Pong(Pong { nonce })),
            HostMessage::Configure(t) => {
                let mut cfg = *self.core.config();
                match cfg.apply(&t) {
                    Ok(()) => {
                        info!("configured");
                        self.core.set_config(cfg);
                        Ok(())
                    }
                    Err(bad) => {
                        warn!("configuration refused: field {=u32}", bad.field);
                        self.send(link, &BoardMessage::Error(bad.report()))
                    }
                }
            }
            HostMessage::Capture { seq } => self.capture(seq, link, camera),
            // A message of a later protocol version: ignored.
            _ => Ok(()),
        }
    }

    /// One capture: rows from the camera through the core, mixtures out.
    fn capture<L, Cam>(&mut self, seq: u16, link: &mut L, camera: &mut Cam) -> Result<(), L::Error>
    where
        L: embedded_io::Write,
        Cam: Camera<W>,
    {
        let mut left = [0u8; W];
        let mut right = [0u8; W];
        let frame_id = match camera.start_frame() {
            Ok(id) => id,
            Err(_) => {
                return self.send(
                    link,
                    &BoardMessage::Error(ErrorReport {
                        code: ErrorCode::CAMERA,
                        detail: 0,
                    }),
                )
            }
        };
        self.send(
            link,
            &BoardMessage::ObservationBegin(ObservationBegin { seq, frame_id }),
        )?;
        self.core.begin(frame_id);
        let now = self.clock.map(|c| c.now);
        let mut timing = CaptureTiming::default();
        let mut camera_failed = None;
        loop {
            match camera.next_row(&mut left, &mut right) {
                Ok(Some(_)) => {
                    let t0 = now.map(|f| f());
                    // Refusals are counted by the core and reported below.
                    let _ = self.core.push_rows(&left, &right);
                    if let (Some(f), Some(t0)) = (now, t0) {
                        let dt = f().wrapping_sub(t0);
                        timing.row_pairs = timing.row_pairs.saturating_add(1);
                        timing.rows = timing.rows.saturating_add(dt);
                        timing.worst_row_pair = timing.worst_row_pair.max(dt);
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    camera_failed = Some(self.core.rows());
                    break;
                }
            }
        }
        if let Some(row) = camera_failed {
            warn!("camera failed at row {=u32}", row);
            self.send(
                link,
                &BoardMessage::Error(ErrorReport {
                    code: ErrorCode::CAMERA,
                    detail: row,
                }),
            )?;
        }
        let t0 = now.map(|f| f());
        let mut sink = wire::FrameSink::new(&mut *link, &mut self.enc);
        let summary = self.core.finish(&mut sink);
        let end = sink.observation_end(seq, &summary);
        info!(
            "capture {=u16}: {=u16} left, {=u16} right segments, {=u16} mixtures sent",
            seq, summary.segments_left, summary.segments_right, end.mixtures_sent
        );
        if let (Some(clock), Some(t0)) = (self.clock, t0) {
            timing.finish_and_send = (clock.now)().wrapping_sub(t0);
            self.last_timing = Some(timing);
            // Counts per pixel per camera, the benchmark's unit.
            info!(
                "capture {=u16} timing at {=u32} counts/s: rows {=u32} ({=f32} per pixel per camera), worst row pair {=u32}, finish and send {=u32}",
                seq,
                clock.hz,
                timing.rows,
                timing.rows as f32 / (2.0 * W as f32 * timing.row_pairs.max(1) as f32),
                timing.worst_row_pair,
                timing.finish_and_send
            );
        }
        self.send(link, &BoardMessage::ObservationEnd(end))
    }
}

#[cfg(test)]
mod tests;

//! The host side of the serial link to a board (a real one on
//! `/dev/ttyACM0`, the simulated one on a pty, or QEMU's UART).
//!
//! This module owns the conversation of `glance_protocol`: the handshake
//! (preamble, `Identify`, `Hello`, version check with an error naming both
//! versions), captures with timeouts and retries, frame decoding, and the
//! bookkeeping that makes sure nothing received is dropped without being
//! counted ([`LinkStats`]). It survives garbage on the line (bad frames are
//! counted and skipped), a board reset (a board that restarts is silent
//! until the host speaks, then numbers its frames from 0 again: the host
//! sees the numbering start again, discards the broken observation,
//! configures the board again and captures again), and a pulled cable (the
//! port is reopened with exponential backoff, the board re-handshaken, the
//! observation captured again).
//!
//! An observation is accepted only from frames that passed the CRC, between
//! an `ObservationBegin` and the `ObservationEnd` of the same capture
//! sequence number. Mixtures whose frames were lost are missing from it, and
//! say so: [`WireObservation::missing`] counts them (from the end's
//! `mixtures_sent` and the segment indices received). A capture is repeated
//! (up to [`LinkConfig::complete_attempts`]) while mixtures are missing; if
//! every attempt lost some, the most complete one is returned, flagged.

use std::io::{ErrorKind, Read, Write};
use std::time::{Duration, Instant};

use std::sync::Arc;

use glance_protocol::{
    BoardMessage, Counters, FrameEncoder, Hello, HostMessage, Mixture, ObservationEnd,
    VersionMismatch, CONNECTION_PREAMBLE, MAX_FRAME_LEN,
};

use crate::config::LinkConfig;
use crate::defmt_log::DefmtLog;
use crate::names::{board_error_text, config_field_name};
use crate::receiver::{Received, Receiver};
use crate::record::Recorder;
use crate::stats::LinkStats;

/// Why the link failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// The board speaks another protocol version.
    #[error("{0}")]
    Version(VersionMismatch),
    /// The port could not be opened or used.
    #[error("serial port {path}: {source}")]
    Port {
        /// The device path.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// No `Hello` arrived.
    #[error("no Hello from the board on {path} after {attempts} attempts ({timeout:?} each)")]
    NoHello {
        /// The device path.
        path: String,
        /// Attempts made.
        attempts: u32,
        /// Wait per attempt.
        timeout: Duration,
    },
    /// No complete observation after every retry.
    #[error("no observation after {attempts} capture attempts: {last}")]
    Capture {
        /// Attempts made.
        attempts: u32,
        /// What went wrong last.
        last: String,
    },
    /// The board refused the configuration (`Error(BAD_CONFIG)`, naming
    /// the field): retrying cannot help.
    #[error("the board refused the configuration: {0}")]
    Configure(String),
    /// No `Hello` reporting the configured rig came back (the `Configure`
    /// or the answers were lost): retried like a lost port.
    #[error("the board did not confirm the configuration: no Hello reporting the configured rig after {attempts} attempts")]
    Unconfirmed {
        /// Attempts made.
        attempts: u32,
    },
    /// The link was asked to stop.
    #[error("interrupted")]
    Interrupted,
}

/// One observation as the link received it: the wire mixtures of one
/// capture, in the camera frame of the capture pose (the model's
/// observation is [`glance_model::fusion::Observation`], made from it by
/// [`crate::wire::observation`]).
#[derive(Clone, Debug, PartialEq)]
pub struct WireObservation {
    /// The capture sequence number.
    pub seq: u16,
    /// The board's camera frame number.
    pub frame_id: u32,
    /// The mixtures received, by increasing segment index.
    pub mixtures: Vec<Mixture>,
    /// What the firmware dropped, clipped or rejected.
    pub counters: Counters,
    /// Mixtures the board sent that did not arrive (0: complete).
    pub missing: u16,
    /// Capture attempts it took.
    pub attempts: u32,
}

impl WireObservation {
    /// The observation of capture `end.seq`: the mixtures received after
    /// its `ObservationBegin` (camera frame `frame_id`), the missing ones
    /// counted from what the board says it sent (segments without a match
    /// are not sent, so indices may skip). One attempt.
    pub fn ended(frame_id: u32, mixtures: Vec<Mixture>, end: &ObservationEnd) -> Self {
        let missing = (end.mixtures_sent as usize).saturating_sub(mixtures.len());
        Self {
            seq: end.seq,
            frame_id,
            mixtures,
            counters: end.counters,
            missing: missing.min(u16::MAX as usize) as u16,
            attempts: 1,
        }
    }

    /// True when every mixture the board sent arrived.
    pub fn is_complete(&self) -> bool {
        self.missing == 0
    }
}

/// A byte transport a [`Link`] talks over: a serial port in production,
/// anything readable and writable in tests.
pub trait Transport: Read + Write + Send {}
impl<T: Read + Write + Send> Transport for T {}

/// Opens (and reopens) the transport.
pub type Opener = Box<dyn FnMut() -> std::io::Result<Box<dyn Transport>> + Send>;

/// The serial-port opener: `serialport` with a short read timeout, so the
/// link can poll its deadlines.
pub fn serial_opener(path: String, baud: u32) -> Opener {
    Box::new(move || {
        let port = serialport::new(&path, baud)
            .timeout(Duration::from_millis(20))
            .open_native()
            .map_err(std::io::Error::from)?;
        Ok(Box::new(port) as Box<dyn Transport>)
    })
}

/// Outcome of reading one message.
pub(crate) enum Event {
    Message(BoardMessage),
    Timeout,
    Disconnected(std::io::Error),
}

/// The host side of a board link.
pub struct Link {
    pub(crate) config: LinkConfig,
    pub(crate) opener: Opener,
    pub(crate) port: Option<Box<dyn Transport>>,
    pub(crate) receiver: Receiver,
    pub(crate) encoder: FrameEncoder,
    pub(crate) hello: Option<Hello>,
    pub(crate) stats: LinkStats,
    pub(crate) next_capture: u16,
    pub(crate) pending: std::collections::VecDeque<BoardMessage>,
    pub(crate) stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    pub(crate) version_error: Option<VersionMismatch>,
    pub(crate) log: Box<dyn FnMut(&str) + Send>,
    /// A board reset was seen since the configuration was last set.
    pub(crate) unconfigured: bool,
    /// The board's frame numbering started again since the current
    /// capture began (it reset): the capture is broken.
    pub(crate) restarted: bool,
    pub(crate) defmt: Option<DefmtLog>,
    pub(crate) recorder: Option<Arc<dyn Recorder>>,
}

impl Link {
    /// Open the serial port named in `config` and handshake.
    pub fn open(config: LinkConfig) -> Result<Self, LinkError> {
        let opener = serial_opener(config.path.clone(), config.baud);
        Self::with_opener(config, opener)
    }

    /// Open through a custom opener and handshake.
    pub fn with_opener(config: LinkConfig, opener: Opener) -> Result<Self, LinkError> {
        Self::with_opener_recorded(config, opener, None)
    }

    /// Open through a custom opener and handshake, every frame recorded.
    pub fn with_opener_recorded(
        config: LinkConfig,
        opener: Opener,
        recorder: Option<Arc<dyn Recorder>>,
    ) -> Result<Self, LinkError> {
        let mut link = Self {
            config,
            opener,
            port: None,
            receiver: Receiver::new(),
            encoder: FrameEncoder::new(),
            hello: None,
            stats: LinkStats::default(),
            next_capture: 0,
            pending: Default::default(),
            stop: None,
            version_error: None,
            log: Box::new(|m| eprintln!("glance link: {m}")),
            unconfigured: false,
            restarted: false,
            defmt: None,
            recorder: None,
        };
        if let Some(r) = recorder {
            link.set_recorder(r);
        }
        link.connect()?;
        Ok(link)
    }

    /// Send human-readable log lines somewhere else than stderr.
    pub fn set_logger(&mut self, log: Box<dyn FnMut(&str) + Send>) {
        self.log = log;
    }

    /// Hand every frame received and every board log line to `recorder`
    /// (from now on: the handshake of [`Link::open`] is not recorded;
    /// [`Link::open_recorded`] records it too).
    pub fn set_recorder(&mut self, recorder: Arc<dyn Recorder>) {
        self.receiver.set_recorder(recorder.clone());
        self.recorder = Some(recorder);
    }

    /// [`Link::open`] with every frame recorded from the first.
    pub fn open_recorded(
        config: LinkConfig,
        recorder: Option<Arc<dyn Recorder>>,
    ) -> Result<Self, LinkError> {
        let opener = serial_opener(config.path.clone(), config.baud);
        Self::with_opener_recorded(config, opener, recorder)
    }

    /// Stop waiting as soon as `flag` is set (Ctrl-C).
    pub fn set_stop_flag(&mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        self.stop = Some(flag);
    }

    /// Decode the board's defmt log (`Log` frames and
    /// [`feed_board_log`](Self::feed_board_log)) with this ELF's table.
    pub fn set_defmt(&mut self, log: DefmtLog) {
        self.defmt = Some(log);
    }

    /// Raw defmt bytes the board sent on another channel (the QEMU board's
    /// UART1): decoded and counted like the contents of `Log` frames.
    pub fn feed_board_log(&mut self, bytes: &[u8]) {
        let Some(d) = self.defmt.as_mut() else {
            return;
        };
        let out = d.feed(bytes);
        self.stats.log_messages += out.lines.len() as u64;
        self.stats.logs_undecodable += out.undecodable;
        for l in out.lines {
            if let Some(r) = &self.recorder {
                r.board_log(&l);
            }
            let m = format!("board: {l}");
            self.say(&m);
        }
    }

    /// The board's latest `Hello`.
    pub fn hello(&self) -> Option<&Hello> {
        self.hello.as_ref()
    }

    /// What the link saw so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    pub(crate) fn stopped(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
    }

    pub(crate) fn say(&mut self, m: &str) {
        (self.log)(m);
    }

    /// Open the port (with backoff) and handshake.
    fn connect(&mut self) -> Result<(), LinkError> {
        let mut delay = self.config.backoff_initial;
        let mut last_err = None;
        for attempt in 0..self.config.reconnect_attempts.max(1) {
            if self.stopped() {
                return Err(LinkError::Interrupted);
            }
            if attempt > 0 {
                std::thread::sleep(delay);
                delay = (delay * 2).min(self.config.backoff_max);
            }
            match (self.opener)() {
                Ok(port) => {
                    self.attach(port);
                    match self.handshake().and_then(|()| self.configure_board()) {
                        Ok(()) => return Ok(()),
                        Err(e @ LinkError::Version(_)) => return Err(e),
                        Err(e @ LinkError::Configure(_)) => return Err(e),
                        Err(e @ LinkError::Interrupted) => return Err(e),
                        Err(e) => {
                            let m = format!("handshake failed: {e}; retrying");
                            self.say(&m);
                            last_err = Some(e);
                            self.port = None;
                        }
                    }
                }
                Err(e) => {
                    let m = format!(
                        "cannot open {}: {e}; retrying in {delay:?}",
                        self.config.path
                    );
                    self.say(&m);
                    last_err = Some(LinkError::Port {
                        path: self.config.path.clone(),
                        source: e,
                    });
                }
            }
        }
        Err(last_err.unwrap_or(LinkError::NoHello {
            path: self.config.path.clone(),
            attempts: 0,
            timeout: self.config.hello_timeout,
        }))
    }

    fn attach(&mut self, port: Box<dyn Transport>) {
        if self.port.is_some() {
            self.stats.reconnects += 1;
        }
        self.port = Some(port);
        self.pending.clear();
        // A partial frame of the old connection is cut off, not decoded.
        self.receiver.reset(&mut self.stats);
    }

    /// Reopen after the port failed: backoff, reopen, handshake.
    pub(crate) fn reconnect(&mut self, why: &str) -> Result<(), LinkError> {
        let m = format!("port lost ({why}); reconnecting");
        self.say(&m);
        self.port = None;
        self.stats.reconnects += 1;
        self.receiver.reset(&mut self.stats);
        self.connect()
    }

    /// Send a message (preceded by the connection preamble on request).
    pub(crate) fn send(&mut self, msg: &HostMessage, preamble: bool) -> std::io::Result<()> {
        let mut buf = [0u8; MAX_FRAME_LEN + 1];
        let mut out = Vec::with_capacity(64);
        if preamble {
            out.extend_from_slice(&CONNECTION_PREAMBLE);
        }
        let frame = self
            .encoder
            .encode(msg, &mut buf)
            .map_err(|e| std::io::Error::new(ErrorKind::InvalidInput, format!("{e:?}")))?;
        out.extend_from_slice(frame);
        match self.port.as_mut() {
            Some(p) => {
                p.write_all(&out)?;
                p.flush()
            }
            None => Err(std::io::Error::new(ErrorKind::NotConnected, "port closed")),
        }
    }

    /// Preamble + `Identify`, wait for a `Hello` of the right version.
    fn handshake(&mut self) -> Result<(), LinkError> {
        for attempt in 0..self.config.hello_attempts.max(1) {
            if let Err(e) = self.send(&HostMessage::Identify, attempt == 0) {
                return Err(LinkError::Port {
                    path: self.config.path.clone(),
                    source: e,
                });
            }
            let deadline = Instant::now() + self.config.hello_timeout;
            loop {
                match self.next_event(deadline) {
                    Event::Message(BoardMessage::Hello(h)) => {
                        self.stats.handshakes += 1;
                        let m = format!(
                            "handshake: board {:?}, protocol {}, firmware {}.{}.{}, {}×{} px",
                            h.board.as_str(),
                            h.protocol_version,
                            h.firmware.major,
                            h.firmware.minor,
                            h.firmware.patch,
                            h.rig.width,
                            h.rig.height
                        );
                        self.say(&m);
                        self.hello = Some(h);
                        return Ok(());
                    }
                    Event::Message(_) => self.stats.frames_unexpected += 1,
                    Event::Timeout => break,
                    Event::Disconnected(e) => {
                        return Err(LinkError::Port {
                            path: self.config.path.clone(),
                            source: e,
                        })
                    }
                }
                if let Some(v) = self.version_error.take() {
                    return Err(LinkError::Version(v));
                }
                if self.stopped() {
                    return Err(LinkError::Interrupted);
                }
            }
            if let Some(v) = self.version_error.take() {
                return Err(LinkError::Version(v));
            }
            if self.stopped() {
                return Err(LinkError::Interrupted);
            }
        }
        Err(LinkError::NoHello {
            path: self.config.path.clone(),
            attempts: self.config.hello_attempts,
            timeout: self.config.hello_timeout,
        })
    }

    /// Send [`LinkConfig::configuration`] (if any), then `Identify`, and
    /// check that the `Hello` reports the rig that was set. A refusal
    /// (`Error` of code `BAD_CONFIG`) is fatal: it names the field. A lost
    /// answer is tried again (`hello_attempts` times), then the whole
    /// handshake is ([`LinkError::Unconfirmed`] is not fatal).
    pub(crate) fn configure_board(&mut self) -> Result<(), LinkError> {
        let Some(c) = self.config.configuration else {
            self.unconfigured = false;
            return Ok(());
        };
        for _ in 0..self.config.hello_attempts.max(1) {
            let port_err = |e: std::io::Error, path: &str| LinkError::Port {
                path: path.to_string(),
                source: e,
            };
            self.send(&HostMessage::Configure(c), false)
                .map_err(|e| port_err(e, &self.config.path))?;
            self.send(&HostMessage::Identify, false)
                .map_err(|e| port_err(e, &self.config.path))?;
            let deadline = Instant::now() + self.config.hello_timeout;
            loop {
                match self.next_event(deadline) {
                    Event::Message(BoardMessage::Hello(h)) => {
                        let ok = glance_protocol::RigSettings::matches(&c.rig, &h.rig);
                        self.hello = Some(h);
                        if ok {
                            self.unconfigured = false;
                            let m = format!(
                                "configured: sigma_e2 {} px², f {} px, b {} m",
                                c.rig.sigma_e2, c.rig.f, c.rig.baseline
                            );
                            self.say(&m);
                            return Ok(());
                        }
                        break;
                    }
                    Event::Message(BoardMessage::Error(e))
                        if e.code == glance_protocol::ErrorCode::BAD_CONFIG =>
                    {
                        return Err(LinkError::Configure(format!(
                            "field {} of Configure ({})",
                            e.detail,
                            config_field_name(e.detail)
                        )));
                    }
                    Event::Message(_) => self.stats.frames_unexpected += 1,
                    Event::Timeout => break,
                    Event::Disconnected(e) => return Err(port_err(e, &self.config.path)),
                }
                if self.stopped() {
                    return Err(LinkError::Interrupted);
                }
            }
            if self.stopped() {
                return Err(LinkError::Interrupted);
            }
        }
        Err(LinkError::Unconfirmed {
            attempts: self.config.hello_attempts,
        })
    }

    /// Read until one message arrives, the deadline passes, or the port fails.
    pub(crate) fn next_event(&mut self, deadline: Instant) -> Event {
        let mut buf = [0u8; 256];
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Event::Message(m);
            }
            if Instant::now() >= deadline || self.stopped() {
                return Event::Timeout;
            }
            let Some(port) = self.port.as_mut() else {
                return Event::Disconnected(std::io::Error::new(
                    ErrorKind::NotConnected,
                    "port closed",
                ));
            };
            match port.read(&mut buf) {
                Ok(0) => {
                    return Event::Disconnected(std::io::Error::new(
                        ErrorKind::UnexpectedEof,
                        "end of file",
                    ))
                }
                Ok(n) => self.ingest(&buf[..n]),
                Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Event::Disconnected(e),
            }
        }
    }

    /// Decode received bytes (counted by the [`Receiver`]); act on what
    /// they meant; queue the messages.
    fn ingest(&mut self, bytes: &[u8]) {
        let mut received = Vec::new();
        self.receiver.push(bytes, &mut self.stats, &mut received);
        for r in received {
            match r {
                Received::Restarted => {
                    self.unconfigured = true;
                    self.restarted = true;
                }
                Received::Version(v) => self.version_error = Some(v),
                Received::Message(BoardMessage::Log(log)) => {
                    if self.defmt.is_some() {
                        self.feed_board_log(&log.data);
                    } else {
                        self.stats.logs_undecodable += 1;
                    }
                }
                Received::Message(BoardMessage::Hello(h))
                    if crate::wire::rig_params_problem(&h.rig).is_some() =>
                {
                    // NaN, infinity or an out-of-range rig value: refused
                    // and counted, never used for triangulation.
                    self.stats.frames_refused += 1;
                    let why = crate::wire::rig_params_problem(&h.rig).unwrap_or_default();
                    let m = format!("Hello refused: {why}");
                    self.say(&m);
                }
                Received::Message(BoardMessage::Error(e)) => {
                    let m = board_error_text(&e);
                    self.say(&m);
                    self.pending.push_back(BoardMessage::Error(e));
                }
                Received::Message(m) => self.pending.push_back(m),
            }
        }
    }
}

#[cfg(test)]
mod tests;

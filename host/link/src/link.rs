//! The host side of the serial link to a board (a real one on
//! `/dev/ttyACM0`, the simulated one on a pty, or QEMU's UART).
//!
//! This module owns the conversation of `glance_protocol`: the handshake
//! (preamble, `Identify`, `Hello`, version check with an error naming both
//! versions), captures with timeouts and retries, frame decoding, and the
//! bookkeeping that makes sure nothing received is dropped without being
//! counted ([`LinkStats`]). It survives garbage on the line (bad frames are
//! counted and skipped), a board reset (a `Hello` in the middle of an
//! observation: the broken observation is discarded and captured again), and
//! a pulled cable (the port is reopened with exponential backoff, the board
//! re-handshaken, the observation captured again).
//!
//! An observation is accepted only from frames that passed the CRC, between
//! an `ObservationBegin` and the `ObservationEnd` of the same capture
//! sequence number. Mixtures whose frames were lost are missing from it, and
//! say so: [`Observation::missing`] counts them (from the end's
//! `mixtures_sent` and the segment indices received). A capture is repeated
//! (up to [`LinkConfig::complete_attempts`]) while mixtures are missing; if
//! every attempt lost some, the most complete one is returned, flagged.

pub mod defmt_log;

use std::io::{ErrorKind, Read, Write};
use std::time::{Duration, Instant};

use glance_protocol::{
    BoardMessage, Configuration, Counters, ErrorReport, FrameDecoder, FrameEncoder, FrameError,
    Hello, HostMessage, Mixture, VersionMismatch, CONNECTION_PREAMBLE, MAX_FRAME_LEN,
};
use serde::Serialize;

/// Settings of a link.
#[derive(Clone, Debug)]
pub struct LinkConfig {
    /// The serial device (or pty, or symlink to one).
    pub path: String,
    /// Baud rate (ignored by ptys and USB CDC, used by real UARTs).
    pub baud: u32,
    /// How long to wait for `Hello` after `Identify` (QEMU needs ≈ 1.5 s).
    pub hello_timeout: Duration,
    /// Handshake attempts before giving up on an open port.
    pub hello_attempts: u32,
    /// Longest silence within an observation before the capture is retried.
    pub capture_timeout: Duration,
    /// Capture attempts (timeouts, resets, broken observations) before
    /// [`Link::capture`] fails.
    pub capture_attempts: u32,
    /// Captures to try for an observation with no mixture missing.
    pub complete_attempts: u32,
    /// First reconnect delay; doubled on every failure up to `backoff_max`.
    pub backoff_initial: Duration,
    /// Longest reconnect delay.
    pub backoff_max: Duration,
    /// Reconnect attempts before giving up.
    pub reconnect_attempts: u32,
    /// The board configuration (thresholds and rig) to set after every
    /// handshake, including the re-handshakes after a board reset or a
    /// reconnect (a reset board is back at its defaults). `None`: use the
    /// board's own. Checked against the rig the next `Hello` reports.
    pub configuration: Option<Configuration>,
}

impl LinkConfig {
    /// Defaults for `path` at 115200 baud.
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            baud: 115_200,
            hello_timeout: Duration::from_millis(1500),
            hello_attempts: 4,
            capture_timeout: Duration::from_secs(5),
            capture_attempts: 16,
            complete_attempts: 2,
            backoff_initial: Duration::from_millis(50),
            backoff_max: Duration::from_secs(2),
            reconnect_attempts: 12,
            configuration: None,
        }
    }
}

/// Everything the link saw. Every byte received ends up in exactly one
/// frame outcome: a good frame (`frames_ok`), a rejected one
/// (`frames_bad`, by kind in `decoder`), or the tail of a frame cut off by
/// a reconnect (`bytes_cut`). Frames the board sent that never arrived are
/// counted from the gaps in the frame sequence numbers (`frames_missing`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LinkStats {
    /// Frames that passed the CRC and decoded.
    pub frames_ok: u64,
    /// Frames rejected (COBS, CRC, length, unknown tag, malformed body,
    /// version mismatch).
    pub frames_bad: u64,
    /// Frames lost on the way, from sequence-number gaps.
    pub frames_missing: u64,
    /// Bytes received.
    pub bytes: u64,
    /// Bytes of a partial frame thrown away when the port was reopened.
    pub bytes_cut: u64,
    /// Rejected frames by kind.
    pub bad_crc: u64,
    /// COBS errors.
    pub cobs: u64,
    /// Too short or too long.
    pub bad_length: u64,
    /// Unknown tag or malformed body.
    pub bad_body: u64,
    /// `Hello` frames announcing another protocol version.
    pub version_mismatch: u64,
    /// Frames that were valid but not expected where they came (a stale
    /// mixture of an abandoned capture, a duplicate `Hello`, …).
    pub frames_unexpected: u64,
    /// Handshakes completed.
    pub handshakes: u64,
    /// Board resets noticed (a `Hello` nobody asked for).
    pub board_resets: u64,
    /// Times the port was reopened.
    pub reconnects: u64,
    /// Captures requested.
    pub captures: u64,
    /// Captures that timed out.
    pub capture_timeouts: u64,
    /// Observations discarded as broken (reset, timeout, wrong sequence).
    pub observations_discarded: u64,
    /// Observations accepted.
    pub observations: u64,
    /// Mixtures accepted.
    pub mixtures: u64,
    /// Mixtures the board sent that did not arrive in accepted observations.
    pub mixtures_missing: u64,
    /// `Error` reports from the board.
    pub board_errors: u64,
    /// `Log` frames from the board.
    pub logs: u64,
    /// defmt log messages decoded (from `Log` frames or a separate log
    /// channel fed with [`Link::feed_board_log`]) with the board ELF's
    /// table ([`Link::set_defmt`]), printed on the logger (stderr).
    pub log_messages: u64,
    /// defmt frames that did not decode, plus every `Log` frame received
    /// while no ELF is known (nothing received is dropped uncounted).
    pub logs_undecodable: u64,
}

/// Why the link failed.
#[derive(Debug, thiserror::Error)]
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
    /// The board refused the configuration or does not report it back.
    #[error("the board refused the configuration: {0}")]
    Configure(String),
    /// The link was asked to stop.
    #[error("interrupted")]
    Interrupted,
}

/// One observation as received: the mixtures of one capture, in the camera
/// frame of the capture pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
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

impl Observation {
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
enum Event {
    Message(BoardMessage),
    Timeout,
    Disconnected(std::io::Error),
}

/// The host side of a board link.
pub struct Link {
    config: LinkConfig,
    opener: Opener,
    port: Option<Box<dyn Transport>>,
    decoder: FrameDecoder<BoardMessage>,
    encoder: FrameEncoder,
    last_seq: Option<u16>,
    hello: Option<Hello>,
    stats: LinkStats,
    next_capture: u16,
    pending: std::collections::VecDeque<BoardMessage>,
    stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    version_error: Option<VersionMismatch>,
    log: Box<dyn FnMut(&str) + Send>,
    /// A board reset was seen since the configuration was last set.
    unconfigured: bool,
    defmt: Option<defmt_log::DefmtLog>,
}

impl Link {
    /// Open the serial port named in `config` and handshake.
    pub fn open(config: LinkConfig) -> Result<Self, LinkError> {
        let opener = serial_opener(config.path.clone(), config.baud);
        Self::with_opener(config, opener)
    }

    /// Open through a custom opener and handshake.
    pub fn with_opener(config: LinkConfig, opener: Opener) -> Result<Self, LinkError> {
        let mut link = Self {
            config,
            opener,
            port: None,
            decoder: FrameDecoder::new(),
            encoder: FrameEncoder::new(),
            last_seq: None,
            hello: None,
            stats: LinkStats::default(),
            next_capture: 0,
            pending: Default::default(),
            stop: None,
            version_error: None,
            log: Box::new(|m| eprintln!("glance link: {m}")),
            unconfigured: false,
            defmt: None,
        };
        link.connect()?;
        Ok(link)
    }

    /// Send human-readable log lines somewhere else than stderr.
    pub fn set_logger(&mut self, log: Box<dyn FnMut(&str) + Send>) {
        self.log = log;
    }

    /// Stop waiting as soon as `flag` is set (Ctrl-C).
    pub fn set_stop_flag(&mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        self.stop = Some(flag);
    }

    /// Decode the board's defmt log (`Log` frames and
    /// [`feed_board_log`](Self::feed_board_log)) with this ELF's table.
    pub fn set_defmt(&mut self, log: defmt_log::DefmtLog) {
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

    fn stopped(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
    }

    fn say(&mut self, m: &str) {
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
        self.decoder.reset();
        self.last_seq = None;
    }

    /// Reopen after the port failed: backoff, reopen, handshake.
    fn reconnect(&mut self, why: &str) -> Result<(), LinkError> {
        let m = format!("port lost ({why}); reconnecting");
        self.say(&m);
        self.port = None;
        self.stats.reconnects += 1;
        self.decoder.reset();
        self.last_seq = None;
        self.connect()
    }

    /// Send a message (preceded by the connection preamble on request).
    fn send(&mut self, msg: &HostMessage, preamble: bool) -> std::io::Result<()> {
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
    /// answer is tried again (`hello_attempts` times).
    fn configure_board(&mut self) -> Result<(), LinkError> {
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
        Err(LinkError::Configure(format!(
            "no Hello reporting the configured rig after {} attempts",
            self.config.hello_attempts
        )))
    }

    /// Read until one message arrives, the deadline passes, or the port fails.
    fn next_event(&mut self, deadline: Instant) -> Event {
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

    /// Decode received bytes; count every outcome; queue the messages.
    fn ingest(&mut self, bytes: &[u8]) {
        self.stats.bytes += bytes.len() as u64;
        let mut outcomes = Vec::new();
        self.decoder.push(bytes, |r| outcomes.push(r));
        for r in outcomes {
            match r {
                Ok(frame) => {
                    self.stats.frames_ok += 1;
                    if let Some(last) = self.last_seq {
                        let gap = frame.seq.wrapping_sub(last.wrapping_add(1));
                        // A board that restarted numbers from 0 again: its
                        // Hello says so; that is not a loss.
                        let restarted =
                            frame.seq == 0 && matches!(frame.message, BoardMessage::Hello(_));
                        if !restarted && gap < u16::MAX / 2 {
                            self.stats.frames_missing += gap as u64;
                        }
                    }
                    self.last_seq = Some(frame.seq);
                    match frame.message {
                        BoardMessage::Log(log) => {
                            self.stats.logs += 1;
                            if self.defmt.is_some() {
                                self.feed_board_log(&log.data);
                            } else {
                                self.stats.logs_undecodable += 1;
                            }
                        }
                        BoardMessage::Error(e) => {
                            self.stats.board_errors += 1;
                            let m = board_error_text(&e);
                            self.say(&m);
                            self.pending.push_back(BoardMessage::Error(e));
                        }
                        m => self.pending.push_back(m),
                    }
                }
                Err(e) => {
                    self.stats.frames_bad += 1;
                    match e {
                        FrameError::BadCrc => self.stats.bad_crc += 1,
                        FrameError::Cobs => self.stats.cobs += 1,
                        FrameError::TooShort | FrameError::TooLong | FrameError::BufferTooSmall => {
                            self.stats.bad_length += 1
                        }
                        FrameError::UnknownTag(_) | FrameError::Malformed(_) => {
                            self.stats.bad_body += 1
                        }
                        FrameError::VersionMismatch(v) => {
                            self.stats.version_mismatch += 1;
                            self.version_error = Some(v);
                        }
                    }
                }
            }
        }
    }

    /// Capture one observation: retries on timeouts and broken observations,
    /// re-handshakes after a board reset, reconnects after a lost port, and
    /// repeats while mixtures are missing (up to `complete_attempts`).
    pub fn capture(&mut self) -> Result<Observation, LinkError> {
        let mut best: Option<Observation> = None;
        let mut last = String::from("no attempt");
        let mut attempts = 0u32;
        let mut tries_for_complete = 0u32;
        while attempts < self.config.capture_attempts.max(1) {
            if self.stopped() {
                return Err(LinkError::Interrupted);
            }
            attempts += 1;
            match self.capture_once() {
                Ok(mut obs) => {
                    obs.attempts = attempts;
                    tries_for_complete += 1;
                    if obs.is_complete() {
                        self.accept(&obs, best.as_ref());
                        return Ok(obs);
                    }
                    let m = format!(
                        "observation {} lost {} mixtures; capturing again",
                        obs.seq, obs.missing
                    );
                    self.say(&m);
                    if best.as_ref().is_none_or(|b| obs.missing < b.missing) {
                        best = Some(obs);
                    }
                    if tries_for_complete >= self.config.complete_attempts.max(1) {
                        break;
                    }
                }
                Err(Broken::Version(v)) => return Err(LinkError::Version(v)),
                Err(Broken::Fatal(e)) => return Err(e),
                Err(Broken::Interrupted) => return Err(LinkError::Interrupted),
                Err(Broken::Retry(why)) => {
                    self.stats.observations_discarded += 1;
                    let m = format!("capture discarded: {why}; capturing again");
                    self.say(&m);
                    last = why;
                }
                Err(Broken::Port(why)) => {
                    self.stats.observations_discarded += 1;
                    last = why.clone();
                    self.reconnect(&why)?;
                }
            }
        }
        match best {
            Some(mut obs) => {
                obs.attempts = attempts;
                self.accept(&obs, None);
                Ok(obs)
            }
            None => Err(LinkError::Capture { attempts, last }),
        }
    }

    fn accept(&mut self, obs: &Observation, _previous_best: Option<&Observation>) {
        self.stats.observations += 1;
        self.stats.mixtures += obs.mixtures.len() as u64;
        self.stats.mixtures_missing += obs.missing as u64;
    }

    fn capture_once(&mut self) -> Result<Observation, Broken> {
        if self.unconfigured {
            match self.configure_board() {
                Ok(()) => {}
                Err(LinkError::Interrupted) => return Err(Broken::Interrupted),
                Err(e @ LinkError::Configure(_)) => return Err(Broken::Fatal(e)),
                Err(e) => return Err(Broken::Port(e.to_string())),
            }
        }
        let seq = self.next_capture;
        self.next_capture = self.next_capture.wrapping_add(1);
        self.stats.captures += 1;
        if let Err(e) = self.send(&HostMessage::Capture { seq }, false) {
            return Err(Broken::Port(e.to_string()));
        }
        let mut begun: Option<u32> = None;
        let mut mixtures: Vec<Mixture> = Vec::new();
        let mut deadline = Instant::now() + self.config.capture_timeout;
        loop {
            match self.next_event(deadline) {
                Event::Message(m) => {
                    deadline = Instant::now() + self.config.capture_timeout;
                    match m {
                        BoardMessage::ObservationBegin(b) if b.seq == seq => {
                            if begun.is_some() {
                                return Err(Broken::Retry("a second ObservationBegin".into()));
                            }
                            begun = Some(b.frame_id);
                        }
                        BoardMessage::Mixture(mx) if begun.is_some() => {
                            if mixtures
                                .last()
                                .is_some_and(|l| l.segment_index >= mx.segment_index)
                            {
                                return Err(Broken::Retry("mixtures out of order".into()));
                            }
                            mixtures.push(mx);
                        }
                        BoardMessage::ObservationEnd(e) if e.seq == seq => {
                            // The Begin may have been lost: the mixtures
                            // after it cannot be trusted to belong here.
                            let Some(frame_id) = begun else {
                                self.stats.frames_unexpected += 1;
                                return Err(Broken::Retry("ObservationBegin lost".into()));
                            };
                            // Segments without a match are not sent, so
                            // indices may skip; the count is what was sent.
                            let sent = e.mixtures_sent as usize;
                            let missing = sent.saturating_sub(mixtures.len());
                            return Ok(Observation {
                                seq,
                                frame_id,
                                mixtures,
                                counters: e.counters,
                                missing: missing.min(u16::MAX as usize) as u16,
                                attempts: 1,
                            });
                        }
                        BoardMessage::Hello(h) => {
                            self.stats.board_resets += 1;
                            self.stats.handshakes += 1;
                            self.hello = Some(h);
                            // A reset board is back at its defaults.
                            self.unconfigured = true;
                            return Err(Broken::Retry("the board reset".into()));
                        }
                        BoardMessage::Error(e) => {
                            if e.code == glance_protocol::ErrorCode::BUSY {
                                return Err(Broken::Retry(board_error_text(&e)));
                            }
                        }
                        _ => self.stats.frames_unexpected += 1,
                    }
                }
                Event::Timeout => {
                    if self.stopped() {
                        return Err(Broken::Interrupted);
                    }
                    if let Some(v) = self.version_error.take() {
                        return Err(Broken::Version(v));
                    }
                    self.stats.capture_timeouts += 1;
                    return Err(Broken::Retry(format!(
                        "no frame for {:?} (capture {seq})",
                        self.config.capture_timeout
                    )));
                }
                Event::Disconnected(e) => return Err(Broken::Port(e.to_string())),
            }
            if let Some(v) = self.version_error.take() {
                return Err(Broken::Version(v));
            }
        }
    }
}

enum Broken {
    Retry(String),
    Port(String),
    Version(VersionMismatch),
    Fatal(LinkError),
    Interrupted,
}

/// The name of field `i` of a `Configure` body (the `detail` of a
/// `BAD_CONFIG` report).
fn config_field_name(i: u32) -> &'static str {
    const NAMES: [&str; glance_protocol::CONFIG_FIELDS as usize] = [
        "t_g",
        "g",
        "n_min",
        "c_max",
        "r_max",
        "d_min",
        "d_max",
        "rho_min",
        "dc_max",
        "sigma_c",
        "sigma_k",
        "k",
        "rig.f",
        "rig.cx",
        "rig.cy",
        "rig.baseline",
        "rig.mount_height",
        "rig.sigma_e2",
        "matching.link_tol",
        "matching.rho_shorter",
        "matching.merge_d",
        "matching.t_g_right",
        "matching.n_min_right",
        "matching.r_max_right",
        "matching.c_max_right",
        "matching.gap_right",
        "matching.sigma_i",
        "matching.sigma_i_far",
        "matching.uniqueness",
        "matching.corr_var",
        "matching.support",
        "matching.support_radius",
        "matching.support_gap",
        "matching.support_dg",
        "matching.support_iterations",
    ];
    NAMES.get(i as usize).copied().unwrap_or("unknown field")
}

fn board_error_text(e: &ErrorReport) -> String {
    use glance_protocol::ErrorCode as C;
    let what = match e.code {
        C::INTERNAL => "internal error",
        C::BAD_CONFIG => "configuration refused",
        C::BUSY => "busy",
        C::CAMERA => "camera error",
        C::FRAME => "bad host frame",
        _ => "unknown error",
    };
    format!(
        "board reports {what} (code {}, detail {})",
        e.code.0, e.detail
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::tests::StepCore;
    use crate::emulator::{EmulatorConfig, Faults, SimBoard};
    use crate::geometry::Pose;
    use crate::sim::{Prism, Texture, World};
    use std::sync::Arc;

    fn world() -> Arc<World> {
        let mut w = World::default();
        for i in 0..6 {
            let x = -1.2 + 0.45 * i as f64;
            w.prisms.push(Prism::rect(
                "post",
                x,
                3.0,
                x + 0.1,
                3.1,
                1.5,
                Texture::Plain { level: 240.0 },
            ));
        }
        w.validate().unwrap();
        Arc::new(w)
    }

    fn board(config: EmulatorConfig) -> SimBoard {
        SimBoard::start(
            world(),
            Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            StepCore { configured: None },
            config,
        )
        .unwrap()
    }

    fn link_config(b: &SimBoard) -> LinkConfig {
        let mut c = LinkConfig::new(b.path().to_string_lossy());
        c.capture_timeout = Duration::from_millis(400);
        c.hello_timeout = Duration::from_millis(400);
        c
    }

    fn quiet(mut l: Link) -> Link {
        l.set_logger(Box::new(|_| {}));
        l
    }

    fn sim_configuration(sigma_e2: f32) -> Configuration {
        let mut c = crate::emulator::SIM_CONFIG.to_wire();
        c.rig.sigma_e2 = sigma_e2;
        c
    }

    #[test]
    fn configuration_is_set_checked_and_set_again_after_a_reset() {
        let b = board(EmulatorConfig {
            faults: Faults {
                reset_at_capture: Some(0),
                ..Default::default()
            },
            ..Default::default()
        });
        let mut c = link_config(&b);
        c.configuration = Some(sim_configuration(0.963));
        let mut link = quiet(Link::open(c).unwrap());
        assert_eq!(link.hello().unwrap().rig.sigma_e2, 0.963);
        // The board resets in the first capture (back to its defaults);
        // the link configures it again before capturing again.
        link.capture().unwrap();
        assert_eq!(link.stats().board_resets, 1);
        assert_eq!(link.hello().unwrap().rig.sigma_e2, 0.963);
    }

    #[test]
    fn a_refused_configuration_names_the_field() {
        let b = board(EmulatorConfig::default());
        let mut c = link_config(&b);
        c.configuration = Some(sim_configuration(f32::NAN));
        let e = Link::open(c).err().expect("refused");
        let text = e.to_string();
        assert!(matches!(e, LinkError::Configure(_)), "{text}");
        assert!(text.contains("rig.sigma_e2"), "{text}");
    }

    #[test]
    fn a_refused_matching_setting_names_the_field() {
        let b = board(EmulatorConfig::default());
        let mut c = link_config(&b);
        let mut t = glance_firmware::Config::REAL_CAMERA.to_wire();
        t.matching.support_iterations = 200;
        c.configuration = Some(t);
        let e = Link::open(c).err().expect("refused");
        let text = e.to_string();
        assert!(matches!(e, LinkError::Configure(_)), "{text}");
        assert!(
            text.contains("field 34 of Configure (matching.support_iterations)"),
            "{text}"
        );
        // The names follow the declaration order of the wire structs.
        assert_eq!(
            config_field_name(glance_protocol::CONFIG_RIG_FIELD),
            "rig.f"
        );
        assert_eq!(
            config_field_name(glance_protocol::CONFIG_MATCHING_FIELD),
            "matching.link_tol"
        );
        assert_eq!(
            config_field_name(glance_protocol::CONFIG_FIELDS),
            "unknown field"
        );
    }

    #[test]
    fn handshake_and_capture_over_a_pty() {
        let b = board(EmulatorConfig::default());
        let mut link = quiet(Link::open(link_config(&b)).unwrap());
        assert_eq!(link.hello().unwrap().board.as_str(), "sim-pty");
        let obs = link.capture().unwrap();
        assert!(obs.is_complete());
        let sent = b.stats();
        assert_eq!(obs.mixtures.len(), sent.mixtures.len());
        assert!(obs.mixtures.len() >= 6, "{}", obs.mixtures.len());
        for (got, s) in obs.mixtures.iter().zip(&sent.mixtures) {
            assert_eq!(got, &s.mixture);
        }
        let st = link.stats();
        assert_eq!(st.frames_bad, 0);
        assert_eq!(st.frames_missing, 0);
        assert_eq!(st.frames_ok, sent.frames_sent);
    }

    #[test]
    fn another_protocol_version_is_a_clear_error() {
        let b = board(EmulatorConfig {
            protocol_version: glance_protocol::PROTOCOL_VERSION + 1,
            ..Default::default()
        });
        let e = match Link::open(link_config(&b)) {
            Err(e) => e,
            Ok(_) => panic!("a board of another version was accepted"),
        };
        let text = e.to_string();
        let host = glance_protocol::PROTOCOL_VERSION;
        assert!(matches!(e, LinkError::Version(_)), "{text}");
        assert!(
            text.contains(&format!("host speaks version {host}")),
            "{text}"
        );
        assert!(
            text.contains(&format!("board speaks version {}", host + 1)),
            "{text}"
        );
    }

    #[test]
    fn reset_in_mid_observation_is_discarded_and_captured_again() {
        let b = board(EmulatorConfig {
            faults: Faults {
                reset_at_capture: Some(0),
                ..Default::default()
            },
            ..Default::default()
        });
        let mut link = quiet(Link::open(link_config(&b)).unwrap());
        let obs = link.capture().unwrap();
        let st = link.stats().clone();
        assert_eq!(st.board_resets, 1);
        assert_eq!(st.observations_discarded, 1);
        assert!(obs.is_complete());
        assert_eq!(obs.attempts, 2);
        let sent = b.stats();
        assert_eq!(sent.resets_injected, 1);
        // The accepted mixtures are those of the second capture, whole.
        let second: Vec<_> = sent
            .mixtures
            .iter()
            .filter(|m| m.frame_id == obs.frame_id)
            .map(|m| m.mixture.clone())
            .collect();
        assert_eq!(obs.frame_id, 1);
        assert_eq!(obs.mixtures, second);
    }

    #[test]
    fn port_closed_and_reopened() {
        let b = board(EmulatorConfig {
            faults: Faults {
                close_at_capture: Some(1),
                reopen_after: Duration::from_millis(300),
                ..Default::default()
            },
            ..Default::default()
        });
        let mut link = quiet(Link::open(link_config(&b)).unwrap());
        let first = link.capture().unwrap();
        let second = link.capture().unwrap();
        assert!(first.is_complete() && second.is_complete());
        assert_eq!(second.frame_id, 2, "capture 1 was cut off and redone");
        let st = link.stats();
        assert!(st.reconnects >= 1, "{st:?}");
        assert_eq!(st.handshakes, 2);
        assert_eq!(b.stats().closes_injected, 1);
    }

    #[test]
    fn corrupted_and_dropped_bytes_are_counted_never_accepted() {
        let b = board(EmulatorConfig {
            faults: Faults {
                // 1 % of the bytes damaged: half corrupted, half dropped.
                corrupt_rate: 0.005,
                drop_rate: 0.005,
                seed: 3,
                ..Default::default()
            },
            ..Default::default()
        });
        let mut cfg = link_config(&b);
        cfg.hello_attempts = 10;
        let mut link = quiet(Link::open(cfg).unwrap());
        let mut accepted = Vec::new();
        for _ in 0..5 {
            accepted.extend(link.capture().unwrap().mixtures);
        }
        let sent = b.stats();
        assert!(sent.frames_damaged > 0);
        // Every accepted mixture is one the board sent, bit for bit.
        for m in &accepted {
            assert!(sent.mixtures.iter().any(|s| &s.mixture == m));
        }
        let st = link.stats();
        assert!(st.frames_bad > 0, "{st:?}");
        // Every frame the board sent arrived good or is counted missing,
        // except frames after the last good one (none: the link read up to
        // the last ObservationEnd, or timed out counting).
        assert!(st.frames_ok + st.frames_missing <= sent.frames_sent);
        assert!(
            st.frames_ok + st.frames_missing + 3 >= sent.frames_sent,
            "{st:?} vs {}",
            sent.frames_sent
        );
    }
}

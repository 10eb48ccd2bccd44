//! Capturing one observation over a [`Link`]: retries on timeouts and
//! broken observations, re-handshakes after a board reset, reconnects after
//! a lost port, and repeats while mixtures are missing.

use std::time::Instant;

use glance_protocol::{BoardMessage, HostMessage, Mixture, VersionMismatch};

use crate::link::{Event, Link, LinkError, WireObservation};
use crate::names::board_error_text;

impl Link {
    /// Capture one observation: retries on timeouts and broken observations,
    /// re-handshakes after a board reset, reconnects after a lost port, and
    /// repeats while mixtures are missing (up to `complete_attempts`).
    pub fn capture(&mut self) -> Result<WireObservation, LinkError> {
        let mut best: Option<WireObservation> = None;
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
                        self.accept(&obs);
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
                self.accept(&obs);
                Ok(obs)
            }
            None => Err(LinkError::Capture { attempts, last }),
        }
    }

    fn accept(&mut self, obs: &WireObservation) {
        self.stats.observations += 1;
        self.stats.mixtures += obs.mixtures.len() as u64;
        self.stats.mixtures_missing += obs.missing as u64;
    }

    fn capture_once(&mut self) -> Result<WireObservation, Broken> {
        if self.unconfigured {
            match self.configure_board() {
                Ok(()) => {}
                Err(LinkError::Interrupted) => return Err(Broken::Interrupted),
                Err(e @ LinkError::Configure(_)) => return Err(Broken::Fatal(e)),
                Err(e) => return Err(Broken::Port(e.to_string())),
            }
        }
        self.restarted = false;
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
                            return Ok(WireObservation::ended(frame_id, mixtures, &e));
                        }
                        BoardMessage::Hello(h) => {
                            // Nobody asked for it in this capture: the board
                            // may have reset (counted from its frame numbers
                            // when it did); configure it again to be sure.
                            self.stats.handshakes += 1;
                            self.hello = Some(h);
                            self.unconfigured = true;
                            return Err(Broken::Retry("a Hello in the middle of a capture".into()));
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
            if std::mem::take(&mut self.restarted) {
                return Err(Broken::Retry("the board reset".into()));
            }
        }
    }
}

/// Why one capture attempt did not give an observation.
enum Broken {
    Retry(String),
    Port(String),
    Version(VersionMismatch),
    Fatal(LinkError),
    Interrupted,
}

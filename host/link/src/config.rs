//! The settings of a link ([`LinkConfig`]).

use std::time::Duration;

use glance_protocol::Configuration;

/// Settings of a link.
#[derive(Clone, Debug)]
#[non_exhaustive]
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
    /// [`Link::capture`](crate::Link::capture) fails.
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

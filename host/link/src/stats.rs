//! What a link saw ([`LinkStats`]): every byte received is counted in
//! exactly one frame outcome.

use serde::{Deserialize, Serialize};

/// Everything the link saw. Every byte received ends up in exactly one
/// frame outcome: a good frame (`frames_ok`, of which `frames_refused`
/// carried unusable values), a rejected one
/// (`frames_bad`, by kind in `decoder`), or the tail of a frame cut off by
/// a reconnect (`bytes_cut`). Frames the board sent that never arrived are
/// counted from the gaps in the frame sequence numbers (`frames_missing`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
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
    /// Frames that decoded but carry values the host cannot use (a
    /// `Hello` whose rig has a NaN, an infinity or a value out of range,
    /// `wire::rig_params_problem`): refused, never used.
    pub frames_refused: u64,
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
    /// channel fed with [`Link::feed_board_log`](crate::Link::feed_board_log)) with the board ELF's
    /// table ([`Link::set_defmt`](crate::Link::set_defmt)), printed on the logger (stderr).
    pub log_messages: u64,
    /// defmt frames that did not decode, plus every `Log` frame received
    /// while no ELF is known (nothing received is dropped uncounted).
    pub logs_undecodable: u64,
}

//! glance wire protocol: what a board and the host say to each other over
//! the serial link, and how it is framed.
//!
//! `#![no_std]`, no heap: every container is a `heapless` one whose
//! capacity is a named constant below. The crate does no I/O; senders
//! encode into their own buffers, receivers push the bytes they read.
//!
//! - [`message`]: the messages. Board → host [`BoardMessage`]: `Hello`
//!   (version, name, firmware version, [`RigParams`], [`Capacities`]),
//!   `ObservationBegin`, one [`Mixture`] per left segment (with its
//!   `p_none`),
//!   `ObservationEnd` with [`Counters`], `Log`, `Error`, `Pong`.
//!   Host → board [`HostMessage`]: `Configure(`[`Configuration`]`)`
//!   ([`Thresholds`], [`RigSettings`] and [`MatchingSettings`]),
//!   `Capture { seq }`, `Ping { nonce }`, `Reset`, `Identify`. Explicit
//!   append-only one-byte tags ([`message::tag`]).
//! - [`hypothesis`]: [`WireHypothesis`], the compact (≈ 12 byte) weight,
//!   mean and SPD covariance of one stereo hypothesis, with its precision
//!   table.
//! - [`frame`]: COBS frames with tag, sequence number, postcard body and
//!   CRC-32; [`encode_frame`], [`FrameEncoder`] (and
//!   [`encode_mixture_frame`], the firmware's path for mixtures, built in
//!   place in the caller's buffer), [`FrameDecoder`] with typed
//!   [`FrameError`]s counted in [`DecoderStats`].
//! - [`version`]: [`check_version`] for the handshake.
//! - [`fmath`]: `roundf`, bit for bit `libm`'s, for the encoders (and the
//!   firmware).
//!
//! # A conversation
//!
//! ```text
//! host                                    board
//!  | 00 (preamble)      ───────────────▶  |
//!  | Identify           ───────────────▶  |
//!  |                    ◀───────────────  | 00 (preamble), Hello   → check_version
//!  | Configure(..)      ───────────────▶  |
//!  | Capture { seq: 7 } ───────────────▶  |
//!  |                    ◀───────────────  | ObservationBegin { seq: 7, .. }
//!  |                    ◀───────────────  | Mixture × n
//!  |                    ◀───────────────  | ObservationEnd { seq: 7, mixtures_sent: n, counters }
//! ```
//!
//! ```
//! use glance_protocol::*;
//! // Board side: encode a mixture of one hypothesis.
//! let h = WireHypothesis::encode(1.0, [0.1, 2.0], [[1e-4, 2e-5], [2e-5, 4e-4]]).unwrap();
//! let mut mixture = Mixture::default();
//! mixture.hypotheses.push(h).unwrap();
//! let mut buf = [0u8; MAX_FRAME_LEN];
//! let wire = encode_frame(0, &BoardMessage::Mixture(mixture.clone()), &mut buf).unwrap();
//!
//! // Host side: decode whatever chunks arrive.
//! let mut decoder = FrameDecoder::<BoardMessage>::new();
//! let frames: Vec<_> = decoder.feed(wire).collect();
//! assert_eq!(frames.len(), 1);
//! assert_eq!(frames[0].as_ref().unwrap().message, BoardMessage::Mixture(mixture));
//! ```
//!
//! # Features
//! - `std`: `std::error::Error` for the error types, `encode_frame_vec` (encode into a new `Vec`).
//! - `defmt`: `defmt::Format` for every wire type.
//!
//! # Fuzzing
//! `protocol/fuzz` holds a cargo-fuzz target for the decoder; see
//! `protocol/README.md`.
#![no_std]
// No unwrap, expect or panic outside the tests: every failure is a value.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod fmath;
pub mod frame;
pub mod hypothesis;
pub mod message;
pub mod version;

#[cfg(test)]
mod testkit;
#[cfg(test)]
mod tests;

/// Protocol version spoken by this crate (the first field of `Hello`).
/// Version 2: `Configure` carries a [`Configuration`] (thresholds and
/// rig) instead of [`Thresholds`] alone. Version 3: the [`Configuration`]
/// also carries [`MatchingSettings`] (every firmware tunable beyond the contract),
/// so a host can set any firmware preset. Version 4: a [`Mixture`] ends
/// with `none_q16` (its `p_none`, "none of these", ×65535) and the
/// [`MatchingSettings`] with the seven weights of the firmware's model of
/// it (`Configure` fields 35–41).
pub const PROTOCOL_VERSION: u16 = 4;

/// `K`: the most hypotheses a mixture carries.
pub const MAX_HYPOTHESES: usize = 4;
/// Longest board name in `Hello`, bytes of UTF-8.
pub const MAX_BOARD_NAME: usize = 32;
/// Most defmt bytes in one `Log` message.
pub const MAX_LOG: usize = 192;
/// Longest encoded frame, delimiter included: every message fits (checked
/// by the tests with worst-case messages). A [`FrameDecoder`] of this size
/// accepts everything a conforming peer sends.
pub const MAX_FRAME_LEN: usize = 256;

#[cfg(feature = "std")]
pub use frame::encode_frame_vec;
pub use frame::{
    decode_frame, encode_frame, encode_mixture_frame, encode_raw_frame, DecoderStats, Feed, Frame,
    FrameDecoder, FrameEncoder, FrameError, CONNECTION_PREAMBLE, DELIMITER,
};
pub use hypothesis::{EncodeError, WireHypothesis};
pub use message::{
    BoardMessage, Capacities, Configuration, Counters, ErrorCode, ErrorReport, FirmwareVersion,
    Hello, HostMessage, Log, MatchingSettings, Mixture, ObservationBegin, ObservationEnd, Polarity,
    Pong, RigParams, RigSettings, SegmentGeometry, Thresholds, WireMessage, CONFIG_FIELDS,
    CONFIG_MATCHING_FIELD, CONFIG_NONE_FIELD, CONFIG_RIG_FIELD,
};
pub use version::{check_version, VersionMismatch};

//! Framing: how one message becomes bytes on the serial link and back.
//!
//! This module owns the frame layout, the COBS byte stuffing, the CRC and
//! the receive-side [`FrameDecoder`]. It does no I/O: senders encode into a
//! caller's buffer ([`encode_frame`], [`FrameEncoder`]) and receivers push
//! whatever byte chunks their link delivered ([`FrameDecoder::push`],
//! [`FrameDecoder::feed`]). A frame is built in place: the raw bytes go
//! into the buffer from its second byte, then one pass computes the CRC
//! (a 256-entry table) and one turns the zeros into COBS code bytes, so
//! the data bytes never move (a `Mixture` body is written field by field,
//! the bytes of its derived postcard encoding).
//!
//! # Layout
//!
//! Before stuffing, a frame is
//!
//! ```text
//! +-----+-----------+---------------------+-------------------+
//! | tag | seq       | body                | CRC-32            |
//! | u8  | u16 LE    | postcard, 0.. bytes | u32 LE            |
//! +-----+-----------+---------------------+-------------------+
//! ```
//!
//! - `tag`: which message (see [`crate::message`] for the numbering);
//! - `seq`: the sender's frame counter, +1 per frame (wrapping), so the
//!   receiver can count lost frames ([`DecoderStats::seq_gaps`]);
//!   observation sequence numbers travel in the bodies;
//! - `body`: the postcard encoding of the message's payload;
//! - CRC-32/ISO-HDLC (the zlib/Ethernet CRC) of `tag`, `seq` and `body`.
//!
//! That is COBS-encoded (consistent overhead byte stuffing: no `0x00`
//! inside, one byte of overhead per 254) and terminated by one `0x00`.
//! A sender starts every connection with a lone `0x00`
//! ([`CONNECTION_PREAMBLE`]) so that a half-received frame left over on the
//! other side is terminated and dropped, not glued to the first real frame.
//! Empty frames (two delimiters in a row) are ignored.
//!
//! # Receiving
//!
//! [`FrameDecoder`] accumulates at most `N` stuffed bytes. At a `0x00` it
//! decodes the COBS, checks length, CRC, tag and body, and yields
//! `Ok(Frame)` or one typed [`FrameError`]; every outcome is counted in
//! [`DecoderStats`]. A frame longer than `N` yields
//! [`FrameError::TooLong`] the moment it overflows and everything up to
//! the next `0x00` is discarded — the tail of an oversized frame is never
//! decoded, and even if it were, its CRC and tag would have to check. The
//! decoder never panics and needs no allocation.
//!
//! # Worked example
//!
//! `Pong { nonce: 0x1234_5678 }` as frame `seq = 0x0102`:
//!
//! ```text
//! raw:   07                  tag PONG
//!        02 01               seq 0x0102, little-endian
//!        f8 ac d1 91 01      body: varint(0x12345678)
//!        17 7d cb df         CRC-32 0xdfcb7d17 of the 8 bytes above, LE
//! COBS:  0d 07 02 01 f8 ac d1 91 01 17 7d cb df   (no zero: one block of 12, code 0x0d)
//! wire:  0d 07 02 01 f8 ac d1 91 01 17 7d cb df 00
//! ```
//!
//! and `Capture { seq: 0 }` as frame `seq = 0`, which shows the stuffing
//! of zeros:
//!
//! ```text
//! raw:   82 00 00 00 ac a1 14 66     tag, seq 0, body varint(0), CRC 0x6614a1ac
//! wire:  02 82 01 01 05 ac a1 14 66 00
//! ```
//!
//! Both are golden vectors, checked here and in the tests:
//!
//! ```
//! use glance_protocol::{encode_frame, BoardMessage, FrameDecoder, HostMessage, Pong};
//! let mut buf = [0u8; 64];
//! let pong = BoardMessage::Pong(Pong { nonce: 0x1234_5678 });
//! let wire = encode_frame(0x0102, &pong, &mut buf).unwrap();
//! assert_eq!(
//!     wire,
//!     &[0x0d, 0x07, 0x02, 0x01, 0xf8, 0xac, 0xd1, 0x91, 0x01, 0x17, 0x7d, 0xcb, 0xdf, 0x00]
//! );
//! let wire2 = [0x02, 0x82, 0x01, 0x01, 0x05, 0xac, 0xa1, 0x14, 0x66, 0x00];
//! assert_eq!(encode_frame(0, &HostMessage::Capture { seq: 0 }, &mut buf).unwrap(), &wire2);
//!
//! // Decoding: garbage, the connection preamble, then the frame in two chunks.
//! let mut dec = FrameDecoder::<BoardMessage>::new();
//! let mut got = Vec::new();
//! dec.push(&[0x13, 0x37, 0x00, 0x00, 0x0d, 0x07, 0x02], |r| got.push(r));
//! dec.push(&[0x01, 0xf8, 0xac, 0xd1, 0x91, 0x01, 0x17, 0x7d, 0xcb, 0xdf, 0x00], |r| got.push(r));
//! assert!(got[0].is_err()); // the garbage
//! let frame = got[1].as_ref().unwrap();
//! assert_eq!((frame.seq, &frame.message), (0x0102, &pong));
//! assert_eq!(dec.stats().frames, 1);
//! ```

mod decode;
mod encode;

pub use decode::{decode_frame, DecoderStats, Feed, FrameDecoder};
#[cfg(feature = "std")]
pub use encode::encode_frame_vec;
pub use encode::{encode_frame, encode_mixture_frame, encode_raw_frame, BodyWriter, FrameEncoder};

use core::fmt;

use crate::version::VersionMismatch;

/// The frame delimiter.
pub const DELIMITER: u8 = 0x00;
/// What a sender writes first on every new connection (see module docs).
pub const CONNECTION_PREAMBLE: [u8; 1] = [DELIMITER];
/// Bytes of `tag` + `seq`.
pub const HEADER_LEN: usize = 3;
/// Bytes of the CRC.
pub const CRC_LEN: usize = 4;

/// The frame CRC, CRC-32/ISO-HDLC (reflected polynomial `0xEDB88320`,
/// initial value and final XOR `0xFFFF_FFFF`), four bytes per step with
/// four tables ("slicing by 4": table `k` advances a byte by `k` more
/// bytes of zeros; 4 KiB of flash).
const CRC_TABLES: [[u32; 256]; 4] = crc_tables();

const fn crc_tables() -> [[u32; 256]; 4] {
    let mut t = [[0u32; 256]; 4];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
            k += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut k = 1;
    while k < 4 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
}

/// CRC-32/ISO-HDLC of `bytes`.
pub(crate) fn crc32(bytes: &[u8]) -> u32 {
    let [t0, t1, t2, t3] = &CRC_TABLES;
    let mut crc = !0u32;
    let mut words = bytes.chunks_exact(4);
    for w in &mut words {
        crc ^= u32::from_le_bytes([w[0], w[1], w[2], w[3]]);
        crc = t3[(crc & 0xFF) as usize]
            ^ t2[((crc >> 8) & 0xFF) as usize]
            ^ t1[((crc >> 16) & 0xFF) as usize]
            ^ t0[(crc >> 24) as usize];
    }
    for &b in words.remainder() {
        crc = t0[((crc as u8) ^ b) as usize] ^ (crc >> 8);
    }
    !crc
}

/// The position of the first zero byte of `bytes`, a word at a time (a
/// word has a zero byte exactly when `(w − 0x01…01) & !w & 0x80…80 != 0`,
/// and the lowest byte that test flags is the first zero: a flag above a
/// zero byte can come from its borrow, never one below).
#[inline(always)]
fn first_zero(bytes: &[u8]) -> Option<usize> {
    let mut words = bytes.chunks_exact(4);
    let mut at = 0;
    for c in &mut words {
        let w = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        let flags = w.wrapping_sub(0x0101_0101) & !w & 0x8080_8080;
        if flags != 0 {
            return Some(at + (flags.trailing_zeros() / 8) as usize);
        }
        at += 4;
    }
    words
        .remainder()
        .iter()
        .position(|&b| b == 0)
        .map(|k| at + k)
}

/// Why a frame could not be built or was rejected.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrameError {
    /// (Encoding) the output buffer is too small for the frame.
    BufferTooSmall,
    /// More bytes than the decoder's buffer arrived without a delimiter;
    /// the rest of that frame is discarded.
    TooLong,
    /// The COBS stuffing is invalid (a block runs past the frame's end, or
    /// the frame is not in canonical form).
    Cobs,
    /// Fewer bytes than a header and a CRC (a truncated frame).
    TooShort,
    /// The CRC does not match.
    BadCrc,
    /// The CRC checks but the tag is not a message of this direction.
    UnknownTag(u8),
    /// The CRC and tag check but the body does not decode (or has
    /// trailing bytes); carries the tag.
    Malformed(u8),
    /// A `Hello` announced an incompatible protocol version.
    VersionMismatch(VersionMismatch),
}

impl FrameError {
    /// A stable number for this error kind (for
    /// [`ErrorCode::FRAME`](crate::ErrorCode::FRAME) reports): 1
    /// `BufferTooSmall`, 2 `TooLong`, 3 `Cobs`, 4 `TooShort`, 5 `BadCrc`,
    /// 6 `UnknownTag`, 7 `Malformed`, 8 `VersionMismatch`.
    pub fn code(&self) -> u8 {
        match self {
            FrameError::BufferTooSmall => 1,
            FrameError::TooLong => 2,
            FrameError::Cobs => 3,
            FrameError::TooShort => 4,
            FrameError::BadCrc => 5,
            FrameError::UnknownTag(_) => 6,
            FrameError::Malformed(_) => 7,
            FrameError::VersionMismatch(_) => 8,
        }
    }
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameError::BufferTooSmall => f.write_str("frame does not fit the output buffer"),
            FrameError::TooLong => f.write_str("frame too long for the receive buffer; skipped"),
            FrameError::Cobs => f.write_str("frame has invalid COBS stuffing"),
            FrameError::TooShort => f.write_str("frame shorter than header and CRC"),
            FrameError::BadCrc => f.write_str("frame CRC mismatch"),
            FrameError::UnknownTag(t) => write!(f, "unknown message tag 0x{t:02x}"),
            FrameError::Malformed(t) => write!(f, "malformed body of message tag 0x{t:02x}"),
            FrameError::VersionMismatch(v) => v.fmt(f),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FrameError {}

/// A received message with its frame sequence number.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Frame<M> {
    /// The sender's frame counter.
    pub seq: u16,
    /// The message.
    pub message: M,
}

#[cfg(test)]
mod first_zero_tests {
    use super::first_zero;

    /// The word-at-a-time search finds the first zero byte as a plain
    /// search does: every 4-byte word over the bytes that stress the
    /// borrow (0, 1, 0x7F, 0x80, 0x81, 0xFF), in slices of every length
    /// and offset within a longer buffer.
    #[test]
    fn first_zero_is_the_plain_search() {
        let bytes = [0u8, 1, 0x7F, 0x80, 0x81, 0xFF];
        let mut checked = 0;
        for i in (0..bytes.len().pow(6)).step_by(if cfg!(miri) { 101 } else { 1 }) {
            let mut buf = [0u8; 6];
            let mut k = i;
            for b in buf.iter_mut() {
                *b = bytes[k % bytes.len()];
                k /= bytes.len();
            }
            for start in 0..buf.len() {
                for end in start..=buf.len() {
                    let s = &buf[start..end];
                    assert_eq!(first_zero(s), s.iter().position(|&b| b == 0), "{s:?}");
                    checked += 1;
                }
            }
        }
        assert!(checked > if cfg!(miri) { 1_000 } else { 100_000 });
    }
}

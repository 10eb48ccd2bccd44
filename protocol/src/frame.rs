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

use core::fmt;
use core::marker::PhantomData;

use serde::Serialize;

use crate::message::{Mixture, WireMessage};
use crate::version::VersionMismatch;
use crate::MAX_FRAME_LEN;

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

/// Where a [`BodyWriter`] puts the first raw byte: byte 0 is the first
/// COBS code byte, so the stuffed frame is the raw one with its zeros
/// replaced (see [`BodyWriter::finish`]).
const RAW_AT: usize = 1;

/// Builds a frame in the caller's buffer: the raw bytes (tag, seq, body,
/// CRC) go in first, from [`RAW_AT`], and [`finish`](Self::finish) then
/// stuffs them in place, so no second buffer is needed. Used through
/// [`encode_frame`].
#[doc(hidden)]
pub struct BodyWriter<'b> {
    buf: &'b mut [u8],
    /// Where the next raw byte goes.
    pos: usize,
}

impl<'b> BodyWriter<'b> {
    fn new(buf: &'b mut [u8]) -> Self {
        Self { buf, pos: RAW_AT }
    }

    /// One raw frame byte; `false` if the buffer is full.
    #[inline(always)]
    fn push(&mut self, byte: u8) -> bool {
        match self.buf.get_mut(self.pos) {
            Some(slot) => {
                *slot = byte;
                self.pos += 1;
                true
            }
            None => false,
        }
    }

    /// Raw frame bytes; an error if the buffer is full.
    fn extend(&mut self, bytes: &[u8]) -> Result<(), FrameError> {
        let end = self.pos.saturating_add(bytes.len());
        let slots = self
            .buf
            .get_mut(self.pos..end)
            .ok_or(FrameError::BufferTooSmall)?;
        slots.copy_from_slice(bytes);
        self.pos = end;
        Ok(())
    }

    /// A postcard varint (LEB128) of `v`.
    #[inline(always)]
    fn varint(&mut self, mut v: u32) -> Result<(), FrameError> {
        while v >= 0x80 {
            if !self.push(v as u8 | 0x80) {
                return Err(FrameError::BufferTooSmall);
            }
            v >>= 7;
        }
        if self.push(v as u8) {
            Ok(())
        } else {
            Err(FrameError::BufferTooSmall)
        }
    }

    /// A postcard signed varint (zigzag, then LEB128) of `v`.
    #[inline(always)]
    fn zigzag(&mut self, v: i32) -> Result<(), FrameError> {
        self.varint(((v << 1) ^ (v >> 31)) as u32)
    }

    /// The postcard encoding of a [`Mixture`], written out field by field
    /// (the same bytes as its derived `Serialize`, which the tests check,
    /// in about half the instructions).
    pub(crate) fn mixture(&mut self, m: &Mixture) -> Result<(), FrameError> {
        // On a local copy, so that the position stays in a register
        // instead of being stored after every byte.
        let mut w = BodyWriter {
            buf: &mut *self.buf,
            pos: self.pos,
        };
        let written = w.mixture_fields(m);
        self.pos = w.pos;
        written
    }

    /// [`mixture`](Self::mixture)'s fields.
    #[inline(always)]
    fn mixture_fields(&mut self, m: &Mixture) -> Result<(), FrameError> {
        let g = &m.segment;
        self.varint(m.segment_index.into())?;
        self.varint(g.v_top.into())?;
        self.varint(g.v_bot.into())?;
        self.varint(g.n.into())?;
        self.varint(g.v_mean_q6)?;
        self.zigzag(g.a_q6)?;
        self.zigzag(g.c_q12)?;
        self.varint(g.contrast_q4.into())?;
        // The enum's variant index.
        self.varint(g.polarity as u32)?;
        self.varint(m.hypotheses.len() as u32)?;
        for h in &m.hypotheses {
            let (weight, x_mm, z_mm, sigma_x, sigma_z, rho) = h.codes();
            let [lo, hi] = weight.to_le_bytes();
            if !(self.push(lo) && self.push(hi)) {
                return Err(FrameError::BufferTooSmall);
            }
            self.zigzag(x_mm)?;
            self.varint(z_mm)?;
            self.varint(sigma_x.into())?;
            self.varint(sigma_z.into())?;
            self.zigzag(rho.into())?;
        }
        Ok(())
    }

    /// Append the postcard encoding of `value` to the body.
    pub(crate) fn serialize<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), FrameError> {
        postcard::serialize_with_flavor(value, Sink(self)).map_err(|_| FrameError::BufferTooSmall)
    }

    /// Append the CRC, then COBS-stuff the raw frame in place and
    /// terminate it; the frame's length including the delimiter.
    fn finish(mut self) -> Result<usize, FrameError> {
        let raw = self
            .buf
            .get(RAW_AT..self.pos)
            .ok_or(FrameError::BufferTooSmall)?;
        let crc = crc32(raw);
        self.extend(&crc.to_le_bytes())?;
        cobs_encode_in_place(self.buf, self.pos)
    }
}

/// COBS-stuff the raw frame `buf[1..end]` in place (byte 0 is the first
/// block's code byte) and append the delimiter; the stuffed length with
/// the delimiter.
///
/// Each zero becomes the code byte of the block after it, so the data
/// bytes stay where they are: a block's code byte is written once its end
/// is found (the next zero, the frame's end, or 254 data bytes). Only a
/// block of 254 data bytes (code `0xFF`) needs a code byte inserted
/// after it, which moves the rest of the frame up by one.
fn cobs_encode_in_place(buf: &mut [u8], mut end: usize) -> Result<usize, FrameError> {
    // The current block's code byte.
    let mut code_pos = 0usize;
    loop {
        let limit = end.min(code_pos + 0xFF);
        let block = buf
            .get(code_pos + 1..limit)
            .ok_or(FrameError::BufferTooSmall)?;
        let zero = first_zero(block);
        let full = block.len() == 0xFE;
        let code = match zero {
            Some(k) => k + 1,
            None if full => 0xFF,
            None => end - code_pos,
        };
        set(buf, code_pos, code as u8)?;
        match zero {
            Some(k) => code_pos += k + 1,
            None if full => {
                // The next block's code byte goes after these 254.
                if end >= buf.len() {
                    return Err(FrameError::BufferTooSmall);
                }
                buf.copy_within(limit..end, limit + 1);
                end += 1;
                code_pos = limit;
            }
            None => break,
        }
    }
    set(buf, end, DELIMITER)?;
    Ok(end + 1)
}

#[inline(always)]
fn set(buf: &mut [u8], at: usize, byte: u8) -> Result<(), FrameError> {
    *buf.get_mut(at).ok_or(FrameError::BufferTooSmall)? = byte;
    Ok(())
}

/// postcard output flavor that feeds a [`BodyWriter`].
struct Sink<'w, 'b>(&'w mut BodyWriter<'b>);

impl postcard::ser_flavors::Flavor for Sink<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn try_push(&mut self, byte: u8) -> postcard::Result<()> {
        if self.0.push(byte) {
            Ok(())
        } else {
            Err(postcard::Error::SerializeBufferFull)
        }
    }

    fn finalize(self) -> postcard::Result<()> {
        Ok(())
    }
}

/// The header and body of a frame into `w`, then the rest.
fn encode_with<'b>(
    buf: &'b mut [u8],
    tag: u8,
    seq: u16,
    body: impl FnOnce(&mut BodyWriter<'_>) -> Result<(), FrameError>,
) -> Result<&'b [u8], FrameError> {
    let mut w = BodyWriter::new(&mut *buf);
    let [lo, hi] = seq.to_le_bytes();
    w.extend(&[tag, lo, hi])?;
    body(&mut w)?;
    let len = w.finish()?;
    let buf: &'b [u8] = buf;
    buf.get(..len).ok_or(FrameError::BufferTooSmall)
}

/// Encode `msg` as one complete frame (stuffed, `0x00`-terminated) with
/// frame sequence number `seq` into `buf`; returns the bytes to send.
/// [`MAX_FRAME_LEN`] bytes are always enough.
pub fn encode_frame<'b, M: WireMessage>(
    seq: u16,
    msg: &M,
    buf: &'b mut [u8],
) -> Result<&'b [u8], FrameError> {
    encode_with(buf, msg.tag(), seq, |w| msg.write_body(w))
}

/// [`encode_frame`] of `BoardMessage::Mixture(m.clone())`, without the
/// copy (the same bytes).
pub fn encode_mixture_frame<'b>(
    seq: u16,
    m: &Mixture,
    buf: &'b mut [u8],
) -> Result<&'b [u8], FrameError> {
    encode_with(buf, crate::message::tag::MIXTURE, seq, |w| w.mixture(m))
}

/// Encode a frame with any `tag` and raw `body` bytes (valid stuffing and
/// CRC, whatever the content): for tests and tools that need to send
/// unknown tags or malformed bodies. A frame needs at most
/// `body.len() + 9 + body.len() / 254` bytes.
pub fn encode_raw_frame<'b>(
    tag: u8,
    seq: u16,
    body: &[u8],
    buf: &'b mut [u8],
) -> Result<&'b [u8], FrameError> {
    encode_with(buf, tag, seq, |w| w.extend(body))
}

/// Encode a frame into a new `Vec` (host helper).
#[cfg(feature = "std")]
pub fn encode_frame_vec<M: WireMessage>(
    seq: u16,
    msg: &M,
) -> Result<std::vec::Vec<u8>, FrameError> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    encode_frame(seq, msg, &mut buf).map(|b| b.to_vec())
}

/// A sender's side of a connection: numbers frames consecutively.
///
/// ```
/// use glance_protocol::{FrameEncoder, HostMessage, CONNECTION_PREAMBLE, MAX_FRAME_LEN};
/// let mut enc = FrameEncoder::new();
/// let mut buf = [0u8; MAX_FRAME_LEN];
/// let mut link = Vec::new();
/// link.extend_from_slice(&CONNECTION_PREAMBLE);
/// link.extend_from_slice(enc.encode(&HostMessage::Ping { nonce: 7 }, &mut buf).unwrap());
/// assert_eq!(enc.next_seq(), 1);
/// ```
#[derive(Clone, Debug, Default)]
pub struct FrameEncoder {
    next_seq: u16,
}

impl FrameEncoder {
    /// Frames numbered from 0.
    pub const fn new() -> Self {
        Self { next_seq: 0 }
    }

    /// The sequence number the next frame gets.
    pub fn next_seq(&self) -> u16 {
        self.next_seq
    }

    /// Encode `msg` as the next frame; the counter advances only on success.
    pub fn encode<'b, M: WireMessage>(
        &mut self,
        msg: &M,
        buf: &'b mut [u8],
    ) -> Result<&'b [u8], FrameError> {
        let out = encode_frame(self.next_seq, msg, buf)?;
        self.next_seq = self.next_seq.wrapping_add(1);
        Ok(out)
    }

    /// [`encode`](Self::encode) of `BoardMessage::Mixture(m.clone())`,
    /// without the copy ([`encode_mixture_frame`]).
    pub fn encode_mixture<'b>(
        &mut self,
        m: &Mixture,
        buf: &'b mut [u8],
    ) -> Result<&'b [u8], FrameError> {
        let out = encode_mixture_frame(self.next_seq, m, buf)?;
        self.next_seq = self.next_seq.wrapping_add(1);
        Ok(out)
    }
}

/// Undo COBS stuffing in place; the decoded length. `data` holds one
/// frame without its delimiter. Rejects zeros inside, blocks that run past
/// the end, and non-canonical endings (a final block of code `0xFF`,
/// which the encoder never produces), so that one byte sequence is the only
/// encoding of its content.
fn cobs_decode_in_place(data: &mut [u8]) -> Result<usize, FrameError> {
    let len = data.len();
    let (mut read, mut write) = (0usize, 0usize);
    while read < len {
        let code = *data.get(read).ok_or(FrameError::Cobs)?;
        if code == 0 {
            return Err(FrameError::Cobs);
        }
        read += 1;
        let n = code as usize - 1;
        let end = read.checked_add(n).ok_or(FrameError::Cobs)?;
        if end > len {
            return Err(FrameError::Cobs);
        }
        // write < read always (each block has one code byte), so this
        // copies backwards within bounds.
        data.copy_within(read..end, write);
        write += n;
        read = end;
        if read < len {
            if code != 0xFF {
                *data.get_mut(write).ok_or(FrameError::Cobs)? = 0;
                write += 1;
            }
        } else if code == 0xFF {
            return Err(FrameError::Cobs);
        }
    }
    Ok(write)
}

/// Decode one frame from its stuffed bytes (without the `0x00`; `encoded`
/// is overwritten). [`FrameDecoder`] does this for every frame; this is
/// the stateless core.
pub fn decode_frame<M: WireMessage>(encoded: &mut [u8]) -> Result<Frame<M>, FrameError> {
    let len = cobs_decode_in_place(encoded)?;
    let raw = encoded.get(..len).ok_or(FrameError::Cobs)?;
    if raw.len() < HEADER_LEN + CRC_LEN {
        return Err(FrameError::TooShort);
    }
    let (content, crc) = raw.split_at(raw.len() - CRC_LEN);
    let mut crc_bytes = [0u8; CRC_LEN];
    crc_bytes.copy_from_slice(crc);
    if crc32(content) != u32::from_le_bytes(crc_bytes) {
        return Err(FrameError::BadCrc);
    }
    let (header, body) = content.split_at(HEADER_LEN);
    let (tag, seq) = match header {
        [tag, lo, hi] => (*tag, u16::from_le_bytes([*lo, *hi])),
        _ => return Err(FrameError::TooShort),
    };
    let message = M::read_body(tag, body)?;
    Ok(Frame { seq, message })
}

/// What a [`FrameDecoder`] has seen. Counts saturate at `u32::MAX`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DecoderStats {
    /// Messages delivered.
    pub frames: u32,
    /// Empty frames (back-to-back delimiters, e.g. the preamble); not errors.
    pub empty: u32,
    /// [`FrameError::TooLong`] frames.
    pub too_long: u32,
    /// [`FrameError::Cobs`] frames.
    pub cobs: u32,
    /// [`FrameError::TooShort`] frames.
    pub too_short: u32,
    /// [`FrameError::BadCrc`] frames.
    pub bad_crc: u32,
    /// [`FrameError::UnknownTag`] frames.
    pub unknown_tag: u32,
    /// [`FrameError::Malformed`] frames.
    pub malformed: u32,
    /// [`FrameError::VersionMismatch`] frames.
    pub version_mismatch: u32,
    /// CRC-valid frames whose `seq` did not follow the previous one (lost
    /// frames, or the sender restarted).
    pub seq_gaps: u32,
    /// Bytes thrown away after a [`FrameError::TooLong`].
    pub bytes_discarded: u32,
}

impl DecoderStats {
    /// All rejected frames.
    pub fn errors(&self) -> u32 {
        [
            self.too_long,
            self.cobs,
            self.too_short,
            self.bad_crc,
            self.unknown_tag,
            self.malformed,
            self.version_mismatch,
        ]
        .iter()
        .fold(0u32, |a, b| a.saturating_add(*b))
    }

    fn count(&mut self, e: &FrameError) {
        let c = match e {
            FrameError::BufferTooSmall => return,
            FrameError::TooLong => &mut self.too_long,
            FrameError::Cobs => &mut self.cobs,
            FrameError::TooShort => &mut self.too_short,
            FrameError::BadCrc => &mut self.bad_crc,
            FrameError::UnknownTag(_) => &mut self.unknown_tag,
            FrameError::Malformed(_) => &mut self.malformed,
            FrameError::VersionMismatch(_) => &mut self.version_mismatch,
        };
        *c = c.saturating_add(1);
    }
}

/// Receive side: turns arbitrary byte chunks into messages of type `M`
/// ([`BoardMessage`](crate::BoardMessage) on the host,
/// [`HostMessage`](crate::HostMessage) on a board), buffering at most `N`
/// stuffed bytes of one frame (default [`MAX_FRAME_LEN`], enough for every
/// message).
pub struct FrameDecoder<M, const N: usize = MAX_FRAME_LEN> {
    buf: [u8; N],
    len: usize,
    /// Discarding the rest of an oversized frame.
    skipping: bool,
    last_seq: Option<u16>,
    stats: DecoderStats,
    _message: PhantomData<fn() -> M>,
}

impl<M: WireMessage, const N: usize> Default for FrameDecoder<M, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<M: WireMessage, const N: usize> FrameDecoder<M, N> {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            skipping: false,
            last_seq: None,
            stats: DecoderStats {
                frames: 0,
                empty: 0,
                too_long: 0,
                cobs: 0,
                too_short: 0,
                bad_crc: 0,
                unknown_tag: 0,
                malformed: 0,
                version_mismatch: 0,
                seq_gaps: 0,
                bytes_discarded: 0,
            },
            _message: PhantomData,
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Drop any partial frame and forget the last sequence number (after
    /// reopening a link); the counts are kept.
    pub fn reset(&mut self) {
        self.len = 0;
        self.skipping = false;
        self.last_seq = None;
    }

    /// Take one byte; at a frame's end, its outcome.
    pub fn feed_byte(&mut self, byte: u8) -> Option<Result<Frame<M>, FrameError>> {
        if byte != DELIMITER {
            if self.skipping {
                self.stats.bytes_discarded = self.stats.bytes_discarded.saturating_add(1);
                return None;
            }
            return match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                    None
                }
                None => {
                    self.skipping = true;
                    self.stats.bytes_discarded = self
                        .stats
                        .bytes_discarded
                        .saturating_add(self.len as u32)
                        .saturating_add(1);
                    self.len = 0;
                    self.stats.count(&FrameError::TooLong);
                    Some(Err(FrameError::TooLong))
                }
            };
        }
        if self.skipping {
            self.skipping = false;
            return None;
        }
        let len = core::mem::take(&mut self.len);
        if len == 0 {
            self.stats.empty = self.stats.empty.saturating_add(1);
            return None;
        }
        let result = match self.buf.get_mut(..len) {
            Some(encoded) => decode_frame::<M>(encoded),
            None => Err(FrameError::TooLong),
        };
        match &result {
            Ok(frame) => {
                self.stats.frames = self.stats.frames.saturating_add(1);
                self.track_seq(frame.seq);
            }
            Err(e) => {
                self.stats.count(e);
                // A frame whose CRC checked still tells us the sequence.
                if matches!(
                    e,
                    FrameError::UnknownTag(_)
                        | FrameError::Malformed(_)
                        | FrameError::VersionMismatch(_)
                ) {
                    if let Some(seq) = self.crc_checked_seq() {
                        self.track_seq(seq);
                    }
                }
            }
        }
        Some(result)
    }

    /// The seq of the frame just decoded in place (CRC known good).
    fn crc_checked_seq(&self) -> Option<u16> {
        match self.buf.get(1..3) {
            Some([lo, hi]) => Some(u16::from_le_bytes([*lo, *hi])),
            _ => None,
        }
    }

    fn track_seq(&mut self, seq: u16) {
        if let Some(last) = self.last_seq {
            if seq != last.wrapping_add(1) {
                self.stats.seq_gaps = self.stats.seq_gaps.saturating_add(1);
            }
        }
        self.last_seq = Some(seq);
    }

    /// Take a chunk of bytes, calling `f` with each frame's outcome.
    pub fn push(&mut self, bytes: &[u8], mut f: impl FnMut(Result<Frame<M>, FrameError>)) {
        for &byte in bytes {
            if let Some(r) = self.feed_byte(byte) {
                f(r);
            }
        }
    }

    /// Take a chunk of bytes as an iterator over frame outcomes (bytes not
    /// consumed when the iterator is dropped are lost).
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b, M, N> {
        Feed {
            decoder: self,
            bytes,
        }
    }
}

/// Iterator returned by [`FrameDecoder::feed`].
pub struct Feed<'d, 'b, M, const N: usize> {
    decoder: &'d mut FrameDecoder<M, N>,
    bytes: &'b [u8],
}

impl<M: WireMessage, const N: usize> Iterator for Feed<'_, '_, M, N> {
    type Item = Result<Frame<M>, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        while let Some((&byte, rest)) = self.bytes.split_first() {
            self.bytes = rest;
            if let Some(r) = self.decoder.feed_byte(byte) {
                return Some(r);
            }
        }
        None
    }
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
        for i in 0..bytes.len().pow(6) {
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
        assert!(checked > 100_000);
    }
}

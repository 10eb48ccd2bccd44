//! The sending side: a frame built in place in the caller's buffer (the
//! raw bytes, the CRC, then the COBS stuffing over them), for any message
//! or field by field for a mixture.

use serde::Serialize;

use super::{crc32, first_zero, FrameError, DELIMITER};
use crate::message::{Mixture, WireMessage};
#[cfg(feature = "std")]
use crate::MAX_FRAME_LEN;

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
        self.varint(m.none_q16.into())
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
/// [`MAX_FRAME_LEN`](crate::MAX_FRAME_LEN) bytes are always enough.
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

//! The receiving side: COBS unstuffing, the CRC check and the body's
//! decoding of one frame ([`decode_frame`]), and [`FrameDecoder`], which
//! finds the frames in whatever byte chunks a link delivers.

use core::marker::PhantomData;

use super::{crc32, Frame, FrameError, CRC_LEN, DELIMITER, HEADER_LEN};
use crate::message::WireMessage;
use crate::MAX_FRAME_LEN;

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

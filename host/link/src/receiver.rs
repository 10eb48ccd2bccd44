//! The receiving end of the link: bytes as read from the port, split into
//! frames at their `0x00` delimiters, decoded ([`FrameDecoder`]) and
//! counted in [`LinkStats`] (every byte in exactly one outcome). The live
//! [`Link`](crate::Link) and `glance replay` run the same code on the same
//! bytes, so a replay counts what the live run counted.
//!
//! Each complete frame (and each partial one cut off by a reopened port)
//! goes to the [`Recorder`] as received, with the counts after it.

use std::sync::Arc;

use glance_protocol::{BoardMessage, FrameDecoder, FrameError, VersionMismatch};

use crate::record::{Recorder, WireFrame};
use crate::stats::LinkStats;

/// Bytes kept for the recorder while waiting for a frame's delimiter;
/// longer runs without one (garbage) go to it in pieces of this size.
const MAX_CARRY: usize = 4 * glance_protocol::MAX_FRAME_LEN;

/// What one received frame meant to the link.
// Short-lived (one chunk's worth in a Vec), moved on at once: boxing the
// message would cost an allocation per frame for nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Received {
    /// A message that passed the CRC (a `Log`'s body included).
    Message(BoardMessage),
    /// The board numbers its frames from 0 again: it restarted (a reset
    /// or a power cycle) and is back at its boot configuration.
    Restarted,
    /// The board speaks another protocol version.
    Version(VersionMismatch),
}

/// Frame decoding and counting for one board link.
pub struct Receiver {
    decoder: FrameDecoder<BoardMessage>,
    last_seq: Option<u16>,
    carry: Vec<u8>,
    recorder: Option<Arc<dyn Recorder>>,
}

impl Default for Receiver {
    fn default() -> Self {
        Self::new()
    }
}

impl Receiver {
    /// A receiver at the start of a connection.
    pub fn new() -> Self {
        Self {
            decoder: FrameDecoder::new(),
            last_seq: None,
            carry: Vec::new(),
            recorder: None,
        }
    }

    /// Hand every frame received to `recorder`.
    pub fn set_recorder(&mut self, recorder: Arc<dyn Recorder>) {
        self.recorder = Some(recorder);
    }

    /// A new connection: the partial frame of the old one is cut off, not
    /// decoded (counted in `bytes_cut`). The frame numbering goes on: a
    /// reopened port does not restart the board, so the frames it sent
    /// while the port was closed count as missing, and a board that did
    /// restart meanwhile and numbers from 0 again counts as a restart.
    pub fn reset(&mut self, stats: &mut LinkStats) {
        self.decoder.reset();
        stats.bytes_cut += self.carry.len() as u64;
        let bytes = std::mem::take(&mut self.carry);
        if bytes.is_empty() {
            return;
        }
        if let Some(r) = &self.recorder {
            r.wire(&WireFrame {
                bytes: &bytes,
                cut: true,
                stats,
            });
        }
    }

    /// Decode `bytes` as they were read; count every outcome in `stats`;
    /// what the frames meant goes to `out`, in order.
    pub fn push(&mut self, bytes: &[u8], stats: &mut LinkStats, out: &mut Vec<Received>) {
        let mut rest = bytes;
        while !rest.is_empty() {
            let (piece, complete) = match rest.iter().position(|&b| b == 0) {
                Some(i) => (&rest[..=i], true),
                None => (rest, false),
            };
            rest = &rest[piece.len()..];
            // Counted frame by frame, so each frame's counts cover the
            // bytes up to its end and no further.
            stats.bytes += piece.len() as u64;
            let mut outcomes = Vec::new();
            self.decoder.push(piece, |r| outcomes.push(r));
            for r in outcomes {
                self.count(r, stats, out);
            }
            if self.recorder.is_none() {
                continue;
            }
            self.carry.extend_from_slice(piece);
            if complete || self.carry.len() >= MAX_CARRY {
                let frame = std::mem::take(&mut self.carry);
                if let Some(r) = &self.recorder {
                    r.wire(&WireFrame {
                        bytes: &frame,
                        cut: false,
                        stats,
                    });
                }
            }
        }
    }

    fn count(
        &mut self,
        r: Result<glance_protocol::Frame<BoardMessage>, FrameError>,
        stats: &mut LinkStats,
        out: &mut Vec<Received>,
    ) {
        match r {
            Ok(frame) => {
                stats.frames_ok += 1;
                if let Some(last) = self.last_seq {
                    let gap = frame.seq.wrapping_sub(last.wrapping_add(1));
                    // Numbers that start again from 0, or go back, are a
                    // board that restarted (only a start numbers frames
                    // from 0), not a loss.
                    if gap >= u16::MAX / 2 || (frame.seq == 0 && gap != 0) {
                        stats.board_resets += 1;
                        out.push(Received::Restarted);
                    } else {
                        stats.frames_missing += gap as u64;
                    }
                }
                self.last_seq = Some(frame.seq);
                if matches!(frame.message, BoardMessage::Log(_)) {
                    stats.logs += 1;
                }
                if matches!(frame.message, BoardMessage::Error(_)) {
                    stats.board_errors += 1;
                }
                out.push(Received::Message(frame.message));
            }
            Err(e) => {
                stats.frames_bad += 1;
                match e {
                    FrameError::BadCrc => stats.bad_crc += 1,
                    FrameError::Cobs => stats.cobs += 1,
                    FrameError::TooShort | FrameError::TooLong | FrameError::BufferTooSmall => {
                        stats.bad_length += 1
                    }
                    FrameError::UnknownTag(_) | FrameError::Malformed(_) => stats.bad_body += 1,
                    FrameError::VersionMismatch(v) => {
                        stats.version_mismatch += 1;
                        out.push(Received::Version(v));
                    }
                    // An error of a later protocol version.
                    _ => stats.bad_body += 1,
                }
            }
        }
    }
}

/// The counts of [`LinkStats`] that decoding alone determines (what a
/// replay of the same bytes must count again).
pub fn decoding_counts(s: &LinkStats) -> [(&'static str, u64); 13] {
    [
        ("bytes", s.bytes),
        ("bytes_cut", s.bytes_cut),
        ("frames_ok", s.frames_ok),
        ("frames_bad", s.frames_bad),
        ("frames_missing", s.frames_missing),
        ("bad_crc", s.bad_crc),
        ("cobs", s.cobs),
        ("bad_length", s.bad_length),
        ("bad_body", s.bad_body),
        ("version_mismatch", s.version_mismatch),
        ("board_resets", s.board_resets),
        ("logs", s.logs),
        ("board_errors", s.board_errors),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use glance_protocol::{encode_frame_vec, Mixture};
    use std::sync::Mutex;

    #[derive(Default)]
    struct Frames(Mutex<Vec<(Vec<u8>, bool, u64)>>);

    impl Recorder for Frames {
        fn wire(&self, f: &WireFrame<'_>) {
            self.0
                .lock()
                .unwrap()
                .push((f.bytes.to_vec(), f.cut, f.stats.frames_ok));
        }
    }

    #[test]
    fn frames_reach_the_recorder_whole_whatever_the_chunks() {
        let mut wire = Vec::new();
        for seq in 0..3u16 {
            let f = encode_frame_vec(seq, &BoardMessage::Mixture(Mixture::default())).unwrap();
            wire.extend_from_slice(&f);
        }
        let frames = Arc::new(Frames::default());
        let mut rx = Receiver::new();
        rx.set_recorder(frames.clone());
        let mut stats = LinkStats::default();
        let mut out = Vec::new();
        for chunk in wire.chunks(7) {
            rx.push(chunk, &mut stats, &mut out);
        }
        // A partial frame, then a reopened port.
        rx.push(&wire[..5], &mut stats, &mut out);
        rx.reset(&mut stats);
        let got = frames.0.lock().unwrap().clone();
        assert_eq!(stats.frames_ok, 3);
        assert_eq!(stats.bytes, wire.len() as u64 + 5);
        assert_eq!(stats.bytes_cut, 5);
        assert_eq!(out.len(), 3);
        assert_eq!(got.len(), 4);
        let joined: Vec<u8> = got[..3].iter().flat_map(|g| g.0.clone()).collect();
        assert_eq!(joined, wire);
        // Each frame carries the counts after it.
        assert_eq!(got.iter().map(|g| g.2).collect::<Vec<_>>(), [1, 2, 3, 3]);
        assert_eq!((got[3].0.len(), got[3].1), (5, true));
    }

    #[test]
    fn a_restart_and_a_gap_are_told_apart() {
        let mut rx = Receiver::new();
        let mut stats = LinkStats::default();
        let mut out = Vec::new();
        for seq in [0u16, 1, 4, 0] {
            let f = encode_frame_vec(seq, &BoardMessage::Mixture(Mixture::default())).unwrap();
            rx.push(&f, &mut stats, &mut out);
        }
        assert_eq!(stats.frames_missing, 2);
        assert_eq!(stats.board_resets, 1);
        assert!(out.contains(&Received::Restarted));
    }

    #[test]
    fn the_numbering_goes_on_across_a_reopened_port() {
        let mut rx = Receiver::new();
        let mut stats = LinkStats::default();
        let mut out = Vec::new();
        let frame =
            |seq| encode_frame_vec(seq, &BoardMessage::Mixture(Mixture::default())).unwrap();
        rx.push(&frame(7), &mut stats, &mut out);
        rx.reset(&mut stats); // reopened; the board restarted meanwhile
        rx.push(&frame(0), &mut stats, &mut out);
        assert_eq!(stats.board_resets, 1);
        rx.reset(&mut stats); // reopened; the board kept running
        rx.push(&frame(3), &mut stats, &mut out);
        assert_eq!((stats.board_resets, stats.frames_missing), (1, 2));
    }
}

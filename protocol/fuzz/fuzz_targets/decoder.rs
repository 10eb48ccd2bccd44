//! Fuzz the frame decoder. Two views of every input:
//!
//! 1. A byte stream, delivered in arbitrary chunks, through `FrameDecoder`
//!    in both directions. Beyond "no panic": every delivered frame's bytes
//!    (from the previous delimiter to its own) are checked with an
//!    independent COBS decoder (the `cobs` crate) and CRC-32, so nothing
//!    whose CRC did not check is ever delivered; the statistics add up to
//!    the outcomes; delivered messages re-encode and decode to the same
//!    bytes.
//! 2. A frame body: `data[0]` as tag, the rest as body, wrapped in a frame
//!    with a valid CRC (so the fuzzer explores the body decoders without
//!    having to forge CRCs). Whatever decodes re-encodes within
//!    `MAX_FRAME_LEN` and round-trips.
#![no_main]

use glance_protocol::{
    decode_frame, encode_frame, encode_raw_frame, BoardMessage, Frame, FrameDecoder, HostMessage,
    WireMessage, MAX_FRAME_LEN,
};
use libfuzzer_sys::fuzz_target;

static CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Re-encode, decode, re-encode: the bytes must agree (bitwise, so NaNs
/// compare equal), and fit `MAX_FRAME_LEN`.
fn round_trip<M: WireMessage>(frame: &Frame<M>) {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let wire = encode_frame(frame.seq, &frame.message, &mut buf)
        .expect("a decoded message re-encodes within MAX_FRAME_LEN")
        .to_vec();
    let mut copy = wire[..wire.len() - 1].to_vec();
    let back = decode_frame::<M>(&mut copy).expect("decode of a re-encoding");
    assert_eq!(back.seq, frame.seq);
    let mut buf2 = [0u8; MAX_FRAME_LEN];
    let again = encode_frame(back.seq, &back.message, &mut buf2).expect("re-encode");
    assert_eq!(again, &wire[..]);
}

fn stream<M: WireMessage>(data: &[u8], chunk_seed: u8) {
    // Byte by byte, with the independent checks.
    let mut dec = FrameDecoder::<M>::new();
    let (mut ok, mut err) = (0u32, 0u32);
    let mut start = 0usize; // first byte of the current frame
    for (i, &byte) in data.iter().enumerate() {
        match dec.feed_byte(byte) {
            Some(Ok(frame)) => {
                ok += 1;
                assert_eq!(byte, 0, "frames end at a delimiter");
                let mut raw = vec![0u8; i - start + 1];
                let len = cobs::decode(&data[start..=i], &mut raw)
                    .expect("independent COBS decode of a delivered frame");
                let raw = &raw[..len];
                assert!(raw.len() >= 7);
                let (content, crc) = raw.split_at(raw.len() - 4);
                assert_eq!(
                    CRC32.checksum(content),
                    u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]),
                    "delivered a frame whose CRC does not check"
                );
                assert_eq!(u16::from_le_bytes([content[1], content[2]]), frame.seq);
                assert_eq!(content[0], frame.message.tag());
                round_trip(&frame);
            }
            Some(Err(_)) => err += 1,
            None => {}
        }
        if byte == 0 {
            start = i + 1;
        }
    }
    let stats = *dec.stats();
    assert_eq!(stats.frames, ok);
    assert_eq!(stats.errors(), err);

    // The same bytes in chunks of 1..=16 give the same outcome counts.
    let mut chunked = FrameDecoder::<M>::new();
    let (mut rest, mut k) = (data, chunk_seed as usize);
    while !rest.is_empty() {
        let n = (k % 16 + 1).min(rest.len());
        let (chunk, tail) = rest.split_at(n);
        chunked.push(chunk, |_| {});
        rest = tail;
        k = k.wrapping_mul(31).wrapping_add(7);
    }
    assert_eq!(*chunked.stats(), stats);
}

fuzz_target!(|data: &[u8]| {
    let (seed, rest) = match data.split_first() {
        Some((s, rest)) => (*s, rest),
        None => (0, data),
    };
    stream::<BoardMessage>(rest, seed);
    stream::<HostMessage>(rest, seed);

    // Body view.
    let mut buf = vec![0u8; data.len() + 16 + data.len() / 254];
    let wire = encode_raw_frame(seed, 0x1234, rest, &mut buf).expect("buffer is large enough");
    let mut copy = wire[..wire.len() - 1].to_vec();
    if let Ok(frame) = decode_frame::<BoardMessage>(&mut copy) {
        round_trip(&frame);
    }
    let mut copy = wire[..wire.len() - 1].to_vec();
    if let Ok(frame) = decode_frame::<HostMessage>(&mut copy) {
        round_trip(&frame);
    }
});

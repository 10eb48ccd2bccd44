//! Fuzz the frame decoder in both directions with arbitrary byte streams
//! delivered in arbitrary chunks. Checks, beyond "no panic":
//! - every delivered frame is a canonical encoding present in the input
//!   right after a delimiter (or at the start), so its CRC was checked;
//! - the statistics add up to the outcomes seen;
//! - a delivered message re-encodes and decodes to itself.
#![no_main]

use glance_protocol::{
    decode_frame, encode_frame, BoardMessage, Frame, FrameDecoder, FrameError, HostMessage,
    WireMessage, MAX_FRAME_LEN,
};
use libfuzzer_sys::fuzz_target;

fn check<M: WireMessage + PartialEq + core::fmt::Debug>(data: &[u8], chunk_seed: u8) {
    let mut dec = FrameDecoder::<M>::new();
    let mut results: Vec<Result<Frame<M>, FrameError>> = Vec::new();
    // Chunk sizes 1..=16 derived from the seed, cycling.
    let mut rest = data;
    let mut k = chunk_seed as usize;
    while !rest.is_empty() {
        let n = (k % 16 + 1).min(rest.len());
        let (chunk, tail) = rest.split_at(n);
        dec.push(chunk, |r| results.push(r));
        rest = tail;
        k = k.wrapping_mul(31).wrapping_add(7);
    }
    let stats = *dec.stats();
    let ok = results.iter().filter(|r| r.is_ok()).count();
    assert_eq!(stats.frames as usize, ok);
    assert_eq!(stats.errors() as usize, results.len() - ok);
    let mut buf = [0u8; MAX_FRAME_LEN];
    for frame in results.iter().flatten() {
        let wire = encode_frame(frame.seq, &frame.message, &mut buf).expect("re-encode");
        let found =
            (0..data.len()).any(|i| (i == 0 || data[i - 1] == 0) && data[i..].starts_with(wire));
        assert!(found, "delivered a frame not present in the input");
        let mut again = wire[..wire.len() - 1].to_vec();
        let back = decode_frame::<M>(&mut again).expect("decode of re-encoding");
        assert_eq!(&back, frame);
    }
}

fuzz_target!(|data: &[u8]| {
    let (seed, stream) = match data.split_first() {
        Some((s, rest)) => (*s, rest),
        None => (0, data),
    };
    check::<BoardMessage>(stream, seed);
    check::<HostMessage>(stream, seed);
    // The stateless core on the whole input as one frame.
    let mut copy = stream.to_vec();
    let _ = decode_frame::<BoardMessage>(&mut copy);
});

//! Frame-level tests: round trips of every message, golden vectors,
//! corruption (bit flips, truncation, garbage, oversize), random streams,
//! worst-case sizes and the error counters.

extern crate std;

use std::string::String as StdString;
use std::vec;
use std::vec::Vec;

use heapless::{String, Vec as HVec};
use proptest::prelude::*;

use crate::hypothesis::{RHO_CODE_MAX, SIGMA_CODE_MAX};
use crate::message::tag;
use crate::*;

// ---------------------------------------------------------------- helpers

fn encode<M: WireMessage>(seq: u16, m: &M) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    encode_frame(seq, m, &mut buf).unwrap().to_vec()
}

/// A frame with an arbitrary tag and body (valid CRC and stuffing).
fn raw_frame(t: u8, seq: u16, body: &[u8]) -> Vec<u8> {
    let mut buf = [0u8; 1024];
    encode_raw_frame(t, seq, body, &mut buf).unwrap().to_vec()
}

fn decode_all<M: WireMessage>(
    dec: &mut FrameDecoder<M>,
    bytes: &[u8],
) -> Vec<Result<Frame<M>, FrameError>> {
    dec.feed(bytes).collect()
}

fn oks<M: WireMessage>(rs: &[Result<Frame<M>, FrameError>]) -> usize {
    rs.iter().filter(|r| r.is_ok()).count()
}

fn sample_board_messages() -> Vec<BoardMessage> {
    let h1 = WireHypothesis::encode(0.6, [-0.4, 3.2], [[3e-4, 1e-4], [1e-4, 2e-3]]).unwrap();
    let h2 = WireHypothesis::encode(0.4, [0.02, 7.5], [[1e-3, -5e-4], [-5e-4, 9e-3]]).unwrap();
    let mut hyps = HVec::new();
    hyps.push(h1).unwrap();
    hyps.push(h2).unwrap();
    vec![
        BoardMessage::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            board: String::try_from("qemu-mps2-an386").unwrap(),
            firmware: FirmwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
            rig: RigParams::default(),
            capacities: Capacities {
                max_width: 320,
                max_edges_per_row: 64,
                max_chains: 64,
                max_segments: 64,
                max_hypotheses: 4,
            },
        }),
        BoardMessage::ObservationBegin(ObservationBegin {
            seq: 7,
            frame_id: 1234,
        }),
        BoardMessage::Mixture(Mixture {
            segment_index: 3,
            segment: SegmentGeometry::new(
                10,
                200,
                180,
                105.5,
                140.25,
                -0.02,
                37.0,
                Polarity::Falling,
            ),
            hypotheses: hyps,
            none_q16: Mixture::none_code(0.125),
        }),
        BoardMessage::ObservationEnd(ObservationEnd {
            seq: 7,
            mixtures_sent: 12,
            counters: Counters {
                rows: 240,
                edge_points_dropped: 3,
                candidates_clipped: 5,
                ..Counters::default()
            },
        }),
        BoardMessage::Log(Log {
            data: HVec::from_slice(&[0, 1, 2, 0, 0, 255]).unwrap(),
        }),
        BoardMessage::Error(ErrorReport {
            code: ErrorCode::BAD_CONFIG,
            detail: 4,
        }),
        BoardMessage::Pong(Pong { nonce: 0xdead_beef }),
    ]
}

fn sample_thresholds() -> Thresholds {
    Thresholds {
        t_g: 20,
        g: 2,
        n_min: 20,
        c_max: 0.2,
        r_max: 0.5,
        d_min: 4.0,
        d_max: 96.0,
        rho_min: 0.5,
        dc_max: 0.05,
        sigma_c: 0.02,
        sigma_k: 0.3,
        k: 4,
    }
}

fn sample_rig() -> RigSettings {
    RigSettings {
        f: 320.0,
        cx: 159.5,
        cy: 119.5,
        baseline: 0.15,
        mount_height: 0.5,
        sigma_e2: 0.963,
    }
}

fn sample_matching() -> MatchingSettings {
    MatchingSettings {
        link_tol: 1.0,
        rho_shorter: true,
        merge_d: 1.0,
        t_g_right: 12,
        n_min_right: 5,
        r_max_right: 2.0,
        c_max_right: 0.3,
        gap_right: 3,
        sigma_i: 8.0,
        sigma_i_far: 16.0,
        uniqueness: 1.0,
        corr_var: 0.0834,
        support: 1.0,
        support_radius: 20.0,
        support_gap: 20,
        support_dg: 0.5,
        support_iterations: 6,
        none_w0: -3.5,
        none_w1: 0.75,
        none_w2: -1.25,
        none_w3: -2.0,
        none_w4: -0.5,
        none_w5: -0.125,
        none_w6: 4.0,
    }
}

fn sample_configuration() -> Configuration {
    Configuration {
        thresholds: sample_thresholds(),
        rig: sample_rig(),
        matching: sample_matching(),
    }
}

fn sample_host_messages() -> Vec<HostMessage> {
    vec![
        HostMessage::Configure(sample_configuration()),
        HostMessage::Capture { seq: 300 },
        HostMessage::Ping { nonce: 99 },
        HostMessage::Reset,
        HostMessage::Identify,
    ]
}

/// Every sample frame of both directions, as `(wire bytes, checker)`.
fn sample_frames() -> Vec<Vec<u8>> {
    let mut v: Vec<Vec<u8>> = sample_board_messages()
        .iter()
        .enumerate()
        .map(|(i, m)| encode(i as u16 * 1000, m))
        .collect();
    v.extend(
        sample_host_messages()
            .iter()
            .enumerate()
            .map(|(i, m)| encode(0xff00 + i as u16, m)),
    );
    v
}

/// Decode `bytes` in both directions; the number of messages delivered.
fn delivered(bytes: &[u8]) -> usize {
    let mut b = FrameDecoder::<BoardMessage>::new();
    let mut h = FrameDecoder::<HostMessage>::new();
    oks(&decode_all(&mut b, bytes)) + oks(&decode_all(&mut h, bytes))
}

// ---------------------------------------------------------------- strategies

fn finite_f32() -> impl Strategy<Value = f32> {
    any::<f32>().prop_filter("finite", |x| !x.is_nan())
}

fn name() -> impl Strategy<Value = String<MAX_BOARD_NAME>> {
    "[ -~]{0,32}".prop_map(|s: StdString| String::try_from(s.as_str()).unwrap())
}

fn rig() -> impl Strategy<Value = RigParams> {
    (
        (finite_f32(), finite_f32(), finite_f32(), finite_f32()),
        (any::<u16>(), any::<u16>()),
        (finite_f32(), finite_f32(), finite_f32(), finite_f32()),
    )
        .prop_map(
            |((f, cx, cy, baseline), (width, height), (mh, se, d0, d1))| RigParams {
                f,
                cx,
                cy,
                baseline,
                width,
                height,
                mount_height: mh,
                sigma_e2: se,
                d_min: d0,
                d_max: d1,
            },
        )
}

fn hello() -> impl Strategy<Value = Hello> {
    (
        name(),
        any::<(u16, u16, u16)>(),
        rig(),
        any::<(u16, u16, u16, u16, u8)>(),
    )
        .prop_map(|(board, (major, minor, patch), rig, c)| Hello {
            protocol_version: PROTOCOL_VERSION,
            board,
            firmware: FirmwareVersion {
                major,
                minor,
                patch,
            },
            rig,
            capacities: Capacities {
                max_width: c.0,
                max_edges_per_row: c.1,
                max_chains: c.2,
                max_segments: c.3,
                max_hypotheses: c.4,
            },
        })
}

fn hypothesis() -> impl Strategy<Value = WireHypothesis> {
    (
        any::<u16>(),
        any::<i32>(),
        any::<u32>(),
        0..=SIGMA_CODE_MAX,
        0..=SIGMA_CODE_MAX,
        -RHO_CODE_MAX..=RHO_CODE_MAX,
    )
        .prop_map(|(w, x, z, a, b, r)| WireHypothesis::from_codes(w, x, z, a, b, r).unwrap())
}

fn mixture() -> impl Strategy<Value = Mixture> {
    (
        any::<u16>(),
        any::<(u16, u16, u16, u32, i32, i32, u16, bool)>(),
        proptest::collection::vec(hypothesis(), 0..=MAX_HYPOTHESES),
        any::<u16>(),
    )
        .prop_map(|(segment_index, g, hs, none_q16)| Mixture {
            segment_index,
            segment: SegmentGeometry {
                v_top: g.0,
                v_bot: g.1,
                n: g.2,
                v_mean_q6: g.3,
                a_q6: g.4,
                c_q12: g.5,
                contrast_q4: g.6,
                polarity: if g.7 {
                    Polarity::Falling
                } else {
                    Polarity::Rising
                },
            },
            hypotheses: HVec::from_slice(&hs).unwrap(),
            none_q16,
        })
}

fn counters() -> impl Strategy<Value = Counters> {
    proptest::array::uniform14(any::<u32>()).prop_map(|c| Counters {
        rows: c[0],
        rows_bad_length: c[1],
        edge_points_dropped: c[2],
        chains_dropped: c[3],
        segments_dropped: c[4],
        rejected_short: c[5],
        rejected_slanted: c[6],
        rejected_residual: c[7],
        segments_left: c[8],
        segments_right: c[9],
        unmatched: c[10],
        candidates_clipped: c[11],
        hypotheses_unencodable: c[12],
        mixtures_unsent: c[13],
    })
}

fn board_message() -> impl Strategy<Value = BoardMessage> {
    prop_oneof![
        hello().prop_map(BoardMessage::Hello),
        any::<(u16, u32)>().prop_map(|(seq, frame_id)| BoardMessage::ObservationBegin(
            ObservationBegin { seq, frame_id }
        )),
        mixture().prop_map(BoardMessage::Mixture),
        (any::<(u16, u16)>(), counters()).prop_map(|((seq, mixtures_sent), counters)| {
            BoardMessage::ObservationEnd(ObservationEnd {
                seq,
                mixtures_sent,
                counters,
            })
        }),
        proptest::collection::vec(any::<u8>(), 0..=MAX_LOG).prop_map(|d| BoardMessage::Log(Log {
            data: HVec::from_slice(&d).unwrap()
        })),
        any::<(u16, u32)>().prop_map(|(c, detail)| BoardMessage::Error(ErrorReport {
            code: ErrorCode(c),
            detail
        })),
        any::<u32>().prop_map(|nonce| BoardMessage::Pong(Pong { nonce })),
    ]
}

fn thresholds() -> impl Strategy<Value = Thresholds> {
    (
        any::<(u16, u16, u16, u8)>(),
        proptest::array::uniform8(finite_f32()),
    )
        .prop_map(|((t_g, g, n_min, k), f)| Thresholds {
            t_g,
            g,
            n_min,
            c_max: f[0],
            r_max: f[1],
            d_min: f[2],
            d_max: f[3],
            rho_min: f[4],
            dc_max: f[5],
            sigma_c: f[6],
            sigma_k: f[7],
            k,
        })
}

fn rig_settings() -> impl Strategy<Value = RigSettings> {
    proptest::array::uniform6(finite_f32()).prop_map(|f| RigSettings {
        f: f[0],
        cx: f[1],
        cy: f[2],
        baseline: f[3],
        mount_height: f[4],
        sigma_e2: f[5],
    })
}

fn matching_settings() -> impl Strategy<Value = MatchingSettings> {
    (
        any::<(bool, u16, u16, u16, u16, u8)>(),
        proptest::array::uniform11(finite_f32()),
        proptest::array::uniform7(finite_f32()),
    )
        .prop_map(
            |(
                (rho_shorter, t_g_right, n_min_right, gap_right, support_gap, support_iterations),
                f,
                w,
            )| {
                MatchingSettings {
                    link_tol: f[0],
                    rho_shorter,
                    merge_d: f[1],
                    t_g_right,
                    n_min_right,
                    r_max_right: f[2],
                    c_max_right: f[3],
                    gap_right,
                    sigma_i: f[4],
                    sigma_i_far: f[5],
                    uniqueness: f[6],
                    corr_var: f[7],
                    support: f[8],
                    support_radius: f[9],
                    support_gap,
                    support_dg: f[10],
                    support_iterations,
                    none_w0: w[0],
                    none_w1: w[1],
                    none_w2: w[2],
                    none_w3: w[3],
                    none_w4: w[4],
                    none_w5: w[5],
                    none_w6: w[6],
                }
            },
        )
}

fn host_message() -> impl Strategy<Value = HostMessage> {
    prop_oneof![
        (thresholds(), rig_settings(), matching_settings()).prop_map(
            |(thresholds, rig, matching)| HostMessage::Configure(Configuration {
                thresholds,
                rig,
                matching,
            })
        ),
        any::<u16>().prop_map(|seq| HostMessage::Capture { seq }),
        any::<u32>().prop_map(|nonce| HostMessage::Ping { nonce }),
        Just(HostMessage::Reset),
        Just(HostMessage::Identify),
    ]
}

/// The frame of `tag`, `seq`, `body` the plain way (the reference for the
/// in-place encoder): the raw bytes and their CRC-32/ISO-HDLC (the `crc`
/// crate's), COBS-stuffed block by block into a new buffer, then `0x00`.
fn reference_frame(tag: u8, seq: u16, body: &[u8]) -> Vec<u8> {
    let mut raw = vec![tag];
    raw.extend(seq.to_le_bytes());
    raw.extend(body);
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&raw);
    raw.extend(crc.to_le_bytes());
    let mut out = vec![0u8];
    let mut code_pos = 0;
    for &b in &raw {
        if b == 0 {
            out[code_pos] = (out.len() - code_pos) as u8;
            code_pos = out.len();
            out.push(0);
        } else {
            out.push(b);
            if out.len() - code_pos == 0xFF {
                out[code_pos] = 0xFF;
                code_pos = out.len();
                out.push(0);
            }
        }
    }
    out[code_pos] = (out.len() - code_pos) as u8;
    out.push(DELIMITER);
    out
}

/// The frame CRC is the `crc` crate's CRC-32/ISO-HDLC at every length and
/// offset (the four-byte steps and the tail).
#[test]
fn crc_is_crc_32_iso_hdlc() {
    let reference = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
    let data = random_body(300, 30, 11);
    for start in 0..8 {
        for end in start..data.len() {
            let part = &data[start..end];
            assert_eq!(
                crate::frame::crc32(part),
                reference.checksum(part),
                "{start}..{end}"
            );
        }
    }
}

/// A body of `len` bytes, each zero with probability `zeros` / 256.
fn random_body(len: usize, zeros: u8, seed: u64) -> Vec<u8> {
    use rand_xoshiro::rand_core::{Rng as _, SeedableRng as _};
    let mut rng = rand_xoshiro::SplitMix64::seed_from_u64(seed);
    (0..len)
        .map(|_| {
            let z = rng.next_u64();
            if (z as u8) < zeros {
                0
            } else {
                ((z >> 8) as u8).max(1)
            }
        })
        .collect()
}

/// The in-place encoder gives the reference frame in every buffer that
/// holds it and `BufferTooSmall` in every shorter one, for bodies up to
/// several blocks of 254 (frames longer than `2 · 254` raw bytes take the
/// path that moves them to the buffer's end first).
#[test]
fn in_place_stuffing_is_the_reference_cobs() {
    for len in (0..12)
        .chain(240..270)
        .chain(495..520)
        .chain([760, 1017, 1300])
    {
        for zeros in [0u8, 1, 40, 255] {
            let body = random_body(len, zeros, len as u64 * 7 + zeros as u64);
            let expect = reference_frame(0x42, 0xA55A, &body);
            let need = expect.len();
            for buf_len in [need, need + 1, need + 3, need + 300]
                .into_iter()
                .chain(need.saturating_sub(4)..need)
            {
                let mut buf = vec![0xEEu8; buf_len];
                let got = encode_raw_frame(0x42, 0xA55A, &body, &mut buf).map(|b| b.to_vec());
                if buf_len >= need {
                    assert_eq!(
                        got.as_deref(),
                        Ok(&expect[..]),
                        "len {len} zeros {zeros} buf {buf_len}"
                    );
                } else {
                    assert_eq!(
                        got,
                        Err(FrameError::BufferTooSmall),
                        "len {len} buf {buf_len}"
                    );
                }
            }
        }
    }
}

/// Messages (postcard bodies) frame exactly as the reference does, and
/// [`encode_mixture_frame`] as `BoardMessage::Mixture`.
#[test]
fn messages_frame_as_the_reference() {
    for m in sample_board_messages() {
        let mut body = [0u8; MAX_FRAME_LEN];
        let n = postcard::to_slice(&BoardMessageBody(&m), &mut body)
            .unwrap()
            .len();
        assert_eq!(
            encode(77, &m),
            reference_frame(m.tag(), 77, &body[..n]),
            "{m:?}"
        );
        if let BoardMessage::Mixture(mix) = &m {
            let mut buf = [0u8; MAX_FRAME_LEN];
            assert_eq!(
                encode_mixture_frame(77, mix, &mut buf).unwrap(),
                &encode(77, &m)[..]
            );
            let mut enc = FrameEncoder::new();
            let mut buf2 = [0u8; MAX_FRAME_LEN];
            assert_eq!(
                enc.encode_mixture(mix, &mut buf2).unwrap(),
                &encode(0, &m)[..]
            );
            assert_eq!(enc.next_seq(), 1);
        }
    }
}

/// The body of a board message as postcard encodes it alone.
struct BoardMessageBody<'a>(&'a BoardMessage);

impl serde::Serialize for BoardMessageBody<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            BoardMessage::Hello(m) => m.serialize(s),
            BoardMessage::ObservationBegin(m) => m.serialize(s),
            BoardMessage::Mixture(m) => m.serialize(s),
            BoardMessage::ObservationEnd(m) => m.serialize(s),
            BoardMessage::Log(m) => m.serialize(s),
            BoardMessage::Error(m) => m.serialize(s),
            BoardMessage::Pong(m) => m.serialize(s),
        }
    }
}

// ---------------------------------------------------------------- round trips

proptest! {
    #![proptest_config(ProptestConfig { cases: crate::testkit::cases(512), ..ProptestConfig::default() })]

    #[test]
    fn board_messages_round_trip(m in board_message(), seq in any::<u16>()) {
        let wire = encode(seq, &m);
        prop_assert!(wire.len() <= MAX_FRAME_LEN);
        prop_assert_eq!(wire.last(), Some(&0));
        prop_assert!(!wire[..wire.len() - 1].contains(&0));
        let mut dec = FrameDecoder::<BoardMessage>::new();
        let got = decode_all(&mut dec, &wire);
        prop_assert_eq!(got, vec![Ok(Frame { seq, message: m })]);
        prop_assert_eq!(dec.stats().frames, 1);
        prop_assert_eq!(dec.stats().errors(), 0);
    }

    #[test]
    fn mixture_frames_are_board_message_frames(mix in mixture(), seq in any::<u16>()) {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let got = encode_mixture_frame(seq, &mix, &mut buf).unwrap().to_vec();
        prop_assert_eq!(got, encode(seq, &BoardMessage::Mixture(mix)));
    }

    /// The hand-written Mixture body is the derived `Serialize`'s.
    #[test]
    fn mixture_body_is_postcard(mix in mixture(), seq in any::<u16>()) {
        let mut body = [0u8; MAX_FRAME_LEN];
        let n = postcard::to_slice(&mix, &mut body).unwrap().len();
        let mut buf = [0u8; MAX_FRAME_LEN];
        let got = encode_mixture_frame(seq, &mix, &mut buf).unwrap().to_vec();
        prop_assert_eq!(got, reference_frame(tag::MIXTURE, seq, &body[..n]));
    }

    #[test]
    fn host_messages_round_trip(m in host_message(), seq in any::<u16>()) {
        let wire = encode(seq, &m);
        prop_assert!(wire.len() <= MAX_FRAME_LEN);
        let mut dec = FrameDecoder::<HostMessage>::new();
        let got = decode_all(&mut dec, &wire);
        prop_assert_eq!(got, vec![Ok(Frame { seq, message: m })]);
    }

    /// Arbitrary chunking of a stream of frames changes nothing.
    #[test]
    fn chunking_is_transparent(
        ms in proptest::collection::vec(board_message(), 1..6),
        cuts in proptest::collection::vec(any::<usize>(), 0..8),
    ) {
        let mut stream = CONNECTION_PREAMBLE.to_vec();
        for (i, m) in ms.iter().enumerate() {
            stream.extend(encode(i as u16, m));
        }
        let mut cuts: Vec<usize> = cuts.iter().map(|c| c % (stream.len() + 1)).collect();
        cuts.push(0);
        cuts.push(stream.len());
        cuts.sort_unstable();
        let mut dec = FrameDecoder::<BoardMessage>::new();
        let mut got = Vec::new();
        for w in cuts.windows(2) {
            dec.push(&stream[w[0]..w[1]], |r| got.push(r));
        }
        let expect: Vec<_> = ms
            .into_iter()
            .enumerate()
            .map(|(i, message)| Ok(Frame { seq: i as u16, message }))
            .collect();
        prop_assert_eq!(got, expect);
        prop_assert_eq!(dec.stats().seq_gaps, 0);
        prop_assert_eq!(dec.stats().empty, 1);
    }

    /// Garbage between two frames: both frames arrive, the garbage yields
    /// only errors.
    #[test]
    fn garbage_between_frames(
        a in board_message(),
        b in board_message(),
        garbage in proptest::collection::vec(any::<u8>(), 0..600),
    ) {
        let mut stream = encode(1, &a);
        stream.extend(&garbage);
        stream.push(0);
        stream.extend(encode(2, &b));
        let mut dec = FrameDecoder::<BoardMessage>::new();
        let got = decode_all(&mut dec, &stream);
        let msgs: Vec<_> = got.iter().filter_map(|r| r.as_ref().ok()).cloned().collect();
        prop_assert_eq!(msgs, vec![Frame { seq: 1, message: a }, Frame { seq: 2, message: b }]);
        let errs = got.iter().filter(|r| r.is_err()).count() as u32;
        prop_assert_eq!(errs, dec.stats().errors());
    }

    /// Random bytes, with valid frames spliced in: never a panic, and every
    /// delivered message is exactly a canonical frame present in the input
    /// after a delimiter (so its CRC checked).
    #[test]
    fn random_streams(
        chunks in proptest::collection::vec(
            prop_oneof![
                proptest::collection::vec(any::<u8>(), 0..80),
                proptest::collection::vec(prop_oneof![Just(0u8), any::<u8>()], 0..40),
                board_message().prop_map(|m| encode(5, &m)),
            ],
            0..12,
        ),
    ) {
        let stream: Vec<u8> = chunks.concat();
        let mut dec = FrameDecoder::<BoardMessage>::new();
        let got = decode_all(&mut dec, &stream);
        for frame in got.iter().flatten() {
            let wire = encode(frame.seq, &frame.message);
            let found = (0..stream.len())
                .any(|i| (i == 0 || stream[i - 1] == 0) && stream[i..].starts_with(&wire));
            prop_assert!(found, "delivered a frame not in the input: {:?}", frame);
        }
        let s = dec.stats();
        prop_assert_eq!(s.frames as usize, oks(&got));
        prop_assert_eq!(s.errors() as usize, got.len() - oks(&got));
        // Host direction on the same bytes: also no panic.
        let mut host = FrameDecoder::<HostMessage>::new();
        let _ = decode_all(&mut host, &stream);
    }

    /// CRC-valid frames with any tag and body: never a panic; whatever
    /// decodes re-encodes within `MAX_FRAME_LEN` and decodes to the same
    /// bytes again.
    #[test]
    fn arbitrary_bodies(
        t in prop_oneof![any::<u8>(), proptest::sample::select(vec![1u8, 2, 3, 4, 5, 6, 7, 0x81, 0x82, 0x83, 0x84, 0x85])],
        body in proptest::collection::vec(any::<u8>(), 0..300)) {
        let wire = raw_frame(t, 3, &body);
        let mut buf = [0u8; MAX_FRAME_LEN];
        let mut copy = wire[..wire.len() - 1].to_vec();
        if let Ok(f) = decode_frame::<BoardMessage>(&mut copy) {
            prop_assert!(t < 0x80);
            let again = encode_frame(f.seq, &f.message, &mut buf).unwrap().to_vec();
            let mut c2 = again[..again.len() - 1].to_vec();
            let back = decode_frame::<BoardMessage>(&mut c2).unwrap();
            prop_assert_eq!(encode(back.seq, &back.message), again);
        }
        let mut copy = wire[..wire.len() - 1].to_vec();
        if let Ok(f) = decode_frame::<HostMessage>(&mut copy) {
            prop_assert!(t >= 0x80);
            prop_assert!(encode_frame(f.seq, &f.message, &mut buf).is_ok());
        }
    }

    /// Pure noise never yields a message.
    #[test]
    fn noise_yields_nothing(noise in proptest::collection::vec(any::<u8>(), 0..2000)) {
        prop_assert_eq!(delivered(&noise), 0);
    }
}

// ---------------------------------------------------------------- golden vectors

/// The worked examples of the `frame` module docs, computed independently
/// (Python: zlib.crc32 and a textbook COBS encoder).
#[test]
fn golden_vectors() {
    let pong = BoardMessage::Pong(Pong { nonce: 0x1234_5678 });
    assert_eq!(
        encode(0x0102, &pong),
        [0x0d, 0x07, 0x02, 0x01, 0xf8, 0xac, 0xd1, 0x91, 0x01, 0x17, 0x7d, 0xcb, 0xdf, 0x00]
    );
    assert_eq!(
        encode(0, &HostMessage::Capture { seq: 0 }),
        [0x02, 0x82, 0x01, 0x01, 0x05, 0xac, 0xa1, 0x14, 0x66, 0x00]
    );
    assert_eq!(
        raw_frame(0x07, 0x0102, &[0xf8, 0xac, 0xd1, 0x91, 0x01]),
        encode(0x0102, &pong)
    );
    // Raw layout of a Pong before stuffing: tag, seq LE, body, CRC LE.
    let raw = [0x07, 0x02, 0x01, 0xf8, 0xac, 0xd1, 0x91, 0x01];
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&raw);
    assert_eq!(crc, 0xdfcb_7d17);
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let got = decode_all(
        &mut dec,
        &[
            0x0d, 0x07, 0x02, 0x01, 0xf8, 0xac, 0xd1, 0x91, 0x01, 0x17, 0x7d, 0xcb, 0xdf, 0x00,
        ],
    );
    assert_eq!(
        got,
        vec![Ok(Frame {
            seq: 0x0102,
            message: pong
        })]
    );
}

// ---------------------------------------------------------------- corruption

/// Every single-bit flip anywhere in a valid frame (delimiter included) is
/// rejected, and the decoder recovers for the next frame.
#[test]
fn every_single_bit_flip_is_rejected() {
    let next = encode(9, &BoardMessage::Pong(Pong { nonce: 1 }));
    let mut flips = 0;
    for wire in sample_frames() {
        for i in 0..wire.len() {
            // Under Miri one bit of each byte (a different one byte to byte).
            for bit in (0..8).filter(|b| !cfg!(miri) || *b == i % 8) {
                let mut bad = wire.clone();
                bad[i] ^= 1 << bit;
                // Terminate in case the delimiter itself was hit.
                bad.push(0);
                assert_eq!(
                    delivered(&bad),
                    0,
                    "flip of byte {i} bit {bit} of {wire:02x?}"
                );
                flips += 1;
                // Recovery: a good frame right after is delivered.
                let mut dec = FrameDecoder::<BoardMessage>::new();
                bad.extend(&next);
                let got = decode_all(&mut dec, &bad);
                assert_eq!(oks(&got), 1);
                assert!(matches!(got.last(), Some(Ok(f)) if f.seq == 9));
            }
        }
    }
    assert!(flips > if cfg!(miri) { 100 } else { 1000 });
}

/// Every strict prefix of a frame, terminated, is rejected.
#[test]
fn truncations_are_rejected() {
    for wire in sample_frames() {
        for cut in 1..wire.len() - 1 {
            let mut t = wire[..cut].to_vec();
            t.push(0);
            assert_eq!(delivered(&t), 0, "prefix {cut} of {wire:02x?}");
            let mut dec = FrameDecoder::<BoardMessage>::new();
            let got = decode_all(&mut dec, &t);
            assert_eq!(got.len(), 1);
            assert!(matches!(
                got[0],
                Err(FrameError::Cobs | FrameError::TooShort | FrameError::BadCrc)
            ));
        }
        // A frame whose front was lost (connection opened mid-frame).
        for cut in 1..wire.len() - 1 {
            assert_eq!(delivered(&wire[cut..]), 0);
        }
    }
}

/// An oversized frame, then a valid one: an error, then the message.
#[test]
fn oversize_then_valid() {
    let good = encode(4, &BoardMessage::Pong(Pong { nonce: 42 }));
    let mut stream = vec![0x55u8; MAX_FRAME_LEN + 10];
    stream.push(0);
    stream.extend(&good);
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let got = decode_all(&mut dec, &stream);
    assert_eq!(got.len(), 2);
    assert_eq!(got[0], Err(FrameError::TooLong));
    assert_eq!(
        got[1],
        Ok(Frame {
            seq: 4,
            message: BoardMessage::Pong(Pong { nonce: 42 })
        })
    );
    assert_eq!(dec.stats().too_long, 1);
    assert_eq!(dec.stats().bytes_discarded as usize, MAX_FRAME_LEN + 10);
}

/// The tail of an oversized frame is never delivered, even when it is a
/// complete valid frame (what postcard's `CobsAccumulator` alone would
/// hand back).
#[test]
fn tail_of_oversize_frame_is_not_a_message() {
    let good = encode(4, &BoardMessage::Pong(Pong { nonce: 42 }));
    let body = &good[..good.len() - 1];
    for pad in [
        1usize,
        7,
        MAX_FRAME_LEN - body.len(),
        MAX_FRAME_LEN,
        3 * MAX_FRAME_LEN,
    ] {
        let mut stream = vec![0x33u8; pad];
        stream.extend(body);
        stream.push(0);
        let n = pad + body.len();
        let mut dec = FrameDecoder::<BoardMessage>::new();
        let got = decode_all(&mut dec, &stream);
        assert_eq!(oks(&got), 0, "pad {pad}");
        assert_eq!(got.len(), 1);
        if n > MAX_FRAME_LEN {
            assert_eq!(got[0], Err(FrameError::TooLong));
        }
        // And the next frame is fine.
        assert_eq!(oks(&decode_all(&mut dec, &good)), 1);
    }
}

/// A small decoder buffer rejects long frames and keeps working.
#[test]
fn small_decoder_buffer() {
    let long = encode(1, &sample_board_messages()[0]);
    let short = encode(2, &BoardMessage::Pong(Pong { nonce: 3 }));
    let mut dec = FrameDecoder::<BoardMessage, 16>::new();
    let mut stream = long.clone();
    stream.extend(&short);
    stream.extend(&long);
    let got: Vec<_> = dec.feed(&stream).collect();
    assert_eq!(got.len(), 3);
    assert_eq!(got[0], Err(FrameError::TooLong));
    assert!(matches!(&got[1], Ok(f) if f.seq == 2));
    assert_eq!(got[2], Err(FrameError::TooLong));
    // Exactly at capacity is fine: the frame is 9 stuffed bytes + delimiter.
    assert_eq!(short.len(), 10);
    let mut exact = FrameDecoder::<BoardMessage, 9>::new();
    assert_eq!(oks(&exact.feed(&short).collect::<Vec<_>>()), 1);
    let mut tight = FrameDecoder::<BoardMessage, 8>::new();
    let got: Vec<_> = tight.feed(&short).collect();
    assert_eq!(got, vec![Err(FrameError::TooLong)]);
}

// ---------------------------------------------------------------- typed errors

#[test]
fn unknown_tag_wrong_direction_and_reserved() {
    // A host frame arriving at the host (loopback) is an unknown tag.
    let wire = encode(0, &HostMessage::Ping { nonce: 5 });
    let mut dec = FrameDecoder::<BoardMessage>::new();
    assert_eq!(
        decode_all(&mut dec, &wire),
        vec![Err(FrameError::UnknownTag(tag::PING))]
    );
    let wire = encode(0, &BoardMessage::Pong(Pong { nonce: 5 }));
    let mut dec = FrameDecoder::<HostMessage>::new();
    assert_eq!(
        decode_all(&mut dec, &wire),
        vec![Err(FrameError::UnknownTag(tag::PONG))]
    );
    for t in [0x00, 0x08, 0x7f, 0x80, 0x86, 0xff] {
        let wire = raw_frame(t, 1, &[]);
        assert_eq!(delivered(&wire), 0);
        let mut dec = FrameDecoder::<BoardMessage>::new();
        let got = decode_all(&mut dec, &wire);
        assert_eq!(got, vec![Err(FrameError::UnknownTag(t))]);
        assert_eq!(dec.stats().unknown_tag, 1);
    }
}

#[test]
fn malformed_bodies() {
    let mut dec = FrameDecoder::<BoardMessage>::new();
    // Trailing byte after a Pong body.
    let got = decode_all(&mut dec, &raw_frame(tag::PONG, 0, &[5, 1]));
    assert_eq!(got, vec![Err(FrameError::Malformed(tag::PONG))]);
    // Truncated varint.
    let got = decode_all(&mut dec, &raw_frame(tag::PONG, 1, &[0x80]));
    assert_eq!(got, vec![Err(FrameError::Malformed(tag::PONG))]);
    // A mixture with 5 hypotheses (capacity is 4).
    let h = WireHypothesis::encode(0.2, [0.0, 1.0], [[1e-4, 0.0], [0.0, 1e-4]]).unwrap();
    let mut body = postcard_bytes(&(0u16, SegmentGeometry::default()));
    body.push(5);
    for _ in 0..5 {
        body.extend(postcard_bytes(&h));
    }
    let got = decode_all(&mut dec, &raw_frame(tag::MIXTURE, 2, &body));
    assert_eq!(got, vec![Err(FrameError::Malformed(tag::MIXTURE))]);
    // The same with 4 (and `none_q16`) is fine.
    body[postcard_bytes(&(0u16, SegmentGeometry::default())).len()] = 4;
    let n = body.len() - postcard_bytes(&h).len();
    let mut four = body[..n].to_vec();
    four.push(0);
    let got = decode_all(&mut dec, &raw_frame(tag::MIXTURE, 3, &four));
    assert_eq!(oks(&got), 1);
    // A hypothesis with an out-of-range ρ code.
    let mut body = postcard_bytes(&(0u16, SegmentGeometry::default()));
    body.push(1);
    body.extend(postcard_bytes(&(
        [0u8, 0],
        0i32,
        1000u32,
        100u16,
        100u16,
        RHO_CODE_MAX + 1,
    )));
    let got = decode_all(&mut dec, &raw_frame(tag::MIXTURE, 4, &body));
    assert_eq!(got, vec![Err(FrameError::Malformed(tag::MIXTURE))]);
    // A board name longer than the capacity.
    let mut body = postcard_bytes(&PROTOCOL_VERSION);
    body.extend(postcard_bytes(&"x".repeat(MAX_BOARD_NAME + 1).as_str()));
    let got = decode_all(&mut dec, &raw_frame(tag::HELLO, 5, &body));
    assert_eq!(got, vec![Err(FrameError::Malformed(tag::HELLO))]);
    // Reset must have an empty body.
    let mut host = FrameDecoder::<HostMessage>::new();
    let got = decode_all(&mut host, &raw_frame(tag::RESET, 0, &[0]));
    assert_eq!(got, vec![Err(FrameError::Malformed(tag::RESET))]);
    assert_eq!(dec.stats().malformed, 5);
    assert_eq!(dec.stats().frames, 1);
}

fn postcard_bytes<T: serde::Serialize + ?Sized>(v: &T) -> Vec<u8> {
    let mut buf = [0u8; 512];
    postcard::to_slice(v, &mut buf).unwrap().to_vec()
}

#[test]
fn version_mismatch_names_both_versions() {
    let mut hello = match &sample_board_messages()[0] {
        BoardMessage::Hello(h) => h.clone(),
        _ => unreachable!(),
    };
    hello.protocol_version = PROTOCOL_VERSION + 1;
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let got = decode_all(&mut dec, &encode(0, &BoardMessage::Hello(hello)));
    let expect = VersionMismatch {
        host: PROTOCOL_VERSION,
        board: PROTOCOL_VERSION + 1,
    };
    assert_eq!(got, vec![Err(FrameError::VersionMismatch(expect))]);
    // A future Hello whose layout changed entirely still says "version".
    let mut body = postcard_bytes(&300u16);
    body.extend([0xff; 9]);
    let got = decode_all(&mut dec, &raw_frame(tag::HELLO, 1, &body));
    let text = std::format!("{}", got[0].as_ref().unwrap_err());
    assert!(text.contains(&std::format!("host speaks version {PROTOCOL_VERSION}")));
    assert!(text.contains("board speaks version 300"));
    assert_eq!(dec.stats().version_mismatch, 2);
}

#[test]
fn non_canonical_cobs_is_rejected() {
    // A final block of code 0xFF is never produced by the encoder.
    let mut raw = vec![0x07u8, 0, 0];
    raw.resize(254, 0x11);
    let mut stuffed = vec![0xff];
    stuffed.extend(raw.iter().map(|&b| if b == 0 { 1 } else { b }));
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let mut bytes = stuffed.clone();
    bytes.push(0);
    assert_eq!(decode_all(&mut dec, &bytes), vec![Err(FrameError::Cobs)]);
    // A block running past the end.
    assert_eq!(
        decode_all(&mut dec, &[0x05, 1, 2, 0]),
        vec![Err(FrameError::Cobs)]
    );
    assert_eq!(dec.stats().cobs, 2);
}

#[test]
fn seq_gaps_are_counted() {
    let m = BoardMessage::Pong(Pong { nonce: 0 });
    let mut stream = Vec::new();
    for seq in [65534u16, 65535, 0, 1, 5, 6, 0] {
        stream.extend(encode(seq, &m));
    }
    let mut dec = FrameDecoder::<BoardMessage>::new();
    assert_eq!(oks(&decode_all(&mut dec, &stream)), 7);
    assert_eq!(dec.stats().seq_gaps, 2);
    dec.reset();
    assert_eq!(oks(&decode_all(&mut dec, &encode(100, &m))), 1);
    assert_eq!(dec.stats().seq_gaps, 2);
}

#[test]
fn encoder_numbers_frames_and_reports_small_buffers() {
    let m = sample_board_messages()[2].clone();
    let need = encode(0, &m).len();
    for len in 0..need {
        let mut buf = vec![0u8; len];
        assert_eq!(
            encode_frame(0, &m, &mut buf),
            Err(FrameError::BufferTooSmall),
            "len {len}"
        );
    }
    let mut buf = vec![0u8; need];
    assert_eq!(encode_frame(0, &m, &mut buf).map(|b| b.len()), Ok(need));

    let mut enc = FrameEncoder::new();
    let mut stream = CONNECTION_PREAMBLE.to_vec();
    let mut buf = [0u8; MAX_FRAME_LEN];
    for m in sample_board_messages() {
        stream.extend(enc.encode(&m, &mut buf).unwrap());
    }
    assert!(enc.encode(&m, &mut [0u8; 4]).is_err());
    assert_eq!(enc.next_seq(), 7);
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let got = decode_all(&mut dec, &stream);
    let seqs: Vec<u16> = got.iter().map(|r| r.as_ref().unwrap().seq).collect();
    assert_eq!(seqs, (0..7).collect::<Vec<u16>>());
    assert_eq!(dec.stats().seq_gaps, 0);
}

/// The largest instance of every message fits in `MAX_FRAME_LEN`.
#[test]
fn worst_case_messages_fit() {
    let h = WireHypothesis::from_codes(
        u16::MAX,
        i32::MIN,
        u32::MAX,
        SIGMA_CODE_MAX,
        SIGMA_CODE_MAX,
        -RHO_CODE_MAX,
    )
    .unwrap();
    let nan = f32::from_bits(0xffff_ffff);
    let worst = [
        BoardMessage::Hello(Hello {
            protocol_version: u16::MAX,
            board: String::try_from("\u{10ffff}".repeat(MAX_BOARD_NAME / 4).as_str()).unwrap(),
            firmware: FirmwareVersion {
                major: u16::MAX,
                minor: u16::MAX,
                patch: u16::MAX,
            },
            rig: RigParams {
                f: nan,
                cx: nan,
                cy: nan,
                baseline: nan,
                width: u16::MAX,
                height: u16::MAX,
                mount_height: nan,
                sigma_e2: nan,
                d_min: nan,
                d_max: nan,
            },
            capacities: Capacities {
                max_width: u16::MAX,
                max_edges_per_row: u16::MAX,
                max_chains: u16::MAX,
                max_segments: u16::MAX,
                max_hypotheses: u8::MAX,
            },
        }),
        BoardMessage::Mixture(Mixture {
            segment_index: u16::MAX,
            segment: SegmentGeometry {
                v_top: u16::MAX,
                v_bot: u16::MAX,
                n: u16::MAX,
                v_mean_q6: u32::MAX,
                a_q6: i32::MIN,
                c_q12: i32::MIN,
                contrast_q4: u16::MAX,
                polarity: Polarity::Falling,
            },
            hypotheses: HVec::from_slice(&[h; MAX_HYPOTHESES]).unwrap(),
            none_q16: u16::MAX,
        }),
        BoardMessage::ObservationEnd(ObservationEnd {
            seq: u16::MAX,
            mixtures_sent: u16::MAX,
            counters: Counters {
                rows: u32::MAX,
                rows_bad_length: u32::MAX,
                edge_points_dropped: u32::MAX,
                chains_dropped: u32::MAX,
                segments_dropped: u32::MAX,
                rejected_short: u32::MAX,
                rejected_slanted: u32::MAX,
                rejected_residual: u32::MAX,
                segments_left: u32::MAX,
                segments_right: u32::MAX,
                unmatched: u32::MAX,
                candidates_clipped: u32::MAX,
                hypotheses_unencodable: u32::MAX,
                mixtures_unsent: u32::MAX,
            },
        }),
        BoardMessage::Log(Log {
            data: HVec::from_slice(&[0xff; MAX_LOG]).unwrap(),
        }),
    ];
    for m in &worst {
        let mut buf = [0u8; 2 * MAX_FRAME_LEN];
        let len = encode_frame(u16::MAX, m, &mut buf).unwrap().len();
        assert!(len <= MAX_FRAME_LEN, "{len} bytes: {m:?}");
    }
    let host = HostMessage::Configure(Configuration {
        thresholds: Thresholds {
            t_g: u16::MAX,
            g: u16::MAX,
            n_min: u16::MAX,
            k: u8::MAX,
            ..sample_thresholds()
        },
        rig: sample_rig(),
        matching: MatchingSettings {
            t_g_right: u16::MAX,
            n_min_right: u16::MAX,
            gap_right: u16::MAX,
            support_gap: u16::MAX,
            support_iterations: u8::MAX,
            none_w0: nan,
            ..sample_matching()
        },
    });
    assert!(encode(u16::MAX, &host).len() <= MAX_FRAME_LEN);
}

#[test]
fn frame_error_codes_are_distinct() {
    let v = VersionMismatch { host: 1, board: 2 };
    let all = [
        FrameError::BufferTooSmall,
        FrameError::TooLong,
        FrameError::Cobs,
        FrameError::TooShort,
        FrameError::BadCrc,
        FrameError::UnknownTag(3),
        FrameError::Malformed(3),
        FrameError::VersionMismatch(v),
    ];
    let codes: Vec<u8> = all.iter().map(|e| e.code()).collect();
    assert_eq!(codes, (1..=8).collect::<Vec<u8>>());
    for e in &all {
        assert!(!std::format!("{e}").is_empty());
    }
}

#[test]
fn segment_geometry_fixed_point() {
    let g = SegmentGeometry::new(5, 90, 80, 47.3, 201.77, -0.1234, 55.5, Polarity::Rising);
    assert!((g.v_mean() - 47.3).abs() <= 1.0 / 128.0);
    assert!((g.a() - 201.77).abs() <= 1.0 / 128.0);
    assert!((g.c() + 0.1234).abs() <= 1.0 / 8192.0);
    assert!((g.contrast() - 55.5).abs() <= 1.0 / 32.0);
    assert!((g.column_at(90.0) - (201.77 - 0.1234 * (90.0 - 47.3))).abs() < 0.02);
    // Saturation and NaN never panic.
    let s = SegmentGeometry::new(
        0,
        0,
        0,
        f32::NAN,
        f32::INFINITY,
        -1e30,
        -5.0,
        Polarity::Rising,
    );
    assert_eq!(
        (s.v_mean_q6, s.a_q6, s.c_q12, s.contrast_q4),
        (0, i32::MAX, i32::MIN, 0)
    );
}

#[cfg(feature = "std")]
#[test]
fn std_helpers() {
    let m = sample_board_messages()[3].clone();
    assert_eq!(encode_frame_vec(11, &m).unwrap(), encode(11, &m));
    let e: std::boxed::Box<dyn std::error::Error> = std::boxed::Box::new(FrameError::BadCrc);
    assert_eq!(std::format!("{e}"), "frame CRC mismatch");
    let v: &dyn std::error::Error = &VersionMismatch { host: 1, board: 2 };
    assert!(std::format!("{v}").contains("board speaks version 2"));
    let h: &dyn std::error::Error = &EncodeError::BadWeight;
    assert!(!std::format!("{h}").is_empty());
}

/// Protocol version 4's `Configure`: every field survives the round trip,
/// the body is the three structs' postcard encodings in order (the
/// matching settings appended after version 2's body, the none-model
/// weights after version 3's), and its size is what the docs say.
#[test]
fn configure_v4_round_trips_every_field_and_appends_the_none_weights() {
    let c = sample_configuration();
    let msg = HostMessage::Configure(c);
    let wire = encode(9, &msg);
    let mut dec = FrameDecoder::<HostMessage>::new();
    let got: Vec<_> = dec.feed(&wire).collect();
    assert_eq!(got.len(), 1);
    let Ok(f) = &got[0] else { panic!("{got:?}") };
    assert_eq!(f.message, msg);
    let HostMessage::Configure(back) = f.message else {
        panic!()
    };
    assert_eq!(back.matching, sample_matching());
    assert!(back.matching.rho_shorter);
    assert_eq!(back.matching.support_iterations, 6);
    assert_eq!(
        back.matching.none_w(),
        [-3.5, 0.75, -1.25, -2.0, -0.5, -0.125, 4.0]
    );
    // The body: version 2's (thresholds, rig), then version 3's matching
    // settings, then the seven none-model weights.
    let v2 = postcard_bytes(&(sample_thresholds(), sample_rig()));
    let m = postcard_bytes(&sample_matching());
    let body = postcard_bytes(&c);
    assert_eq!(body.len(), v2.len() + m.len());
    assert_eq!(&body[..v2.len()], &v2[..]);
    assert_eq!(&body[v2.len()..], &m[..]);
    // 11 + 7 f32, a bool and 5 small varints (1 byte each below 128).
    assert_eq!(m.len(), 18 * 4 + 1 + 5);
    let v3 = &body[..body.len() - 7 * 4];
    let mut w = std::vec::Vec::new();
    for x in sample_matching().none_w() {
        w.extend(x.to_le_bytes());
    }
    assert_eq!(&body[v3.len()..], &w[..], "the weights last, f32 LE");
    assert_eq!(
        (v2.len(), v3.len(), body.len()),
        (60, 110, 138),
        "the sizes in the docs"
    );
    assert_eq!(wire.len(), 147, "the frame size in the docs");
    // A version 2 or 3 body is refused as malformed, never misread.
    for old in [&v2[..], v3] {
        assert!(matches!(
            HostMessage::read_body(tag::CONFIGURE, old),
            Err(FrameError::Malformed(t)) if t == tag::CONFIGURE
        ));
    }
    // A bool other than 0 or 1 is malformed, never a panic.
    let mut bad = body.clone();
    bad[v2.len() + 4] = 2;
    assert!(HostMessage::read_body(tag::CONFIGURE, &bad).is_err());
    assert_eq!(CONFIG_MATCHING_FIELD, CONFIG_RIG_FIELD + 6);
    assert_eq!(CONFIG_NONE_FIELD, CONFIG_MATCHING_FIELD + 17);
    assert_eq!(CONFIG_FIELDS, CONFIG_NONE_FIELD + 7);
    // `set_none_w` is `none_w`'s inverse.
    let mut s = sample_matching();
    s.set_none_w([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    assert_eq!(s.none_w(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    assert_eq!((s.none_w0, s.none_w6), (1.0, 7.0));
}

/// Protocol version 4's `Mixture`: `none_q16` last, a varint; its
/// accessor and constructor; a version 3 body (without it) is malformed.
#[test]
fn mixture_v4_carries_p_none() {
    let BoardMessage::Mixture(mix) = sample_board_messages()[2].clone() else {
        panic!()
    };
    assert_eq!(mix.none_q16, 8192);
    assert!((mix.p_none() - 0.125).abs() <= 0.5 / 65535.0);
    let wire = encode(4, &BoardMessage::Mixture(mix.clone()));
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let got = decode_all(&mut dec, &wire);
    assert_eq!(
        got,
        vec![Ok(Frame {
            seq: 4,
            message: BoardMessage::Mixture(mix.clone())
        })]
    );
    // The body: version 3's, then `none_q16` as a varint (8192: 2 bytes).
    let v3 = postcard_bytes(&(mix.segment_index, mix.segment, &mix.hypotheses));
    let body = postcard_bytes(&mix);
    assert_eq!(&body[..v3.len()], &v3[..]);
    assert_eq!(&body[v3.len()..], &[0x80, 0x40]);
    // `p_none` = 0 (the firmware's default) costs one byte.
    let off = mix.clone().with_p_none(0.0);
    assert_eq!(off.none_q16, 0);
    assert_eq!(off.p_none(), 0.0);
    assert_eq!(postcard_bytes(&off).len(), v3.len() + 1);
    assert_eq!(
        encode(4, &BoardMessage::Mixture(off)).len() + 1,
        wire.len(),
        "one more byte on the wire for p_none = 1/8"
    );
    // A version 3 body is malformed, never misread (nor a trailing byte).
    for bad in [v3.clone(), [&body[..], &[0]].concat()] {
        let got = decode_all(&mut dec, &raw_frame(tag::MIXTURE, 5, &bad));
        assert_eq!(got, vec![Err(FrameError::Malformed(tag::MIXTURE))]);
    }
    // The code: rounded, clamped; NaN is 0; the ends are exact.
    assert_eq!(Mixture::none_code(0.0), 0);
    assert_eq!(Mixture::none_code(1.0), u16::MAX);
    assert_eq!(Mixture::none_code(0.5), 32768);
    assert_eq!(Mixture::none_code(0.4 / 65535.0), 0);
    assert_eq!(Mixture::none_code(0.6 / 65535.0), 1);
    assert_eq!(Mixture::none_code(-0.5), 0);
    assert_eq!(Mixture::none_code(2.0), u16::MAX);
    assert_eq!(Mixture::none_code(f32::INFINITY), u16::MAX);
    assert_eq!(Mixture::none_code(f32::NEG_INFINITY), 0);
    assert_eq!(Mixture::none_code(f32::NAN), 0);
    let mut m = Mixture::default();
    m.set_p_none(1.0);
    assert_eq!(m.p_none(), 1.0);
    for q in [0u16, 1, 2, 8191, 32767, 65534, 65535] {
        let m = Mixture {
            none_q16: q,
            ..Mixture::default()
        };
        assert!((0.0..=1.0).contains(&m.p_none()));
        assert_eq!(Mixture::none_code(m.p_none()), q, "the code round-trips");
    }
}

/// A version 3 board's `Hello` (the previous version) is refused by this
/// (version 4) decoder with a `VersionMismatch` naming both versions,
/// whether or not the rest of its body parses.
#[test]
fn version_3_hello_is_a_version_mismatch() {
    assert_eq!(PROTOCOL_VERSION, 4);
    let BoardMessage::Hello(mut hello) = sample_board_messages()[0].clone() else {
        panic!()
    };
    hello.protocol_version = 3;
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let got = decode_all(&mut dec, &encode(0, &BoardMessage::Hello(hello)));
    let e = VersionMismatch { host: 4, board: 3 };
    assert_eq!(got, vec![Err(FrameError::VersionMismatch(e))]);
    let text = std::format!("{}", got[0].as_ref().unwrap_err());
    assert!(text.contains("host speaks version 4"), "{text}");
    assert!(text.contains("board speaks version 3"), "{text}");
    // Only the version is read: a truncated v3 Hello says the same.
    let got = decode_all(&mut dec, &raw_frame(tag::HELLO, 1, &[3]));
    assert_eq!(got, vec![Err(FrameError::VersionMismatch(e))]);
    assert_eq!(dec.stats().version_mismatch, 2);
    assert_eq!(dec.stats().malformed, 0);
}

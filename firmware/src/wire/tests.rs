//! Tests of the firmware's side of the link.

use super::*;
use crate::testkit::{Bar, Camera, Scene, SplitMix64};
use crate::Qvga;
use glance_protocol::{FrameDecoder, HostMessage};
use std::vec::Vec;

/// A writer into a fixed buffer that can be told to fail.
struct Uart {
    bytes: Vec<u8>,
    fail_after: usize,
}

#[derive(Debug)]
struct Broken;
impl core::fmt::Display for Broken {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("broken pipe")
    }
}
impl core::error::Error for Broken {}
impl embedded_io::Error for Broken {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::BrokenPipe
    }
}
impl embedded_io::ErrorType for Uart {
    type Error = Broken;
}
impl embedded_io::Write for Uart {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Broken> {
        if self.bytes.len() + buf.len() > self.fail_after {
            return Err(Broken);
        }
        self.bytes.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Broken> {
        Ok(())
    }
}

fn capture(core: &mut Qvga, uart: &mut Uart) -> (Summary, proto::ObservationEnd) {
    let rig = core.config().rig;
    let mut scene = Scene::<3> {
        bars: heapless::Vec::new(),
        background: 80.0,
        noise: 2.0,
        mount_height: 0.5,
    };
    for (x, z, i) in [
        (-0.6f32, 4.0f32, 170.0f32),
        (0.1, 3.0, 20.0),
        (0.7, 2.0, 200.0),
    ] {
        let _ = scene.bars.push(Bar {
            x,
            z,
            half_width: 0.08,
            height: 1.5,
            intensity: i,
        });
    }
    let mut rng = SplitMix64::new(1);
    let (mut l, mut r) = ([0u8; 320], [0u8; 320]);
    let mut enc = FrameEncoder::new();
    send(
        uart,
        &mut enc,
        &BoardMessage::ObservationBegin(proto::ObservationBegin {
            seq: 3,
            frame_id: 9,
        }),
    )
    .unwrap();
    core.begin(9);
    for v in 0..240 {
        scene.render_row(&rig, Camera::Left, v, &mut l, &mut rng);
        scene.render_row(&rig, Camera::Right, v, &mut r, &mut rng);
        core.push_rows(&l, &r).unwrap();
    }
    let mut sink = FrameSink::new(uart, &mut enc);
    let summary = core.finish(&mut sink);
    let end = sink.observation_end(3, &summary);
    let _ = send(uart, &mut enc, &BoardMessage::ObservationEnd(end));
    (summary, end)
}

#[test]
fn observation_round_trips_through_frames() {
    let mut core = Qvga::new(Config::DEFAULT);
    let mut uart = Uart {
        bytes: Vec::new(),
        fail_after: usize::MAX,
    };
    let (summary, end) = capture(&mut core, &mut uart);
    assert_eq!(summary.mixtures, 6);
    assert_eq!(end.mixtures_sent, 6);
    assert_eq!(end.counters.segments_left, 6);
    assert_eq!(end.counters.rows, 240);
    let mut dec = FrameDecoder::<BoardMessage>::new();
    let msgs: Vec<BoardMessage> = dec.feed(&uart.bytes).map(|f| f.unwrap().message).collect();
    assert_eq!(msgs.len(), 8);
    assert!(matches!(msgs[0], BoardMessage::ObservationBegin(b) if b.seq == 3 && b.frame_id == 9));
    assert_eq!(msgs[7], BoardMessage::ObservationEnd(end));
    let segs = core.left_segments();
    for m in &msgs[1..7] {
        let BoardMessage::Mixture(m) = m else {
            panic!("{m:?}")
        };
        let s = segs[m.segment_index as usize];
        assert!((m.segment.a() - s.u_mean).abs() < 1.0 / 64.0);
        assert_eq!(m.segment.polarity, s.polarity);
        let w: f32 = m.hypotheses.iter().map(|h| h.weight()).sum();
        assert!((w - 1.0).abs() < 0.01);
        let (_, mean, _) = m.hypotheses[0].decode();
        assert!(mean[1] > 1.5 && mean[1] < 4.5);
        // `NoneModel::OFF` (the default): "one of these", exactly.
        assert_eq!((m.none_q16, m.p_none()), (0, 0.0));
    }
}

/// Protocol version 4: each `Mixture` frame carries the core's `p_none`
/// (rounded to 1/65535), set by a `Configure`'s none-model weights.
#[test]
fn mixtures_carry_p_none() {
    let mut cfg = Config::DEFAULT;
    let mut c = cfg.to_wire();
    assert_eq!(c.matching.none_w(), crate::matching::NoneModel::OFF.w);
    // A bias of 0 and nothing else: p_none = 1/2 for every mixture.
    c.matching.none_w0 = 0.0;
    cfg.apply(&c).unwrap();
    assert_eq!(cfg.thresholds.none.w, [0.0; 7]);
    // A model that looks at the features: the p_none the core computed.
    let w = [-2.0, 0.5, -0.25, -1.0, -0.125, 0.25, 3.0];
    for (model, expect_half) in [([0.0; 7], true), (w, false)] {
        let mut c = Config::DEFAULT.to_wire();
        c.matching.set_none_w(model);
        let mut cfg = Config::DEFAULT;
        cfg.apply(&c).unwrap();
        let mut core = Qvga::new(cfg);
        let mut uart = Uart {
            bytes: Vec::new(),
            fail_after: usize::MAX,
        };
        let (_, end) = capture(&mut core, &mut uart);
        assert_eq!(end.mixtures_sent, 6);
        let msgs: Vec<BoardMessage> = FrameDecoder::<BoardMessage>::new()
            .feed(&uart.bytes)
            .map(|f| f.unwrap().message)
            .collect();
        let mut seen = 0;
        for m in &msgs {
            let BoardMessage::Mixture(m) = m else {
                continue;
            };
            seen += 1;
            if expect_half {
                assert_eq!(m.none_q16, 32768);
            } else {
                assert!(m.none_q16 > 0 && m.none_q16 < u16::MAX, "{}", m.none_q16);
            }
            assert!((0.0..=1.0).contains(&m.p_none()));
        }
        assert_eq!(seen, 6);
    }
    // `to_wire` of a core mixture: its p_none, rounded and clamped.
    let mut m = crate::matching::Mixture::EMPTY;
    for (p, q) in [
        (0.0, 0),
        (0.25, 16384),
        (1.0, 65535),
        (1.5, 65535),
        (f32::NAN, 0),
    ] {
        m.p_none = p;
        assert_eq!(m.to_wire().0.none_q16, q, "{p}");
    }
}

#[test]
fn writer_failure_is_counted_not_fatal() {
    let mut core = Qvga::new(Config::DEFAULT);
    let mut uart = Uart {
        bytes: Vec::new(),
        fail_after: 200,
    };
    let (summary, end) = capture(&mut core, &mut uart);
    assert!(end.counters.mixtures_unsent > 0);
    assert_eq!(summary.counters.sink_errors, end.counters.mixtures_unsent);
    assert_eq!(end.mixtures_sent as u32 + end.counters.mixtures_unsent, 6);
}

#[test]
fn configure_applies_or_names_the_bad_field() {
    let mut cfg = Config::DEFAULT;
    let mut t = Config::DEFAULT.to_wire();
    assert_eq!(
        Thresholds::from_wire(&t.thresholds),
        Ok(Thresholds::DEFAULT)
    );
    assert_eq!(Rig::from_wire(&t.rig, 240), Ok(Rig::DEFAULT));
    t.thresholds.t_g = 30;
    t.thresholds.k = 2;
    t.rig.sigma_e2 = 0.963;
    t.rig.f = 400.0;
    cfg.apply(&t).unwrap();
    assert_eq!((cfg.thresholds.t_g, cfg.thresholds.k), (30, 2));
    assert_eq!((cfg.rig.sigma_e2, cfg.rig.f), (0.963, 400.0));
    assert_eq!(cfg.rig.height, 240, "the image height is the board's");
    assert_eq!(cfg.to_wire(), t);
    type Spoil = fn(&mut proto::Configuration);
    let bad: [(usize, Spoil); 46] = [
        (0, |t| t.thresholds.t_g = 0),
        (2, |t| t.thresholds.n_min = 1),
        (4, |t| t.thresholds.r_max = f32::NAN),
        (6, |t| t.thresholds.d_max = 1.0),
        (7, |t| t.thresholds.rho_min = 1.5),
        (11, |t| t.thresholds.k = 5),
        (12, |t| t.rig.f = 0.0),
        (12, |t| t.rig.f = f32::INFINITY),
        (13, |t| t.rig.cx = -1.0),
        (14, |t| t.rig.cy = f32::NAN),
        (15, |t| t.rig.baseline = -0.15),
        (16, |t| t.rig.mount_height = 1.0e9),
        (17, |t| t.rig.sigma_e2 = 0.0),
        (17, |t| t.rig.sigma_e2 = f32::NAN),
        (18, |t| t.matching.link_tol = 9.0),
        (18, |t| t.matching.link_tol = f32::NAN),
        (20, |t| t.matching.merge_d = -1.0),
        (20, |t| t.matching.merge_d = f32::INFINITY),
        (21, |t| t.matching.t_g_right = 256),
        (22, |t| t.matching.n_min_right = 2),
        (22, |t| t.matching.n_min_right = MAX_ROWS as u16 + 1),
        (23, |t| t.matching.r_max_right = -0.5),
        (23, |t| t.matching.r_max_right = f32::NAN),
        (24, |t| t.matching.c_max_right = f32::NEG_INFINITY),
        (25, |t| t.matching.gap_right = 300),
        (26, |t| t.matching.sigma_i = -8.0),
        (26, |t| t.matching.sigma_i = 1001.0),
        (27, |t| t.matching.sigma_i_far = f32::NAN),
        (28, |t| t.matching.uniqueness = 17.0),
        (29, |t| t.matching.corr_var = -0.1),
        (29, |t| t.matching.corr_var = f32::INFINITY),
        (30, |t| t.matching.support = 101.0),
        (30, |t| t.matching.support = f32::NAN),
        (31, |t| t.matching.support_radius = -1.0),
        (32, |t| t.matching.support_gap = MAX_ROWS as u16 + 1),
        (33, |t| t.matching.support_dg = f32::INFINITY),
        (34, |t| {
            t.matching.support_iterations = MAX_SUPPORT_ITERATIONS + 1
        }),
        (35, |t| t.matching.none_w0 = f32::NAN),
        (35, |t| t.matching.none_w0 = -1000.5),
        (36, |t| t.matching.none_w1 = f32::INFINITY),
        (37, |t| t.matching.none_w2 = 1001.0),
        (38, |t| t.matching.none_w3 = f32::NEG_INFINITY),
        (39, |t| t.matching.none_w4 = f32::NAN),
        (40, |t| t.matching.none_w5 = -2000.0),
        (41, |t| t.matching.none_w6 = f32::MAX),
        // The first bad field is named when several are bad.
        (11, |t| {
            t.thresholds.k = 0;
            t.matching.support = f32::NAN;
        }),
    ];
    for (field, f) in bad {
        let mut t = Config::DEFAULT.to_wire();
        f(&mut t);
        let before = cfg;
        assert_eq!(
            cfg.apply(&t),
            Err(BadConfig {
                field: field as u32
            })
        );
        assert_eq!(cfg, before);
        assert_eq!(
            BadConfig {
                field: field as u32
            }
            .report()
            .code,
            proto::ErrorCode::BAD_CONFIG
        );
    }
    // What the host sends decodes to what the firmware applies.
    let msg = HostMessage::Configure(t);
    let mut buf = [0u8; MAX_FRAME_LEN];
    let bytes = FrameEncoder::new().encode(&msg, &mut buf).unwrap().to_vec();
    let mut dec = FrameDecoder::<HostMessage>::new();
    let got: Vec<_> = dec.feed(&bytes).collect();
    let Ok(f) = &got[0] else { panic!() };
    let HostMessage::Configure(t2) = f.message else {
        panic!()
    };
    let mut fresh = Config::DEFAULT;
    assert!(fresh.apply(&t2).is_ok());
    assert_eq!(fresh.thresholds.t_g, 30);
    assert_eq!(fresh.rig.sigma_e2, 0.963);
}

/// Protocol versions 3 and 4: both presets travel whole. A board at
/// `Config::DEFAULT` configured with `Config::REAL_CAMERA`'s
/// `Configure` runs exactly `Config::REAL_CAMERA` (support included),
/// and back; the edges of every range are accepted.
#[test]
fn configure_sets_every_threshold_of_either_preset() {
    let mut cfg = Config::DEFAULT;
    let real = Config::REAL_CAMERA.to_wire();
    assert!(real.matching.support > 0.0 && real.matching.rho_shorter);
    cfg.apply(&real).unwrap();
    assert_eq!(cfg, Config::REAL_CAMERA);
    assert_eq!(cfg.to_wire(), real);
    cfg.apply(&Config::DEFAULT.to_wire()).unwrap();
    assert_eq!(cfg, Config::DEFAULT);
    // Through the frame codec, as the board receives it.
    let mut buf = [0u8; MAX_FRAME_LEN];
    let bytes = FrameEncoder::new()
        .encode(&HostMessage::Configure(real), &mut buf)
        .unwrap()
        .to_vec();
    let got: Vec<_> = FrameDecoder::<HostMessage>::new().feed(&bytes).collect();
    let Ok(f) = &got[0] else { panic!("{got:?}") };
    let HostMessage::Configure(c) = f.message else {
        panic!()
    };
    // Body 138 B + tag, sequence number and CRC 7 B + COBS 2 B (v3: 119 B,
    // v2: 69 B).
    assert_eq!(bytes.len(), 147, "the frame size in the protocol docs");
    let mut board = Config::DEFAULT;
    board.apply(&c).unwrap();
    assert_eq!(board, Config::REAL_CAMERA);
    // The largest and smallest accepted values.
    let mut edge = Config::REAL_CAMERA.to_wire();
    edge.matching = proto::MatchingSettings {
        link_tol: 8.0,
        rho_shorter: false,
        merge_d: 64.0,
        t_g_right: 255,
        n_min_right: MAX_ROWS as u16,
        r_max_right: 0.0,
        c_max_right: 0.0,
        gap_right: 255,
        sigma_i: 1000.0,
        sigma_i_far: 0.0,
        uniqueness: 16.0,
        corr_var: 1.0e4,
        support: 100.0,
        support_radius: 65535.0,
        support_gap: MAX_ROWS as u16,
        support_dg: 16.0,
        support_iterations: MAX_SUPPORT_ITERATIONS,
        none_w0: -MAX_NONE_WEIGHT,
        none_w1: MAX_NONE_WEIGHT,
        none_w2: 0.0,
        none_w3: -0.0,
        none_w4: 1.0e-30,
        none_w5: -999.9,
        none_w6: 1000.0,
    };
    let mut c = Config::DEFAULT;
    c.apply(&edge).unwrap();
    assert_eq!(c.to_wire(), edge);
    assert_eq!(c.thresholds.t_g_right, 255);
    assert_eq!(c.thresholds.none.w, edge.matching.none_w());
    edge.matching.n_min_right = 3;
    assert!(c.apply(&edge).is_ok());
    edge.matching.n_min_right = 0;
    assert!(c.apply(&edge).is_ok());
}

mod any_configure {
    use super::*;
    use proptest::prelude::*;

    fn configuration() -> impl Strategy<Value = proto::Configuration> {
        let f = || proptest::num::f32::ANY;
        (
            (any::<(u16, u16, u16, u8)>(), proptest::array::uniform8(f())),
            proptest::array::uniform6(f()),
            (
                any::<(bool, u16, u16, u16, u16, u8)>(),
                proptest::array::uniform11(f()),
            ),
            proptest::array::uniform7(f()),
        )
            .prop_map(
                |(((t_g, g, n_min, k), t), r, ((rs, tgr, nr, gr, sg, si), m), w)| {
                    proto::Configuration {
                        thresholds: proto::Thresholds {
                            t_g,
                            g,
                            n_min,
                            c_max: t[0],
                            r_max: t[1],
                            d_min: t[2],
                            d_max: t[3],
                            rho_min: t[4],
                            dc_max: t[5],
                            sigma_c: t[6],
                            sigma_k: t[7],
                            k,
                        },
                        rig: proto::RigSettings {
                            f: r[0],
                            cx: r[1],
                            cy: r[2],
                            baseline: r[3],
                            mount_height: r[4],
                            sigma_e2: r[5],
                        },
                        matching: proto::MatchingSettings {
                            link_tol: m[0],
                            rho_shorter: rs,
                            merge_d: m[1],
                            t_g_right: tgr,
                            n_min_right: nr,
                            r_max_right: m[2],
                            c_max_right: m[3],
                            gap_right: gr,
                            sigma_i: m[4],
                            sigma_i_far: m[5],
                            uniqueness: m[6],
                            corr_var: m[7],
                            support: m[8],
                            support_radius: m[9],
                            support_gap: sg,
                            support_dg: m[10],
                            support_iterations: si,
                            none_w0: w[0],
                            none_w1: w[1],
                            none_w2: w[2],
                            none_w3: w[3],
                            none_w4: w[4],
                            none_w5: w[5],
                            none_w6: w[6],
                        },
                    }
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: crate::testkit::scaled(512) as u32, ..ProptestConfig::default() })]
        /// Any `Configure` body: no panic; refused with an index below
        /// `CONFIG_FIELDS` and nothing changed, or applied whole (it
        /// reads back as sent).
        #[test]
        fn is_applied_whole_or_refused_by_field(c in configuration()) {
            let mut cfg = Config::REAL_CAMERA;
            match cfg.apply(&c) {
                Ok(()) => prop_assert_eq!(cfg.to_wire(), c),
                Err(e) => {
                    prop_assert!(e.field < proto::CONFIG_FIELDS);
                    prop_assert_eq!(cfg, Config::REAL_CAMERA);
                }
            }
        }
    }
}

#[test]
fn hello_reports_rig_and_capacities() {
    let core = Qvga::new(Config::DEFAULT);
    let h = core.hello(
        "qemu-mps2-an386-with-a-very-long-name",
        proto::FirmwareVersion::default(),
    );
    assert_eq!(h.board.len(), proto::MAX_BOARD_NAME);
    assert_eq!(h.rig.width, 320);
    assert_eq!(h.rig.height, 240);
    assert_eq!(h.rig.sigma_e2, crate::SIGMA_E2);
    assert_eq!(h.capacities.max_chains as usize, crate::QVGA_CHAINS);
    assert_eq!(h.capacities.max_hypotheses, 4);
    let mut buf = [0u8; MAX_FRAME_LEN];
    assert!(glance_protocol::encode_frame(0, &BoardMessage::Hello(h), &mut buf).is_ok());
}

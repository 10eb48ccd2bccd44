//! The firmware's side of the link (`glance-protocol`): configuration from
//! `Configure`, `Hello` contents, mixtures and counters in wire form, and a
//! [`MixtureSink`] that writes frames to any [`embedded_io::Write`].
//!
//! A board's capture, in full:
//!
//! ```
//! use glance_firmware::{wire, Config, Qvga};
//! use glance_protocol::{BoardMessage, FrameEncoder, ObservationBegin};
//!
//! let mut core = Qvga::new(Config::DEFAULT); // a `static` on a board
//! let mut buf = [0u8; 1024];
//! let mut uart: &mut [u8] = &mut buf; // any embedded_io::Write
//! let mut enc = FrameEncoder::new();
//! let (seq, frame_id) = (7, 1234);
//! wire::send(&mut uart, &mut enc, &BoardMessage::ObservationBegin(ObservationBegin { seq, frame_id }))
//!     .unwrap();
//! core.begin(frame_id);
//! let row = [128u8; 320];
//! for _ in 0..240 {
//!     let _ = core.push_rows(&row, &row); // errors are counted, not fatal
//! }
//! let mut sink = wire::FrameSink::new(&mut uart, &mut enc);
//! let summary = core.finish(&mut sink);
//! let end = sink.observation_end(seq, &summary);
//! wire::send(&mut uart, &mut enc, &BoardMessage::ObservationEnd(end)).unwrap();
//! assert_eq!(end.mixtures_sent, 0);
//! ```

use glance_protocol as proto;
use glance_protocol::{BoardMessage, FrameEncoder, FrameError, MAX_FRAME_LEN};

use crate::config::{Config, Rig, Thresholds};
use crate::core::{MixtureSink, StereoCore, Summary};
use crate::matching::{Mixture, NoneModel, MAX_SUPPORT_ITERATIONS};
use crate::segment::MAX_ROWS;
use crate::MAX_HYPOTHESES;

/// A `Configure` value the firmware refuses: `field` is the index of the
/// first bad field in declaration order of [`proto::Configuration`]: 0–11
/// the fields of [`proto::Thresholds`], 12–17 those of
/// [`proto::RigSettings`], 18–41 those of [`proto::MatchingSettings`]
/// (the `detail` of an [`proto::ErrorCode::BAD_CONFIG`] report).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BadConfig {
    /// Index of the first bad field (0 = `t_g`, …, 11 = `k`, 12 = `f`, …,
    /// 17 = `sigma_e2`, 18 = `link_tol`, …, 34 = `support_iterations`,
    /// 35 = `none_w0`, …, 41 = `none_w6`).
    pub field: u32,
}

impl BadConfig {
    /// The error report to send back.
    pub fn report(&self) -> proto::ErrorReport {
        proto::ErrorReport {
            code: proto::ErrorCode::BAD_CONFIG,
            detail: self.field,
        }
    }
}

fn finite_pos(x: f32) -> bool {
    x.is_finite() && x > 0.0
}

fn finite_nonneg(x: f32) -> bool {
    x.is_finite() && x >= 0.0
}

/// The first failed check of a `Configure` part whose fields start at
/// index `first` (`BAD_CONFIG` names that field).
fn first_bad(checks: &[bool], first: u32) -> Result<(), BadConfig> {
    match checks.iter().position(|ok| !ok) {
        Some(i) => Err(BadConfig {
            field: first + i as u32,
        }),
        None => Ok(()),
    }
}

impl Thresholds {
    /// From the wire, validated: `1 <= t_g <= 255`, `g <= 255`,
    /// `3 <= n_min <= MAX_ROWS`, `c_max >= 0`, `r_max > 0`,
    /// `0 < d_min < d_max`, `0 <= ρ_min <= 1`, `Δc_max >= 0`, `σ_c > 0`,
    /// `σ_k > 0` (all finite), `1 <= k <= MAX_HYPOTHESES`. The settings
    /// beyond the contract are [`Thresholds::DEFAULT`]'s (see
    /// [`Thresholds::from_wire_full`] for all of them).
    pub fn from_wire(t: &proto::Thresholds) -> Result<Thresholds, BadConfig> {
        let checks = [
            (1..=255).contains(&t.t_g),
            t.g <= 255,
            t.n_min >= 3 && (t.n_min as usize) <= MAX_ROWS,
            finite_nonneg(t.c_max),
            finite_pos(t.r_max),
            finite_pos(t.d_min),
            t.d_max.is_finite() && t.d_max > t.d_min,
            finite_nonneg(t.rho_min) && t.rho_min <= 1.0,
            finite_nonneg(t.dc_max),
            finite_pos(t.sigma_c),
            finite_pos(t.sigma_k),
            t.k >= 1 && t.k as usize <= MAX_HYPOTHESES,
        ];
        first_bad(&checks, 0)?;
        Ok(Thresholds {
            t_g: t.t_g as u8,
            gap: t.g as u8,
            n_min: t.n_min,
            c_max: t.c_max,
            r_max: t.r_max,
            d_min: t.d_min,
            d_max: t.d_max,
            rho_min: t.rho_min,
            dc_max: t.dc_max,
            sigma_c: t.sigma_c,
            sigma_k: t.sigma_k,
            k: t.k,
            ..Thresholds::DEFAULT
        })
    }

    /// To the wire.
    pub fn to_wire(&self) -> proto::Thresholds {
        proto::Thresholds {
            t_g: self.t_g as u16,
            g: self.gap as u16,
            n_min: self.n_min,
            c_max: self.c_max,
            r_max: self.r_max,
            d_min: self.d_min,
            d_max: self.d_max,
            rho_min: self.rho_min,
            dc_max: self.dc_max,
            sigma_c: self.sigma_c,
            sigma_k: self.sigma_k,
            k: self.k,
        }
    }
}

impl Rig {
    /// From the wire, validated (all finite): `0 < f <= 100000` px,
    /// `0 <= cx, cy <= 65535` px, `0 < baseline <= 100` m,
    /// `0 <= mount_height <= 100` m, `0 < sigma_e2 <= 10000` px². The
    /// image height is the board's and stays `height`.
    pub fn from_wire(r: &proto::RigSettings, height: u16) -> Result<Rig, BadConfig> {
        let within = |x: f32, lo: f32, hi: f32| x.is_finite() && x >= lo && x <= hi;
        let checks = [
            finite_pos(r.f) && r.f <= 1.0e5,
            within(r.cx, 0.0, 65535.0),
            within(r.cy, 0.0, 65535.0),
            finite_pos(r.baseline) && r.baseline <= 100.0,
            within(r.mount_height, 0.0, 100.0),
            finite_pos(r.sigma_e2) && r.sigma_e2 <= 1.0e4,
        ];
        first_bad(&checks, proto::CONFIG_RIG_FIELD)?;
        Ok(Rig {
            f: r.f,
            cx: r.cx,
            cy: r.cy,
            baseline: r.baseline,
            height,
            mount_height: r.mount_height,
            sigma_e2: r.sigma_e2,
        })
    }

    /// To the wire.
    pub fn to_wire(&self) -> proto::RigSettings {
        proto::RigSettings {
            f: self.f,
            cx: self.cx,
            cy: self.cy,
            baseline: self.baseline,
            mount_height: self.mount_height,
            sigma_e2: self.sigma_e2,
        }
    }
}

/// The largest `|w|` of a none-model weight a `Configure` may set: far
/// beyond any fitted weight (features are logarithms and fractions), and
/// small enough that `w · features` stays finite in `f32`.
pub const MAX_NONE_WEIGHT: f32 = 1000.0;

/// The checks of [`Thresholds::from_wire_full`] on fields 18–41, in order.
fn matching_checks(m: &proto::MatchingSettings) -> [bool; 24] {
    let within = |x: f32, hi: f32| x.is_finite() && (0.0..=hi).contains(&x);
    let weight = |w: f32| w.is_finite() && (-MAX_NONE_WEIGHT..=MAX_NONE_WEIGHT).contains(&w);
    let w = m.none_w();
    [
        within(m.link_tol, 8.0),
        true,
        within(m.merge_d, 64.0),
        m.t_g_right <= 255,
        m.n_min_right == 0 || (m.n_min_right >= 3 && m.n_min_right as usize <= MAX_ROWS),
        finite_nonneg(m.r_max_right),
        finite_nonneg(m.c_max_right),
        m.gap_right <= 255,
        within(m.sigma_i, 1000.0),
        within(m.sigma_i_far, 1000.0),
        within(m.uniqueness, 16.0),
        within(m.corr_var, 1.0e4),
        within(m.support, 100.0),
        within(m.support_radius, 65535.0),
        m.support_gap as usize <= MAX_ROWS,
        within(m.support_dg, 16.0),
        m.support_iterations <= MAX_SUPPORT_ITERATIONS,
        weight(w[0]),
        weight(w[1]),
        weight(w[2]),
        weight(w[3]),
        weight(w[4]),
        weight(w[5]),
        weight(w[6]),
    ]
}

impl Thresholds {
    /// The settings beyond the contract in wire form (fields 18–41 of a
    /// `Configure`).
    pub fn matching_to_wire(&self) -> proto::MatchingSettings {
        let [none_w0, none_w1, none_w2, none_w3, none_w4, none_w5, none_w6] = self.none.w;
        proto::MatchingSettings {
            link_tol: self.link_tol,
            rho_shorter: self.rho_shorter,
            merge_d: self.merge_d,
            t_g_right: self.t_g_right as u16,
            n_min_right: self.n_min_right,
            r_max_right: self.r_max_right,
            c_max_right: self.c_max_right,
            gap_right: self.gap_right as u16,
            sigma_i: self.sigma_i,
            sigma_i_far: self.sigma_i_far,
            uniqueness: self.uniqueness,
            corr_var: self.corr_var,
            support: self.support,
            support_radius: self.support_radius,
            support_gap: self.support_gap,
            support_dg: self.support_dg,
            support_iterations: self.support_iterations,
            none_w0,
            none_w1,
            none_w2,
            none_w3,
            none_w4,
            none_w5,
            none_w6,
        }
    }

    /// Every threshold from the wire, validated: the contract's
    /// ([`Thresholds::from_wire`], fields 0–11) and the settings beyond
    /// the contract ([`proto::MatchingSettings`], fields 18–41): every `f32`
    /// finite, and
    ///
    ///
    /// | index | field                | accepted            | unit        |
    /// |-------|----------------------|---------------------|-------------|
    /// | 18    | `link_tol`           | `0..=8`             | px          |
    /// | 19    | `rho_shorter`        | any                 | —           |
    /// | 20    | `merge_d`            | `0..=64`            | px          |
    /// | 21    | `t_g_right`          | `0..=255`           | grey levels |
    /// | 22    | `n_min_right`        | 0 or `3..=MAX_ROWS` | edge points |
    /// | 23    | `r_max_right`        | `>= 0`              | px          |
    /// | 24    | `c_max_right`        | `>= 0`              | px per row  |
    /// | 25    | `gap_right`          | `0..=255`           | rows        |
    /// | 26    | `sigma_i`            | `0..=1000`          | grey levels |
    /// | 27    | `sigma_i_far`        | `0..=1000`          | grey levels |
    /// | 28    | `uniqueness`         | `0..=16`            | —           |
    /// | 29    | `corr_var`           | `0..=10000`         | px²         |
    /// | 30    | `support`            | `0..=100`           | —           |
    /// | 31    | `support_radius`     | `0..=65535`         | px          |
    /// | 32    | `support_gap`        | `0..=MAX_ROWS`      | rows        |
    /// | 33    | `support_dg`         | `0..=16`            | —           |
    /// | 34    | `support_iterations` | `0..=MAX_SUPPORT_ITERATIONS` (16) | steps |
    /// | 35–41 | `none_w0` … `none_w6` | `-1000..=1000` ([`MAX_NONE_WEIGHT`]) | — |
    ///
    /// 0 switches a term off (or, for the right image's thresholds, means
    /// "the left image's"); the upper bounds are far beyond any useful value
    /// and keep the arithmetic of the core in range. Fields 35–41 are the
    /// weights of the "none of these" model ([`crate::matching::NoneModel`],
    /// in the order of its features; [`NoneModel::OFF`](crate::matching::NoneModel::OFF)
    /// is `-16, 0, …, 0`).
    pub fn from_wire_full(
        t: &proto::Thresholds,
        m: &proto::MatchingSettings,
    ) -> Result<Thresholds, BadConfig> {
        let spec = Thresholds::from_wire(t)?;
        first_bad(&matching_checks(m), proto::CONFIG_MATCHING_FIELD)?;
        // The checks above keep the narrowing casts exact.
        Ok(Thresholds {
            link_tol: m.link_tol,
            rho_shorter: m.rho_shorter,
            merge_d: m.merge_d,
            t_g_right: m.t_g_right as u8,
            n_min_right: m.n_min_right,
            r_max_right: m.r_max_right,
            c_max_right: m.c_max_right,
            gap_right: m.gap_right as u8,
            sigma_i: m.sigma_i,
            sigma_i_far: m.sigma_i_far,
            uniqueness: m.uniqueness,
            corr_var: m.corr_var,
            support: m.support,
            support_radius: m.support_radius,
            support_gap: m.support_gap,
            support_dg: m.support_dg,
            support_iterations: m.support_iterations,
            none: NoneModel { w: m.none_w() },
            ..spec
        })
    }
}

impl Config {
    /// The host's `Configure` body that sets exactly this configuration
    /// (every threshold and the rig; the image height is the board's).
    pub fn to_wire(&self) -> proto::Configuration {
        proto::Configuration {
            thresholds: self.thresholds.to_wire(),
            rig: self.rig.to_wire(),
            matching: self.thresholds.matching_to_wire(),
        }
    }

    /// Apply the host's `Configure`: every threshold and the rig, all or
    /// none (on error nothing changes). The image height is the board's
    /// and keeps its value.
    pub fn apply(&mut self, c: &proto::Configuration) -> Result<(), BadConfig> {
        // Field order of the report: thresholds (0–11), rig (12–17),
        // matching settings (18–41).
        Thresholds::from_wire(&c.thresholds)?;
        let rig = Rig::from_wire(&c.rig, self.rig.height)?;
        let thresholds = Thresholds::from_wire_full(&c.thresholds, &c.matching)?;
        self.thresholds = thresholds;
        self.rig = rig;
        Ok(())
    }

    /// The rig as reported in `Hello`, for rows of `width` pixels.
    pub fn rig_params(&self, width: u16) -> proto::RigParams {
        let r = &self.rig;
        proto::RigParams {
            f: r.f,
            cx: r.cx,
            cy: r.cy,
            baseline: r.baseline,
            width,
            height: r.height,
            mount_height: r.mount_height,
            sigma_e2: r.sigma_e2,
            d_min: self.thresholds.d_min,
            d_max: self.thresholds.d_max,
        }
    }
}

impl<const W: usize, const C: usize, const S: usize, const P: usize> StereoCore<W, C, S, P> {
    /// Capacities for `Hello` (the row's edge buffer has `C` slots, see
    /// [`StereoCore`]).
    pub fn capacities(&self) -> proto::Capacities {
        let sat = |x: usize| x.min(u16::MAX as usize) as u16;
        proto::Capacities {
            max_width: sat(W),
            max_edges_per_row: sat(C),
            max_chains: sat(C),
            max_segments: sat(S),
            max_hypotheses: MAX_HYPOTHESES as u8,
        }
    }

    /// The `Hello` of a board called `board` (truncated to
    /// [`proto::MAX_BOARD_NAME`] bytes at a character boundary).
    pub fn hello(&self, board: &str, firmware: proto::FirmwareVersion) -> proto::Hello {
        let mut name = heapless::String::new();
        for ch in board.chars() {
            if name.push(ch).is_err() {
                break;
            }
        }
        proto::Hello {
            protocol_version: proto::PROTOCOL_VERSION,
            board: name,
            firmware,
            rig: self.config().rig_params(W.min(u16::MAX as usize) as u16),
            capacities: self.capacities(),
        }
    }
}

impl Mixture {
    /// The wire form and the number of hypotheses that could not be
    /// encoded (dropped; the others are renormalised to sum to 1). Its
    /// `none_q16` is [`Mixture::p_none`] as is (rounded, clamped): what
    /// the core estimated before any hypothesis was dropped.
    pub fn to_wire(&self) -> (proto::Mixture, u32) {
        let mut out = proto::Mixture::default();
        let bad = self.to_wire_into(&mut out);
        (out, bad)
    }

    /// [`to_wire`](Self::to_wire) into `out` (no copy of the result).
    pub fn to_wire_into(&self, out: &mut proto::Mixture) -> u32 {
        let g = &self.geometry;
        out.segment_index = self.index;
        out.segment = proto::SegmentGeometry::new(
            g.v_top, g.v_bot, g.n, g.v_mean, g.u, g.slope, g.contrast, g.polarity,
        );
        out.set_p_none(self.p_none);
        out.hypotheses.clear();
        // Each hypothesis quantised once; its weight after renormalising.
        let mut shapes = [None; MAX_HYPOTHESES];
        for (shape, h) in shapes.iter_mut().zip(&self.hypotheses) {
            *shape =
                proto::WireHypothesis::encode_unweighted_with(h.mean, h.cov, crate::arch::sqrtf)
                    .ok();
        }
        // Those that `WireHypothesis::encode` takes with their weight.
        let encodable = |h: &crate::Hypothesis, shape: &Option<proto::WireHypothesis>| {
            shape.is_some() && proto::WireHypothesis::accepts_weight(h.weight)
        };
        let kept: f32 = self
            .hypotheses
            .iter()
            .zip(&shapes)
            .filter(|(h, s)| encodable(h, s))
            .map(|(h, _)| h.weight)
            .sum();
        let mut bad = 0u32;
        for (h, shape) in self.hypotheses.iter().zip(&shapes) {
            let w = if kept > 0.0 {
                h.weight / kept
            } else {
                h.weight
            };
            match shape.map(|s| s.with_weight(w.clamp(0.0, 1.0))) {
                Some(Ok(wh)) if out.hypotheses.push(wh).is_ok() => {}
                _ => bad += 1,
            }
        }
        bad
    }
}

impl Summary {
    /// The frame's counters in wire form; `unencodable` and `unsent` come
    /// from the sink (see [`FrameSink`]).
    pub fn wire_counters(&self, unencodable: u32, unsent: u32) -> proto::Counters {
        let c = &self.counters;
        let (l, r) = (&c.left, &c.right);
        proto::Counters {
            rows: c.rows,
            rows_bad_length: c.rows_bad_length,
            edge_points_dropped: l.edges_dropped.saturating_add(r.edges_dropped),
            chains_dropped: l.chain_overflow.saturating_add(r.chain_overflow),
            segments_dropped: l.segment_overflow.saturating_add(r.segment_overflow),
            rejected_short: l.rejected_short.saturating_add(r.rejected_short),
            rejected_slanted: l.rejected_slanted.saturating_add(r.rejected_slanted),
            rejected_residual: l.rejected_residual.saturating_add(r.rejected_residual),
            segments_left: self.segments_left as u32,
            segments_right: self.segments_right as u32,
            unmatched: c.unmatched,
            candidates_clipped: c.candidates_dropped,
            hypotheses_unencodable: unencodable,
            mixtures_unsent: unsent,
        }
    }
}

/// Why a message could not be sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SendError<E> {
    /// Encoding failed (cannot happen for messages within the protocol's
    /// limits).
    Frame(FrameError),
    /// The writer failed.
    Io(E),
}

/// Encode `msg` as the next frame of `encoder` and write it all to `w`
/// (a 256-byte buffer on the stack).
pub fn send<T: embedded_io::Write>(
    w: &mut T,
    encoder: &mut FrameEncoder,
    msg: &BoardMessage,
) -> Result<(), SendError<T::Error>> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let bytes = encoder.encode(msg, &mut buf).map_err(SendError::Frame)?;
    w.write_all(bytes).map_err(SendError::Io)
}

/// A [`MixtureSink`] that sends every mixture with at least one hypothesis
/// as a `Mixture` frame (left segments without a candidate are only
/// counted, as `unmatched`), and keeps what `ObservationEnd` needs.
pub struct FrameSink<'a, T> {
    writer: &'a mut T,
    encoder: &'a mut FrameEncoder,
    /// Where each frame is built.
    buf: [u8; MAX_FRAME_LEN],
    /// `Mixture` frames written.
    pub sent: u16,
    /// Hypotheses dropped because they could not be encoded.
    pub unencodable: u32,
    /// Mixtures not sent (nothing encodable, or the writer failed).
    pub unsent: u32,
}

impl<'a, T: embedded_io::Write> FrameSink<'a, T> {
    /// A sink writing to `writer`, numbering frames with `encoder`.
    pub fn new(writer: &'a mut T, encoder: &'a mut FrameEncoder) -> Self {
        Self {
            writer,
            encoder,
            buf: [0; MAX_FRAME_LEN],
            sent: 0,
            unencodable: 0,
            unsent: 0,
        }
    }

    /// The `ObservationEnd` for capture `seq` after
    /// [`StereoCore::finish`] returned `summary` into this sink.
    pub fn observation_end(&self, seq: u16, summary: &Summary) -> proto::ObservationEnd {
        proto::ObservationEnd {
            seq,
            mixtures_sent: self.sent,
            counters: summary.wire_counters(self.unencodable, self.unsent),
        }
    }
}

impl<T: embedded_io::Write> MixtureSink for FrameSink<'_, T> {
    type Error = SendError<T::Error>;

    fn mixture(&mut self, m: &Mixture) -> Result<(), Self::Error> {
        if m.hypotheses.is_empty() {
            return Ok(());
        }
        let mut wm = proto::Mixture::default();
        let bad = m.to_wire_into(&mut wm);
        self.unencodable = self.unencodable.saturating_add(bad);
        if wm.hypotheses.is_empty() {
            self.unsent = self.unsent.saturating_add(1);
            return Ok(());
        }
        let sent = match self.encoder.encode_mixture(&wm, &mut self.buf) {
            Ok(bytes) => self.writer.write_all(bytes).map_err(SendError::Io),
            Err(e) => Err(SendError::Frame(e)),
        };
        match sent {
            Ok(()) => {
                self.sent = self.sent.saturating_add(1);
                Ok(())
            }
            Err(e) => {
                self.unsent = self.unsent.saturating_add(1);
                Err(e)
            }
        }
    }
}

#[cfg(test)]
mod tests;

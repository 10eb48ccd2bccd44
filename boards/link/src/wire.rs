//! Conversions between the firmware core's types and the wire's, and the
//! [`FrameSink`] that writes each mixture as a protocol frame.
//!
//! * A firmware mixture becomes a `glance_protocol::Mixture`: segment
//!   geometry in fixed point (`SegmentGeometry::new`), every hypothesis
//!   through `WireHypothesis::encode`. A hypothesis that cannot be encoded
//!   (non-finite, out of range, not SPD) is dropped and counted; a mixture
//!   left without hypotheses (a left segment without a stereo candidate) is
//!   not sent and counted as `unmatched`.
//! * Wire thresholds become firmware thresholds after a range check; the
//!   first bad field's index (declaration order of
//!   `glance_protocol::Thresholds`) is the refusal's detail.

use glance_firmware::{Mixture as CoreMixture, MixtureSink, Summary, Thresholds as CoreThresholds};
use glance_protocol::{
    BoardMessage, Counters, FrameEncoder, Mixture, Polarity, SegmentGeometry, Thresholds,
    WireHypothesis,
};

/// What a [`FrameSink`] did with the mixtures of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SinkStats {
    /// Mixtures written to the link.
    pub mixtures_sent: u16,
    /// Hypotheses in them.
    pub hypotheses_sent: u32,
    /// Left segments without any hypothesis (not sent).
    pub unmatched: u32,
    /// Hypotheses that could not be encoded (dropped).
    pub hypotheses_unencodable: u32,
    /// Mixtures that could not be framed (dropped).
    pub mixtures_unsent: u32,
    /// Bytes written for the mixtures (framed, with delimiters).
    pub wire_bytes: u32,
}

/// The wire form of a firmware mixture and the number of hypotheses that
/// could not be encoded; `None` when no hypothesis is left.
pub fn mixture_to_wire(m: &CoreMixture) -> (Option<Mixture>, u32) {
    let g = &m.geometry;
    let segment = SegmentGeometry::new(
        g.v_top,
        g.v_bot,
        g.n,
        g.v_mean,
        g.u,
        g.slope,
        g.contrast,
        match g.polarity {
            glance_firmware::Polarity::Rising => Polarity::Rising,
            glance_firmware::Polarity::Falling => Polarity::Falling,
        },
    );
    let mut out = Mixture {
        segment_index: m.index,
        segment,
        hypotheses: heapless::Vec::new(),
    };
    let mut bad = 0u32;
    for h in &m.hypotheses {
        match WireHypothesis::encode(h.weight, h.mean, h.cov) {
            Ok(w) => {
                if out.hypotheses.push(w).is_err() {
                    bad = bad.saturating_add(1);
                }
            }
            Err(_) => bad = bad.saturating_add(1),
        }
    }
    if out.hypotheses.is_empty() {
        (None, bad)
    } else {
        (Some(out), bad)
    }
}

/// Wire thresholds to firmware thresholds, or the index of the first field
/// out of range.
pub fn thresholds_from_wire(t: &Thresholds) -> Result<CoreThresholds, u32> {
    let finite_pos = |x: f32| x.is_finite() && x > 0.0;
    let checks = [
        t.t_g >= 1 && t.t_g <= 255,
        t.g <= 255,
        t.n_min >= 2,
        finite_pos(t.c_max),
        finite_pos(t.r_max),
        finite_pos(t.d_min),
        finite_pos(t.d_max) && t.d_max > t.d_min,
        t.rho_min.is_finite() && (0.0..=1.0).contains(&t.rho_min),
        finite_pos(t.dc_max),
        finite_pos(t.sigma_c),
        finite_pos(t.sigma_k),
        t.k >= 1 && usize::from(t.k) <= glance_firmware::MAX_HYPOTHESES,
    ];
    if let Some(bad) = checks.iter().position(|ok| !ok) {
        return Err(bad as u32);
    }
    Ok(CoreThresholds {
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
        ..CoreThresholds::DEFAULT
    })
}

/// The `ObservationEnd` counters of a frame.
pub fn counters(s: &Summary, k: &SinkStats) -> Counters {
    let c = &s.counters;
    Counters {
        rows: c.rows,
        rows_bad_length: c.rows_bad_length,
        edge_points_dropped: c.left.chain_overflow.saturating_add(c.right.chain_overflow),
        chains_dropped: 0,
        segments_dropped: c
            .left
            .segment_overflow
            .saturating_add(c.right.segment_overflow),
        rejected_short: 0,
        rejected_slanted: 0,
        rejected_residual: 0,
        segments_left: u32::from(s.segments_left),
        segments_right: u32::from(s.segments_right),
        unmatched: k.unmatched,
        candidates_clipped: c.candidates_dropped,
        hypotheses_unencodable: k.hypotheses_unencodable,
        mixtures_unsent: k.mixtures_unsent.saturating_add(c.sink_errors),
    }
}

/// A [`MixtureSink`] that frames every mixture onto a link.
pub struct FrameSink<'a, L: embedded_io::Write> {
    /// The link.
    pub link: &'a mut L,
    /// The connection's frame encoder.
    pub enc: &'a mut FrameEncoder,
    /// Encoding buffer.
    pub buf: &'a mut [u8],
    /// What was sent.
    pub stats: SinkStats,
    /// The first link error (later mixtures are then not written).
    pub error: Option<L::Error>,
}

impl<L: embedded_io::Write> MixtureSink for FrameSink<'_, L> {
    type Error = ();

    fn mixture(&mut self, m: &CoreMixture) -> Result<(), ()> {
        let (wire, bad) = mixture_to_wire(m);
        self.stats.hypotheses_unencodable = self.stats.hypotheses_unencodable.saturating_add(bad);
        let Some(wire) = wire else {
            self.stats.unmatched = self.stats.unmatched.saturating_add(1);
            return Ok(());
        };
        if self.error.is_some() {
            return Err(());
        }
        let n = wire.hypotheses.len() as u32;
        match self.enc.encode(&BoardMessage::Mixture(wire), self.buf) {
            Ok(bytes) => {
                let len = bytes.len() as u32;
                if let Err(e) = self.link.write_all(bytes) {
                    self.error = Some(e);
                    return Err(());
                }
                self.stats.mixtures_sent = self.stats.mixtures_sent.saturating_add(1);
                self.stats.hypotheses_sent = self.stats.hypotheses_sent.saturating_add(n);
                self.stats.wire_bytes = self.stats.wire_bytes.saturating_add(len);
                Ok(())
            }
            Err(_) => {
                self.stats.mixtures_unsent = self.stats.mixtures_unsent.saturating_add(1);
                Ok(())
            }
        }
    }
}

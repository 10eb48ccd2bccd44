//! The messages: what a board tells the host ([`BoardMessage`]) and what the
//! host asks of a board ([`HostMessage`]).
//!
//! This module owns the message *contents* and their tags; [`crate::frame`]
//! owns how a message becomes bytes on the link.
//!
//! # Tags (append-only)
//!
//! Every frame carries an explicit one-byte tag ([`tag`]) that names the
//! message; the body is the postcard encoding of the variant's payload
//! struct, never of the enum itself (postcard would number serde enum
//! variants by declaration order, which makes reordering a silent break).
//!
//! | tag    | direction    | message                                   |
//! |--------|--------------|-------------------------------------------|
//! | `0x01` | board → host | [`BoardMessage::Hello`]                   |
//! | `0x02` | board → host | [`BoardMessage::ObservationBegin`]        |
//! | `0x03` | board → host | [`BoardMessage::Mixture`]                 |
//! | `0x04` | board → host | [`BoardMessage::ObservationEnd`]          |
//! | `0x05` | board → host | [`BoardMessage::Log`]                     |
//! | `0x06` | board → host | [`BoardMessage::Error`]                   |
//! | `0x07` | board → host | [`BoardMessage::Pong`]                    |
//! | `0x81` | host → board | [`HostMessage::Configure`]                |
//! | `0x82` | host → board | [`HostMessage::Capture`]                  |
//! | `0x83` | host → board | [`HostMessage::Ping`]                     |
//! | `0x84` | host → board | [`HostMessage::Reset`]                    |
//! | `0x85` | host → board | [`HostMessage::Identify`]                 |
//!
//! Rules that keep the wire stable:
//! - tags are never reused or renumbered; `0x00` is reserved;
//!   board → host tags are below `0x80`, host → board tags at or above, so
//!   a frame sent the wrong way (a loopback) is an `UnknownTag`, never a
//!   misread message;
//! - a new message gets the next free tag; an older peer skips it as
//!   [`FrameError::UnknownTag`] (counted) and
//!   stays in sync, so adding a message does not need a version bump;
//! - changing any existing body (adding, removing or retyping a field)
//!   bumps [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION); new fields are
//!   appended at the end of a struct. Bodies are decoded strictly: trailing
//!   bytes are [`Malformed`](crate::FrameError::Malformed);
//! - the first field of [`Hello`] is the protocol version, a postcard
//!   varint `u16`, and stays so forever: the decoder reads it before the
//!   rest and reports [`VersionMismatch`](crate::VersionMismatch) instead
//!   of a confusing `Malformed`;
//! - the one serde enum on the wire ([`Polarity`]) keeps its declaration
//!   order (its postcard form is the variant index).
//!
//! Units: SI (metres) for positions, pixels and rows for image geometry,
//! as model.md §1 says; fixed-point fields say their scale in their name
//! (`_q6` = ×64, `_q12` = ×4096, `_q4` = ×16; `_q16` = ×65535, a
//! probability in `[0, 1]`) and have `f32` accessors.

use heapless::{String, Vec};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::frame::{BodyWriter, FrameError};
use crate::hypothesis::WireHypothesis;
use crate::version::check_version;
use crate::{MAX_BOARD_NAME, MAX_HYPOTHESES, MAX_LOG};

/// Frame tags, one per message (see the module docs for the rules).
pub mod tag {
    /// [`BoardMessage::Hello`](super::BoardMessage::Hello).
    pub const HELLO: u8 = 0x01;
    /// [`BoardMessage::ObservationBegin`](super::BoardMessage::ObservationBegin).
    pub const OBSERVATION_BEGIN: u8 = 0x02;
    /// [`BoardMessage::Mixture`](super::BoardMessage::Mixture).
    pub const MIXTURE: u8 = 0x03;
    /// [`BoardMessage::ObservationEnd`](super::BoardMessage::ObservationEnd).
    pub const OBSERVATION_END: u8 = 0x04;
    /// [`BoardMessage::Log`](super::BoardMessage::Log).
    pub const LOG: u8 = 0x05;
    /// [`BoardMessage::Error`](super::BoardMessage::Error).
    pub const ERROR: u8 = 0x06;
    /// [`BoardMessage::Pong`](super::BoardMessage::Pong).
    pub const PONG: u8 = 0x07;
    /// [`HostMessage::Configure`](super::HostMessage::Configure).
    pub const CONFIGURE: u8 = 0x81;
    /// [`HostMessage::Capture`](super::HostMessage::Capture).
    pub const CAPTURE: u8 = 0x82;
    /// [`HostMessage::Ping`](super::HostMessage::Ping).
    pub const PING: u8 = 0x83;
    /// [`HostMessage::Reset`](super::HostMessage::Reset).
    pub const RESET: u8 = 0x84;
    /// [`HostMessage::Identify`](super::HostMessage::Identify).
    pub const IDENTIFY: u8 = 0x85;
}

/// A board's firmware version (semantic versioning).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FirmwareVersion {
    /// Major version.
    pub major: u16,
    /// Minor version.
    pub minor: u16,
    /// Patch version.
    pub patch: u16,
}

/// The board's stereo rig (model.md §1), in SI units and pixels. The host
/// builds its rig model from these instead of assuming the defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RigParams {
    /// Focal length, pixels.
    pub f: f32,
    /// Principal point column, pixels.
    pub cx: f32,
    /// Principal point row, pixels.
    pub cy: f32,
    /// Baseline `b`, metres (left centre at `X = -b/2`, right at `+b/2`).
    pub baseline: f32,
    /// Image width, pixels.
    pub width: u16,
    /// Image height, rows.
    pub height: u16,
    /// Height of the optical centres above the floor, metres.
    pub mount_height: f32,
    /// Variance of one edge point's horizontal position, px² (model.md §2.4).
    pub sigma_e2: f32,
    /// Smallest disparity the matcher accepts, pixels.
    pub d_min: f32,
    /// Largest disparity the matcher accepts, pixels.
    pub d_max: f32,
}

impl Default for RigParams {
    /// The default rig of model.md §1 (320×240, f = 320 px, b = 0.15 m,
    /// σ_e² = 1/12 px², disparities 4–96 px).
    fn default() -> Self {
        Self {
            f: 320.0,
            cx: 159.5,
            cy: 119.5,
            baseline: 0.15,
            width: 320,
            height: 240,
            mount_height: 0.5,
            sigma_e2: 1.0 / 12.0,
            d_min: 4.0,
            d_max: 96.0,
        }
    }
}

/// What the board's firmware was built to hold. Exceeding any of these is
/// counted in [`Counters`], never a failure.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Capacities {
    /// Longest image row the firmware accepts, pixels.
    pub max_width: u16,
    /// Edge points kept per row and image.
    pub max_edges_per_row: u16,
    /// Active chains (segments being linked) per image.
    pub max_chains: u16,
    /// Finished segments per image and observation.
    pub max_segments: u16,
    /// Hypotheses per mixture (`K` upper bound, at most [`MAX_HYPOTHESES`]).
    pub max_hypotheses: u8,
}

/// `Hello`: the board introduces itself (on start-up and on
/// [`HostMessage::Identify`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Hello {
    /// The protocol version the board speaks. Always the first field.
    pub protocol_version: u16,
    /// Human-readable board name, e.g. `"qemu-mps2-an386"`.
    pub board: String<MAX_BOARD_NAME>,
    /// The firmware's version.
    pub firmware: FirmwareVersion,
    /// The rig the board sees through.
    pub rig: RigParams,
    /// The firmware's capacities.
    pub capacities: Capacities,
}

/// The firmware's tunables in wire form (model.md §2–§3). The firmware maps
/// them onto its configuration and answers a bad value with an
/// [`ErrorReport`] of code [`ErrorCode::BAD_CONFIG`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Thresholds {
    /// Gradient threshold `T_g` on `|g|`, grey levels.
    pub t_g: u16,
    /// Gap `G`: rows a chain may skip and still be linked.
    pub g: u16,
    /// `N_min`: fewest edge points for a segment.
    pub n_min: u16,
    /// `c_max`: largest `|slope|` of a segment, px per row.
    pub c_max: f32,
    /// `r_max`: largest RMS residual of a segment's line fit, px.
    pub r_max: f32,
    /// Smallest disparity of a candidate, px.
    pub d_min: f32,
    /// Largest disparity of a candidate, px.
    pub d_max: f32,
    /// `ρ_min`: smallest vertical overlap ratio of a candidate, in `[0, 1]`.
    pub rho_min: f32,
    /// `Δc_max`: largest slope difference of a candidate, px per row.
    pub dc_max: f32,
    /// `σ_c`: width of the slope-similarity term of the weight, px per row.
    pub sigma_c: f32,
    /// `σ_k`: width of the log-contrast-ratio term of the weight.
    pub sigma_k: f32,
    /// `K`: hypotheses kept per mixture (at most [`MAX_HYPOTHESES`]).
    pub k: u8,
}

/// The rig settings a host may set on a board (model.md §1, §2.4): the camera
/// model and the quantization-error model. The image size and the
/// disparity range are not here: the size is the board's hardware, the
/// range is in [`Thresholds`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RigSettings {
    /// Focal length, pixels (`0 < f <= 100000`).
    pub f: f32,
    /// Principal point column, pixels (`0 <= cx <= 65535`).
    pub cx: f32,
    /// Principal point row, pixels (`0 <= cy <= 65535`).
    pub cy: f32,
    /// Baseline `b`, metres (`0 < b <= 100`).
    pub baseline: f32,
    /// Height of the optical centres above the floor, metres (`0..=100`).
    pub mount_height: f32,
    /// Variance of one edge point's horizontal position, px²
    /// (`0 < σ_e² <= 10000`; model.md §2.4).
    pub sigma_e2: f32,
}

impl RigSettings {
    /// The settable part of a board's [`RigParams`].
    pub fn from_params(r: &RigParams) -> Self {
        Self {
            f: r.f,
            cx: r.cx,
            cy: r.cy,
            baseline: r.baseline,
            mount_height: r.mount_height,
            sigma_e2: r.sigma_e2,
        }
    }

    /// True when `r` (a board's `Hello`) reports exactly these settings.
    pub fn matches(&self, r: &RigParams) -> bool {
        *self == Self::from_params(r)
    }
}

/// The firmware's tunables beyond the contract's [`Thresholds`] (protocol
/// version 3; the "none of these" weights since version 4): the right
/// image's acceptance, the linking window, how candidates are gated and
/// merged, the side-intensity, uniqueness and correlated-error terms of
/// the weight, the neighbourhood support, and the logistic model of a
/// mixture's `p_none` ([`Mixture::p_none`]).
/// A firmware preset (the contract as written, or the real-camera preset) is a
/// [`Thresholds`] and a [`MatchingSettings`]; "0: off" fields disable
/// their term, "0: same as left" fields fall back to the left image's
/// threshold. Ranges in brackets are what the firmware accepts; anything
/// else is refused with [`ErrorCode::BAD_CONFIG`] and the field's index
/// (18 = `link_tol`, …, 34 = `support_iterations`, 35–41 = `none_w0` …
/// `none_w6`, see [`CONFIG_MATCHING_FIELD`]). Every `f32` must be finite.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MatchingSettings {
    /// 18 — linking window, px: an edge point continues a chain whose last
    /// point is within `±link_tol` (`0..=8`).
    pub link_tol: f32,
    /// 19 — gate the vertical overlap against the shorter segment instead
    /// of the longer one (any value).
    pub rho_shorter: bool,
    /// 20 — candidates within `merge_d` px of disparity of a kept
    /// hypothesis are pieces of the same right edge (`0..=64`; 0: off).
    pub merge_d: f32,
    /// 21 — gradient threshold of the right image, grey levels
    /// (`0..=255`; 0: `t_g`).
    pub t_g_right: u16,
    /// 22 — `N_min` of the right image, edge points (0, or
    /// `3..=4096`; 0: `n_min`).
    pub n_min_right: u16,
    /// 23 — largest RMS residual of a right segment, px (`>= 0`; 0: `r_max`).
    pub r_max_right: f32,
    /// 24 — largest `|slope|` of a right segment, px per row (`>= 0`;
    /// 0: `c_max`).
    pub c_max_right: f32,
    /// 25 — gap of a right chain, rows (`0..=255`; 0: `g`).
    pub gap_right: u16,
    /// 26 — scale `σ_i` of the near-side intensity similarity, grey levels
    /// (`0..=1000`; 0: off).
    pub sigma_i: f32,
    /// 27 — scale of the far-side intensity similarity, grey levels
    /// (`0..=1000`; 0: off).
    pub sigma_i_far: f32,
    /// 28 — exponent `γ` of the uniqueness term (`0..=16`; 0: off).
    pub uniqueness: f32,
    /// 29 — variance of the error common to all rows of a match, px²
    /// (`0..=10000`; 0: off).
    pub corr_var: f32,
    /// 30 — strength `β` of the neighbourhood support (`0..=100`; 0: off).
    pub support: f32,
    /// 31 — largest horizontal distance of two supporting left segments,
    /// px (`0..=65535`).
    pub support_radius: f32,
    /// 32 — largest vertical gap of two supporting left segments, rows
    /// (`0..=4096`).
    pub support_gap: u16,
    /// 33 — disparity-gradient limit of the support (`0..=16`).
    pub support_dg: f32,
    /// 34 — relaxation steps of the support (`0..=16`).
    pub support_iterations: u8,
    /// 35 — weight of the bias of the "none of these" model
    /// (`-1000..=1000`, as are 36–41). The firmware's `NoneModel::OFF`
    /// (every mixture's `p_none` exactly 0) is `-16` here and 0 in 36–41.
    pub none_w0: f32,
    /// 36 — weight of `ln(1 + candidates)`.
    pub none_w1: f32,
    /// 37 — weight of `ln(best score)`.
    pub none_w2: f32,
    /// 38 — weight of the best hypothesis's weight.
    pub none_w3: f32,
    /// 39 — weight of `ln(edge points)` of the left segment.
    pub none_w4: f32,
    /// 40 — weight of `ln(1 + |contrast|)` of the left segment.
    pub none_w5: f32,
    /// 41 — weight of the border cut (the fraction of the disparity range
    /// whose right column is outside the right image).
    pub none_w6: f32,
}

impl MatchingSettings {
    /// The weights of the "none of these" model, fields 35–41 in order.
    pub fn none_w(&self) -> [f32; 7] {
        [
            self.none_w0,
            self.none_w1,
            self.none_w2,
            self.none_w3,
            self.none_w4,
            self.none_w5,
            self.none_w6,
        ]
    }

    /// Set fields 35–41 from the weights in order.
    pub fn set_none_w(&mut self, w: [f32; 7]) {
        [
            self.none_w0,
            self.none_w1,
            self.none_w2,
            self.none_w3,
            self.none_w4,
            self.none_w5,
            self.none_w6,
        ] = w;
    }
}

/// The body of [`HostMessage::Configure`] (protocol version 4): every
/// firmware tunable — the contract's thresholds, the rig, and the matching
/// settings beyond the contract — applied all or nothing. A refused value is
/// answered with an [`ErrorReport`] of code [`ErrorCode::BAD_CONFIG`] whose
/// `detail` is the field's index in declaration order: 0–11 the fields of
/// [`Thresholds`], 12–17 those of [`RigSettings`] (12 = `f`, …,
/// 17 = `sigma_e2`), 18–41 those of [`MatchingSettings`] (18 =
/// `link_tol`, …, 34 = `support_iterations`, 35–41 = `none_w0` …
/// `none_w6`).
///
/// Wire size (postcard): 36 + 24 + 78 = 138 bytes for the firmware's
/// presets (version 3's body, without the none-model weights, was 110
/// bytes, version 2's, without `matching`, 60); a frame of 147 bytes with
/// tag, sequence number, CRC and COBS (119 in version 3, 69 in version 2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Configuration {
    /// Extraction and matching thresholds (model.md §2–§3).
    pub thresholds: Thresholds,
    /// Camera and quantization-error model.
    pub rig: RigSettings,
    /// The firmware's tunables beyond the contract.
    pub matching: MatchingSettings,
}

/// Index of the first [`RigSettings`] field in a
/// [`ErrorCode::BAD_CONFIG`] report's `detail`.
pub const CONFIG_RIG_FIELD: u32 = 12;

/// Index of the first [`MatchingSettings`] field in a
/// [`ErrorCode::BAD_CONFIG`] report's `detail`.
pub const CONFIG_MATCHING_FIELD: u32 = 18;

/// Index of the first none-model weight (`none_w0`) of
/// [`MatchingSettings`] in a [`ErrorCode::BAD_CONFIG`] report's `detail`
/// (protocol version 4).
pub const CONFIG_NONE_FIELD: u32 = 35;

/// Number of fields of a [`Configuration`] (indices `0..CONFIG_FIELDS`;
/// 35 in protocol version 3).
pub const CONFIG_FIELDS: u32 = 42;

/// `ObservationBegin`: the board starts sending the mixtures of one capture.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ObservationBegin {
    /// The sequence number of the [`HostMessage::Capture`] this answers.
    pub seq: u16,
    /// The camera controller's frame number of the image pair.
    pub frame_id: u32,
}

/// The polarity of a vertical segment: the sign of the horizontal gradient
/// `g(u) = I(u+1) - I(u-1)` along it. Wire form: the declaration index
/// (`Rising` = 0, `Falling` = 1); never reorder.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Polarity {
    /// `g > 0`: dark on the left, bright on the right.
    #[default]
    Rising,
    /// `g < 0`: bright on the left, dark on the right.
    Falling,
}

/// A left segment's image geometry (model.md §2.3): the line
/// `u = a + c (v - v̄)` over rows `v_top..=v_bot`, in fixed point.
///
/// | field         | unit            | scale | resolution   |
/// |---------------|-----------------|-------|--------------|
/// | `v_top, v_bot`| row             | 1     | 1 row        |
/// | `n`           | edge points     | 1     | 1            |
/// | `v_mean_q6`   | row             | ×64   | 1/64 row     |
/// | `a_q6`        | pixel (column)  | ×64   | 1/64 px      |
/// | `c_q12`       | px per row      | ×4096 | 1/4096       |
/// | `contrast_q4` | grey level      | ×16   | 1/16         |
///
/// [`SegmentGeometry::new`] rounds and saturates (NaN becomes 0); the
/// accessors return `f32`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SegmentGeometry {
    /// Topmost row of the segment.
    pub v_top: u16,
    /// Bottom row of the segment (inclusive).
    pub v_bot: u16,
    /// Number of edge points (rows) in the fit.
    pub n: u16,
    /// Mean row `v̄` of the fit, ×64.
    pub v_mean_q6: u32,
    /// Column `a` at `v̄`, ×64.
    pub a_q6: i32,
    /// Slope `c = du/dv`, ×4096.
    pub c_q12: i32,
    /// Mean contrast `|g|`, ×16.
    pub contrast_q4: u16,
    /// Gradient sign.
    pub polarity: Polarity,
}

fn round_to_i32(x: f32) -> i32 {
    // `as` saturates and maps NaN to 0.
    crate::fmath::roundf(x) as i32
}

impl SegmentGeometry {
    /// From floating-point values: rows, fit mean `v̄` (row), column `a` at
    /// `v̄` (px), slope `c` (px/row), mean contrast (grey levels).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        v_top: u16,
        v_bot: u16,
        n: u16,
        v_mean: f32,
        a: f32,
        c: f32,
        contrast: f32,
        polarity: Polarity,
    ) -> Self {
        Self {
            v_top,
            v_bot,
            n,
            v_mean_q6: crate::fmath::roundf(v_mean * 64.0) as u32,
            a_q6: round_to_i32(a * 64.0),
            c_q12: round_to_i32(c * 4096.0),
            contrast_q4: crate::fmath::roundf(contrast * 16.0) as u16,
            polarity,
        }
    }

    /// Mean row `v̄` of the fit.
    pub fn v_mean(&self) -> f32 {
        self.v_mean_q6 as f32 / 64.0
    }

    /// Column `a` at `v̄`, pixels.
    pub fn a(&self) -> f32 {
        self.a_q6 as f32 / 64.0
    }

    /// Slope `c`, pixels per row.
    pub fn c(&self) -> f32 {
        self.c_q12 as f32 / 4096.0
    }

    /// Mean contrast, grey levels.
    pub fn contrast(&self) -> f32 {
        self.contrast_q4 as f32 / 16.0
    }

    /// Column at row `v`: `a + c (v - v̄)`, pixels.
    pub fn column_at(&self, v: f32) -> f32 {
        self.a() + self.c() * (v - self.v_mean())
    }
}

/// `Mixture`: one left segment and its stereo hypotheses (model.md §3), in the
/// camera frame. An unambiguous segment has one hypothesis of weight 1.
///
/// Since protocol version 4 a mixture also carries `p_none`, the chance
/// that none of its hypotheses is the true match (model.md §3.10), as
/// `none_q16 = round(p_none × 65535)` (a varint: one byte when `p_none`
/// is 0, as with the firmware's default model). The hypotheses' weights
/// still sum to about 1: they are conditional on "one of these".
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Mixture {
    /// Index of this left segment within the observation, from 0.
    pub segment_index: u16,
    /// The left segment's image geometry.
    pub segment: SegmentGeometry,
    /// Up to `K` hypotheses, best first; weights sum to about 1.
    pub hypotheses: Vec<WireHypothesis, MAX_HYPOTHESES>,
    /// `p_none` ×65535 (protocol version 4): 0 = one of the hypotheses is
    /// the true match, 65535 = none is. See [`Mixture::p_none`].
    pub none_q16: u16,
}

impl Mixture {
    /// The code of a probability `p` in `none_q16`: `round(p × 65535)`,
    /// clamped to `[0, 65535]` (NaN becomes 0).
    pub fn none_code(p: f32) -> u16 {
        // `as` saturates and maps NaN to 0.
        crate::fmath::roundf(p.clamp(0.0, 1.0) * 65535.0) as u16
    }

    /// Set `none_q16` from the probability `p_none` ([`Mixture::none_code`]).
    pub fn set_p_none(&mut self, p_none: f32) {
        self.none_q16 = Self::none_code(p_none);
    }

    /// This mixture with `none_q16` set from `p_none`.
    pub fn with_p_none(mut self, p_none: f32) -> Self {
        self.set_p_none(p_none);
        self
    }

    /// The probability that none of the hypotheses is the true match, in
    /// `[0, 1]` (exactly 0 for code 0, exactly 1 for 65535).
    pub fn p_none(&self) -> f32 {
        self.none_q16 as f32 / 65535.0
    }
}

/// Counts of everything the firmware dropped, clipped or rejected during
/// one observation. Capacity overflows are faults worth reporting; the
/// `rejected` and `unmatched` counts are normal filtering, kept because
/// they explain what the host does not see. Fields are appended, never
/// reordered (and appending one bumps the protocol version).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Counters {
    /// Row pairs processed.
    pub rows: u32,
    /// Rows rejected because their length was not the image width.
    pub rows_bad_length: u32,
    /// Edge points dropped because a row's edge buffer was full.
    pub edge_points_dropped: u32,
    /// Chains dropped because the active-chain table was full.
    pub chains_dropped: u32,
    /// Segments dropped because the segment table was full.
    pub segments_dropped: u32,
    /// Chains rejected as too short (`n < N_min`).
    pub rejected_short: u32,
    /// Chains rejected as too slanted (`|c| > c_max`).
    pub rejected_slanted: u32,
    /// Chains rejected for their fit residual (`> r_max`).
    pub rejected_residual: u32,
    /// Segments accepted in the left image.
    pub segments_left: u32,
    /// Segments accepted in the right image.
    pub segments_right: u32,
    /// Left segments without any stereo candidate (no mixture sent).
    pub unmatched: u32,
    /// Candidates beyond the `K` best, clipped from their mixture.
    pub candidates_clipped: u32,
    /// Hypotheses that could not be encoded (out of range, not SPD).
    pub hypotheses_unencodable: u32,
    /// Mixtures not sent (encoding or transmit buffer failure).
    pub mixtures_unsent: u32,
}

/// `ObservationEnd`: the last message of one capture.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ObservationEnd {
    /// The capture's sequence number (as in [`ObservationBegin::seq`]).
    pub seq: u16,
    /// Number of [`Mixture`] messages sent for this capture.
    pub mixtures_sent: u16,
    /// What was dropped, clipped or rejected.
    pub counters: Counters,
}

/// `Log`: a chunk of the board's defmt log stream (raw defmt frames; the
/// host decodes them with the ELF's defmt table).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Log {
    /// Raw defmt bytes.
    pub data: Vec<u8, MAX_LOG>,
}

/// An error code a board reports. A number, not an enum, so that new codes
/// never disturb old ones; the known codes are associated constants.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ErrorCode(pub u16);

impl ErrorCode {
    /// An internal invariant failed (the firmware recovered).
    pub const INTERNAL: ErrorCode = ErrorCode(1);
    /// A [`HostMessage::Configure`] value was refused; `detail` is the
    /// index of the first bad field in declaration order of
    /// [`Configuration`] (0–11 [`Thresholds`], 12–17 [`RigSettings`],
    /// 18–41 [`MatchingSettings`]).
    pub const BAD_CONFIG: ErrorCode = ErrorCode(2);
    /// A capture was requested while one is running; `detail` is the
    /// running capture's sequence number.
    pub const BUSY: ErrorCode = ErrorCode(3);
    /// The camera controller failed or delivered a bad row; `detail` is
    /// the row.
    pub const CAMERA: ErrorCode = ErrorCode(4);
    /// A host frame was rejected; `detail` is
    /// [`FrameError::code`](crate::FrameError::code).
    pub const FRAME: ErrorCode = ErrorCode(5);
}

/// `Error`: the board reports a problem it recovered from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ErrorReport {
    /// What went wrong.
    pub code: ErrorCode,
    /// Code-specific detail (see the [`ErrorCode`] constants).
    pub detail: u32,
}

/// `Pong`: the answer to [`HostMessage::Ping`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pong {
    /// The ping's nonce, echoed.
    pub nonce: u32,
}

/// Board → host messages.
#[non_exhaustive]
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum BoardMessage {
    /// Tag `0x01`: the board introduces itself.
    Hello(Hello),
    /// Tag `0x02`: an observation starts.
    ObservationBegin(ObservationBegin),
    /// Tag `0x03`: one left segment's mixture.
    Mixture(Mixture),
    /// Tag `0x04`: an observation ends.
    ObservationEnd(ObservationEnd),
    /// Tag `0x05`: defmt log bytes.
    Log(Log),
    /// Tag `0x06`: a reported error.
    Error(ErrorReport),
    /// Tag `0x07`: the answer to a ping.
    Pong(Pong),
}

/// Host → board messages.
#[non_exhaustive]
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum HostMessage {
    /// Tag `0x81`: set the firmware's thresholds, rig and matching
    /// settings (no reply unless
    /// refused; the next `Hello` reports the rig in force).
    Configure(Configuration),
    /// Tag `0x82`: capture one image pair and send its observation, tagged
    /// with `seq`.
    Capture {
        /// Sequence number echoed in `ObservationBegin`/`ObservationEnd`.
        seq: u16,
    },
    /// Tag `0x83`: answer with a `Pong` carrying `nonce`.
    Ping {
        /// Any value; echoed.
        nonce: u32,
    },
    /// Tag `0x84`: drop any capture in progress, restore the default
    /// configuration, and send `Hello`.
    Reset,
    /// Tag `0x85`: send `Hello` (nothing else changes).
    Identify,
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for super::BoardMessage {}
    impl Sealed for super::HostMessage {}
}

/// A message that travels in a frame: [`BoardMessage`] or [`HostMessage`].
/// Sealed; see [`crate::frame`] for how to encode and decode one.
pub trait WireMessage: Sized + sealed::Sealed {
    /// This message's frame tag.
    fn tag(&self) -> u8;

    /// Write the postcard body into a frame being built.
    #[doc(hidden)]
    fn write_body(&self, w: &mut BodyWriter<'_>) -> Result<(), FrameError>;

    /// Decode a body for `tag`.
    #[doc(hidden)]
    fn read_body(tag: u8, body: &[u8]) -> Result<Self, FrameError>;
}

fn de<T: DeserializeOwned>(tag: u8, body: &[u8]) -> Result<T, FrameError> {
    match postcard::take_from_bytes::<T>(body) {
        Ok((value, [])) => Ok(value),
        _ => Err(FrameError::Malformed(tag)),
    }
}

impl WireMessage for BoardMessage {
    fn tag(&self) -> u8 {
        match self {
            BoardMessage::Hello(_) => tag::HELLO,
            BoardMessage::ObservationBegin(_) => tag::OBSERVATION_BEGIN,
            BoardMessage::Mixture(_) => tag::MIXTURE,
            BoardMessage::ObservationEnd(_) => tag::OBSERVATION_END,
            BoardMessage::Log(_) => tag::LOG,
            BoardMessage::Error(_) => tag::ERROR,
            BoardMessage::Pong(_) => tag::PONG,
        }
    }

    fn write_body(&self, w: &mut BodyWriter<'_>) -> Result<(), FrameError> {
        match self {
            BoardMessage::Hello(m) => w.serialize(m),
            BoardMessage::ObservationBegin(m) => w.serialize(m),
            BoardMessage::Mixture(m) => w.mixture(m),
            BoardMessage::ObservationEnd(m) => w.serialize(m),
            BoardMessage::Log(m) => w.serialize(m),
            BoardMessage::Error(m) => w.serialize(m),
            BoardMessage::Pong(m) => w.serialize(m),
        }
    }

    fn read_body(t: u8, body: &[u8]) -> Result<Self, FrameError> {
        Ok(match t {
            tag::HELLO => {
                // The version comes first and is read on its own, so that a
                // board speaking another version gets a clear answer even
                // when the rest of its Hello no longer parses.
                let (board, _) =
                    postcard::take_from_bytes::<u16>(body).map_err(|_| FrameError::Malformed(t))?;
                check_version(board).map_err(FrameError::VersionMismatch)?;
                BoardMessage::Hello(de(t, body)?)
            }
            tag::OBSERVATION_BEGIN => BoardMessage::ObservationBegin(de(t, body)?),
            tag::MIXTURE => BoardMessage::Mixture(de(t, body)?),
            tag::OBSERVATION_END => BoardMessage::ObservationEnd(de(t, body)?),
            tag::LOG => BoardMessage::Log(de(t, body)?),
            tag::ERROR => BoardMessage::Error(de(t, body)?),
            tag::PONG => BoardMessage::Pong(de(t, body)?),
            other => return Err(FrameError::UnknownTag(other)),
        })
    }
}

impl WireMessage for HostMessage {
    fn tag(&self) -> u8 {
        match self {
            HostMessage::Configure(_) => tag::CONFIGURE,
            HostMessage::Capture { .. } => tag::CAPTURE,
            HostMessage::Ping { .. } => tag::PING,
            HostMessage::Reset => tag::RESET,
            HostMessage::Identify => tag::IDENTIFY,
        }
    }

    fn write_body(&self, w: &mut BodyWriter<'_>) -> Result<(), FrameError> {
        match self {
            HostMessage::Configure(m) => w.serialize(m),
            HostMessage::Capture { seq } => w.serialize(seq),
            HostMessage::Ping { nonce } => w.serialize(nonce),
            HostMessage::Reset | HostMessage::Identify => Ok(()),
        }
    }

    fn read_body(t: u8, body: &[u8]) -> Result<Self, FrameError> {
        Ok(match t {
            tag::CONFIGURE => HostMessage::Configure(de(t, body)?),
            tag::CAPTURE => HostMessage::Capture { seq: de(t, body)? },
            tag::PING => HostMessage::Ping {
                nonce: de(t, body)?,
            },
            tag::RESET => {
                de::<()>(t, body)?;
                HostMessage::Reset
            }
            tag::IDENTIFY => {
                de::<()>(t, body)?;
                HostMessage::Identify
            }
            other => return Err(FrameError::UnknownTag(other)),
        })
    }
}

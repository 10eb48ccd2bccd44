//! Configuration of the stereo core: the rig (camera model and the
//! quantization-error model) and the thresholds of extraction and matching,
//! in one [`Config`] (model.md §1–§3).
//!
//! All defaults are for the default rig of model.md §1 (320×240 8-bit grey,
//! `f = 320 px`, `cx = 159.5`, `cy = 119.5`, `b = 0.15 m`). Columns `u` and
//! rows `v` are pixels with the centre of pixel `k` at coordinate `k`
//! (so `cx = 159.5` is the centre of a 320-pixel row).

use crate::matching::NoneModel;

/// Parameters of the rectified, parallel stereo rig as the firmware uses them
/// (f32; the host keeps an f64 twin in `glance_host::rig::Rig`).
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Rig {
    /// Focal length, pixels.
    pub f: f32,
    /// Principal point column, pixels.
    pub cx: f32,
    /// Principal point row, pixels.
    pub cy: f32,
    /// Baseline (distance between the optical centres), metres.
    pub baseline: f32,
    /// Image height, rows (reported in `Hello`; the core itself takes any
    /// number of rows up to [`MAX_ROWS`](crate::MAX_ROWS)).
    pub height: u16,
    /// Height of the optical centres above the floor, metres (reported in
    /// `Hello`).
    pub mount_height: f32,
    /// Per-edge-point variance of the horizontal position, px²: the
    /// quantization error of the sub-pixel detector (model.md §2.4).
    ///
    /// Default [`SIGMA_E2`](crate::edge::SIGMA_E2), measured by the test
    /// `edge::tests::sigma_e2_measured_on_synthetic_edges`. A segment uses
    /// `max(sigma_e2, s²)` per edge, where `s²` is the variance of its own
    /// fit residuals (see [`Segment::var_edge`](crate::segment::Segment::var_edge)).
    pub sigma_e2: f32,
}

impl Rig {
    /// The default rig (model.md §1).
    pub const DEFAULT: Rig = Rig {
        f: 320.0,
        cx: 159.5,
        cy: 119.5,
        baseline: 0.15,
        height: 240,
        mount_height: 0.5,
        sigma_e2: crate::edge::SIGMA_E2,
    };
}

impl Default for Rig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Thresholds of segment extraction (model.md §2) and stereo matching (model.md §3).
/// All of them are on the wire (protocol version 4's `Configure`: the contract's in
/// `glance_protocol::Thresholds`, the others in
/// `glance_protocol::MatchingSettings`; see [`crate::wire`]).
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Thresholds {
    /// Gradient threshold `T_g` on `|g(u)| = |I(u+1) − I(u−1)|`, grey levels
    /// (default 16; values below 1 act as 1).
    pub t_g: u8,
    /// Largest gap `G`, rows, a chain may bridge (default 2).
    pub gap: u8,
    /// Smallest number of edge points `N_min` of a segment (default 10).
    pub n_min: u16,
    /// Largest slope `|c|` of an accepted segment, px per row (default 0.08).
    pub c_max: f32,
    /// Largest RMS fit residual of an accepted segment, px (default 0.5).
    pub r_max: f32,
    /// Smallest disparity `d_min`, px (default 4; sets the largest range,
    /// `f b / d_min` = 12 m for the default rig).
    pub d_min: f32,
    /// Largest disparity `d_max`, px (default 96; sets the smallest range,
    /// 0.5 m for the default rig).
    pub d_max: f32,
    /// Smallest vertical overlap ratio `ρ_min` (overlap rows / rows of the
    /// longer segment) of a candidate match (default 0.5).
    pub rho_min: f32,
    /// Largest slope difference `Δc_max = |c_l − c_r|` of a candidate match,
    /// px per row (default 0.1).
    pub dc_max: f32,
    /// Scale `σ_c` of the direction similarity `exp(−Δc²/2σ_c²)`, px per row
    /// (default 0.03).
    pub sigma_c: f32,
    /// Scale `σ_k` of the contrast similarity `exp(−ln(k_l/k_r)²/2σ_k²)`
    /// (default 0.25). It also gates: a candidate needs
    /// `|ln(k_l/k_r)| <= 3 σ_k` (a contrast ratio of at most 2.1 by default).
    pub sigma_k: f32,
    /// Hypotheses kept per mixture, `K` (default 4, at most
    /// [`MAX_HYPOTHESES`](crate::MAX_HYPOTHESES); 0 acts as 1).
    pub k: u8,
    /// Linking window, px: an edge point continues a chain whose last point
    /// is within `±link_tol` (default 1, model.md §2.2; clamped to `0..=8`).
    pub link_tol: f32,
    /// Overlap gate relative to the *shorter* segment: when `true`, a
    /// candidate needs `overlap / min(rows_l, rows_r) >= ρ_min` instead of
    /// model.md §3's `overlap / max(..)` (the score keeps the contract's ρ). A right
    /// edge broken into pieces then offers every piece as a candidate.
    /// Default `false`.
    pub rho_shorter: bool,
    /// Collinear pieces, px: a candidate whose disparity is within
    /// `merge_d` of an already kept hypothesis is taken as another piece of
    /// the same right edge and its score is added to that hypothesis (the
    /// geometry of the piece with the larger overlap is kept). Default 0
    /// (off).
    pub merge_d: f32,
    /// Gradient threshold of the *right* image, grey levels (0: `t_g`).
    /// Left segments are the observations; right segments are only
    /// candidates, so a lower right threshold keeps the twin of a left edge
    /// whose contrast falls just below `t_g` in the other view. Default 0.
    pub t_g_right: u8,
    /// `N_min` of the *right* image (0: `n_min`): a shorter right piece is
    /// still a candidate. Default 0.
    pub n_min_right: u16,
    /// Largest RMS residual of a *right* segment, px (0: `r_max`).
    /// Default 0.
    pub r_max_right: f32,
    /// Largest slope `|c|` of a *right* segment, px per row (0: `c_max`).
    /// Default 0.
    pub c_max_right: f32,
    /// Largest gap of a *right* chain, rows (0: `gap`). Default 0.
    pub gap_right: u8,
    /// Scale `σ_i` of the intensity similarity, grey levels (0: off, the
    /// default). With `e_j` the difference of the left
    /// and right segments' mean side intensities
    /// ([`Segment::sides`](crate::segment::Segment::sides)) on side `j`,
    /// the score gains `exp(−e_near²/2σ_i²)` for the side that agrees
    /// better: at an occlusion edge only the occluding surface's side is
    /// the same in both views.
    pub sigma_i: f32,
    /// Scale of the other side's intensity similarity, grey levels
    /// (`exp(−e_far²/2σ²)`; 0: off, the default).
    pub sigma_i_far: f32,
    /// Exponent `γ` of the uniqueness term (see
    /// [`match_segment_unique`](crate::matching::match_segment_unique));
    /// 0: off, the default.
    pub uniqueness: f32,
    /// Variance of the error common to all rows of a match, px² (0: off,
    /// the default). model.md §2.4's model takes the rows'
    /// edge errors as independent, so they average down with `1/n`; on
    /// real edges part of the error is the same in every row (blur,
    /// texture, aliasing, and the two sensors integrating different
    /// profiles of the same edge) and does not. Half of it is added to each
    /// column's variance, so `σ_d² = σ_l² + σ_r² + corr_var`. Calibrated
    /// from data (`glance eval stereo`, docs/evaluation.md).
    pub corr_var: f32,
    /// Strength `β` of the neighbourhood support (figural continuity) of
    /// [`Support`](crate::matching::Support); 0: off, the default. Each relaxation step multiplies a hypothesis' weight by
    /// `1 + β Σ_j max_h' w_j(h')` over the nearby left segments `j` with a
    /// hypothesis `h'` compatible with it (disparity-gradient limit
    /// `support_dg`), then renormalises the mixture.
    pub support: f32,
    /// Largest horizontal distance, px, between two left segments that
    /// support each other (measured at the middle of their shared rows;
    /// default 20).
    pub support_radius: f32,
    /// Largest vertical gap, rows, between two left segments that support
    /// each other (0: they must share a row; default 20).
    pub support_gap: u16,
    /// Disparity-gradient limit of the support: hypotheses `d`, `d'` of
    /// left segments `Δu` px apart are compatible when
    /// `|d − d'| <= support_dg · max(|Δu − (d − d')/2|, 1)`, the cyclopean
    /// separation (default 0.5, Pollard–Mayhew–Frisby's limit).
    pub support_dg: f32,
    /// Relaxation steps of the support (default 6; clamped to
    /// `0..=`[`MAX_SUPPORT_ITERATIONS`](crate::matching::MAX_SUPPORT_ITERATIONS)).
    pub support_iterations: u8,
    /// The "none of these" model ([`NoneModel`]): the weights of the
    /// logistic regression that gives each mixture's `p_none` (default
    /// [`NoneModel::OFF`]: 0 whenever there is a hypothesis). `--set`
    /// names `none_w0` … `none_w6`; on the wire, `Configure` fields 35–41
    /// (protocol version 4).
    pub none: NoneModel,
}

impl Thresholds {
    /// Defaults for the default rig.
    pub const DEFAULT: Thresholds = Thresholds {
        t_g: 16,
        gap: 2,
        n_min: 10,
        c_max: 0.08,
        r_max: 0.5,
        d_min: 4.0,
        d_max: 96.0,
        rho_min: 0.5,
        dc_max: 0.1,
        sigma_c: 0.03,
        sigma_k: 0.25,
        k: 4,
        link_tol: 1.0,
        rho_shorter: false,
        merge_d: 0.0,
        t_g_right: 0,
        n_min_right: 0,
        r_max_right: 0.0,
        c_max_right: 0.0,
        gap_right: 0,
        sigma_i: 0.0,
        sigma_i_far: 0.0,
        uniqueness: 0.0,
        corr_var: 0.0,
        support: 0.0,
        support_radius: 20.0,
        support_gap: 20,
        support_dg: 0.5,
        support_iterations: 6,
        none: NoneModel::OFF,
    };

    /// Preset for real cameras (textured, slightly blurred edges), the one
    /// `glance eval stereo` uses; [`DEFAULT`](Self::DEFAULT) otherwise.
    /// On real pairs a straight edge breaks into chains that differ
    /// between the views. Left segments (the observations) keep the
    /// default acceptance; the right image's are only candidates, so its
    /// acceptance is looser (`n_min_right` 5, `r_max_right` 1.5 px,
    /// `c_max_right` 0.3 px/row; the tuning protocol's choice,
    /// docs/evaluation.md), every right piece is offered (overlap
    /// gated against the shorter segment, `rho_shorter`), collinear pieces
    /// within 1 px of disparity are one hypothesis (`merge_d`), slopes
    /// may differ by 0.2 px/row (`dc_max`), and the weights lean less on
    /// direction and contrast (`σ_c` 0.1 px/row, `σ_k` 0.35: the slope of a
    /// short real segment is noisy, and contrast differs between views)
    /// and more on the intensities beside the edge (`sigma_i` 8,
    /// `sigma_i_far` 16 grey levels) and on uniqueness (`uniqueness` 1).
    /// Then the mixtures of a frame support one another (`support` 1:
    /// nearby left edges mostly lie on one surface; radius 20 px, gap 20
    /// rows, disparity-gradient limit 0.5, 6 relaxation steps, see
    /// [`Support`](crate::matching::Support)).
    /// The error model adds a correlated variance per match (`corr_var`
    /// 0.0834 px², calibrated on the Middlebury motorcycle pair; the
    /// evaluation recalibrates it every run). No per-pixel cost beyond the
    /// side intensities of each edge point. "None of these" is the
    /// protocol's in-sample fit at full size
    /// ([`NoneModel`]). Measured on the Middlebury
    /// scenes (docs/evaluation.md, same left segments) against the contract's
    /// defaults: recall books 48.4→71.3 %, motorcycle 50.7→85.0 %, teddy
    /// 39.6→84.6 %, tsukuba 69.3→96.0 %; top-1 error 63.4→31.3,
    /// 56.2→16.8, 63.7→18.7, 36.0→6.0 % (40.9, 24.8, 28.6, 8.0 % before
    /// the support). The synthetic tests use
    /// [`DEFAULT`](Self::DEFAULT) (model.md §2–§3 as written).
    pub const REAL_CAMERA: Thresholds = Thresholds {
        dc_max: 0.2,
        rho_shorter: true,
        merge_d: 1.0,
        n_min_right: 5,
        r_max_right: 1.5,
        c_max_right: 0.3,
        sigma_c: 0.1,
        sigma_k: 0.35,
        sigma_i: 8.0,
        sigma_i_far: 16.0,
        uniqueness: 1.0,
        corr_var: 0.0834,
        support: 1.0,
        none: NoneModel {
            w: [1.3875, 0.7267, -0.4543, -2.8642, -0.4670, -0.3145, 1.9667],
        },
        ..Thresholds::DEFAULT
    };

    /// [`REAL_CAMERA`](Self::REAL_CAMERA) for a board's segment tables
    /// (256 per camera on the QVGA boards) and resolution: the right
    /// image's acceptance (`n_min_right` 6, `r_max_right` 1.5 px,
    /// `c_max_right` 0.3 px/row), `corr_var` 0.0824 px² and the "none of
    /// these" model, all chosen by the tuning protocol on the developer
    /// scenes at board scale (`glance eval stereo --board --loo`,
    /// docs/evaluation.md); the full-size preset's acceptance (`n_min_right`
    /// 5) finds more right segments than even 256 entries hold on the
    /// textured frames.
    /// The neighbourhood support is off: at board scale it changes the top
    /// hypothesis of one segment in the four Middlebury scenes (`glance
    /// eval stereo --board --set support=1`, docs/evaluation.md) and would
    /// multiply the Cortex-M4's `finish` cost (docs/measurements.md). What
    /// the daemon sends a board by default.
    pub const REAL_CAMERA_BOARD: Thresholds = Thresholds {
        n_min_right: 6,
        r_max_right: 1.5,
        c_max_right: 0.3,
        corr_var: 0.0824,
        support: 0.0,
        none: NoneModel {
            w: [2.7714, -0.0949, -0.3868, 0.3551, -0.9924, -0.8078, -0.0156],
        },
        ..Thresholds::REAL_CAMERA
    };

    /// The thresholds the right image's extraction uses: `t_g_right`,
    /// `n_min_right`, `r_max_right`, `c_max_right` and `gap_right` in place
    /// of `t_g`, `n_min`, `r_max`, `c_max` and `gap` where they are
    /// positive.
    pub fn for_right(&self) -> Thresholds {
        let mut t = *self;
        if self.t_g_right > 0 {
            t.t_g = self.t_g_right;
        }
        if self.n_min_right > 0 {
            t.n_min = self.n_min_right;
        }
        if self.r_max_right > 0.0 {
            t.r_max = self.r_max_right;
        }
        if self.c_max_right > 0.0 {
            t.c_max = self.c_max_right;
        }
        if self.gap_right > 0 {
            t.gap = self.gap_right;
        }
        t
    }

    /// `K` clamped to `1..=MAX_HYPOTHESES`.
    pub fn k_clamped(&self) -> usize {
        (self.k as usize).clamp(1, crate::MAX_HYPOTHESES)
    }

    /// The field names [`set`](Self::set) accepts, in declaration order.
    pub const NAMES: [&'static str; 36] = [
        "t_g",
        "gap",
        "n_min",
        "c_max",
        "r_max",
        "d_min",
        "d_max",
        "rho_min",
        "dc_max",
        "sigma_c",
        "sigma_k",
        "k",
        "link_tol",
        "rho_shorter",
        "merge_d",
        "t_g_right",
        "n_min_right",
        "r_max_right",
        "c_max_right",
        "gap_right",
        "sigma_i",
        "sigma_i_far",
        "uniqueness",
        "corr_var",
        "support",
        "support_radius",
        "support_gap",
        "support_dg",
        "support_iterations",
        "none_w0",
        "none_w1",
        "none_w2",
        "none_w3",
        "none_w4",
        "none_w5",
        "none_w6",
    ];

    /// Set the field called `name` (as in the source; see
    /// [`NAMES`](Self::NAMES)) to `value`, in the field's units. Integer
    /// fields take whole numbers in their range (`rho_shorter`: 0 or 1);
    /// real fields take any finite value, rounded to `f32`. On error
    /// nothing changes.
    ///
    /// ```
    /// use glance_firmware::{SetError, Thresholds};
    /// let mut th = Thresholds::DEFAULT;
    /// th.set("t_g", 24.0)?;
    /// assert_eq!(th.t_g, 24);
    /// assert_eq!(th.set("t_g", 256.0), Err(SetError::NotWhole { max: 255 }));
    /// assert_eq!(th.set("tg", 1.0), Err(SetError::Unknown));
    /// # Ok::<(), SetError>(())
    /// ```
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), SetError> {
        if !value.is_finite() {
            return Err(SetError::NotANumber);
        }
        let int = |max: u16| -> Result<u16, SetError> {
            if libm::trunc(value) != value || !(0.0..=max as f64).contains(&value) {
                Err(SetError::NotWhole { max })
            } else {
                Ok(value as u16)
            }
        };
        let real = value as f32;
        match name {
            "t_g" => self.t_g = int(255)? as u8,
            "gap" => self.gap = int(255)? as u8,
            "n_min" => self.n_min = int(u16::MAX)?,
            "c_max" => self.c_max = real,
            "r_max" => self.r_max = real,
            "d_min" => self.d_min = real,
            "d_max" => self.d_max = real,
            "rho_min" => self.rho_min = real,
            "dc_max" => self.dc_max = real,
            "sigma_c" => self.sigma_c = real,
            "sigma_k" => self.sigma_k = real,
            "k" => self.k = int(255)? as u8,
            "link_tol" => self.link_tol = real,
            "rho_shorter" => self.rho_shorter = int(1)? == 1,
            "merge_d" => self.merge_d = real,
            "t_g_right" => self.t_g_right = int(255)? as u8,
            "n_min_right" => self.n_min_right = int(u16::MAX)?,
            "r_max_right" => self.r_max_right = real,
            "c_max_right" => self.c_max_right = real,
            "gap_right" => self.gap_right = int(255)? as u8,
            "sigma_i" => self.sigma_i = real,
            "sigma_i_far" => self.sigma_i_far = real,
            "uniqueness" => self.uniqueness = real,
            "corr_var" => self.corr_var = real,
            "support" => self.support = real,
            "support_radius" => self.support_radius = real,
            "support_gap" => self.support_gap = int(u16::MAX)?,
            "support_dg" => self.support_dg = real,
            "support_iterations" => self.support_iterations = int(255)? as u8,
            _ if name.starts_with("none_w") => {
                let i: usize = name["none_w".len()..]
                    .parse()
                    .map_err(|_| SetError::Unknown)?;
                *self.none.w.get_mut(i).ok_or(SetError::Unknown)? = real;
            }
            _ => return Err(SetError::Unknown),
        }
        Ok(())
    }

    /// Parse the setting `NAME=VALUE` (a command line's `--set`; spaces
    /// around either part are ignored) and check it as [`set`](Self::set)
    /// would, without setting anything: the name and the value.
    ///
    /// ```
    /// use glance_firmware::{SetError, Thresholds};
    /// assert_eq!(Thresholds::parse_setting("rho_min = 0.3"), Ok(("rho_min", 0.3)));
    /// assert_eq!(Thresholds::parse_setting("gap"), Err(SetError::NoValue));
    /// assert_eq!(Thresholds::parse_setting("gap=two"), Err(SetError::NotANumber));
    /// ```
    pub fn parse_setting(s: &str) -> Result<(&str, f64), SetError> {
        let (name, value) = s.split_once('=').ok_or(SetError::NoValue)?;
        let (name, value) = (name.trim(), value.trim());
        let value: f64 = value.parse().map_err(|_| SetError::NotANumber)?;
        let mut probe = Thresholds::DEFAULT;
        probe.set(name, value)?;
        Ok((name, value))
    }
}

/// Why [`Thresholds::set`] or [`Thresholds::parse_setting`] refused a
/// value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SetError {
    /// No field has that name.
    Unknown,
    /// A setting without `=` ([`Thresholds::parse_setting`]).
    NoValue,
    /// The value is NaN or infinite.
    NotANumber,
    /// An integer field got a value that is not a whole number in
    /// `0..=max`.
    NotWhole {
        /// The field's largest value.
        max: u16,
    },
}

impl core::fmt::Display for SetError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SetError::Unknown => write!(f, "unknown threshold"),
            SetError::NoValue => write!(f, "expected NAME=VALUE"),
            SetError::NotANumber => write!(f, "not a number"),
            SetError::NotWhole { max } => write!(f, "not a whole number in 0..={max}"),
        }
    }
}

impl Default for Thresholds {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Everything the stereo core needs to know: rig and thresholds. Capacities
/// (image width, chains, segments) are const generics of
/// [`StereoCore`](crate::StereoCore), not configuration.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Config {
    /// Camera model and quantization-error model.
    pub rig: Rig,
    /// Extraction and matching thresholds.
    pub thresholds: Thresholds,
}

impl Config {
    /// Defaults for the default rig (model.md §1).
    pub const DEFAULT: Config = Config {
        rig: Rig::DEFAULT,
        thresholds: Thresholds::DEFAULT,
    };

    /// The default rig with the real-camera thresholds
    /// ([`Thresholds::REAL_CAMERA`]).
    pub const REAL_CAMERA: Config = Config {
        rig: Rig::DEFAULT,
        thresholds: Thresholds::REAL_CAMERA,
    };

    /// The default rig with the real-camera thresholds for a board's small
    /// segment tables ([`Thresholds::REAL_CAMERA_BOARD`]).
    pub const REAL_CAMERA_BOARD: Config = Config {
        rig: Rig::DEFAULT,
        thresholds: Thresholds::REAL_CAMERA_BOARD,
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_sets_its_own_field() {
        for name in Thresholds::NAMES {
            let mut th = Thresholds::DEFAULT;
            // 1 differs from every default but `rho_shorter` (false) and
            // `link_tol` (1.0); 0 differs from those two.
            let v = if name == "link_tol" { 0.0 } else { 1.0 };
            assert_eq!(th.set(name, v), Ok(()), "{name}");
            assert_ne!(th, Thresholds::DEFAULT, "{name} changed nothing");
            // Setting the default's value back restores the default.
            let mut other = Thresholds::DEFAULT;
            for n in Thresholds::NAMES.iter().filter(|n| **n != name) {
                assert_eq!(th.set(n, 0.0).and(other.set(n, 0.0)), Ok(()));
            }
            assert_ne!(th, other, "{name} is not its own field");
        }
    }

    #[test]
    fn bad_values_are_refused_and_change_nothing() {
        let mut th = Thresholds::DEFAULT;
        assert_eq!(th.set("t_g", 1.5), Err(SetError::NotWhole { max: 255 }));
        assert_eq!(
            th.set("n_min", -1.0),
            Err(SetError::NotWhole { max: 65535 })
        );
        assert_eq!(
            th.set("rho_shorter", 2.0),
            Err(SetError::NotWhole { max: 1 })
        );
        assert_eq!(th.set("c_max", f64::NAN), Err(SetError::NotANumber));
        assert_eq!(th.set("r_max", f64::INFINITY), Err(SetError::NotANumber));
        assert_eq!(th.set("T_g", 20.0), Err(SetError::Unknown));
        assert_eq!(th, Thresholds::DEFAULT);
        assert_eq!(th.set("c_max", 0.25), Ok(()));
        assert_eq!(th.c_max, 0.25);
    }
}

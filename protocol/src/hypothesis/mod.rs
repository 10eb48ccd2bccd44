//! The compact stereo hypothesis: a weight, a mean `(X, Z)` and a 2×2
//! covariance in the camera frame (model.md §1, §3), in about 12 bytes.
//!
//! This module owns the quantisation; [`WireHypothesis::encode`] (or
//! [`WireHypothesis::encode_unweighted`] then
//! [`WireHypothesis::with_weight`], the same codes) and
//! [`WireHypothesis::decode`] are the only ways in and out. The encoder
//! evaluates its `libm` formulas mostly without `libm` (the σ code from a
//! threshold table, `sqrt` and `round` from [`crate::fmath`]), always to
//! the same codes; the tests compare it with the plain `libm` encoder.
//!
//! # Encoding
//!
//! The covariance is sent as `σ_X`, `σ_Z` and the correlation `ρ`, so the
//! decoded matrix `[[σ_X², ρσ_Xσ_Z], [ρσ_Xσ_Z, σ_Z²]]` is symmetric
//! positive-definite by construction (`σ > 0`, `|ρ| < 1`, checked on every
//! wire value, also in `f32` arithmetic).
//!
//! | field    | wire type (postcard)  | quantity and scale                                | range                         | precision                        |
//! |----------|-----------------------|---------------------------------------------------|-------------------------------|----------------------------------|
//! | weight   | 2 raw bytes, LE `u16` | `w = q / 65535`                                   | `[0, 1]`                      | ±7.7·10⁻⁶ absolute               |
//! | X        | varint `i32`          | millimetres                                       | ±2147 km                      | ±0.5 mm                          |
//! | Z        | varint `u32`          | millimetres (`Z ≥ 0`: in front of the rig)        | 0 – 4295 km                   | ±0.5 mm                          |
//! | σ_X, σ_Z | varint `u16`          | `σ = 2^(q/256 − 24)` m                            | 2⁻²⁴ m (60 nm) – 2²⁰ m        | ±0.136 % relative (step 0.27 %)  |
//! | ρ        | varint `i16`          | `ρ = tanh(q / 512)`, `|q| ≤ 3072`                 | `|ρ| ≤ tanh 6 = 0.99998771`   | `1−ρ²` ±0.1 % relative           |
//!
//! Notes on the choices:
//! - Log-quantised σ gives the same *relative* precision from a tenth of a
//!   millimetre to metres; σ below 2⁻²⁴ m is raised to 2⁻²⁴ m.
//! - Stereo covariances are long thin ellipses along the viewing ray
//!   (`ρ = s / √(d² + s²)` for equal edge variances, `|ρ|` ≈ 0.9998 at the
//!   edge of the default rig's field of view at 12 m). Quantising
//!   `atanh ρ` instead of `ρ` keeps the minor axis
//!   (`∝ √(1−ρ²)`) within 0.05 % however thin the ellipse; `|ρ|` above
//!   `tanh 6` is clamped, which only widens the minor axis (conservative).
//! - Varints: on the default rig (`|X| < 8.19 m`, `Z < 16.38 m`,
//!   σ codes below 16384) every field takes at most 2 bytes, so a
//!   hypothesis is at most 12 bytes (11 when `|X| < 64 mm` or
//!   `|ρ| < 0.124`); the test `tests::default_rig_average_size` measures
//!   the average on realistic mixtures (about 12 bytes, docs/measurements.md).
//!
//! # Example
//! ```
//! use glance_protocol::WireHypothesis;
//! let h = WireHypothesis::encode(0.75, [0.42, 3.0], [[4e-4, 1e-4], [1e-4, 2.5e-3]]).unwrap();
//! let (w, mu, cov) = h.decode();
//! assert!((w - 0.75).abs() < 1e-4);
//! assert!((mu[0] - 0.42).abs() < 5e-4 && (mu[1] - 3.0).abs() < 5e-4);
//! assert!((cov[0][0].sqrt() / 0.02 - 1.0).abs() < 0.01);
//! assert_eq!(cov[0][1], cov[1][0]);
//! // 11 bytes: the small correlation code takes one varint byte.
//! assert_eq!(postcard::to_slice(&h, &mut [0u8; 16]).unwrap().len(), 11);
//! ```

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::fmath;

/// Steps per octave of the σ code.
pub const SIGMA_STEPS_PER_OCTAVE: u16 = 256;
/// σ of code 0 is `2^-SIGMA_MIN_EXP2` metres.
pub const SIGMA_MIN_EXP2: u16 = 24;
/// Largest valid σ code (σ = 2²⁰ m).
pub const SIGMA_CODE_MAX: u16 = (SIGMA_MIN_EXP2 + 20) * SIGMA_STEPS_PER_OCTAVE;
/// Steps per unit of `atanh ρ` in the ρ code.
pub const RHO_STEPS: i16 = 512;
/// Largest valid `|ρ code|` (`atanh ρ = 6`).
pub const RHO_CODE_MAX: i16 = 6 * RHO_STEPS;

/// `tanh 6` (`libm::tanhf(6.0)`, tested): the largest `|ρ|` the code
/// distinguishes.
const RHO_LIM: f32 = f32::from_bits(0x3F7F_FF32);

/// Tolerance on inputs that are slightly out of range from `f32`
/// rounding: a weight in `[-1e-3, 1 + 1e-3]` is clamped to `[0, 1]`, a
/// correlation `|ρ| ≤ 1 + 1e-3` is clamped to the largest code.
pub const ROUNDING_TOLERANCE: f32 = 1e-3;

/// Why a hypothesis could not be encoded.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum EncodeError {
    /// A weight, mean or covariance entry is NaN or infinite.
    NonFinite,
    /// The weight is outside `[0, 1]` (beyond rounding tolerance).
    BadWeight,
    /// The mean is outside the representable range (`Z < 0`, or beyond
    /// ±2147 km).
    MeanOutOfRange,
    /// The covariance is not symmetric positive-definite (a variance
    /// `≤ 0` or `|ρ| > 1`), or a σ exceeds 2²⁰ m.
    NotPositiveDefinite,
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EncodeError::NonFinite => "hypothesis has a non-finite value",
            EncodeError::BadWeight => "hypothesis weight is outside [0, 1]",
            EncodeError::MeanOutOfRange => "hypothesis mean is out of range (Z < 0 or too far)",
            EncodeError::NotPositiveDefinite => {
                "hypothesis covariance is not positive-definite or too large"
            }
        })
    }
}

#[cfg(feature = "std")]
impl std::error::Error for EncodeError {}

/// One stereo hypothesis in wire form (see the module docs for the
/// quantisation). Construct with [`WireHypothesis::encode`]; every value
/// that deserialises is valid and decodes to an SPD covariance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "Raw", try_from = "Raw")]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WireHypothesis {
    weight: u16,
    x_mm: i32,
    z_mm: u32,
    sigma_x: u16,
    sigma_z: u16,
    rho: i16,
}

/// The serde shape: the weight as two raw bytes (a varint would take 3
/// bytes for weights above 0.25), the rest as postcard varints.
#[derive(Clone, Copy, Serialize, Deserialize)]
struct Raw([u8; 2], i32, u32, u16, u16, i16);

impl From<WireHypothesis> for Raw {
    fn from(h: WireHypothesis) -> Self {
        Raw(
            h.weight.to_le_bytes(),
            h.x_mm,
            h.z_mm,
            h.sigma_x,
            h.sigma_z,
            h.rho,
        )
    }
}

/// A wire hypothesis with a code outside its valid range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InvalidCode;

impl fmt::Display for InvalidCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("hypothesis code out of range")
    }
}

impl TryFrom<Raw> for WireHypothesis {
    type Error = InvalidCode;
    fn try_from(r: Raw) -> Result<Self, InvalidCode> {
        if r.3 > SIGMA_CODE_MAX || r.4 > SIGMA_CODE_MAX || r.5.unsigned_abs() > RHO_CODE_MAX as u16
        {
            return Err(InvalidCode);
        }
        Ok(WireHypothesis {
            weight: u16::from_le_bytes(r.0),
            x_mm: r.1,
            z_mm: r.2,
            sigma_x: r.3,
            sigma_z: r.4,
            rho: r.5,
        })
    }
}

/// The σ code of `sigma` (`> 0`, finite): `round((log2 σ + 24) · 256)`,
/// 0 below the range, an error above it — evaluated as `libm` evaluates
/// it ([`sigma_code_libm`]), but mostly from a table: within an octave
/// `[2^E, 2^(E+1))` the code is `256 (E + 24)` plus the number of the
/// octave's 256 thresholds at or below σ's mantissa. The thresholds lie
/// where `log2` of the mantissa crosses `(j − ½)/256`; the `libm`
/// evaluation (`log2f`, the `+ 24` in `f32`, `roundf`) moves each by less
/// than [`SIGMA_MARGIN`] mantissa steps, so a mantissa that far from every
/// ideal threshold has the table's code, and a nearer one (about 0.4 % of
/// them) is evaluated with `libm`. The test `sigma_code_is_libm_s` checks
/// every `f32` of the encoder's range.
fn sigma_code(sigma: f32) -> Result<u16, EncodeError> {
    let bits = sigma.to_bits();
    if bits >= 0x7F80_0000 {
        // Infinite, NaN or negative (not given by the encoder).
        return sigma_code_libm(sigma);
    }
    let e = (bits >> 23) as i32 - 127;
    if e < -25 {
        // σ < 2^-25 m (and zero or subnormal): below code 0.
        return Ok(0);
    }
    if e > 20 {
        // σ >= 2^21 m: beyond the largest code, 2^20 m.
        return Err(EncodeError::NotPositiveDefinite);
    }
    let m = bits & 0x7F_FFFF;
    let below = sigma_steps(m.saturating_sub(SIGMA_MARGIN));
    let above = sigma_steps((m + SIGMA_MARGIN).min(0x7F_FFFF));
    if below != above {
        return sigma_code_libm(sigma);
    }
    let q = 256 * (e + SIGMA_MIN_EXP2 as i32) + below as i32;
    if q > SIGMA_CODE_MAX as i32 {
        return Err(EncodeError::NotPositiveDefinite);
    }
    Ok(q.max(0) as u16)
}

/// [`sigma_code`] in `libm`, as the protocol defines it.
fn sigma_code_libm(sigma: f32) -> Result<u16, EncodeError> {
    let q =
        libm::roundf((libm::log2f(sigma) + SIGMA_MIN_EXP2 as f32) * SIGMA_STEPS_PER_OCTAVE as f32);
    if q > SIGMA_CODE_MAX as f32 {
        return Err(EncodeError::NotPositiveDefinite);
    }
    Ok(if q < 0.0 { 0 } else { q as u16 })
}

/// Mantissa steps (of 2^23 per octave) around an ideal σ threshold
/// within which [`sigma_code`] asks `libm` (the largest shift measured,
/// over every octave, is printed by `sigma_thresholds_are_near_ideal`).
const SIGMA_MARGIN: u32 = 64;

/// The ideal σ thresholds of an octave, in mantissa steps:
/// `2^23 (2^((j − ½)/256) − 1)` for `j = 1..=256`.
const SIGMA_THRESHOLDS: [u32; 256] = sigma_thresholds();

const fn sigma_thresholds() -> [u32; 256] {
    // 2^(1/512); the product of up to 511 factors is within 1e-13 of
    // 2^(k/512), far below a mantissa step (1.2e-7).
    const R: f64 = 1.001_354_719_892_108_2;
    let mut t = [0u32; 256];
    let mut x = R;
    let mut j = 0;
    while j < 256 {
        t[j] = ((x - 1.0) * 8_388_608.0 + 0.5) as u32;
        x *= R * R;
        j += 1;
    }
    t
}

/// Mantissa buckets of 2^14 steps (each holds at most one threshold: they
/// are at least 22 775 apart): `count << 23 | at`, so that the thresholds
/// at or below a mantissa `m` of the bucket number
/// `count + (m >= at)` ([`sigma_steps`]).
const SIGMA_BUCKETS: [u32; 512] = sigma_buckets();

const fn sigma_buckets() -> [u32; 512] {
    let t = SIGMA_THRESHOLDS;
    let mut out = [0u32; 512];
    let mut b = 0;
    let mut j = 0; // thresholds below the bucket
    while b < 512 {
        let start = (b as u32) << 14;
        while j < 256 && t[j] < start {
            j += 1;
        }
        out[b] = if j < 256 && t[j] < start + (1 << 14) {
            (j as u32) << 23 | t[j]
        } else {
            // No threshold here: `m >= start` always, so count one less.
            // (Bucket 0 holds the first threshold, so j >= 1.)
            assert!(j >= 1);
            ((j - 1) as u32) << 23 | start
        };
        b += 1;
    }
    out
}

/// Ideal thresholds at or below mantissa `m` (`< 2^23`).
#[inline(always)]
fn sigma_steps(m: u32) -> u32 {
    let e = SIGMA_BUCKETS[(m >> 14) as usize & 511];
    (e >> 23) + (m >= (e & 0x7F_FFFF)) as u32
}

fn sigma_value(code: u16) -> f32 {
    let code = code.min(SIGMA_CODE_MAX);
    libm::exp2f(code as f32 / SIGMA_STEPS_PER_OCTAVE as f32 - SIGMA_MIN_EXP2 as f32)
}

/// The weight code of a finite `weight`.
fn weight_code(weight: f32) -> Result<u16, EncodeError> {
    if !(-ROUNDING_TOLERANCE..=1.0 + ROUNDING_TOLERANCE).contains(&weight) {
        return Err(EncodeError::BadWeight);
    }
    Ok(fmath::roundf(weight.clamp(0.0, 1.0) * 65535.0) as u16)
}

fn mm(x: f32) -> f32 {
    fmath::roundf(x * 1000.0)
}

impl WireHypothesis {
    /// Quantise a hypothesis: `weight` in `[0, 1]`, `mean = [X, Z]` in
    /// metres (camera frame, `Z ≥ 0`), `cov` the 2×2 covariance of
    /// `(X, Z)` in m² (symmetric positive-definite; the off-diagonal used
    /// is the mean of `cov[0][1]` and `cov[1][0]`).
    pub fn encode(weight: f32, mean: [f32; 2], cov: [[f32; 2]; 2]) -> Result<Self, EncodeError> {
        let finite = weight.is_finite()
            && mean.iter().all(|v| v.is_finite())
            && cov.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(EncodeError::NonFinite);
        }
        let weight = weight_code(weight)?;
        let h = Self::encode_unweighted(mean, cov)?;
        Ok(WireHypothesis { weight, ..h })
    }

    /// [`encode`](Self::encode) of the mean and covariance alone, weight 0:
    /// `encode(w, mean, cov)` is `encode_unweighted(mean, cov)` then
    /// [`with_weight(w)`](Self::with_weight) (the same value; when both
    /// fail, possibly another error), so a hypothesis whose weight changes
    /// is quantised once.
    pub fn encode_unweighted(mean: [f32; 2], cov: [[f32; 2]; 2]) -> Result<Self, EncodeError> {
        Self::encode_unweighted_with(mean, cov, libm::sqrtf)
    }

    /// [`encode_unweighted`](Self::encode_unweighted) with the caller's
    /// square root, which must be correctly rounded (IEEE 754, as
    /// `libm::sqrtf`) so that the code does not depend on which one ran:
    /// the firmware passes the Cortex-M4F's `VSQRT.F32`.
    #[inline]
    pub fn encode_unweighted_with(
        mean: [f32; 2],
        cov: [[f32; 2]; 2],
        sqrt: impl Fn(f32) -> f32,
    ) -> Result<Self, EncodeError> {
        let finite =
            mean.iter().all(|v| v.is_finite()) && cov.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(EncodeError::NonFinite);
        }
        let (x, z) = (mm(mean[0]), mm(mean[1]));
        // i32::MAX as f32 rounds up to 2^31, hence the strict bound.
        let x_ok = (i32::MIN as f32..i32::MAX as f32).contains(&x);
        let z_ok = (0.0..u32::MAX as f32).contains(&z);
        if !(x_ok && z_ok) {
            return Err(EncodeError::MeanOutOfRange);
        }

        let (vx, vz) = (cov[0][0], cov[1][1]);
        if vx <= 0.0 || vz <= 0.0 {
            return Err(EncodeError::NotPositiveDefinite);
        }
        let (sx, sz) = (sqrt(vx), sqrt(vz));
        let sigma_x = sigma_code(sx)?;
        let sigma_z = sigma_code(sz)?;
        // Correlation in f64-free form: the product can overflow f32 only
        // for σ beyond 2^64, excluded above.
        let cxz = 0.5 * cov[0][1] + 0.5 * cov[1][0];
        let rho = cxz / (sx * sz);
        if !rho.is_finite() || rho.abs() > 1.0 + ROUNDING_TOLERANCE {
            return Err(EncodeError::NotPositiveDefinite);
        }
        let max_t = RHO_CODE_MAX as f32 / RHO_STEPS as f32;
        let rho_lim = RHO_LIM;
        let t = libm::atanhf(rho.clamp(-rho_lim, rho_lim)).clamp(-max_t, max_t);
        let rho = (fmath::roundf(t * RHO_STEPS as f32) as i16).clamp(-RHO_CODE_MAX, RHO_CODE_MAX);

        Ok(WireHypothesis {
            weight: 0,
            x_mm: x as i32,
            z_mm: z as u32,
            sigma_x,
            sigma_z,
            rho,
        })
    }

    /// Whether [`with_weight(weight)`](Self::with_weight) succeeds (the
    /// check alone, without quantising the weight).
    #[inline]
    pub fn accepts_weight(weight: f32) -> bool {
        weight.is_finite() && (-ROUNDING_TOLERANCE..=1.0 + ROUNDING_TOLERANCE).contains(&weight)
    }

    /// This hypothesis with weight `weight` in `[0, 1]` (finite, within
    /// [`ROUNDING_TOLERANCE`]; see [`encode_unweighted`](Self::encode_unweighted)).
    pub fn with_weight(self, weight: f32) -> Result<Self, EncodeError> {
        if !weight.is_finite() {
            return Err(EncodeError::NonFinite);
        }
        Ok(WireHypothesis {
            weight: weight_code(weight)?,
            ..self
        })
    }

    /// From raw codes (tests only); `None` for codes out of range.
    #[cfg(test)]
    pub(crate) fn from_codes(
        weight: u16,
        x_mm: i32,
        z_mm: u32,
        sigma_x: u16,
        sigma_z: u16,
        rho: i16,
    ) -> Option<Self> {
        WireHypothesis::try_from(Raw(weight.to_le_bytes(), x_mm, z_mm, sigma_x, sigma_z, rho)).ok()
    }

    /// The codes in wire order: weight, `X` and `Z` (mm), `σ_X`, `σ_Z`, `ρ`.
    pub(crate) fn codes(&self) -> (u16, i32, u32, u16, u16, i16) {
        (
            self.weight,
            self.x_mm,
            self.z_mm,
            self.sigma_x,
            self.sigma_z,
            self.rho,
        )
    }

    /// The weight in `[0, 1]`.
    pub fn weight(&self) -> f32 {
        self.weight as f32 / 65535.0
    }

    /// The mean `[X, Z]`, metres, camera frame.
    pub fn mean(&self) -> [f32; 2] {
        [self.x_mm as f32 / 1000.0, self.z_mm as f32 / 1000.0]
    }

    /// `(σ_X, σ_Z, ρ)`: standard deviations (m) and correlation (`|ρ| < 1`).
    pub fn sigmas(&self) -> (f32, f32, f32) {
        let rho = self.rho.clamp(-RHO_CODE_MAX, RHO_CODE_MAX);
        (
            sigma_value(self.sigma_x),
            sigma_value(self.sigma_z),
            libm::tanhf(rho as f32 / RHO_STEPS as f32),
        )
    }

    /// `(weight, [X, Z] in m, covariance in m²)`; the covariance is
    /// symmetric positive-definite.
    pub fn decode(&self) -> (f32, [f32; 2], [[f32; 2]; 2]) {
        let (sx, sz, rho) = self.sigmas();
        let c = rho * sx * sz;
        (self.weight(), self.mean(), [[sx * sx, c], [c, sz * sz]])
    }
}

#[cfg(test)]
mod tests;

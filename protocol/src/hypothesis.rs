//! The compact stereo hypothesis: a weight, a mean `(X, Z)` and a 2×2
//! covariance in the camera frame (SPEC §1, §3), in about 12 bytes.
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
//!   the average on realistic mixtures (11.96 bytes).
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
        let (sx, sz) = (fmath::sqrtf(vx), fmath::sqrtf(vz));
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
mod tests {
    use super::*;
    extern crate std;
    use std::vec::Vec;

    /// The encoder as first written, all in `libm` (the reference every
    /// faster path must equal bit for bit).
    pub(crate) fn reference_encode(
        weight: f32,
        mean: [f32; 2],
        cov: [[f32; 2]; 2],
    ) -> Result<WireHypothesis, EncodeError> {
        fn sigma_code(sigma: f32) -> Result<u16, EncodeError> {
            let q = libm::roundf(
                (libm::log2f(sigma) + SIGMA_MIN_EXP2 as f32) * SIGMA_STEPS_PER_OCTAVE as f32,
            );
            if q > SIGMA_CODE_MAX as f32 {
                return Err(EncodeError::NotPositiveDefinite);
            }
            Ok(if q < 0.0 { 0 } else { q as u16 })
        }
        let mm = |x: f32| libm::roundf(x * 1000.0);
        let finite = weight.is_finite()
            && mean.iter().all(|v| v.is_finite())
            && cov.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(EncodeError::NonFinite);
        }
        if !(-ROUNDING_TOLERANCE..=1.0 + ROUNDING_TOLERANCE).contains(&weight) {
            return Err(EncodeError::BadWeight);
        }
        let weight = libm::roundf(weight.clamp(0.0, 1.0) * 65535.0) as u16;
        let (x, z) = (mm(mean[0]), mm(mean[1]));
        let x_ok = (i32::MIN as f32..i32::MAX as f32).contains(&x);
        let z_ok = (0.0..u32::MAX as f32).contains(&z);
        if !(x_ok && z_ok) {
            return Err(EncodeError::MeanOutOfRange);
        }
        let (vx, vz) = (cov[0][0], cov[1][1]);
        if vx <= 0.0 || vz <= 0.0 {
            return Err(EncodeError::NotPositiveDefinite);
        }
        let (sx, sz) = (libm::sqrtf(vx), libm::sqrtf(vz));
        let sigma_x = sigma_code(sx)?;
        let sigma_z = sigma_code(sz)?;
        let cxz = 0.5 * cov[0][1] + 0.5 * cov[1][0];
        let rho = cxz / (sx * sz);
        if !rho.is_finite() || rho.abs() > 1.0 + ROUNDING_TOLERANCE {
            return Err(EncodeError::NotPositiveDefinite);
        }
        let max_t = RHO_CODE_MAX as f32 / RHO_STEPS as f32;
        let rho_lim = libm::tanhf(max_t);
        let t = libm::atanhf(rho.clamp(-rho_lim, rho_lim)).clamp(-max_t, max_t);
        let rho = (libm::roundf(t * RHO_STEPS as f32) as i16).clamp(-RHO_CODE_MAX, RHO_CODE_MAX);
        Ok(WireHypothesis {
            weight,
            x_mm: x as i32,
            z_mm: z as u32,
            sigma_x,
            sigma_z,
            rho,
        })
    }

    /// `accepts_weight` is `with_weight(..).is_ok()`: every 4099th `f32`
    /// and the edges of the tolerance.
    #[test]
    fn accepts_weight_is_with_weight_ok() {
        let h = WireHypothesis::encode_unweighted([0.1, 2.0], [[1e-4, 0.0], [0.0, 1e-3]]).unwrap();
        let edges = [
            -ROUNDING_TOLERANCE,
            1.0 + ROUNDING_TOLERANCE,
            f32::NAN,
            f32::INFINITY,
            -0.0,
        ];
        let edges = edges.iter().flat_map(|&x| {
            [
                x,
                f32::from_bits(x.to_bits() + 1),
                f32::from_bits(x.to_bits().wrapping_sub(1)),
            ]
        });
        for w in (0..=u32::MAX)
            .step_by(4099)
            .map(f32::from_bits)
            .chain(edges)
        {
            assert_eq!(
                WireHypothesis::accepts_weight(w),
                h.with_weight(w).is_ok(),
                "{w:e}"
            );
        }
    }

    /// Random hypotheses over every path of the encoder (finite and not,
    /// every range and error) give the reference's codes or error, and
    /// `encode_unweighted` + `with_weight` give the same.
    #[test]
    fn encode_is_the_reference() {
        let mut rng = Rng(0x005E_ED0F_C0DE);
        let special = |rng: &mut Rng| -> f32 {
            match rng.next_u64() % 16 {
                0 => f32::NAN,
                1 => f32::INFINITY,
                2 => -f32::INFINITY,
                3 => 0.0,
                4 => -0.0,
                5 => f32::from_bits(rng.next_u64() as u32),
                6 => f32::MIN_POSITIVE * rng.uniform(0.0, 4.0) as f32,
                _ => {
                    let e = rng.uniform(-60.0, 40.0);
                    let sign = if rng.next_u64() & 1 == 0 { 1.0 } else { -1.0 };
                    (sign * 2f64.powf(e)) as f32
                }
            }
        };
        let mut ok = 0;
        for i in 0..400_000 {
            let (w, mean, cov) = if i % 2 == 0 {
                // Realistic: SPD covariances of the default rig's range.
                let x = rng.uniform(-8.0, 8.0);
                let z = rng.uniform(0.3, 16.0);
                let c = spec_cov(x, z, rng.uniform(3.0, 200.0), rng.uniform(-50.0, 50.0));
                let scale = 2f64.powf(rng.uniform(-30.0, 30.0));
                let c = to_f32([
                    [c[0][0] * scale, c[0][1] * scale],
                    [c[1][0] * scale, c[1][1] * scale],
                ]);
                (rng.uniform(-0.01, 1.01) as f32, [x as f32, z as f32], c)
            } else {
                let w = if rng.next_u64() % 4 == 0 {
                    special(&mut rng)
                } else {
                    rng.uniform(-0.002, 1.002) as f32
                };
                let mean = [special(&mut rng), special(&mut rng).abs()];
                let v = [special(&mut rng).abs(), special(&mut rng).abs()];
                let r = rng.uniform(-1.01, 1.01);
                let c = r as f32 * libm::sqrtf(v[0]) * libm::sqrtf(v[1]);
                (w, mean, [[v[0], c], [c, v[1]]])
            };
            let expect = reference_encode(w, mean, cov);
            assert_eq!(
                WireHypothesis::encode(w, mean, cov),
                expect,
                "{w:e} {mean:?} {cov:?}"
            );
            if let Ok(h) = expect {
                ok += 1;
                let split =
                    WireHypothesis::encode_unweighted(mean, cov).and_then(|u| u.with_weight(w));
                assert_eq!(split, Ok(h));
            } else {
                let split =
                    WireHypothesis::encode_unweighted(mean, cov).and_then(|u| u.with_weight(w));
                assert!(split.is_err());
            }
        }
        assert!(ok > 150_000, "{ok} encodable");
    }

    /// The σ code as a number: an error (beyond the range) counts as
    /// `SIGMA_CODE_MAX + 1`.
    fn sigma_number(c: Result<u16, EncodeError>) -> i32 {
        c.map_or(SIGMA_CODE_MAX as i32 + 1, i32::from)
    }

    /// Every threshold of every octave of the code's range moves less
    /// than `SIGMA_MARGIN` from its ideal place in `libm`'s evaluation,
    /// and the code is monotone around it: so a mantissa at least
    /// `SIGMA_MARGIN` from every ideal threshold has the table's code.
    #[test]
    fn sigma_thresholds_are_near_ideal() {
        let mut worst = 0i64;
        for e in -24i32..=20 {
            for (j, &t) in SIGMA_THRESHOLDS.iter().enumerate() {
                let code = 256 * (e + 24) + j as i32 + 1;
                if code > SIGMA_CODE_MAX as i32 + 1 {
                    continue;
                }
                let window = 4 * SIGMA_MARGIN as i64;
                let lo = (t as i64 - window).max(0);
                let hi = (t as i64 + window).min(0x7F_FFFF);
                let at = |m: i64| {
                    let s = f32::from_bits(((e + 127) as u32) << 23 | m as u32);
                    sigma_number(sigma_code_libm(s))
                };
                assert!(at(lo) < code && at(hi) >= code, "octave {e} step {j}");
                let mut crossed = None;
                let mut last = at(lo);
                for m in lo + 1..=hi {
                    let c = at(m);
                    assert!(c >= last, "not monotone at octave {e} mantissa {m}");
                    if c >= code && last < code {
                        crossed = Some(m);
                    }
                    last = c;
                }
                let shift = (crossed.unwrap_or(lo) - t as i64).abs();
                worst = worst.max(shift);
            }
        }
        std::println!("largest threshold shift: {worst} mantissa steps");
        assert!(worst < SIGMA_MARGIN as i64, "{worst}");
    }

    /// `sigma_code` is `sigma_code_libm` on every `step`-th positive `f32`
    /// of the octaves `2^-27 ..= 2^22` (every one with `step = 1`), and on
    /// every 4099th elsewhere (zero, subnormals, infinity, NaN, negatives).
    fn check_sigma_code(step: u32) {
        let first = 0x3200_0000u32; // 2^-27
        let last = 0x4B00_0000u32; // 2^23
        for b in (first..last).step_by(step as usize) {
            let s = f32::from_bits(b);
            assert_eq!(sigma_code(s), sigma_code_libm(s), "{s:e} ({b:#010x})");
        }
        for b in (0..=u32::MAX)
            .step_by(4099)
            .chain([0, 0x7F80_0000, 0x7FC0_0000, 0x8000_0000])
        {
            let s = f32::from_bits(b);
            assert_eq!(sigma_code(s), sigma_code_libm(s), "{s:e} ({b:#010x})");
        }
    }

    #[test]
    fn sigma_code_is_libm_s() {
        check_sigma_code(13);
    }

    #[test]
    #[cfg_attr(
        debug_assertions,
        ignore = "every f32 of the range: seconds in --release (as `cargo xtask test` runs it), minutes in a debug build"
    )]
    fn sigma_code_is_libm_s_everywhere() {
        check_sigma_code(1);
    }

    #[test]
    fn rho_lim_is_libm_tanh_6() {
        let max_t = RHO_CODE_MAX as f32 / RHO_STEPS as f32;
        assert_eq!(RHO_LIM.to_bits(), libm::tanhf(max_t).to_bits());
    }

    /// splitmix64, deterministic.
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
        }
    }

    /// SPEC §3 covariance of the point `(X, Z)` on the default rig, with
    /// each column's variance from a fit over `n` rows evaluated at the
    /// fit's centre plus an offset `dv` (SPEC §2.4), in f64.
    fn spec_cov(x: f64, z: f64, n: f64, dv: f64) -> [[f64; 2]; 2] {
        let (f, cx, b) = (320.0, 159.5, 0.15);
        let sigma_e2 = 1.0 / 12.0;
        let ul = cx + f * (x + b / 2.0) / z;
        let ur = cx + f * (x - b / 2.0) / z;
        let d = ul - ur;
        let s = ul + ur - 2.0 * cx;
        // S_vv for n consecutive rows: n(n²-1)/12.
        let svv = n * (n * n - 1.0) / 12.0;
        let var = sigma_e2 * (1.0 / n + dv * dv / svv);
        let j = [
            [b * (d - s) / (2.0 * d * d), b * (d + s) / (2.0 * d * d)],
            [-f * b / (d * d), f * b / (d * d)],
        ];
        let mut c = [[0.0; 2]; 2];
        for (r, row) in c.iter_mut().enumerate() {
            for (k, out) in row.iter_mut().enumerate() {
                *out = j[r][0] * var * j[k][0] + j[r][1] * var * j[k][1];
            }
        }
        c
    }

    fn to_f32(c: [[f64; 2]; 2]) -> [[f32; 2]; 2] {
        [
            [c[0][0] as f32, c[0][1] as f32],
            [c[1][0] as f32, c[1][1] as f32],
        ]
    }

    /// Eigenvalues of a symmetric 2×2 matrix, ascending (the small one
    /// from the determinant, which keeps its precision for thin ellipses).
    fn eig(c: [[f64; 2]; 2]) -> (f64, f64) {
        let m = 0.5 * (c[0][0] + c[1][1]);
        let r = (0.25 * (c[0][0] - c[1][1]).powi(2) + c[0][1] * c[0][1]).sqrt();
        let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
        (det / (m + r), m + r)
    }

    fn widen(c: [[f32; 2]; 2]) -> [[f64; 2]; 2] {
        [
            [c[0][0] as f64, c[0][1] as f64],
            [c[1][0] as f64, c[1][1] as f64],
        ]
    }

    fn check(weight: f32, mean: [f32; 2], sx: f64, sz: f64, rho: f64) {
        let cxz = rho * sx * sz;
        let cov32 = to_f32([[sx * sx, cxz], [cxz, sz * sz]]);
        // The reference is what the encoder was given: the f32 matrix.
        let cov = widen(cov32);
        let (sx, sz) = (cov[0][0].sqrt(), cov[1][1].sqrt());
        let h = WireHypothesis::encode(weight, mean, cov32).unwrap();
        let (w, mu, dc) = h.decode();
        assert!(
            (w - weight).abs() <= 1.0 / 65535.0,
            "weight {w} vs {weight}"
        );
        for k in 0..2 {
            assert!(
                (mu[k] as f64 - mean[k] as f64).abs() < 1e-3,
                "mean {mu:?} vs {mean:?}"
            );
        }
        let dsx = (dc[0][0] as f64).sqrt();
        let dsz = (dc[1][1] as f64).sqrt();
        assert!((dsx / sx - 1.0).abs() < 0.01, "σX {dsx} vs {sx}");
        assert!((dsz / sz - 1.0).abs() < 0.01, "σZ {dsz} vs {sz}");
        assert_eq!(dc[0][1], dc[1][0]);
        let dcf = widen(dc);
        assert!(dcf[0][0] * dcf[1][1] - dcf[0][1] * dcf[0][1] > 0.0);
        // Principal axes within 1 % as long as ρ is inside the clamp.
        if rho.abs() < 0.99998 {
            let (a0, a1) = eig(cov);
            let (b0, b1) = eig(dcf);
            assert!(
                ((b0 / a0).sqrt() - 1.0).abs() < 0.01,
                "minor axis {b0} vs {a0}"
            );
            assert!(((b1 / a1).sqrt() - 1.0).abs() < 0.01);
        }
    }

    #[test]
    fn precision_over_default_rig_range() {
        let mut rng = Rng(1);
        for _ in 0..20_000 {
            let z = rng.uniform(0.5, 12.0);
            let x = z * rng.uniform(-0.5, 0.5);
            // σ from 0.1 mm to 2 m, log-uniform.
            let sx = 10f64.powf(rng.uniform(-4.0, 0.301));
            let sz = 10f64.powf(rng.uniform(-4.0, 0.301));
            let rho = rng.uniform(-0.9999, 0.9999);
            let w = rng.uniform(0.0, 1.0) as f32;
            check(w, [x as f32, z as f32], sx, sz, rho);
        }
    }

    #[test]
    fn precision_on_spec_covariances() {
        let mut rng = Rng(2);
        for _ in 0..20_000 {
            let z = rng.uniform(0.5, 12.0);
            let x = z * rng.uniform(-0.49, 0.49);
            let n = rng.uniform(20.0, 200.0).floor();
            let dv = rng.uniform(-0.5, 0.5) * n;
            let c = spec_cov(x, z, n, dv);
            let (sx, sz) = (c[0][0].sqrt(), c[1][1].sqrt());
            check(1.0, [x as f32, z as f32], sx, sz, c[0][1] / (sx * sz));
        }
    }

    #[test]
    fn every_code_decodes_spd() {
        // Every ρ code against the smallest, largest and a spread of σ codes.
        let sigmas = [0u16, 1, 2560, 6400, 11263, SIGMA_CODE_MAX];
        for rho in -RHO_CODE_MAX..=RHO_CODE_MAX {
            for &a in &sigmas {
                for &b in &sigmas {
                    let h = WireHypothesis {
                        weight: 0,
                        x_mm: 0,
                        z_mm: 0,
                        sigma_x: a,
                        sigma_z: b,
                        rho,
                    };
                    let (_, _, c) = h.decode();
                    assert!(c.iter().flatten().all(|v| v.is_finite()));
                    assert!(c[0][0] > 0.0 && c[1][1] > 0.0);
                    let det = c[0][0] as f64 * c[1][1] as f64 - (c[0][1] as f64).powi(2);
                    assert!(det > 0.0, "rho {rho} a {a} b {b}");
                    // Also SPD in f32 arithmetic (what a firmware-side user sees).
                    assert!(c[0][0] * c[1][1] - c[0][1] * c[1][0] > 0.0);
                }
            }
        }
    }

    #[test]
    fn invalid_codes_do_not_deserialise() {
        let good = Raw([0, 0], 0, 0, 10, 10, 0);
        let mut buf = [0u8; 32];
        for bad in [
            Raw([0, 0], 0, 0, SIGMA_CODE_MAX + 1, 10, 0),
            Raw([0, 0], 0, 0, 10, u16::MAX, 0),
            Raw([0, 0], 0, 0, 10, 10, RHO_CODE_MAX + 1),
            Raw([0, 0], 0, 0, 10, 10, i16::MIN),
        ] {
            let bytes = postcard::to_slice(&bad, &mut buf).unwrap();
            assert!(postcard::from_bytes::<WireHypothesis>(bytes).is_err());
        }
        let bytes = postcard::to_slice(&good, &mut buf).unwrap();
        assert!(postcard::from_bytes::<WireHypothesis>(bytes).is_ok());
    }

    #[test]
    fn encode_errors() {
        let cov = [[1e-4, 0.0], [0.0, 1e-4]];
        let e = |w, m, c| WireHypothesis::encode(w, m, c).unwrap_err();
        assert_eq!(e(f32::NAN, [0.0, 1.0], cov), EncodeError::NonFinite);
        assert_eq!(e(0.5, [0.0, f32::INFINITY], cov), EncodeError::NonFinite);
        assert_eq!(e(1.5, [0.0, 1.0], cov), EncodeError::BadWeight);
        assert_eq!(e(-0.1, [0.0, 1.0], cov), EncodeError::BadWeight);
        assert_eq!(e(0.5, [0.0, -1.0], cov), EncodeError::MeanOutOfRange);
        assert_eq!(e(0.5, [3e6, 1.0], cov), EncodeError::MeanOutOfRange);
        assert_eq!(
            e(0.5, [0.0, 1.0], [[0.0, 0.0], [0.0, 1.0]]),
            EncodeError::NotPositiveDefinite
        );
        assert_eq!(
            e(0.5, [0.0, 1.0], [[1.0, 1.1], [1.1, 1.0]]),
            EncodeError::NotPositiveDefinite
        );
        assert_eq!(
            e(0.5, [0.0, 1.0], [[1e14, 0.0], [0.0, 1.0]]),
            EncodeError::NotPositiveDefinite
        );
        // Rounding noise is tolerated and clamped.
        let h = WireHypothesis::encode(1.0000001, [0.0, 1.0], [[1.0, 1.0000001], [1.0, 1.0]]);
        let (w, _, c) = h.unwrap().decode();
        assert_eq!(w, 1.0);
        assert!(c[0][0] * c[1][1] - c[0][1] * c[1][0] > 0.0);
        // σ below the smallest code is raised to it.
        let (_, _, c) = WireHypothesis::encode(0.5, [0.0, 1.0], [[1e-20, 0.0], [0.0, 1.0]])
            .unwrap()
            .decode();
        assert_eq!(c[0][0], sigma_value(0) * sigma_value(0));
    }

    /// SPEC §3 triangulation and covariance from image columns on the
    /// default rig, with per-column variances (px²): `(mean, cov)`.
    fn triangulate(ul: f64, ur: f64, var_l: f64, var_r: f64) -> ([f64; 2], [[f64; 2]; 2]) {
        let (f, cx, b) = (320.0, 159.5, 0.15);
        let d = ul - ur;
        let s = ul + ur - 2.0 * cx;
        let j = [
            [b * (d - s) / (2.0 * d * d), b * (d + s) / (2.0 * d * d)],
            [-f * b / (d * d), f * b / (d * d)],
        ];
        let mut c = [[0.0; 2]; 2];
        for (r, row) in c.iter_mut().enumerate() {
            for (k, out) in row.iter_mut().enumerate() {
                *out = j[r][0] * var_l * j[k][0] + j[r][1] * var_r * j[k][1];
            }
        }
        ([b * s / (2.0 * d), f * b / d], c)
    }

    /// Realistic default-rig mixtures: a left segment at a random column,
    /// 1–4 candidate right segments at disparities that put the point at
    /// 0.5–12 m (d = 4–96 px), each column's variance from a fit over
    /// 20–200 rows with σ_e² = 1/12 px² evaluated within the fit
    /// (SPEC §2.4), SPEC §3 triangulation and covariance, weights
    /// normalised. Reports and bounds the average encoded size of a
    /// hypothesis.
    #[test]
    fn default_rig_average_size() {
        let mut rng = Rng(3);
        let mut buf = [0u8; 64];
        let (mut bytes, mut count) = (0usize, 0usize);
        let mut sizes = Vec::new();
        let var = |n: f64, dv: f64| {
            let svv = n * (n * n - 1.0) / 12.0;
            (1.0 / 12.0) * (1.0 / n + dv * dv / svv)
        };
        while count < 10_000 {
            let ul = rng.uniform(4.0, 319.0);
            let k = 1 + (rng.next_u64() % 4) as usize;
            let mut ws: Vec<f64> = (0..k).map(|_| rng.uniform(0.05, 1.0)).collect();
            let total: f64 = ws.iter().sum();
            ws.iter_mut().for_each(|w| *w /= total);
            let n_l = rng.uniform(20.0, 200.0).floor();
            for w in ws {
                let z = rng.uniform(0.5, 12.0);
                let ur = ul - 48.0 / z;
                if ur < 0.0 {
                    continue;
                }
                let n_r = rng.uniform(20.0, 200.0).floor();
                let v_l = var(n_l, rng.uniform(-0.5, 0.5) * n_l);
                let v_r = var(n_r, rng.uniform(-0.5, 0.5) * n_r);
                let (mu, c) = triangulate(ul, ur, v_l, v_r);
                assert!((mu[1] - z).abs() < 1e-9);
                let h = WireHypothesis::encode(w as f32, [mu[0] as f32, mu[1] as f32], to_f32(c))
                    .unwrap();
                // The codec's precision holds on these too.
                let (_, dmu, dc) = h.decode();
                assert!((dmu[0] as f64 - mu[0]).abs() < 1e-3);
                assert!(((dc[1][1] as f64 / c[1][1]).sqrt() - 1.0).abs() < 0.01);
                let len = postcard::to_slice(&h, &mut buf).unwrap().len();
                bytes += len;
                count += 1;
                sizes.push(len);
            }
        }
        let avg = bytes as f64 / count as f64;
        std::println!(
            "default rig: {count} hypotheses, average {avg:.3} bytes, max {}",
            sizes.iter().max().unwrap()
        );
        assert!(avg <= 16.0, "average {avg} bytes per hypothesis");
    }
}

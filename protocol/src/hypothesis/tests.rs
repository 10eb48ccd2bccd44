//! Tests of the compact hypothesis encoding.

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
        .step_by(crate::testkit::stride(4099))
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
    let mut rng = Rng::new(0x005E_ED0F_C0DE);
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
    for i in 0..crate::testkit::scaled(400_000) {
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
            let split = WireHypothesis::encode_unweighted(mean, cov).and_then(|u| u.with_weight(w));
            assert_eq!(split, Ok(h));
        } else {
            let split = WireHypothesis::encode_unweighted(mean, cov).and_then(|u| u.with_weight(w));
            assert!(split.is_err());
        }
    }
    assert!(
        ok > crate::testkit::scaled(400_000) * 3 / 8,
        "{ok} encodable"
    );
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
#[cfg_attr(miri, ignore = "exhaustive: every mantissa near every threshold")]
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
    for b in (first..last).step_by(crate::testkit::stride(step as usize)) {
        let s = f32::from_bits(b);
        assert_eq!(sigma_code(s), sigma_code_libm(s), "{s:e} ({b:#010x})");
    }
    for b in (0..=u32::MAX).step_by(crate::testkit::stride(4099)).chain([
        0,
        0x7F80_0000,
        0x7FC0_0000,
        0x8000_0000,
    ]) {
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

/// splitmix64 (`rand_xoshiro`), deterministic, with a uniform `f64` draw.
struct Rng(rand_xoshiro::SplitMix64);
impl Rng {
    fn new(seed: u64) -> Self {
        use rand_xoshiro::rand_core::SeedableRng;
        Rng(rand_xoshiro::SplitMix64::seed_from_u64(seed))
    }
    fn next_u64(&mut self) -> u64 {
        use rand_xoshiro::rand_core::Rng as _;
        self.0.next_u64()
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// model.md §3 covariance of the point `(X, Z)` on the default rig, with
/// each column's variance from a fit over `n` rows evaluated at the
/// fit's centre plus an offset `dv` (model.md §2.4), in f64.
fn spec_cov(x: f64, z: f64, n: f64, dv: f64) -> [[f64; 2]; 2] {
    let (f, cx, b) = (320.0, 159.5, 0.15);
    let ul = cx + f * (x + b / 2.0) / z;
    let ur = cx + f * (x - b / 2.0) / z;
    let var = column_var(n, dv);
    triangulate(ul, ur, var, var).1
}

/// model.md §2.4 variance (px²) of a column fitted over `n` consecutive
/// rows with σ_e² = 1/12 px², evaluated `dv` rows from the fit's centre:
/// `σ_e² (1/n + dv²/S_vv)`, `S_vv = n(n²−1)/12`.
fn column_var(n: f64, dv: f64) -> f64 {
    let sigma_e2 = 1.0 / 12.0;
    let svv = n * (n * n - 1.0) / 12.0;
    sigma_e2 * (1.0 / n + dv * dv / svv)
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
    let mut rng = Rng::new(1);
    for _ in 0..crate::testkit::scaled(20_000) {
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
    let mut rng = Rng::new(2);
    for _ in 0..crate::testkit::scaled(20_000) {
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
    for rho in (-RHO_CODE_MAX..=RHO_CODE_MAX).step_by(crate::testkit::stride(1)) {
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

/// model.md §3 triangulation and covariance from image columns on the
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
/// (model.md §2.4), model.md §3 triangulation and covariance, weights
/// normalised. Reports and bounds the average encoded size of a
/// hypothesis.
#[test]
fn default_rig_average_size() {
    let mut rng = Rng::new(3);
    let mut buf = [0u8; 64];
    let (mut bytes, mut count) = (0usize, 0usize);
    let mut sizes = Vec::new();
    while count < crate::testkit::scaled(10_000) {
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
            let v_l = column_var(n_l, rng.uniform(-0.5, 0.5) * n_l);
            let v_r = column_var(n_r, rng.uniform(-0.5, 0.5) * n_r);
            let (mu, c) = triangulate(ul, ur, v_l, v_r);
            assert!((mu[1] - z).abs() < 1e-9);
            let h =
                WireHypothesis::encode(w as f32, [mu[0] as f32, mu[1] as f32], to_f32(c)).unwrap();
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

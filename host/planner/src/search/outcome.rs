//! Eq. 5 as the search needs it: the undecided band discretised into
//! equal-probability slices, the caps on their passable probability, and
//! the normal quantile behind both.

use glance_model::width::{normal_cdf, Width};

/// `Φ(3)`: the posterior passability probability at the 3σ decision line.
pub const PHI3: f64 = 0.998_650_101_968_369_9;

/// Eq. 5's `P_passable` of observing `width` with variance `obs_var` (m²)
/// for robot width `robot`: [`glance_model::width::outcome`]'s `passable`, bit for bit, without
/// the impassable and undecided parts (one normal CDF instead of two).
pub fn passable(width: &Width, obs_var: f64, robot: f64) -> f64 {
    let p = width.predict(obs_var);
    let s1 = p.posterior_var.max(0.0).sqrt();
    let sw = p.mean_spread_var.max(0.0).sqrt();
    let hi = robot + 3.0 * s1;
    if sw > 0.0 {
        1.0 - normal_cdf((hi - width.mean) / sw)
    } else if width.mean > hi {
        1.0
    } else {
        0.0
    }
}

/// Perfect-sensor passability bound `min(1, P(w > W) / Φ(3))` of a width
/// `N(mean, var)` for robot width `robot` (m).
pub fn pass_cap(mean: f64, var: f64, robot: f64) -> f64 {
    let sd = var.max(0.0).sqrt();
    let p = if sd > 0.0 {
        normal_cdf((mean - robot) / sd)
    } else if mean > robot {
        1.0
    } else {
        0.0
    };
    (p / PHI3).min(1.0)
}

/// Inverse of the standard normal CDF (Acklam's rational approximation
/// refined by one Halley step; relative error below 1e-13 in the body).
pub fn normal_quantile(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let pl = 0.02425;
    let x = if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step.
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * core::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

pub(super) fn normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * core::f64::consts::PI).sqrt()
}

/// The undecided branch of eq. 5, discretised: the posterior mean
/// `w₁ ~ N(w₀, σ_w1²)` restricted to the band `[lo, hi] = [W − 3σ₁, W + 3σ₁]`
/// is cut into `n` slices of equal probability (each carries
/// `P_undecided / n`). Each slice is represented by the mean `m_k` whose
/// perfect-sensor passability `Φ((m_k − W)/σ₁)` equals the slice average
/// of `Φ((w₁ − W)/σ₁)` (8-point Gauss–Legendre per slice): the discretised
/// tree keeps the martingale property the lower bound relies on (see
/// `docs/planner.md`). Returns the slice means (m).
pub fn undecided_nodes(
    w0: f64,
    sw: f64,
    lo: f64,
    hi: f64,
    n: usize,
    robot: f64,
    s1: f64,
) -> Vec<f64> {
    let n = n.max(1);
    if sw <= 0.0 || s1 <= 0.0 {
        return vec![w0.clamp(lo, hi); n];
    }
    let a = (lo - w0) / sw;
    let b = (hi - w0) / sw;
    let pa = normal_cdf(a);
    let pb = normal_cdf(b);
    let mut cuts = Vec::with_capacity(n + 1);
    cuts.push(a);
    for j in 1..n {
        cuts.push(normal_quantile(pa + (pb - pa) * j as f64 / n as f64).clamp(a, b));
    }
    cuts.push(b);
    const GX: [f64; 4] = [
        0.183_434_642_495_649_8,
        0.525_532_409_916_329,
        0.796_666_477_413_626_7,
        0.960_289_856_497_536_3,
    ];
    const GW: [f64; 4] = [
        0.362_683_783_378_362,
        0.313_706_645_877_887_3,
        0.222_381_034_453_374_5,
        0.101_228_536_290_376_3,
    ];
    (0..n)
        .map(|j| {
            let (x, y) = (cuts[j], cuts[j + 1]);
            let (c, h) = ((x + y) / 2.0, (y - x) / 2.0);
            let (mut num, mut den) = (0.0, 0.0);
            for k in 0..4 {
                for sgn in [-1.0, 1.0] {
                    let z = c + sgn * h * GX[k];
                    let wz = GW[k] * normal_pdf(z);
                    den += wz;
                    num += wz * normal_cdf((w0 + sw * z - robot) / s1);
                }
            }
            let m = if den > 1e-300 {
                let avg = (num / den).clamp(1e-300, 1.0 - 1e-16);
                robot + s1 * normal_quantile(avg)
            } else {
                w0 + sw * c
            };
            m.clamp(lo, hi)
        })
        .collect()
}

/// Upper bounds of the passability caps `min(1, P*/Φ(3))` of the slices
/// of [`undecided_nodes`] (same arguments), written to `out`: each slice's
/// representative mean lies inside its slice (its perfect-sensor
/// passability is the slice average of an increasing function), so the cap
/// at the slice's upper end bounds its cap. Costs `n − 1` quantiles
/// instead of the slice quadratures; a `1e-12` margin covers rounding.
#[allow(clippy::too_many_arguments)]
pub fn upper_slice_caps(
    w0: f64,
    sw: f64,
    lo: f64,
    hi: f64,
    n: usize,
    robot: f64,
    s1: f64,
    best_var: Option<f64>,
    out: &mut Vec<f64>,
) {
    let n = n.max(1);
    out.clear();
    if sw <= 0.0 || s1 <= 0.0 {
        out.resize(n, 1.0);
        return;
    }
    let a = (lo - w0) / sw;
    let b = (hi - w0) / sw;
    let (pa, pb) = (normal_cdf(a), normal_cdf(b));
    let var1 = s1 * s1;
    for j in 1..=n {
        let z = if j < n {
            normal_quantile(pa + (pb - pa) * j as f64 / n as f64).clamp(a, b)
        } else {
            b
        };
        let w = w0 + sw * z;
        let q = if j < n { pass_cap(w, var1, robot) } else { 1.0 };
        out.push((last_cap(q, w, var1, robot, best_var) + 1e-12).min(1.0));
    }
}

/// A slice's cap `q` for a width `N(m, var)` (m, m²), tightened when only
/// one observation is left: the gap can then only end known passable
/// through that observation, with probability at most eq. 5's
/// `P_passable` at the smallest predicted variance `best_var` of any
/// viewpoint (it falls as the variance grows, and rises with `m`).
pub(super) fn last_cap(q: f64, m: f64, var: f64, robot: f64, best_var: Option<f64>) -> f64 {
    match best_var {
        Some(bv) => q.min(passable(&Width { mean: m, var }, bv, robot)),
        None => q,
    }
}

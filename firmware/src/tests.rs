//! Pipeline tests of the whole core on synthetic stereo rows (testkit).

use std::println;
use std::vec::Vec;

use crate::config::{Config, Rig};
use crate::core::{FnSink, RowError, StereoCore};
use crate::edge::Polarity;
use crate::matching::{triangulate, Mixture};
use crate::segment::MAX_ROWS;
use crate::testkit::{step_row, Bar, Camera, Scene, SplitMix64, TrueEdge};
use crate::Qvga;

const W: usize = 320;
const H: i32 = 240;

/// Run a scene through `core`, collecting all mixtures.
fn run_scene<const N: usize, const C: usize, const S: usize>(
    core: &mut StereoCore<W, C, S>,
    scene: &Scene<N>,
    rng: &mut SplitMix64,
) -> Vec<Mixture> {
    let rig = core.config().rig;
    let mut l = [0u8; W];
    let mut r = [0u8; W];
    core.begin(1);
    for v in 0..H {
        scene.render_row(&rig, Camera::Left, v, &mut l, rng);
        scene.render_row(&rig, Camera::Right, v, &mut r, rng);
        assert_eq!(core.push_rows(&l, &r), Ok(()));
    }
    let mut out = Vec::new();
    let s = core.finish(&mut FnSink(|m: &Mixture| {
        out.push(m.clone());
        Ok::<(), ()>(())
    }));
    assert_eq!(s.mixtures as usize, out.len());
    assert_eq!(s.counters.overflows(), 0);
    out
}

fn nees(h: &crate::Hypothesis, truth: [f32; 2]) -> f64 {
    let e = [(h.mean[0] - truth[0]) as f64, (h.mean[1] - truth[1]) as f64];
    let c = h.cov;
    let (a, b, d) = (c[0][0] as f64, c[0][1] as f64, c[1][1] as f64);
    let det = a * d - b * b;
    (d * e[0] * e[0] - 2.0 * b * e[0] * e[1] + a * e[1] * e[1]) / det
}

#[test]
fn static_memory_of_qvga_fits_64_kib() {
    let sizes = [
        (
            "Qvga (StereoCore<320, 128, 256>)",
            core::mem::size_of::<Qvga>(),
        ),
        (
            "Linker<128, 256>",
            core::mem::size_of::<crate::segment::Linker<128, 256>>(),
        ),
        ("Segment", core::mem::size_of::<crate::Segment>()),
        (
            "Mixture (stack, per emitted mixture)",
            core::mem::size_of::<Mixture>(),
        ),
        ("Config", core::mem::size_of::<Config>()),
        ("Wide<1390>", core::mem::size_of::<crate::Wide<1390>>()),
    ];
    for (name, s) in sizes {
        println!("size_of {name}: {s} bytes");
    }
    assert!(core::mem::size_of::<Qvga>() <= 64 * 1024);
}

/// A vertical step edge at a known sub-pixel column with pixel noise: the
/// segment column is unbiased (< 0.05 px) and its predicted variance
/// matches the empirical one over many noise draws (within 20 %).
#[test]
#[cfg_attr(miri, ignore = "statistical: hundreds of synthetic frames")]
fn step_edge_position_unbiased_and_variance_predicted() {
    let mut core = Qvga::new(Config::DEFAULT);
    let mut rng = SplitMix64::new(42);
    let truth = 100.37f32;
    let (top, bot) = (60, 179);
    let draws = 400;
    let (mut errs, mut pred) = (Vec::new(), 0.0f64);
    let mut l = [0u8; W];
    let mut r = [0u8; W];
    for _ in 0..draws {
        core.begin(0);
        for v in 0..H {
            if (top..=bot).contains(&v) {
                step_row(&mut l, truth, 80.0, 120.0, 3.0, &mut rng);
                step_row(&mut r, truth - 20.0, 80.0, 120.0, 3.0, &mut rng);
            } else {
                step_row(&mut l, 1e9, 80.0, 80.0, 3.0, &mut rng);
                step_row(&mut r, 1e9, 80.0, 80.0, 3.0, &mut rng);
            }
            core.push_rows(&l, &r).unwrap();
        }
        let mut out: heapless::Vec<Mixture, 4> = heapless::Vec::new();
        core.finish(&mut out);
        let segs = core.left_segments();
        assert_eq!(segs.len(), 1, "{segs:?}");
        let s = segs[0];
        assert_eq!((s.v_top as i32, s.v_bot as i32), (top, bot));
        errs.push((s.u_at(s.v_mean) - truth) as f64);
        pred += s.var_at(s.v_mean) as f64;
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].hypotheses.len(), 1);
    }
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let emp = errs.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / (n - 1.0);
    let pred = pred / n;
    println!("step edge: mean error {mean:.4} px, empirical var {emp:.3e}, predicted {pred:.3e}");
    assert!(mean.abs() < 0.05);
    assert!(
        (emp / pred - 1.0).abs() < 0.2,
        "empirical {emp:.3e} vs predicted {pred:.3e}"
    );
}

/// A random scene of 1–3 separated bars, fully visible in both images.
fn random_scene(rig: &Rig, rng: &mut SplitMix64) -> Scene<3> {
    loop {
        let mut scene = Scene::<3> {
            bars: heapless::Vec::new(),
            background: rng.range(70.0, 180.0),
            noise: 2.0,
            mount_height: 0.5,
        };
        let n = 1 + (rng.next_u64() % 3) as usize;
        for _ in 0..n {
            let z = rng.range(1.2, 8.0);
            let half_fov = 0.4 * z; // keeps columns inside the image
            let c = rng.range(30.0, 110.0);
            let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            let _ = scene.bars.push(Bar {
                x: rng.range(-half_fov, half_fov),
                z,
                half_width: rng.range(0.04, 0.25),
                height: rng.range(0.6, 2.0),
                intensity: (scene.background + sign * c).clamp(5.0, 250.0),
            });
        }
        // Far to near; every edge inside both images; bars at least 6 px
        // apart in both images (no occlusion, separate edge points).
        scene
            .bars
            .sort_unstable_by(|a, b| b.z.partial_cmp(&a.z).unwrap_or(core::cmp::Ordering::Equal));
        let ok = [Camera::Left, Camera::Right].iter().all(|&cam| {
            let cols: Vec<(f32, f32)> = scene
                .bars
                .iter()
                .map(|b| Scene::<3>::bar_columns(rig, cam, b))
                .collect();
            cols.iter()
                .all(|&(l, r)| l > 4.0 && r < (W - 5) as f32 && r - l > 6.0)
                && cols.iter().enumerate().all(|(i, a)| {
                    cols.iter()
                        .skip(i + 1)
                        .all(|b| a.1 + 6.0 < b.0 || b.1 + 6.0 < a.0)
                })
        });
        let contrast_ok = scene
            .bars
            .iter()
            .all(|b| (b.intensity - scene.background).abs() >= 30.0);
        if ok && contrast_ok {
            return scene;
        }
    }
}

fn true_edges<const N: usize>(scene: &Scene<N>, rig: &Rig) -> Vec<TrueEdge> {
    (0..scene.bars.len())
        .filter_map(|i| scene.edges(rig, i))
        .flatten()
        .collect()
}

/// The true edge a left segment belongs to: same polarity, left column
/// within 1 px.
fn associate<'a>(m: &Mixture, edges: &'a [TrueEdge]) -> Option<&'a TrueEdge> {
    edges
        .iter()
        .filter(|e| e.polarity == m.geometry.polarity && (e.u[0] - m.geometry.u).abs() < 1.0)
        .min_by(|a, b| {
            let da = (a.u[0] - m.geometry.u).abs();
            let db = (b.u[0] - m.geometry.u).abs();
            da.partial_cmp(&db).unwrap_or(core::cmp::Ordering::Equal)
        })
}

/// Over 1000 random scenes of vertical bars at known floor positions: the
/// NEES of the hypothesis nearest the truth follows χ²(2) (mean in
/// [1.6, 2.4]) and the true match is among the hypotheses in ≥ 99 % of the
/// left segments.
#[test]
#[cfg_attr(miri, ignore = "statistical: hundreds of synthetic frames")]
fn random_bar_scenes_nees_and_recall() {
    let cfg = Config::DEFAULT;
    let mut core = Qvga::new(cfg);
    let mut rng = SplitMix64::new(0x0bad_5eed);
    let (mut segments, mut spurious, mut found, mut edges_total) = (0usize, 0usize, 0usize, 0usize);
    let mut nees_all = Vec::new();
    let mut multi = 0usize;
    for _ in 0..1000 {
        let scene = random_scene(&cfg.rig, &mut rng);
        let edges = true_edges(&scene, &cfg.rig);
        edges_total += edges.len();
        let out = run_scene(&mut core, &scene, &mut rng);
        for m in &out {
            let Some(t) = associate(m, &edges) else {
                spurious += 1;
                continue;
            };
            segments += 1;
            if m.hypotheses.len() > 1 {
                multi += 1;
            }
            assert!((m.weight_sum() - 1.0).abs() < 1e-5 || m.hypotheses.is_empty());
            if m.hypotheses
                .iter()
                .any(|h| (h.image.u_right - t.u[1]).abs() < 1.0)
            {
                found += 1;
            }
            let nearest = m.hypotheses.iter().min_by(|a, b| {
                let da = (a.mean[0] - t.pos[0]).powi(2) + (a.mean[1] - t.pos[1]).powi(2);
                let db = (b.mean[0] - t.pos[0]).powi(2) + (b.mean[1] - t.pos[1]).powi(2);
                da.partial_cmp(&db).unwrap_or(core::cmp::Ordering::Equal)
            });
            if let Some(h) = nearest {
                nees_all.push(nees(h, t.pos));
            }
        }
    }
    let recall = found as f64 / segments as f64;
    let mean_nees = nees_all.iter().sum::<f64>() / nees_all.len() as f64;
    let mut sorted = nees_all.clone();
    sorted.sort_by(|a, b| a.partial_cmp(b).unwrap_or(core::cmp::Ordering::Equal));
    let median = sorted[sorted.len() / 2];
    let frac_in_99 = sorted.iter().filter(|&&x| x < 9.21).count() as f64 / sorted.len() as f64;
    println!(
        "random bars: {edges_total} true edges, {segments} left segments associated, {spurious} spurious, \
         {multi} multi-hypothesis, recall {recall:.4}, NEES mean {mean_nees:.3} median {median:.3} \
         (χ²(2): 1.386), within χ²(2) 99 %: {frac_in_99:.4}"
    );
    assert!(
        segments as f64 >= 0.95 * edges_total as f64,
        "segments missed"
    );
    assert!(spurious as f64 <= 0.01 * segments as f64);
    assert!(recall >= 0.99);
    assert!((1.6..=2.4).contains(&mean_nees), "NEES mean {mean_nees}");
}

/// Evenly spaced identical bars: several right bars fit each left bar, so
/// mixtures have several hypotheses, their weights sum to 1, and the true
/// match is always among them.
#[test]
fn repetitive_bars_give_multi_hypothesis_mixtures() {
    let cfg = Config::DEFAULT;
    let mut core = Qvga::new(cfg);
    let mut rng = SplitMix64::new(3);
    let mut scene = Scene::<8> {
        bars: heapless::Vec::new(),
        background: 60.0,
        noise: 2.0,
        mount_height: 0.5,
    };
    // Pitch 0.3 m at Z = 3 m: 32 px in the image, true disparity 16 px, so
    // disparities 16, 48, 80 px all fit [4, 96]: up to 3 hypotheses.
    for i in 0..6 {
        let _ = scene.bars.push(Bar {
            x: -0.75 + 0.3 * i as f32,
            z: 3.0,
            half_width: 0.05,
            height: 1.2,
            intensity: 180.0,
        });
    }
    let edges = true_edges(&scene, &cfg.rig);
    let out = run_scene(&mut core, &scene, &mut rng);
    assert_eq!(out.len(), 12);
    let mut multi = 0;
    for m in &out {
        let t = associate(m, &edges).expect("every segment is a bar edge");
        assert!((m.weight_sum() - 1.0).abs() < 1e-5);
        assert!(m
            .hypotheses
            .iter()
            .any(|h| (h.image.u_right - t.u[1]).abs() < 1.0));
        assert!(m.hypotheses.len() as u16 == m.candidates.min(4));
        if m.hypotheses.len() > 1 {
            multi += 1;
            // Identical bars: equal evidence, equal weights.
            let w0 = m.hypotheses[0].weight;
            assert!(m.hypotheses.iter().all(|h| (h.weight - w0).abs() < 0.05));
        }
    }
    println!(
        "repetitive bars: {multi} of {} mixtures have several hypotheses",
        out.len()
    );
    assert!(multi >= 6);
}

/// Slanted lines are linked but rejected by |c| <= c_max; a vertical edge
/// in the same image is kept.
#[test]
fn slanted_lines_rejected() {
    let mut core = Qvga::new(Config::DEFAULT);
    let mut rng = SplitMix64::new(5);
    for slope in [0.15f32, 0.3, 0.6] {
        let mut l = [0u8; W];
        core.begin(0);
        for v in 0..H {
            let u_slant = 60.0 + slope * v as f32;
            for (k, p) in l.iter_mut().enumerate() {
                let lo = k as f32 - 0.5;
                let cov = (lo + 1.0 - u_slant).clamp(0.0, 1.0);
                let cov_v = (lo + 1.0 - 250.3).clamp(0.0, 1.0);
                let x = 60.0 + 100.0 * cov - 100.0 * cov_v + 2.0 * rng.gauss();
                *p = x.round().clamp(0.0, 255.0) as u8;
            }
            core.push_rows(&l, &l).unwrap();
        }
        let mut out: heapless::Vec<Mixture, 8> = heapless::Vec::new();
        core.finish(&mut out);
        let segs = core.left_segments();
        assert_eq!(segs.len(), 1, "slope {slope}: {segs:?}");
        assert!((segs[0].u_mean - 250.3).abs() < 0.05);
        assert_eq!(segs[0].polarity, Polarity::Falling);
        assert!(core.counters().left.chains >= 2);
    }
}

/// Saturated noise, every-pixel edges, wrong lengths, rows outside a frame,
/// too many rows and absurd thresholds: no panic, everything counted.
#[test]
fn adversarial_rows_never_panic_and_report_overflows() {
    let mut rng = SplitMix64::new(9);
    let mut small: StereoCore<W, 8, 4> = StereoCore::new(Config::DEFAULT);
    let mut core = Qvga::new(Config::DEFAULT);
    let mut l = [0u8; W];
    let mut r = [0u8; W];
    let mut sink: heapless::Vec<Mixture, 2> = heapless::Vec::new();
    // Saturated noise.
    small.begin(1);
    core.begin(1);
    for _ in 0..H {
        for p in l.iter_mut().chain(r.iter_mut()) {
            *p = if rng.next_u64() & 1 == 0 { 0 } else { 255 };
        }
        small.push_rows(&l, &r).unwrap();
        core.push_rows(&l, &r).unwrap();
    }
    let s = small.finish(&mut sink);
    assert!(s.counters.left.edges_dropped > 0 && s.counters.right.edges_dropped > 0);
    assert!(s.counters.left.chain_overflow > 0);
    let s2 = core.finish(&mut sink);
    assert!(s2.counters.left.edges > 10_000);
    println!(
        "saturated noise: small core {:?}, qvga {:?}",
        s.counters, s2.counters
    );
    // Every pixel passes the gradient threshold, edges every other pixel.
    small.begin(2);
    for (k, p) in l.iter_mut().enumerate() {
        *p = [0u8, 255, 255, 0, 0, 255][k % 6];
    }
    for _ in 0..H {
        small.push_rows(&l, &l).unwrap();
    }
    sink.clear();
    let s = small.finish(&mut sink);
    println!(
        "stripes: {:?}, {} mixtures ({} refused by the sink)",
        s.counters, s.mixtures, s.counters.sink_errors
    );
    assert!(s.counters.left.edges_dropped > 0);
    assert!(s.counters.left.segment_overflow > 0);
    assert!(s.counters.sink_errors > 0);
    // Wrong lengths and rows outside a frame.
    assert_eq!(
        core.push_rows(&l, &r),
        Err(RowError::NotStarted),
        "finish closes the frame"
    );
    core.begin(3);
    assert_eq!(
        core.push_rows(&l[..319], &r),
        Err(RowError::WrongLength {
            left: 319,
            right: 320
        })
    );
    assert_eq!(
        core.push_rows(&[], &[]),
        Err(RowError::WrongLength { left: 0, right: 0 })
    );
    let long = [0u8; 400];
    assert!(core.push_rows(&long, &long).is_err());
    for _ in 0..MAX_ROWS {
        core.push_rows(&l, &r).unwrap();
    }
    assert_eq!(core.push_rows(&l, &r), Err(RowError::TooManyRows));
    let s = core.finish(&mut sink);
    assert_eq!(s.counters.rows_bad_length, 3);
    assert_eq!(s.counters.rows_refused, 1);
    assert_eq!(s.counters.rows, MAX_ROWS as u32);
    let again = core.finish(&mut sink);
    assert_eq!(again.frame_id, 3);
    // Absurd thresholds.
    let mut cfg = Config::DEFAULT;
    cfg.thresholds.t_g = 0;
    cfg.thresholds.n_min = 0;
    cfg.thresholds.c_max = f32::NAN;
    cfg.thresholds.sigma_c = 0.0;
    cfg.thresholds.sigma_k = f32::INFINITY;
    cfg.thresholds.k = 0;
    cfg.thresholds.d_min = -1.0;
    cfg.rig.f = f32::NAN;
    small.set_config(cfg);
    small.begin(4);
    for _ in 0..50 {
        for p in l.iter_mut() {
            *p = rng.next_u64() as u8;
        }
        small.push_rows(&l, &l).unwrap();
    }
    small.finish(&mut sink);
}

/// The overlap approximation: with the right segment occluded over half its
/// length, the left column at the overlap centre comes from the whole left
/// fit, off its centre; its stated variance matches the empirical one.
#[test]
#[cfg_attr(miri, ignore = "statistical: hundreds of synthetic frames")]
fn partial_overlap_variance_is_truthful() {
    let mut core = Qvga::new(Config::DEFAULT);
    let mut rng = SplitMix64::new(11);
    let (ul_true, ur_true) = (140.6f32, 120.2f32);
    let mut l = [0u8; W];
    let mut r = [0u8; W];
    let (mut errs, mut pred, mut full_var, mut overlap_var) = (Vec::new(), 0.0f64, 0.0f64, 0.0f64);
    for _ in 0..400 {
        core.begin(0);
        for v in 0..H {
            let lu = if (40..=200).contains(&v) {
                ul_true
            } else {
                1e9
            };
            let ru = if (120..=200).contains(&v) {
                ur_true
            } else {
                1e9
            };
            step_row(&mut l, lu, 90.0, 130.0, 3.0, &mut rng);
            step_row(&mut r, ru, 90.0, 130.0, 3.0, &mut rng);
            core.push_rows(&l, &r).unwrap();
        }
        let mut out: heapless::Vec<Mixture, 4> = heapless::Vec::new();
        core.finish(&mut out);
        assert_eq!(out.len(), 1);
        let h = out[0].hypotheses[0];
        assert!((h.image.v_m - 160.0).abs() < 0.01);
        errs.push((h.image.u_left - ul_true) as f64);
        pred += h.image.var_left as f64;
        let s = core.left_segments()[0];
        full_var += s.var_edge as f64 / s.n as f64;
        overlap_var += s.var_edge as f64 / 81.0;
    }
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let emp = errs.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / (n - 1.0);
    let (pred, full_var, overlap_var) = (pred / n, full_var / n, overlap_var / n);
    println!(
        "partial overlap: error mean {mean:.4} px, empirical var {emp:.3e}, stated {pred:.3e} \
         (at v̄: {full_var:.3e}; overlap-only fit would be {overlap_var:.3e})"
    );
    assert!(mean.abs() < 0.05);
    assert!((emp / pred - 1.0).abs() < 0.2);
    // Off-centre evaluation costs precision, but less than fitting the
    // overlap rows alone.
    assert!(pred > full_var && pred < overlap_var);
}

#[test]
fn triangulation_inverts_projection_and_covariance_is_linearised() {
    let cfg = Config::DEFAULT;
    let rig = cfg.rig;
    for &(x, z) in &[(0.0f32, 2.0f32), (-0.7, 3.5), (1.1, 6.0)] {
        let ul = Scene::<1>::project(&rig, Camera::Left, x, z);
        let ur = Scene::<1>::project(&rig, Camera::Right, x, z);
        let (m, c) = triangulate(&cfg, ul, ur, 0.01, 0.02).unwrap();
        assert!((m[0] - x).abs() < 1e-4 && (m[1] - z).abs() < 1e-4);
        // Numerical Jacobian.
        let h = 1e-2;
        let (pl, _) = triangulate(&cfg, ul + h, ur, 0.01, 0.02).unwrap();
        let (ml, _) = triangulate(&cfg, ul - h, ur, 0.01, 0.02).unwrap();
        let (pr, _) = triangulate(&cfg, ul, ur + h, 0.01, 0.02).unwrap();
        let (mr, _) = triangulate(&cfg, ul, ur - h, 0.01, 0.02).unwrap();
        let jl = [(pl[0] - ml[0]) / (2.0 * h), (pl[1] - ml[1]) / (2.0 * h)];
        let jr = [(pr[0] - mr[0]) / (2.0 * h), (pr[1] - mr[1]) / (2.0 * h)];
        let want = [
            [
                jl[0] * jl[0] * 0.01 + jr[0] * jr[0] * 0.02,
                jl[0] * jl[1] * 0.01 + jr[0] * jr[1] * 0.02,
            ],
            [0.0, jl[1] * jl[1] * 0.01 + jr[1] * jr[1] * 0.02],
        ];
        for (a, b) in [
            (c[0][0], want[0][0]),
            (c[0][1], want[0][1]),
            (c[1][0], want[0][1]),
            (c[1][1], want[1][1]),
        ] {
            assert!((a - b).abs() <= 5e-3 * b.abs().max(1e-6), "{a} vs {b}");
        }
    }
    assert!(triangulate(&cfg, 10.0, 10.0, 1.0, 1.0).is_none());
    assert!(triangulate(&cfg, 10.0, 12.0, 1.0, 1.0).is_none());
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    fn thresholds() -> impl Strategy<Value = crate::Thresholds> {
        (
            any::<u8>(),
            any::<u8>(),
            any::<u16>(),
            proptest::array::uniform10(proptest::num::f32::ANY),
            any::<u8>(),
        )
            .prop_map(|(t_g, gap, n_min, f, k)| crate::Thresholds {
                t_g,
                gap,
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
                link_tol: f[8],
                rho_shorter: gap & 1 == 1,
                merge_d: f[9],
                t_g_right: k,
                n_min_right: n_min / 2,
                r_max_right: f[0] - f[1],
                c_max_right: f[2] * f[3],
                gap_right: gap.wrapping_mul(3),
                sigma_i: f[4] * f[5],
                sigma_i_far: f[6] - f[7],
                uniqueness: f[8] * f[9],
                corr_var: f[0] * f[9],
                support: f[1] * f[8],
                support_radius: f[2] - f[9],
                support_gap: n_min / 3,
                support_dg: f[3] * f[4],
                support_iterations: k / 16,
                none: crate::matching::NoneModel {
                    w: [f[5], f[6], f[7], f[8], f[9], f[0], f[1]],
                },
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: crate::testkit::scaled(128) as u32, ..ProptestConfig::default() })]
        /// Any rows (any lengths, any bytes), any thresholds, any rig: no
        /// panic (overflow checks included in debug builds), consistent
        /// counts, weights that sum to 1 whenever they are finite.
        #[test]
        fn any_input_is_survived(
            rows in proptest::collection::vec(
                (proptest::collection::vec(any::<u8>(), 0..40), proptest::collection::vec(any::<u8>(), 0..40)),
                0..60,
            ),
            th in thresholds(),
            rig in proptest::array::uniform5(proptest::num::f32::ANY),
        ) {
            let mut cfg = Config::DEFAULT;
            cfg.thresholds = th;
            cfg.rig.f = rig[0];
            cfg.rig.cx = rig[1];
            cfg.rig.baseline = rig[2];
            cfg.rig.sigma_e2 = rig[3];
            let mut core: StereoCore<32, 6, 5> = StereoCore::new(cfg);
            core.begin(1);
            let mut bad = 0;
            for (l, r) in &rows {
                // Half of the rows padded to the right length so linking runs.
                let (mut l2, mut r2) = (l.clone(), r.clone());
                if l.len() % 2 == 0 {
                    l2.resize(32, l.first().copied().unwrap_or(0));
                    r2.resize(32, r.first().copied().unwrap_or(0));
                }
                if core.push_rows(&l2, &r2).is_err() {
                    bad += 1;
                }
            }
            let mut n = 0u16;
            let s = core.finish(&mut FnSink(|m: &Mixture| {
                n += 1;
                let w = m.weight_sum();
                assert!(m.hypotheses.is_empty() || !w.is_finite() || (w - 1.0).abs() < 1e-3);
                Ok::<(), ()>(())
            }));
            prop_assert_eq!(s.mixtures, n);
            prop_assert_eq!(s.counters.rows_bad_length, bad);
            prop_assert_eq!(s.counters.rows as usize + bad as usize, rows.len());
        }
    }
}

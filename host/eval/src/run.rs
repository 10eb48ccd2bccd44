//! Running the firmware core (`glance_firmware::StereoCore`) on a scene at
//! full resolution, and timing it.
//!
//! The core's row width is a const generic; it is instantiated here for the
//! widths in [`WIDTHS`] (the shared scenes' widths and common sizes up to
//! 1390 px). An image of another width runs in the next larger instance,
//! each row padded on the right by repeating its last pixel (a flat run
//! with no gradient, so no edge, no segment and no column shift). Capacities
//! are [`CHAINS`] active chains and [`SEGMENTS`] segments per camera, enough
//! for the shared scenes, and [`CANDIDATES`] candidate-cache slots (the same
//! mixtures as without, faster); overflows are counted and reported. Each
//! timed run is timed by stage ([`StageTimes`]).
//!
//! With [`CoreOptions::board`] the scene (already at board scale, see
//! [`super::board`]) runs in the board's exact instance instead:
//! `glance_firmware::Qvga` = `StereoCore<320, QVGA_CHAINS, QVGA_SEGMENTS>`,
//! whose overflows are then part of the result.

use std::time::Instant;

use glance_firmware::edge::scan_row;
use glance_firmware::{
    Config, EdgePoint, FnSink, Mixture, Segment, StereoCore, Summary, Thresholds, QVGA_CHAINS,
    QVGA_SEGMENTS,
};

use super::metrics::DisparityHypothesis;
use super::scene::Scene;
use super::truth::SegmentLine;
use crate::preset::Preset;

/// Widths the core is instantiated for, pixels, ascending.
pub const WIDTHS: &[usize] = &[320, 384, 450, 640, 741, 1024, 1390];
/// Active-chain capacity per camera.
pub const CHAINS: usize = 1024;
/// Segment capacity per camera.
pub const SEGMENTS: usize = 8192;
/// Candidate-cache slots (`glance_firmware::matching::CandidateCache`): the
/// uniqueness pass's candidates, kept for the matching pass (books, the
/// largest scene, needs about 8 900).
pub const CANDIDATES: usize = 16384;

/// Overrides of the firmware's default thresholds and error model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CoreOptions {
    /// The threshold preset the overrides apply over.
    pub preset: Preset,
    /// Run the board's instance (`glance_firmware::Qvga`); the scene must
    /// be 320 px wide (see [`super::board::board_scene`]).
    pub board: bool,
    /// Per-edge variance floor σ_e², px² (default: the firmware's).
    pub sigma_e2: Option<f64>,
    /// Correlated variance of a match `corr_var`, px² (default: the
    /// preset's).
    pub corr_var: Option<f64>,
    /// Threshold overrides `(name, value)`, names as the fields of
    /// `glance_firmware::Thresholds` (see [`set_threshold`]).
    pub thresholds: Vec<(String, f64)>,
}

/// Names accepted by [`set_threshold`] (`Thresholds::NAMES`).
pub const THRESHOLD_NAMES: &[&str] = &Thresholds::NAMES;

/// Set one field of the firmware's thresholds by name
/// ([`Thresholds::set`]); an unknown name or a value out of the field's
/// range is an error naming it.
pub fn set_threshold(th: &mut Thresholds, name: &str, value: f64) -> Result<(), String> {
    th.set(name, value).map_err(|e| match e {
        glance_firmware::SetError::Unknown => format!(
            "unknown threshold `{name}` (known: {})",
            THRESHOLD_NAMES.join(", ")
        ),
        other => format!("threshold `{name}`: {value} is {other}"),
    })
}

/// Parse `name=value` (a `--set` argument; `Thresholds::parse_setting`).
pub fn parse_setting(s: &str) -> Result<(String, f64), String> {
    let (name, value) = Thresholds::parse_setting(s).map_err(|e| {
        let name = s.split_once('=').map_or(s, |(k, _)| k).trim();
        match e {
            glance_firmware::SetError::NoValue => format!("`{s}`: expected name=value"),
            glance_firmware::SetError::Unknown => format!(
                "unknown threshold `{name}` (known: {})",
                THRESHOLD_NAMES.join(", ")
            ),
            other => format!("threshold `{name}` in `{s}`: {other}"),
        }
    })?;
    Ok((name.to_string(), value))
}

/// A left segment as the core reported it, in disparity space.
#[derive(Clone, Debug, PartialEq)]
pub struct ObservedSegment {
    /// Image geometry of the left segment.
    pub line: SegmentLine,
    /// Its hypotheses: weight, disparity `u_l − u_r` (px) and
    /// `σ_d = sqrt(σ_l² + σ_r²)` (px).
    pub hypotheses: Vec<DisparityHypothesis>,
    /// The firmware's mixture as the core emitted it (camera-frame
    /// hypotheses in the same order as `hypotheses`, with their image
    /// measurements), for evaluations that need positions, not only
    /// disparities.
    pub mixture: Mixture,
}

/// One run of the core on a scene.
#[derive(Clone, Debug)]
pub struct CoreRun {
    /// Every left segment's observation.
    pub segments: Vec<ObservedSegment>,
    /// The core's frame summary (segment counts, overflow counters).
    pub summary: Summary,
    /// The configuration used.
    pub config: Config,
    /// The width of the instance that ran, pixels.
    pub instance_width: usize,
    /// The right image's segments (geometry only), for the diagnosis of
    /// missed matches.
    pub right: Vec<SegmentLine>,
    /// The left segments as the firmware holds them (same order as
    /// `segments`), for the diagnosis.
    pub left_raw: Vec<Segment>,
    /// The right segments as the firmware holds them.
    pub right_raw: Vec<Segment>,
}

/// The configuration for a scene: its rig (or a nominal one, see
/// [`Scene::rig`]), its disparity range, the preset's thresholds
/// ([`CoreOptions::preset`], by default
/// `glance_firmware::Thresholds::REAL_CAMERA`) and any overrides (applied
/// last, so they may also replace the range).
pub fn config_for(scene: &Scene, opts: &CoreOptions) -> Result<Config, String> {
    let (f, cx, cy, b, _) = scene.rig();
    let (d_min, d_max) = scene.disparity_range();
    let mut cfg = opts.preset.config();
    cfg.rig.f = f as f32;
    cfg.rig.cx = cx as f32;
    cfg.rig.cy = cy as f32;
    cfg.rig.baseline = b as f32;
    if let Some(s) = opts.sigma_e2 {
        cfg.rig.sigma_e2 = s as f32;
    }
    if let Some(c) = opts.corr_var {
        cfg.thresholds.corr_var = c as f32;
    }
    cfg.thresholds.d_min = d_min as f32;
    cfg.thresholds.d_max = d_max as f32;
    for (k, v) in &opts.thresholds {
        set_threshold(&mut cfg.thresholds, k, *v)?;
    }
    Ok(cfg)
}

/// The instance width for an image width, or `None` when wider than all.
pub fn instance_width(width: usize) -> Option<usize> {
    WIDTHS.iter().copied().find(|&w| w >= width)
}

/// Copy row `v` of an image into `buf` (the instance's width), padding by
/// repeating the last pixel.
fn fill_row(buf: &mut [u8], img: &super::image::GreyImage, v: usize) {
    if let Some(row) = img.row(v) {
        let n = row.len().min(buf.len());
        buf[..n].copy_from_slice(&row[..n]);
        let last = row.last().copied().unwrap_or(0);
        for b in &mut buf[n..] {
            *b = last;
        }
    }
}

/// Wall-clock seconds of one timed run of the core, by stage, both
/// cameras.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Every row pushed (`StereoCore::push_rows`: edge scan and linking), s.
    pub rows: f64,
    /// `StereoCore::finish` (the last chains' fits, matching, neighbourhood
    /// support and the mixtures), s.
    pub finish: f64,
    /// The edge scan alone (`glance_firmware::edge::scan_row`) over the
    /// same rows, timed in a separate pass, s.
    pub scan: f64,
}

impl StageTimes {
    /// The whole core: rows and finish, s.
    pub fn total(&self) -> f64 {
        self.rows + self.finish
    }
}

/// Push a whole scene through a core instance; `keep` receives every
/// mixture. Returns the summary and the stage times (`scan` left 0).
fn run_frame<const W: usize, const C: usize, const S: usize, const P: usize>(
    core: &mut StereoCore<W, C, S, P>,
    scene: &Scene,
    mut keep: impl FnMut(&Mixture),
) -> Result<(Summary, StageTimes), String> {
    let mut l = vec![0u8; W];
    let mut r = vec![0u8; W];
    let exact = scene.left.width == W && scene.right.width == W;
    let t0 = Instant::now();
    core.begin(0);
    for v in 0..scene.left.height {
        let pushed = match (exact, scene.left.row(v), scene.right.row(v)) {
            // Rows of the instance's width go in as they are.
            (true, Some(lr), Some(rr)) => core.push_rows(lr, rr),
            _ => {
                fill_row(&mut l, &scene.left, v);
                fill_row(&mut r, &scene.right, v);
                core.push_rows(&l, &r)
            }
        };
        pushed.map_err(|e| format!("{}: the core refused row {v}: {e:?}", scene.name))?;
    }
    let t1 = Instant::now();
    let mut sink = FnSink(|m: &Mixture| -> Result<(), ()> {
        keep(m);
        Ok(())
    });
    let summary = core.finish(&mut sink);
    let times = StageTimes {
        rows: (t1 - t0).as_secs_f64(),
        finish: t1.elapsed().as_secs_f64(),
        scan: 0.0,
    };
    Ok((summary, times))
}

/// The edge scan alone over every row pair of `scene`, as the core's
/// `push_rows` runs it (the same rows, padding and thresholds, into a
/// buffer of the core's capacity `C`); returns the seconds and the number
/// of edge points found.
fn scan_frame<const W: usize, const C: usize>(
    scene: &Scene,
    cfg: &Config,
    edges: &mut [EdgePoint; C],
) -> (f64, usize) {
    let mut l = vec![0u8; W];
    let mut r = vec![0u8; W];
    let exact = scene.left.width == W && scene.right.width == W;
    let (t_left, t_right) = (cfg.thresholds.t_g, cfg.thresholds.for_right().t_g);
    let mut found = 0usize;
    let t0 = Instant::now();
    for v in 0..scene.left.height {
        let (lr, rr) = match (exact, scene.left.row(v), scene.right.row(v)) {
            (true, Some(lr), Some(rr)) => (lr, rr),
            _ => {
                fill_row(&mut l, &scene.left, v);
                fill_row(&mut r, &scene.right, v);
                (&l[..], &r[..])
            }
        };
        found += scan_row(lr, t_left, edges).0;
        found += scan_row(rr, t_right, edges).0;
    }
    (t0.elapsed().as_secs_f64(), std::hint::black_box(found))
}

fn observed(m: &Mixture) -> ObservedSegment {
    let g = &m.geometry;
    ObservedSegment {
        line: SegmentLine {
            v_top: u32::from(g.v_top),
            v_bot: u32::from(g.v_bot),
            a: f64::from(g.u),
            c: f64::from(g.slope),
            v_mean: f64::from(g.v_mean),
        },
        hypotheses: m
            .hypotheses
            .iter()
            .map(|h| DisparityHypothesis {
                weight: f64::from(h.weight),
                d: f64::from(h.image.disparity()),
                sigma_d: f64::from(h.image.var_disparity()).max(0.0).sqrt(),
            })
            .collect(),
        mixture: m.clone(),
    }
}

fn run_width<const W: usize>(
    scene: &Scene,
    cfg: Config,
    repeat: usize,
) -> Result<(CoreRun, Vec<StageTimes>), String> {
    run_instance::<W, CHAINS, SEGMENTS, CANDIDATES>(scene, cfg, repeat)
}

/// Run `f` on a thread whose stack holds `bytes` more than usual: the
/// evaluation's instances are megabytes (1390 px and 8192 segments per
/// camera) and `Box::new` builds its value on the stack before moving it,
/// which overflows a test thread's 2 MiB (the CLI's main thread has 8).
pub(crate) fn on_large_stack<T: Send>(
    bytes: usize,
    f: impl FnOnce() -> T + Send,
) -> Result<T, String> {
    let stack = bytes.saturating_mul(3).saturating_add(8 << 20);
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("glance-eval-core".into())
            .stack_size(stack)
            .spawn_scoped(scope, f)
            .map_err(|e| format!("cannot start a thread with a {stack} B stack: {e}"))?
            .join()
            .map_err(|_| "the core's thread panicked".to_string())
    })
}

fn run_instance<const W: usize, const C: usize, const S: usize, const P: usize>(
    scene: &Scene,
    cfg: Config,
    repeat: usize,
) -> Result<(CoreRun, Vec<StageTimes>), String> {
    on_large_stack(std::mem::size_of::<StereoCore<W, C, S, P>>(), || {
        run_instance_here::<W, C, S, P>(scene, cfg, repeat)
    })?
}

fn run_instance_here<const W: usize, const C: usize, const S: usize, const P: usize>(
    scene: &Scene,
    cfg: Config,
    repeat: usize,
) -> Result<(CoreRun, Vec<StageTimes>), String> {
    let mut core: Box<StereoCore<W, C, S, P>> = Box::new(StereoCore::new(cfg));
    let mut segments = Vec::new();
    let (summary, _) = run_frame(&mut core, scene, |m| segments.push(observed(m)))?;
    let right = core
        .right_segments()
        .iter()
        .map(|r| SegmentLine {
            v_top: u32::from(r.v_top),
            v_bot: u32::from(r.v_bot),
            a: f64::from(r.u_mean),
            c: f64::from(r.slope),
            v_mean: f64::from(r.v_mean),
        })
        .collect();
    let left_raw = core.left_segments().to_vec();
    let right_raw = core.right_segments().to_vec();
    let mut times = Vec::with_capacity(repeat);
    let mut edges = Box::new([EdgePoint::EMPTY; C]);
    for _ in 0..repeat {
        let mut count = 0usize;
        let (_, mut t) = run_frame(&mut core, scene, |_| count += 1)?;
        std::hint::black_box(count);
        t.scan = scan_frame::<W, C>(scene, &cfg, &mut edges).0;
        times.push(t);
    }
    Ok((
        CoreRun {
            segments,
            summary,
            config: cfg,
            instance_width: W,
            right,
            left_raw,
            right_raw,
        },
        times,
    ))
}

/// Run the core once on `scene` (and `repeat` more timed runs); returns the
/// run and the timed runs' wall-clock seconds per frame by stage (whole
/// core: all rows pushed, then `finish`; grey conversion excluded; the
/// edge scan alone in a separate pass after each run).
pub fn run_core(
    scene: &Scene,
    opts: &CoreOptions,
    repeat: usize,
) -> Result<(CoreRun, Vec<StageTimes>), String> {
    let cfg = config_for(scene, opts)?;
    let w = scene.left.width;
    if opts.board {
        return if w == super::board::BOARD_WIDTH {
            run_instance::<{ super::board::BOARD_WIDTH }, QVGA_CHAINS, QVGA_SEGMENTS, 0>(
                scene, cfg, repeat,
            )
        } else {
            Err(format!(
                "{}: the board's instance takes {} px rows, not {w} (resample the scene first)",
                scene.name,
                super::board::BOARD_WIDTH
            ))
        };
    }
    match instance_width(w) {
        Some(320) => run_width::<320>(scene, cfg, repeat),
        Some(384) => run_width::<384>(scene, cfg, repeat),
        Some(450) => run_width::<450>(scene, cfg, repeat),
        Some(640) => run_width::<640>(scene, cfg, repeat),
        Some(741) => run_width::<741>(scene, cfg, repeat),
        Some(1024) => run_width::<1024>(scene, cfg, repeat),
        Some(1390) => run_width::<1390>(scene, cfg, repeat),
        _ => Err(format!(
            "{}: width {w} px is wider than the largest core instance ({} px)",
            scene.name,
            WIDTHS.last().copied().unwrap_or(0)
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::top_hypothesis;

    /// A synthetic pair: dark bars on a bright background, the right image
    /// shifted by `d` px, width `w` (not an instance width, to test padding).
    fn bars(w: usize, h: usize, d: usize) -> Scene {
        crate::testkit::bars_scene(w, h, d)
    }

    #[test]
    fn settings_parse_and_unknown_names_are_refused() {
        assert_eq!(
            parse_setting("rho_min=0.3").unwrap(),
            ("rho_min".into(), 0.3)
        );
        assert!(parse_setting("rho=0.3")
            .unwrap_err()
            .contains("unknown threshold `rho`"));
        assert!(parse_setting("t_g=300").unwrap_err().contains("`t_g`"));
        assert!(parse_setting("gap").unwrap_err().contains("name=value"));
        let mut th = Thresholds::DEFAULT;
        set_threshold(&mut th, "gap", 4.0).unwrap();
        assert_eq!(th.gap, 4);
        // Every advertised name is a real field that the setter changes.
        for name in THRESHOLD_NAMES {
            let mut th = Thresholds::DEFAULT;
            let v = if *name == "rho_shorter" { 1.0 } else { 3.0 };
            assert!(set_threshold(&mut th, name, v).is_ok(), "{name}");
            assert_ne!(th, Thresholds::DEFAULT, "{name} changed nothing");
        }
    }

    /// The neighbourhood support on a whole frame: a narrow right-only bar
    /// offers each edge of the first left bar a wrong twin (at 20 and 27
    /// px), which the other edge of the bar does not share (the disparity
    /// gradient between them is too steep), while both share the true 9
    /// px. With the support the true hypothesis gains weight on both edges
    /// and stays the top one; the hypotheses themselves (disparity, σ_d)
    /// are the same as without it.
    #[test]
    fn support_reweights_a_frame_without_changing_its_hypotheses() {
        let mut s = bars(320, 40, 9);
        let w = s.right.width;
        for v in 0..s.right.height {
            for u in 40..45 {
                s.right.data[v * w + u] = 40;
            }
        }
        let off = CoreOptions {
            thresholds: vec![("support".into(), 0.0)],
            ..CoreOptions::default()
        };
        let (plain, _) = run_core(&s, &off, 0).unwrap();
        let (relaxed, _) = run_core(&s, &CoreOptions::default(), 0).unwrap();
        assert!(relaxed.config.thresholds.support > 0.0);
        assert_eq!(plain.segments.len(), relaxed.segments.len());
        let true_weight = |seg: &ObservedSegment| {
            seg.hypotheses
                .iter()
                .filter(|h| (h.d - 9.0).abs() < 0.5)
                .map(|h| h.weight)
                .sum::<f64>()
        };
        let mut gained = 0;
        for (a, b) in plain.segments.iter().zip(relaxed.segments.iter()) {
            let key = |seg: &ObservedSegment| {
                let mut k: Vec<(u64, u64)> = seg
                    .hypotheses
                    .iter()
                    .map(|h| (h.d.to_bits(), h.sigma_d.to_bits()))
                    .collect();
                k.sort_unstable();
                k
            };
            assert_eq!(key(a), key(b), "{a:?} {b:?}");
            if b.hypotheses.is_empty() {
                continue;
            }
            let sum: f64 = b.hypotheses.iter().map(|h| h.weight).sum();
            assert!((sum - 1.0).abs() < 1e-4, "{b:?}");
            let top = top_hypothesis(&b.hypotheses).unwrap();
            assert!((top.d - 9.0).abs() < 0.5, "{b:?}");
            assert!(true_weight(b) >= true_weight(a) - 1e-4, "{a:?} {b:?}");
            if a.hypotheses.len() > 1 && true_weight(b) > true_weight(a) + 0.01 {
                gained += 1;
            }
        }
        assert!(gained >= 2, "{:?} {:?}", plain.segments, relaxed.segments);
    }

    /// At board scale: a 640×480 pair with 18 px disparity resampled to
    /// 320×240 runs in the board's instance and matches at 9 px; a frame
    /// with more edges than the board's segment table overflows there
    /// but not in the large instance of the same width.
    #[test]
    fn board_instance_matches_the_resampled_pair_and_has_the_board_capacity() {
        use crate::board::board_scene;
        let s = board_scene(&bars(640, 480, 18));
        assert_eq!((s.left.width, s.left.height), (320, 240));
        assert_eq!(s.gt.get(100, 100), Some(9.0));
        assert_eq!(s.disparity_range(), (1.0, 16.0)); // ceil(31 / 2)
        let board = CoreOptions {
            board: true,
            preset: Preset::RealCameraBoard,
            ..CoreOptions::default()
        };
        let (run, _) = run_core(&s, &board, 0).unwrap();
        assert_eq!(run.instance_width, 320);
        assert_eq!(run.config.thresholds, {
            let mut t = Thresholds::REAL_CAMERA_BOARD;
            t.d_min = 1.0;
            t.d_max = 16.0;
            t
        });
        assert_eq!(run.segments.len(), 4, "{:?}", run.summary);
        for seg in &run.segments {
            let best = top_hypothesis(&seg.hypotheses).unwrap();
            assert!((best.d - 9.0).abs() < 0.1, "{best:?}");
        }
        // Bands of 20 rows of 50 three-pixel bars (period 6), each band
        // shifted by 2 px: 100 edges a row (within the chain table) and 100
        // segments per band and camera, enough bands to pass the board's
        // segment table.
        let bands = QVGA_SEGMENTS / 100 + 1;
        let h = 20 * bands;
        let mut dense = bars(320, h, 3);
        for img in [&mut dense.left, &mut dense.right] {
            for v in 0..h {
                let shift = 2 * (v / 20);
                for u in 0..320 {
                    let dark = (10..310).contains(&u) && (u + 6 - shift % 6) % 6 < 3;
                    img.data[v * 320 + u] = if dark { 40 } else { 200 };
                }
            }
        }
        let (small, _) = run_core(&dense, &board, 0).unwrap();
        let (large, _) = run_core(&dense, &CoreOptions::default(), 0).unwrap();
        let c = small.summary.counters;
        assert!(
            c.left.segment_overflow > 0 && c.right.segment_overflow > 0,
            "{c:?}"
        );
        assert_eq!(usize::from(small.summary.segments_left), QVGA_SEGMENTS);
        assert_eq!(large.summary.counters.overflows(), 0);
        assert!(usize::from(large.summary.segments_left) > QVGA_SEGMENTS);
        // The board instance refuses a scene of another width.
        assert!(run_core(&bars(300, 4, 3), &board, 0)
            .unwrap_err()
            .contains("300"));
    }

    #[test]
    fn instance_widths_cover_up_to_1390() {
        assert_eq!(instance_width(384), Some(384));
        assert_eq!(instance_width(300), Some(320));
        assert_eq!(instance_width(742), Some(1024));
        assert_eq!(instance_width(1390), Some(1390));
        assert_eq!(instance_width(1391), None);
    }

    #[test]
    fn padded_synthetic_bars_are_matched_at_their_disparity() {
        let s = bars(300, 60, 9);
        let (run, times) = run_core(&s, &CoreOptions::default(), 1).unwrap();
        assert_eq!(run.instance_width, 320);
        assert_eq!(times.len(), 1);
        let t = times[0];
        assert!(t.rows > 0.0 && t.finish > 0.0 && t.scan > 0.0, "{t:?}");
        assert_eq!(t.total(), t.rows + t.finish);
        // Four vertical edges (two per bar), each matched at d = 9.
        assert_eq!(run.segments.len(), 4, "{:?}", run.summary);
        for seg in &run.segments {
            let best = top_hypothesis(&seg.hypotheses).unwrap();
            assert!((best.d - 9.0).abs() < 0.1, "{best:?}");
            assert!(best.sigma_d > 0.0);
        }
        assert_eq!(run.config.thresholds.d_max, 31.0);
        let wide = bars(1500, 4, 3);
        assert!(run_core(&wide, &CoreOptions::default(), 0)
            .unwrap_err()
            .contains("1500"));
    }
}

//! End-to-end: the firmware core on the shared real stereo pairs, scored
//! against their ground truth, with sane bounds that a broken
//! loader, ground-truth rule or core would violate. The OpenCV peer is
//! checked when it is installed (`cargo xtask setup`).

use glance::cli::eval::StereoArgs;
use glance_eval::board::board_d_max;
use glance_eval::peer::{self, PeerScene};
use glance_eval::report::evaluate;
use glance_eval::run::{run_core, CoreOptions};
use glance_eval::scene::{data_dir, Scene};

use glance_tests::qemu::{repo_root, skip};

const SCENES: &[&str] = &["tsukuba", "teddy", "motorcycle", "books"];

fn load(test: &str) -> Option<Vec<Scene>> {
    let dir = data_dir(&repo_root());
    if !SCENES
        .iter()
        .all(|s| dir.join(s).join("calib.txt").is_file())
    {
        skip(test, &format!("no stereo data in {}", dir.display()));
        return None;
    }
    Some(
        SCENES
            .iter()
            .map(|s| Scene::load(&dir.join(s)).expect("shared scene loads"))
            .collect(),
    )
}

#[test]
fn shared_scenes_load_with_their_documented_ground_truth() {
    let Some(scenes) = load("shared_scenes_load_with_their_documented_ground_truth") else {
        return;
    };
    // Ranges and unknown fractions documented in the data's README/SOURCE.
    let expect = [
        ("tsukuba", 384, 288, 5.0, 14.0, 0.207),
        ("teddy", 450, 375, 12.5, 52.75, 0.0202),
        ("motorcycle", 741, 500, 7.19, 59.91, 0.0735),
        ("books", 1390, 1110, 9.0, 222.0, 0.0094),
    ];
    for (s, (name, w, h, lo, hi, unknown)) in scenes.iter().zip(expect) {
        assert_eq!(s.name, name);
        assert_eq!((s.left.width, s.left.height), (w, h), "{name}");
        let (glo, ghi) = s.gt.range().expect("ground truth has values");
        assert!((f64::from(glo) - lo).abs() < 0.01, "{name}: min {glo}");
        assert!((f64::from(ghi) - hi).abs() < 0.01, "{name}: max {ghi}");
        let u = 1.0 - s.gt.known_fraction();
        assert!((u - unknown).abs() < 0.002, "{name}: unknown {u}");
    }
    assert_eq!(scenes[3].dmin, Some(200.0));
}

#[test]
fn core_on_shared_scenes_has_sane_metrics() {
    let Some(scenes) = load("core_on_shared_scenes_has_sane_metrics") else {
        return;
    };
    // A fixed σ_e² (the calibration itself runs in `glance eval stereo`).
    let opts = CoreOptions {
        sigma_e2: Some(0.5),
        ..CoreOptions::default()
    };
    for s in &scenes {
        let (run, _) = run_core(s, &opts, 0).expect("core runs");
        for seg in &run.segments {
            if !seg.hypotheses.is_empty() {
                let w: f64 = seg.hypotheses.iter().map(|h| h.weight).sum();
                assert!((w - 1.0).abs() < 1e-4, "{}: weights sum to {w}", s.name);
            }
            for h in &seg.hypotheses {
                let (lo, hi) = s.disparity_range();
                assert!(
                    h.d >= lo - 1e-3 && h.d <= hi + 1e-3,
                    "{}: d {}",
                    s.name,
                    h.d
                );
                assert!(
                    h.sigma_d > 0.0 && h.sigma_d < 2.0,
                    "{}: σ_d {}",
                    s.name,
                    h.sigma_d
                );
            }
        }
        assert_eq!(run.summary.counters.overflows(), 0, "{}", s.name);
        let e = evaluate(s, &run);
        let m = &e.metrics;
        eprintln!("{}: {m:?}", s.name);
        assert!(m.segments >= 50, "{}: {} segments", s.name, m.segments);
        assert!(m.with_gt * 10 >= m.segments * 7, "{}: {m:?}", s.name);
        // Far above chance (a wrong ground-truth scale or sign would give
        // almost no correct hypotheses), and top-1 accuracy within recall.
        assert!(
            m.recall >= 0.3 && m.recall <= 1.0,
            "{}: recall {}",
            s.name,
            m.recall
        );
        assert!(1.0 - m.top1_error <= m.recall + 1e-12, "{}", s.name);
        assert!(
            1.0 - m.top1_error >= 0.2,
            "{}: top-1 error {}",
            s.name,
            m.top1_error
        );
        assert!(m.mean_true_weight > 0.2 && m.mean_true_weight <= m.recall + 1e-9);
        assert!(m.z_count >= 20, "{}: {m:?}", s.name);
        assert!(
            m.z_std.is_finite() && m.z_std > 0.2 && m.z_std < 5.0,
            "{}: {m:?}",
            s.name
        );
        assert!(e.pixels.len() >= m.with_gt * 5, "{}", s.name);
        // Occlusion from the ground truth: a subset of the segments with
        // ground truth (most are visible on these pairs), and the recalled
        // visible ones are among the recalled ones.
        assert!(
            m.visible <= m.with_gt && m.visible * 10 >= m.with_gt * 9,
            "{}: {m:?}",
            s.name
        );
        assert!(
            m.recall_visible * m.visible as f64 <= m.recall * m.with_gt as f64 + 1e-9,
            "{}: {m:?}",
            s.name
        );
    }
}

#[test]
fn opencv_peer_reports_sgbm_and_fld_on_the_same_images() {
    let test = "opencv_peer_reports_sgbm_and_fld_on_the_same_images";
    let Some(scenes) = load(test) else {
        return;
    };
    let py = peer::python();
    let ok = std::process::Command::new(&py)
        .args(["-c", "import cv2; cv2.ximgproc.createFastLineDetector()"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        skip(
            test,
            &format!(
                "{} cannot import cv2.ximgproc (run cargo xtask setup)",
                py.display()
            ),
        );
        return;
    }
    let s = &scenes[0]; // tsukuba: small and fast
    let (run, _) = run_core(s, &CoreOptions::default(), 0).expect("core runs");
    let e = evaluate(s, &run);
    let ps = [PeerScene {
        name: &s.name,
        left: &s.left,
        right: &s.right,
        ndisp: 15,
        segments_gt: e.segments_gt.clone(),
        pixels: e.pixels.clone(),
    }];
    let r = peer::run(&ps, true, 1).expect("peer runs");
    let p = &r.scenes[0];
    assert_eq!(p.name, "tsukuba");
    assert_eq!(p.sgbm_pixels, Some(e.pixels.len()));
    let bad = p.sgbm_bad1.expect("bad-1 rate");
    // SGBM is a competent matcher on Tsukuba: neither perfect nor broken.
    assert!(bad > 0.0 && bad < 0.5, "SGBM bad-1 {bad}");
    assert!(p.fld_mpx_s > 0.0 && p.fld_lines_left > 50, "{p:?}");
}

/// `glance eval stereo --board` on one real scene (tsukuba): the pair runs
/// at 320×240 in the board's instance with the board preset, the range is
/// the scaled one, and the overflow counters are reported.
#[test]
fn board_scale_eval_runs_on_a_real_scene_at_320_by_240() {
    let test = "board_scale_eval_runs_on_a_real_scene_at_320_by_240";
    let Some(scenes) = load(test) else {
        return;
    };
    let s = &scenes[0];
    let dir = s.dir.display().to_string();
    let args = StereoArgs::parse_args(&[&dir, "--board", "--no-peer", "--repeat", "0", "--json"])
        .expect("arguments parse");
    let out = args.evaluate().expect("board evaluation runs");
    let obj = &out.json.as_array().expect("array")[0];
    assert_eq!(obj["scene"], "tsukuba");
    assert_eq!(
        (obj["width"].as_u64(), obj["height"].as_u64()),
        (Some(320), Some(240))
    );
    assert_eq!(obj["board"], true);
    assert_eq!(obj["preset"], "real-camera-board");
    let ndisp = s.calib.ndisp.expect("tsukuba has ndisp");
    assert_eq!(
        obj["d_max"].as_f64(),
        Some(f64::from(board_d_max(ndisp, 384)))
    );
    // The board's table holds at most QVGA_SEGMENTS segments per camera.
    let cap = glance_firmware::QVGA_SEGMENTS as u64;
    let segments = obj["segments"].as_u64().expect("segments");
    assert!(segments > 20 && segments <= cap, "{obj}");
    assert!(
        obj["segments_right"].as_u64().expect("right") <= cap,
        "{obj}"
    );
    for key in [
        "segments_dropped_left",
        "segments_dropped_right",
        "unmatched",
    ] {
        assert!(obj[key].is_u64(), "{key}: {obj}");
    }
    let recall = obj["recall"].as_f64().expect("recall");
    assert!(recall > 0.3 && recall <= 1.0, "{obj}");
    assert!(
        out.markdown.contains("| tsukuba | 320×240 |"),
        "{}",
        out.markdown
    );
}

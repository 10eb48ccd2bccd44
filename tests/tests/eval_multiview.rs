//! End-to-end: `glance eval multiview` on the shared multi-view set
//! (Middlebury 2005 *Books*, seven views 40 mm apart) at board scale: the
//! three rig positions through the board's instance of the firmware core,
//! fused in one world frame, judged by the ground truth of views 1 and 5,
//! the disambiguation model's predictions and the planner's choice checked
//! against the real captures. Bounds a broken geometry, truth rule, fusion
//! or prediction would violate. Skipped (and reported) without the data.

use glance::cli::multiview::MultiviewArgs;
use glance_eval::multiview::data_dir;
use glance_eval::peer;

use glance_tests::qemu::{repo_root, skip};

#[test]
fn books_at_board_scale_fuse_three_positions_and_check_the_predictions() {
    let test = "books_at_board_scale_fuse_three_positions_and_check_the_predictions";
    let dir = data_dir(&repo_root()).join("books");
    if !dir.join("calib.txt").is_file() {
        skip(test, &format!("no multi-view data in {}", dir.display()));
        return;
    }
    let svg = std::env::temp_dir().join(format!("glance-mv-books-{}", std::process::id()));
    let d = dir.display().to_string();
    let s = svg.display().to_string();
    let args = MultiviewArgs::parse_args(&[&d, "--board", "--no-peer", "--svg-dir", &s])
        .expect("arguments parse");
    let out = args.evaluate().expect("the evaluation runs");
    let e = &out.sets[0];
    assert_eq!((e.width, e.height, e.board), (320, 240, true));
    assert_eq!(e.preset, "real-camera-board");
    let positions: Vec<(usize, f64)> = e.pairs.iter().map(|p| (p.position, p.offset_mm)).collect();
    assert_eq!(positions, vec![(0, -40.0), (1, 0.0), (2, 40.0)]);
    for p in &e.pairs {
        // The board's table holds at most QVGA_SEGMENTS segments per camera.
        assert!(
            p.mixtures >= 20 && p.segments <= glance_firmware::QVGA_SEGMENTS,
            "{p:?}"
        );
    }
    assert_eq!(e.order, vec![1, 0, 2]);
    assert_eq!(e.steps.len(), 3);
    let (first, last) = (&e.steps[0], &e.steps[2]);
    // The first look is the single pair; most of its features have a true
    // hypothesis by the ground truth of views 1 and 5.
    assert_eq!(e.single_pair_top1_error, first.top1_error);
    assert!(first.judged * 10 >= first.features * 8, "{first:?}");
    assert!(first.top1_error.expect("judged") < 0.4, "{first:?}");
    assert!(first.ambiguous_after >= 1, "{first:?}");
    // The later looks find the same segments at the same world points.
    for s in &e.steps[1..] {
        assert!(s.associated * 2 >= s.associated + s.created, "{s:?}");
    }
    // True hypotheses kept, some false ones refuted, the first look's
    // features no worse for the fusion.
    assert!(last.true_hypotheses >= 30, "{last:?}");
    assert!(
        last.true_refuted.expect("true hypotheses") <= 0.05,
        "{last:?}"
    );
    assert!(
        last.false_refuted.expect("false hypotheses") >= 0.15,
        "{last:?}"
    );
    assert!(
        last.top1_error.expect("judged") <= first.top1_error.expect("judged") + 0.02,
        "{:?}",
        e.steps
    );
    assert!(last.z_std.is_some_and(|z| z > 0.3 && z < 4.0), "{last:?}");
    // Every ambiguous feature against both other positions; where the
    // capture saw the feature again the model predicted its resolution.
    let p = &e.prediction;
    assert_eq!(p.confusion.total(), 2 * p.features.len(), "{p:?}");
    assert_eq!(p.confusion.total(), p.reobserved.total() + p.not_reobserved);
    assert!(p.reobserved.total() >= 3, "{p:?}");
    assert!(p.reobserved.agreement().expect("cases") >= 0.7, "{p:?}");
    // The planner chooses another position for some gap; the plans whose
    // predicted features the capture saw again are confirmed.
    let plans = &e.planning;
    assert!(plans.observe >= 1, "{plans:?}");
    for g in plans.gaps.iter().filter(|g| g.chosen.is_some()) {
        assert!(matches!(g.chosen, Some(0) | Some(2)), "{g:?}");
        assert!(!g.predicted.is_empty(), "{g:?}");
    }
    let seen = plans.observe - plans.unconfirmed_not_seen_again;
    assert!(2 * plans.confirmed >= seen, "{plans:?}");
    // The figures: one per look and the looks side by side.
    assert_eq!(e.figures.len(), 4, "{:?}", e.figures);
    for f in &e.figures {
        let text = std::fs::read_to_string(f).expect("figure written");
        assert!(
            text.starts_with("<svg") && text.contains("<polygon"),
            "{}",
            f.display()
        );
    }
    let json = &out.json[0];
    for key in [
        "single_pair_top1_error",
        "sgbm_bad1",
        "steps",
        "best_order",
        "prediction",
        "planning",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
    assert!(out.markdown.contains("| 3 | 2 (+40) |"), "{}", out.markdown);
    let _ = std::fs::remove_dir_all(&svg);
}

/// With the OpenCV peer: SGBM's bad-1 on the reference pair, at every
/// segment's pixels (as `glance eval stereo --board` measures it on the
/// same pair) and at the pixels of the segments that became features.
#[test]
fn books_at_board_scale_put_sgbm_beside_the_fused_map() {
    let test = "books_at_board_scale_put_sgbm_beside_the_fused_map";
    let dir = data_dir(&repo_root()).join("books");
    if !dir.join("calib.txt").is_file() {
        skip(test, &format!("no multi-view data in {}", dir.display()));
        return;
    }
    let py = peer::python();
    let ok = std::process::Command::new(&py)
        .args(["-c", "import cv2; cv2.ximgproc.createFastLineDetector()"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        let why = format!(
            "{} cannot import cv2.ximgproc (run cargo xtask setup)",
            py.display()
        );
        skip(test, &why);
        return;
    }
    let d = dir.display().to_string();
    let args = MultiviewArgs::parse_args(&[&d, "--board"]).expect("arguments parse");
    let e = &args.evaluate().expect("the evaluation runs").sets[0];
    let features = e.sgbm_bad1.expect("SGBM at the features' pixels");
    let segments = e
        .sgbm_bad1_segments
        .expect("SGBM at every segment's pixels");
    assert!(features > 0.0 && features < 0.6, "{features}");
    assert!(segments > 0.0 && segments < 0.6, "{segments}");
    assert!(e.opencv_version.is_some());
}

/// Bad input is an error that names the file, not a panic.
#[test]
fn multiview_refuses_a_folder_without_a_set_by_name() {
    let root = std::env::temp_dir().join(format!("glance-mv-empty-{}", std::process::id()));
    std::fs::create_dir_all(&root).expect("temp dir");
    let d = root.display().to_string();
    let args = MultiviewArgs::parse_args(&[&d, "--no-peer"]).expect("arguments parse");
    let e = args.evaluate().err().expect("no set there");
    assert!(e.contains(&d) && e.contains("not a multi-view set"), "{e}");
    assert!(MultiviewArgs::parse_args(&[&d, "--gap", "3"]).is_err());
    let _ = std::fs::remove_dir_all(&root);
}

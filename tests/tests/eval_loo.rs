//! End-to-end: the tuning protocol (`glance eval stereo --loo`) on the
//! eight developer scenes, at board scale and at full size, with bounds at
//! the measured figures (docs/evaluation.md) that a regression in the
//! matcher, the error model or "none of these" would cross; and the
//! presets are the protocol's in-sample choice.

use serde_json::Value;

use glance::cli::eval::StereoArgs;
use glance_eval::scene::data_dir;
use glance_firmware::Thresholds;

use glance_tests::qemu::{repo_root, skip};

const SCENES: &[&str] = &[
    "aloe",
    "baby1",
    "books",
    "bowling1",
    "flowerpots",
    "motorcycle",
    "teddy",
    "tsukuba",
];

fn run(test: &str, board: bool) -> Option<Vec<Value>> {
    let dir = data_dir(&repo_root());
    if !SCENES
        .iter()
        .all(|s| dir.join(s).join("calib.txt").is_file())
    {
        skip(
            test,
            &format!("no stereo data (eight scenes) in {}", dir.display()),
        );
        return None;
    }
    let dir = dir.display().to_string();
    let mut args = vec![dir.as_str(), "--loo", "--no-peer"];
    if board {
        args.push("--board");
    }
    let out = StereoArgs::parse_args(&args)
        .expect("arguments parse")
        .evaluate_loo()
        .expect("the protocol runs");
    let rows = out.json.as_array().expect("an array").clone();
    assert_eq!(rows.len(), SCENES.len());
    assert!(
        out.markdown.contains("Leave-one-scene-out"),
        "{}",
        out.markdown
    );
    Some(rows)
}

fn f(row: &Value, key: &str) -> f64 {
    row[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is a number: {row}"))
}

fn counted(rows: &[Value]) -> Vec<&Value> {
    rows.iter().filter(|r| r["counted"] == true).collect()
}

/// The preset carries exactly what the protocol chose on all scenes.
fn preset_is_the_choice(row: &Value, th: &Thresholds, corr_var: f64) {
    let setting = format!(
        "n_min_right={} r_max_right={} c_max_right={}",
        th.n_min_right, th.r_max_right, th.c_max_right
    );
    assert_eq!(row["setting"], setting.as_str(), "{row}");
    let fitted = row["none_weights"].as_array().expect("weights");
    for (w, p) in fitted.iter().zip(th.none.w.iter()) {
        let w = w.as_f64().expect("a weight");
        assert!(
            (w - f64::from(*p)).abs() < 2e-3,
            "fit {fitted:?} preset {:?}",
            th.none.w
        );
    }
    let c = f(row, "corr_var");
    assert!(
        (c - corr_var).abs() < 0.02 * corr_var,
        "corr_var {c} vs {corr_var}"
    );
}

#[test]
fn the_protocol_at_board_scale_keeps_its_measured_figures() {
    let Some(rows) = run(
        "the_protocol_at_board_scale_keeps_its_measured_figures",
        true,
    ) else {
        return;
    };
    let th = Thresholds::REAL_CAMERA_BOARD;
    preset_is_the_choice(&rows[0], &th, f64::from(th.corr_var));
    let counted = counted(&rows);
    assert_eq!(counted.len(), 5, "baby1, books, motorcycle, teddy, tsukuba");
    let mean = |k: &str| counted.iter().map(|r| f(r, k)).sum::<f64>() / counted.len() as f64;
    // Measured: 80.1 % in-sample, 78.1 % left out.
    assert!(mean("recall") >= 0.77, "{}", mean("recall"));
    assert!(mean("loo_recall") >= 0.75, "{}", mean("loo_recall"));
    for r in &counted {
        let z = f(r, "loo_z_std");
        assert!((0.75..=1.3).contains(&z), "{r}");
        assert!(f(r, "recall_ceiling") >= f(r, "recall") - 1e-12, "{r}");
    }
    // "None of these" beats the base rate on all but one scene, in-sample
    // and left out (tsukuba, with almost no misses: 0.023 against 0.022
    // and 0.042 against 0.033).
    for prefix in ["", "loo_"] {
        let beaten = counted
            .iter()
            .filter(|r| {
                f(r, &format!("{prefix}none_brier")) < f(r, &format!("{prefix}none_base_brier"))
            })
            .count();
        assert!(
            beaten + 1 >= counted.len(),
            "{prefix}: {beaten} of {}",
            counted.len()
        );
    }
}

#[test]
fn the_protocol_at_full_size_keeps_its_measured_figures() {
    let Some(rows) = run(
        "the_protocol_at_full_size_keeps_its_measured_figures",
        false,
    ) else {
        return;
    };
    let th = Thresholds::REAL_CAMERA;
    // At full size corr_var = κ (W / 640 px): check κ, not a scene's value.
    let kappa = f(&rows[0], "corr_var_kappa");
    assert_eq!(f(&rows[0], "corr_var_exponent"), 1.0);
    assert!((0.05..0.2).contains(&kappa), "{kappa}");
    preset_is_the_choice(&rows[0], &th, f(&rows[0], "corr_var"));
    let counted = counted(&rows);
    assert_eq!(counted.len(), 7, "every scene but flowerpots");
    for r in &counted {
        assert!(f(r, "loo_none_brier") < f(r, "loo_none_base_brier"), "{r}");
        let z = f(r, "loo_z_std");
        assert!((0.78..=1.25).contains(&z), "{r}");
        assert!(f(r, "loo_z_within_2") >= 0.85, "{r}");
        assert!(f(r, "loo_recall") >= 0.7, "{r}");
    }
}

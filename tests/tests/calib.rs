//! `--calib` end to end: the demo through the calibration samples made
//! with OpenCV (`scripts/calibration_samples.py`). The simulated rig's own
//! calibration, read from OpenCV's and from ROS's files, gives the demo it
//! gives without one; a calibration for other images is refused.

use std::path::PathBuf;

use glance_model::calibration::{from_opencv, from_ros};
use glance_sim::demo::{run, DemoOptions, DemoReport, DemoScene};

fn sample(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../host/testdata/calib")
        .join(name);
    std::fs::read_to_string(&p).unwrap()
}

fn demo(
    calibration: Option<glance_model::calibration::StereoCalibration>,
) -> Result<DemoReport, String> {
    let mut opts = DemoOptions::new(DemoScene::builtin().unwrap());
    opts.calibration = calibration;
    let mut log = Vec::new();
    run(&opts, &mut log).map(|r| r.report)
}

/// The whole report as JSON.
fn comparable(r: &DemoReport) -> serde_json::Value {
    serde_json::to_value(r).unwrap()
}

#[test]
fn calib_the_simulated_rigs_own_calibration_changes_nothing() {
    let plain = demo(None).unwrap();
    assert!(plain.reached_goal);
    let opencv = from_opencv(&sample("sim_qvga_opencv_rectified.yml")).unwrap();
    let ros = from_ros(
        &sample("sim_qvga_ros_left.yaml"),
        &sample("sim_qvga_ros_right.yaml"),
    )
    .unwrap();
    for c in [opencv, ros] {
        let r = demo(Some(c)).unwrap();
        assert_eq!(comparable(&r), comparable(&plain));
    }
}

#[test]
fn calib_for_other_images_is_refused_by_the_demo() {
    let c = from_opencv(&sample("motorcycle_opencv_rectified.yml")).unwrap();
    let e = demo(Some(c)).unwrap_err();
    assert!(e.contains("741×500") && e.contains("320×240"), "{e}");
}

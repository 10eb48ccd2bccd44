use super::*;

macro_rules! sample {
    ($name:literal) => {
        include_str!(concat!("../../../testdata/calib/", $name))
    };
}

fn close(a: &StereoCalibration, b: &StereoCalibration) {
    for (x, y) in [
        (a.f, b.f),
        (a.cx, b.cx),
        (a.cy, b.cy),
        (a.baseline, b.baseline),
    ] {
        assert!((x - y).abs() <= 1e-9, "{a:?} vs {b:?}");
    }
    assert_eq!(a.size, b.size);
}

#[test]
fn opencv_and_ros_samples_give_the_same_rig() {
    for (rect, ext, left, right) in [
        (
            sample!("motorcycle_opencv_rectified.yml"),
            sample!("motorcycle_opencv_extrinsics.yml"),
            sample!("motorcycle_ros_left.yaml"),
            sample!("motorcycle_ros_right.yaml"),
        ),
        (
            sample!("sim_qvga_opencv_rectified.yml"),
            sample!("sim_qvga_opencv_extrinsics.yml"),
            sample!("sim_qvga_ros_left.yaml"),
            sample!("sim_qvga_ros_right.yaml"),
        ),
    ] {
        let a = from_opencv(rect).unwrap();
        let b = from_opencv(ext).unwrap();
        let c = from_ros(left, right).unwrap();
        assert_eq!(a.format, CalibrationFormat::OpenCvRectified);
        assert_eq!(b.format, CalibrationFormat::OpenCvExtrinsics);
        assert_eq!(c.format, CalibrationFormat::RosCameraInfo);
        close(&a, &b);
        close(&a, &c);
        assert_eq!(from_texts(&[left, right]).unwrap(), c);
    }
    // The motorcycle scene: its calib.txt's baseline, 193.001 mm.
    let m = from_opencv(sample!("motorcycle_opencv_rectified.yml")).unwrap();
    assert!((m.baseline - 0.193001).abs() < 1e-12);
    assert_eq!(m.size, Some((741, 500)));
    // The demo's simulated rig, exactly.
    let s = from_opencv(sample!("sim_qvga_opencv_extrinsics.yml")).unwrap();
    let rig = s.apply(&Rig::default());
    assert_eq!(rig, Rig::default());
}

#[test]
fn a_rotated_rig_is_refused() {
    let e = from_opencv(sample!("motorcycle_opencv_rotated.yml")).unwrap_err();
    assert_eq!(e.field, "R");
    assert!(e.message.contains("rotated by 1.0000°"), "{e}");
    assert!(e.message.contains("not a rectified rig"), "{e}");
}

#[test]
fn the_opencv_1_0_header_and_tags_are_read() {
    let text = sample!("sim_qvga_opencv_rectified.yml").replacen("%YAML 1.2", "%YAML:1.0", 1);
    assert!(text.starts_with("%YAML:1.0"));
    let a = from_opencv(&text).unwrap();
    assert_eq!((a.f, a.baseline), (320.0, 0.15));
}

fn rectified(p2: &str) -> String {
    format!(
        "%YAML:1.0\n---\nimage_width: 320\nimage_height: 240\n\
         P1: !!opencv-matrix\n   rows: 3\n   cols: 4\n   dt: d\n   data: [ 320., 0., 159.5, 0., 0., 320., 119.5, 0., 0., 0., 1., 0. ]\n\
         P2: !!opencv-matrix\n   rows: 3\n   cols: 4\n   dt: d\n   data: [ {p2} ]\n"
    )
}

#[test]
fn offsets_and_bad_files_are_refused_naming_the_field() {
    let ok = rectified("320., 0., 159.5, -48., 0., 320., 119.5, 0., 0., 0., 1., 0.");
    let c = from_opencv(&ok).unwrap();
    assert!((c.baseline - 0.15).abs() < 1e-15);
    let cases = [
        // Vertical offset: T_y = 0.01 m on a 0.15 m baseline.
        (
            rectified("320., 0., 159.5, -48., 0., 320., 119.5, 3.2, 0., 0., 1., 0."),
            "P2",
            "along y",
        ),
        // The principal point rows differ by 2 px.
        (
            rectified("320., 0., 159.5, -48., 0., 320., 121.5, 0., 0., 0., 1., 0."),
            "P2",
            "vertical offset",
        ),
        // A disparity offset of 10 px.
        (
            rectified("320., 0., 169.5, -48., 0., 320., 119.5, 0., 0., 0., 1., 0."),
            "P2",
            "CALIB_ZERO_DISPARITY",
        ),
        // The baseline in millimetres.
        (
            rectified("320., 0., 159.5, -48000., 0., 320., 119.5, 0., 0., 0., 1., 0."),
            "P2",
            "metres",
        ),
        // The right camera on the left.
        (
            rectified("320., 0., 159.5, 48., 0., 320., 119.5, 0., 0., 0., 1., 0."),
            "P2",
            "right of the left",
        ),
        // Another focal length.
        (
            rectified("330., 0., 159.5, -49.5, 0., 330., 119.5, 0., 0., 0., 1., 0."),
            "P2",
            "focal length",
        ),
        // Too few numbers.
        (rectified("320., 0., 159.5"), "P2", "3 numbers"),
        ("a: [1, 2".to_string(), "OpenCV file", "not YAML"),
        (
            "image_width: 3\n".to_string(),
            "OpenCV file",
            "needs P1 and P2",
        ),
    ];
    for (text, field, words) in cases {
        let e = from_opencv(&text).unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.message.contains(words), "{e}");
    }
    // Distortion that moves a corner by pixels.
    let d = sample!("sim_qvga_opencv_extrinsics.yml").replacen(
        "D1: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]",
        "D1: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.2, 0.05, 0., 0., 0. ]",
        1,
    );
    assert_ne!(d, sample!("sim_qvga_opencv_extrinsics.yml"));
    let e = from_opencv(&d).unwrap_err();
    assert_eq!(e.field, "D1");
    assert!(e.message.contains("distortion"), "{e}");
    // ROS: a rectification rotation names its side.
    let rot = sample!("sim_qvga_ros_right.yaml").replacen(
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]",
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [0.9998476951563913, 0.0, 0.01745240643728351, 0.0, 1.0, 0.0, -0.01745240643728351, 0.0, 0.9998476951563913]",
        1,
    );
    let e = from_ros(sample!("sim_qvga_ros_left.yaml"), &rot).unwrap_err();
    assert_eq!(e.field, "right rectification_matrix");
    assert!(e.message.contains("rotated by 1.0000°"), "{e}");
    let e = from_texts(&[]).unwrap_err();
    assert_eq!(e.field, "--calib");
}

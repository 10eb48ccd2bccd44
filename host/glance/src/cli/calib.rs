//! `--calib FILE [--calib FILE]` of `glance daemon`, `glance demo` and
//! `glance eval stereo`: one OpenCV `cv::FileStorage` YAML file, or the
//! left and right ROS `camera_info` files, read into the rectified rig
//! (`glance_model::calibration`).

use std::path::PathBuf;

use glance_model::calibration::{from_texts, StereoCalibration};

/// Read the calibration the `--calib` files give (`None` when none is
/// given); an error names the files and the field.
pub fn read(files: &[PathBuf]) -> Result<Option<StereoCalibration>, String> {
    if files.is_empty() {
        return Ok(None);
    }
    let texts = files
        .iter()
        .map(|p| std::fs::read_to_string(p).map_err(|e| format!("--calib {}: {e}", p.display())))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
    let names: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
    from_texts(&refs)
        .map(Some)
        .map_err(|e| format!("--calib {}: {e}", names.join(" + ")))
}

/// The help text of `--calib`.
pub const HELP: &str = "Rig calibration: one OpenCV cv::FileStorage YAML file (P1/P2, or K1/D1/K2/D2/R/T), or --calib LEFT --calib RIGHT for a ROS camera_info pair; a rig that is not rectified is refused";

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../testdata/calib")
            .join(name)
    }

    #[test]
    fn files_are_read_and_errors_name_them() {
        assert_eq!(read(&[]).unwrap(), None);
        let c = read(&[sample("sim_qvga_opencv_rectified.yml")])
            .unwrap()
            .unwrap();
        assert_eq!((c.f, c.cx, c.cy, c.baseline), (320.0, 159.5, 119.5, 0.15));
        let ros = read(&[
            sample("sim_qvga_ros_left.yaml"),
            sample("sim_qvga_ros_right.yaml"),
        ])
        .unwrap()
        .unwrap();
        assert_eq!((ros.f, ros.baseline), (c.f, c.baseline));
        let e = read(&[sample("motorcycle_opencv_rotated.yml")]).unwrap_err();
        assert!(
            e.contains("motorcycle_opencv_rotated.yml") && e.contains("R: "),
            "{e}"
        );
        let e = read(&[sample("no-such-file.yml")]).unwrap_err();
        assert!(e.contains("no-such-file.yml"), "{e}");
    }
}

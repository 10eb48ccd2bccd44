#!/usr/bin/env python3
"""Regenerate the calibration samples of host/testdata/calib with OpenCV.

    .xtask/py/bin/python3 scripts/calibration_samples.py [STEREO_DATA]

STEREO_DATA defaults to $GLANCE_STEREO_DATA or ../shared/data/stereo. Two
rigs: the `motorcycle` scene's own calibration (its calib.txt: cam0, cam1,
baseline in mm, image size), and the demo's simulated QVGA rig (f 320 px,
principal point (159.5, 119.5), b 0.15 m). For each, OpenCV's
cv2.stereoRectify (CALIB_ZERO_DISPARITY, alpha 0, no distortion, R = I,
T = (-b, 0, 0) in metres) gives the rectified rig, written three ways:

  <rig>_opencv_rectified.yml   cv::FileStorage: R1, R2, P1, P2, Q, image size
  <rig>_opencv_extrinsics.yml  cv::FileStorage: K1, D1, K2, D2, R, T of the
                               rectified cameras (what cv2.stereoCalibrate
                               reports for an already rectified rig)
  <rig>_ros_left.yaml, <rig>_ros_right.yaml
                               ROS camera_info pair (camera_calibration's
                               format): K, D, R, P of each camera

and one rig that is NOT rectified, refused by glance:

  motorcycle_opencv_rotated.yml  the motorcycle cameras with the right one
                                 yawed by 1 degree (R = Rodrigues(0, 1 deg, 0)),
                                 K1, D1, K2, D2, R, T and stereoRectify's
                                 R1, R2, P1, P2.
"""
import os
import sys

import cv2
import numpy as np


def calib_txt(path):
    kv = {}
    for line in open(path):
        line = line.strip()
        if line and not line.startswith("#") and "=" in line:
            k, v = line.split("=", 1)
            kv[k.strip()] = v.strip()

    def mat(s):
        rows = [r.split() for r in s.strip("[]").split(";")]
        return np.array(rows, dtype=np.float64)

    return (
        mat(kv["cam0"]),
        mat(kv["cam1"]),
        float(kv["baseline"]) / 1000.0,
        (int(kv["width"]), int(kv["height"])),
    )


def rectify(k1, k2, r, t, size):
    d = np.zeros(5)
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
        k1, d, k2, d, size, r, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0
    )
    return r1, r2, p1, p2, q


def write_fs(path, size, **mats):
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    for k, v in mats.items():
        fs.write(k, np.asarray(v, dtype=np.float64))
    fs.release()


def ros_matrix(name, m):
    m = np.asarray(m, dtype=np.float64)
    rows, cols = m.shape if m.ndim == 2 else (1, m.size)
    data = ", ".join(repr(float(x)) for x in m.flatten())
    return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"


def write_ros(path, name, size, k, r, p):
    with open(path, "w") as f:
        f.write(f"image_width: {size[0]}\nimage_height: {size[1]}\ncamera_name: {name}\n")
        f.write(ros_matrix("camera_matrix", k))
        f.write("distortion_model: plumb_bob\n")
        f.write(ros_matrix("distortion_coefficients", np.zeros((1, 5))))
        f.write(ros_matrix("rectification_matrix", r))
        f.write(ros_matrix("projection_matrix", p))


def samples(rig, k1, k2, b, size, out):
    r = np.eye(3)
    t = np.array([[-b], [0.0], [0.0]])
    r1, r2, p1, p2, q = rectify(k1, k2, r, t, size)
    base = os.path.join(out, rig)
    write_fs(base + "_opencv_rectified.yml", size, R1=r1, R2=r2, P1=p1, P2=p2, Q=q)
    kr1, kr2 = p1[:, :3], p2[:, :3]
    # The rectified pair as its own calibration: R = I, T along x.
    tr = np.array([[p2[0, 3] / p2[0, 0]], [0.0], [0.0]])
    write_fs(
        base + "_opencv_extrinsics.yml",
        size,
        K1=kr1,
        D1=np.zeros((1, 5)),
        K2=kr2,
        D2=np.zeros((1, 5)),
        R=np.eye(3),
        T=tr,
    )
    write_ros(base + "_ros_left.yaml", rig + "_left", size, kr1, r1, p1)
    write_ros(base + "_ros_right.yaml", rig + "_right", size, kr2, r2, p2)
    print(f"{rig}: f {p1[0, 0]} px, c ({p1[0, 2]}, {p1[1, 2]}) px, b {-p2[0, 3] / p2[0, 0]} m, {size[0]}x{size[1]}")


def main():
    data = sys.argv[1] if len(sys.argv) > 1 else os.environ.get(
        "GLANCE_STEREO_DATA",
        os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "stereo"),
    )
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "host", "testdata", "calib")
    os.makedirs(out, exist_ok=True)
    k1, k2, b, size = calib_txt(os.path.join(data, "motorcycle", "calib.txt"))
    samples("motorcycle", k1, k2, b, size, out)
    sim = np.array([[320.0, 0, 159.5], [0, 320.0, 119.5], [0, 0, 1]])
    samples("sim_qvga", sim, sim, 0.15, (320, 240), out)
    # Not rectified: the right camera yawed by 1 degree.
    r, _ = cv2.Rodrigues(np.array([0.0, np.radians(1.0), 0.0]))
    t = np.array([[-b], [0.0], [0.0]])
    r1, r2, p1, p2, q = rectify(k1, k2, r, t, size)
    write_fs(
        os.path.join(out, "motorcycle_opencv_rotated.yml"),
        size,
        K1=k1,
        D1=np.zeros((1, 5)),
        K2=k2,
        D2=np.zeros((1, 5)),
        R=r,
        T=t,
        R1=r1,
        R2=r2,
        P1=p1,
        P2=p2,
    )
    print("motorcycle_opencv_rotated: R = Rodrigues(0, 1 deg, 0)")


if __name__ == "__main__":
    main()

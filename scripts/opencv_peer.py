#!/usr/bin/env python3
"""OpenCV peer of `glance eval stereo` and `cargo xtask bench core`.

Called by the Rust evaluation in the same run:

    python3 scripts/opencv_peer.py REQUEST.json  > RESPONSE.json

REQUEST.json:
    {"threads": 1, "fld_repeat": 5, "sgbm": true,
     "scenes": [{"name": "tsukuba", "left": "/tmp/.../left.pgm", "right": "/tmp/.../right.pgm",
                 "ndisp": 15,
                 "segments_gt": [d_gt_0, d_gt_1, ...],          # per segment with ground truth, px
                 "pixels": [[segment_index, u, v, d_gt_row], ...]}]}   # the segments' pixels

The grey images are the exact buffers the Rust core saw (binary PGM).

For each scene it reports
  * StereoSGBM's bad-1 rate at the given pixels: |d_sgbm(u, v) - d_gt_row| > 1 px, an invalid SGBM
    pixel counting as bad (Middlebury's convention), and per segment (median SGBM disparity over
    the segment's valid pixels vs the segment's ground truth);
  * FastLineDetector (opencv-contrib ximgproc, default parameters) throughput on the left and the
    right image: best (smallest) of `fld_repeat` timed runs (after one warm-up) of detect(left) +
    detect(right); Mpx/s = 2 * width * height / time.

SGBM parameters: minDisparity 0, numDisparities = ndisp rounded up to a multiple of 16,
blockSize 5, P1 = 8 * 5^2, P2 = 32 * 5^2, disp12MaxDiff 1, uniquenessRatio 10,
speckleWindowSize 100, speckleRange 2, mode MODE_SGBM (OpenCV's documented defaults for grey
images, as in its stereo_match sample).

StereoBM (with every SGBM request, at the same pixels and under the same bad-1 rule as `bm_bad1`,
`bm_invalid`): numDisparities as SGBM's, blockSize 9 (at least 5, odd, and 21 when the image is
wider than 1000 px, as OpenCV's stereo_match sample scales it), prefilter XSOBEL cap 31,
textureThreshold 10, uniquenessRatio 15, speckleWindowSize 100, speckleRange 32,
disp12MaxDiff 1 (the sample's settings).
"""

import json
import sys
import time

import cv2
import numpy as np


def sgbm_disparity(left, right, ndisp):
    num = max(16, ((int(ndisp) + 15) // 16) * 16)
    block = 5
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )
    t0 = time.perf_counter()
    disp = sgbm.compute(left, right)
    secs = time.perf_counter() - t0
    # Fixed point, 4 fractional bits; invalid pixels are below minDisparity.
    d = disp.astype(np.float32) / 16.0
    d[disp < 0] = np.nan
    return d, secs, num


def bm_disparity(left, right, ndisp):
    num = max(16, ((int(ndisp) + 15) // 16) * 16)
    block = 21 if left.shape[1] > 1000 else 9
    bm = cv2.StereoBM_create(numDisparities=num, blockSize=block)
    bm.setPreFilterCap(31)
    bm.setTextureThreshold(10)
    bm.setUniquenessRatio(15)
    bm.setSpeckleWindowSize(100)
    bm.setSpeckleRange(32)
    bm.setDisp12MaxDiff(1)
    disp = bm.compute(left, right)
    d = disp.astype(np.float32) / 16.0
    d[disp < 0] = np.nan
    return d


def bad1_at(d, px, w, h):
    """(bad-1, invalid) of disparity map `d` at the request's pixels."""
    u = np.clip(px[:, 1].astype(np.int64), 0, w - 1)
    v = np.clip(px[:, 2].astype(np.int64), 0, h - 1)
    ds = d[v, u]
    invalid = np.isnan(ds)
    bad = invalid | (np.abs(np.nan_to_num(ds, nan=-1e9) - px[:, 3]) > 1.0)
    return float(bad.mean()), float(invalid.mean())


def fld_time(left, right, repeat):
    fld = cv2.ximgproc.createFastLineDetector()
    lines = fld.detect(left)
    fld.detect(right)
    times = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        fld.detect(left)
        fld.detect(right)
        times.append(time.perf_counter() - t0)
    n_lines = 0 if lines is None else int(len(lines))
    return min(times), n_lines


def load(path):
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"opencv_peer: cannot read {path}")
    return img


def scene(req, sc):
    left = load(sc["left"])
    right = load(sc["right"])
    h, w = left.shape
    out = {"name": sc["name"], "width": w, "height": h}
    if req.get("sgbm", True):
        d, secs, num = sgbm_disparity(left, right, sc["ndisp"])
        px = np.asarray(sc.get("pixels", []), dtype=np.float64).reshape(-1, 4)
        out["sgbm_seconds"] = secs
        out["sgbm_num_disparities"] = num
        if len(px):
            seg = px[:, 0].astype(np.int64)
            u = np.clip(px[:, 1].astype(np.int64), 0, w - 1)
            v = np.clip(px[:, 2].astype(np.int64), 0, h - 1)
            gt = px[:, 3]
            ds = d[v, u]
            invalid = np.isnan(ds)
            bad = invalid | (np.abs(np.nan_to_num(ds, nan=-1e9) - gt) > 1.0)
            out["sgbm_pixels"] = int(len(px))
            out["sgbm_bad1"] = float(bad.mean())
            out["sgbm_invalid"] = float(invalid.mean())
            seg_gt = np.asarray(sc["segments_gt"], dtype=np.float64)
            seg_bad = 0
            for i in range(len(seg_gt)):
                vals = ds[(seg == i) & ~invalid]
                if len(vals) == 0 or abs(float(np.median(vals)) - seg_gt[i]) > 1.0:
                    seg_bad += 1
            out["sgbm_bad1_segment"] = seg_bad / max(1, len(seg_gt))
            out["bm_bad1"], out["bm_invalid"] = bad1_at(
                bm_disparity(left, right, sc["ndisp"]), px, w, h
            )
        else:
            out["bm_bad1"] = None
            out["bm_invalid"] = None
            out["sgbm_pixels"] = 0
            out["sgbm_bad1"] = None
            out["sgbm_invalid"] = None
            out["sgbm_bad1_segment"] = None
    secs, n_lines = fld_time(left, right, int(req.get("fld_repeat", 5)))
    out["fld_seconds"] = secs
    out["fld_lines_left"] = n_lines
    out["fld_mpx_s"] = 2.0 * w * h / secs / 1e6
    return out


def main():
    if len(sys.argv) != 2:
        raise SystemExit("usage: opencv_peer.py REQUEST.json")
    with open(sys.argv[1], encoding="utf-8") as f:
        req = json.load(f)
    threads = int(req.get("threads", 1))
    cv2.setNumThreads(threads)
    res = {
        "opencv_version": cv2.__version__,
        "threads": threads,
        "scenes": [scene(req, sc) for sc in req["scenes"]],
    }
    json.dump(res, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()

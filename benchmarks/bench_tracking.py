"""Per-frame cost of tracking (Viola-Jones + KLT + Kalman) against JPEG decoding of the same frames.

Run: ``python -m benchmarks.bench_tracking [--frames N]``. A robot drives a straight line
in CASE I; its frames are JPEG-encoded once, then each stage is timed per frame (median ms)
and printed with its ratio to decoding the JPEG to gray (the cost every replay pays anyway):
Viola-Jones in a crop at the known scale range, Viola-Jones on the full frame at the known
scale range, Viola-Jones on the full frame at all scales, one KLT step on the crop, one
Kalman predict + update, and the whole RobotTracker.step.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from benchmarks.common import median_ms
from sanav_replay.config import RobotParams, TrackerParams
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.tracking.detector import RobotDetector
from sanav_replay.tracking.kalman import CvKalman
from sanav_replay.tracking.klt import select_features, track_points
from sanav_replay.tracking.tracker import RobotTracker
from sanav_replay.world import Pose2D, load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    n = args.frames
    scenario = load_scenario("case1")
    cam = OverheadCamera(scenario, seed=0)
    cal = cam.true_calibration()
    params = TrackerParams()
    times = cam.frame_times_s(n)
    poses = [Pose2D(0.5 + 0.178 * t, 1.2, 0.0) for t in times]
    jpegs = [cv2.imencode(".jpg", cam.render(p, float(t)), [cv2.IMWRITE_JPEG_QUALITY, 80])[1] for p, t in zip(poses, times, strict=True)]
    grays = [cv2.imdecode(j, cv2.IMREAD_GRAYSCALE) for j in jpegs]
    centres = [tuple(cam.project(p.xy_m)[0]) for p in poses]
    diam = [float(cam.robot_box_px(p)[2]) for p in poses]
    det = RobotDetector.from_params(params)
    boxes = [cam.robot_box_px(p) for p in poses]
    feats = [select_features(g, b, params) for g, b in zip(grays, boxes, strict=True)]

    decode = median_ms(lambda k: cv2.imdecode(jpegs[k % n], cv2.IMREAD_GRAYSCALE), n)
    vj_crop = median_ms(lambda k: det.detect(grays[k % n], diam[k % n], center_px=centres[k % n]), n)
    vj_full = median_ms(lambda k: det.detect(grays[k % n], diam[k % n]), max(n // 5, 5))
    vj_all = median_ms(lambda k: det.classifier.detectMultiScale2(grays[k % n], scaleFactor=1.1, minNeighbors=3),
                        max(n // 10, 3))
    klt = median_ms(lambda k: track_points(grays[k % (n - 1)], grays[k % (n - 1) + 1], feats[k % (n - 1)],
                                            centres[k % (n - 1)], params), n)
    kf = CvKalman(params, np.array(poses[0].xy_m))
    kf_ms = median_ms(lambda k: (kf.predict(1 / 30), kf.update(np.array(poses[k % n].xy_m))), n)
    tracker = RobotTracker(params, cal, RobotParams(), det, scenario.start)
    step_ms = median_ms(lambda k: tracker.step(grays[(k + 1) % n], (k + 1) * 33_333_333, (3.49, 3.49)), n)
    print(f"frames: {n}  (640x480, JPEG q80)")
    rows = [
        ("JPEG decode to gray (baseline)", decode),
        ("Viola-Jones, 160 px crop, known scales", vj_crop),
        ("Viola-Jones, full frame, known scales", vj_full),
        ("Viola-Jones, full frame, all scales", vj_all),
        ("KLT forward-backward on 128 px crop", klt),
        ("Kalman predict + update (cv)", kf_ms),
        ("RobotTracker.step (all of it)", step_ms),
    ]
    for name, ms in rows:
        print(f"{name:<42s} {ms:8.3f} ms   x{ms / decode:6.2f} of decode")


if __name__ == "__main__":
    main()

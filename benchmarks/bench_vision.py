"""Per-frame cost of rendering and obstacle detection against JPEG encode/decode of the same frame.

Run: ``python -m benchmarks.bench_vision [--frames N]``. Prints milliseconds per frame
(median) and ratios to the JPEG baseline (quality 80) measured in the same run.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from benchmarks.common import median_ms
from sanav_replay.config import CameraParams, DetectionParams
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.vision.obstacles import detect_obstacles
from sanav_replay.world import Pose2D, load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--scenario", default="case2")
    args = parser.parse_args()
    n = args.frames

    scenario = load_scenario(args.scenario)
    cam = OverheadCamera(scenario, seed=0)
    calib = cam.true_calibration()
    params = DetectionParams()
    quality = CameraParams().jpeg_quality
    times = cam.frame_times_s(n + 1)
    poses = [Pose2D(0.4 + 2.8 * k / n, 1.2 + 0.3 * np.sin(k / 20), 0.01 * k) for k in range(n + 1)]
    frame = cam.render(poses[0], 0.0)
    jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, quality])[1]

    rows = {
        "jpeg encode (q80)": median_ms(lambda k: cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, quality]), n),
        "jpeg decode": median_ms(lambda k: cv2.imdecode(jpeg, cv2.IMREAD_COLOR), n),
        "render (robot in view)": median_ms(lambda k: cam.render(poses[k], float(times[k])), n),
        "render (no robot)": median_ms(lambda k: cam.render(None, float(times[k])), n),
        "detect obstacles (pixels)": median_ms(lambda k: detect_obstacles(frame, params), n),
        "detect obstacles (+ floor m)": median_ms(lambda k: detect_obstacles(frame, params, calib), n),
    }
    base = rows["jpeg encode (q80)"] + rows["jpeg decode"]
    print(f"{args.scenario}, {frame.shape[1]}x{frame.shape[0]}, {n} frames, cv2 threads {cv2.getNumThreads()}")
    print(f"{'stage':32s} {'ms/frame':>9s} {'x jpeg enc+dec':>15s}")
    for name, ms in rows.items():
        print(f"{name:32s} {ms:9.3f} {ms / base:15.2f}")
    budget = 1000.0 / scenario.camera.fps
    print(f"render + detect = {rows['render (robot in view)'] + rows['detect obstacles (+ floor m)']:.2f} ms "
          f"of the {budget:.1f} ms frame budget at {scenario.camera.fps:g} fps")


if __name__ == "__main__":
    main()

"""Must-show: label + train-detector on an imported log of a simulated run whose robot wears a
marker the shipped cascade does not know (``bullseye``); held-out frames come from another run
(other camera seed, lighting, noise, trajectory phase) with every 5th frame robot-free."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sanav_replay.config import TrackerParams
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.tracking.detector import DetectionQuality, RobotDetector, evaluate_detector
from sanav_replay.tracking.training_data import expected_marker_diameter_px
from sanav_replay.world import Lighting, Noise, Pose2D, load_scenario

ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
EPOCH_NS = 1_767_225_600_000_000_000


def loop_poses(n: int, phase: float, dt_s: float, speed_m_s: float = 0.17) -> list[Pose2D]:
    """The robot driving an ellipse round case1's obstacles (semi-axes 1.3 x 0.98 m), heading
    along the motion, ``dt_s`` apart."""
    out, s = [], phase
    for _ in range(n):
        dx, dy = -1.3 * math.sin(s), 0.98 * math.cos(s)
        out.append(Pose2D(1.8 + 1.3 * math.cos(s), 1.2 + 0.98 * math.sin(s), math.atan2(dy, dx)))
        s += speed_m_s * dt_s / math.hypot(dx, dy)
    return out


@dataclass(frozen=True)
class HeldOut:
    frames: list[np.ndarray]
    centers: list[tuple[float, float] | None]
    diameters: list[float]


def held_out(n: int) -> HeldOut:
    scenario = replace(load_scenario("case1"), lighting=Lighting(floor_gray=80, obstacle_gray=230, gain_drift=0.12,
                                                                 shadow=True), noise=Noise(pixel_sigma=4.0))
    cam = OverheadCamera(scenario, seed=77, marker="bullseye")
    out = HeldOut([], [], [])
    for k, pose in enumerate(loop_poses(n, 1.0, dt_s=42.0 / n)):
        empty = k % 5 == 4
        out.frames.append(cam.render(None if empty else pose, 0.35 * k + 0.05)[:, :, 0].copy())
        c = cam.project([pose.x_m, pose.y_m])[0]
        out.centers.append(None if empty else (float(c[0]), float(c[1])))
        out.diameters.append(expected_marker_diameter_px(cam, pose))
    return out


def sanav(*args: Any) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([sys.executable, "-m", "sanav_replay.cli", *map(str, args)], capture_output=True,
                          text=True, env=ENV, timeout=1200)
    assert proc.returncode == 0, proc.stderr
    return proc


@dataclass(frozen=True)
class Outcome:
    shipped: DetectionQuality
    retrained: DetectionQuality
    cascade: Path
    log: Path
    poses: list[Pose2D]


def label_and_train(tmp: Path, native_run: Any, bag_writer: Any, *, frames: int, recipe: dict[str, Any],
                    augment: int) -> Outcome:
    """Simulated run (one loop in ``frames`` frames) -> rosbag2 MCAP of bgr8 Images -> sanav
    import -> sanav label from one box on frame 0 -> sanav train-detector --only; then the
    shipped and the retrained cascade on the held-out frames."""
    cam = OverheadCamera(load_scenario("case1"), seed=5, marker="bullseye")
    poses = loop_poses(frames, 0.0, dt_s=42.0 / frames)
    gray = [cam.render(p, 0.2 * k)[:, :, 0].copy() for k, p in enumerate(poses)]
    stamps = [EPOCH_NS + k * int(42e9 / frames) for k in range(frames)]
    calib = tmp / "calib.json"
    calib.write_text(cam.true_calibration().to_json())
    run = type(native_run)(Path("unused"), calib, "case1", stamps, gray, [b""] * frames, [(0.17, 0.1)] * frames)
    bag = bag_writer(tmp / "bullseye_run", "mcap", run, "bgr8")
    sanav("import", bag, "--calib", calib, "--scenario", "case1", "--out", tmp / "run.mcap")
    x, y, w, h = cam.robot_box_px(poses[0])
    out = sanav("label", tmp / "run.mcap", "--box", f"{x},{y},{w},{h}", "--out", tmp / "label",
                "--augment", augment).stdout
    assert f"labelled frames 0..{frames - 1}" in out and "end of log" in out
    (tmp / "recipe.json").write_text(json.dumps(recipe))
    trained = sanav("train-detector", "--only", "--positives", tmp / "label" / "positives", "--negatives",
                    tmp / "label" / "negatives", "--negative-crops", tmp / "label" / "negative_crops", "--recipe",
                    tmp / "recipe.json", "--out", tmp / "cascade.xml", "--no-progress").stdout
    # every 5th labelled frame was held out and judged both cascades: this marker is new to the shipped one
    assert f"on {frames // 5} held-out frames of this robot" in trained, trained
    assert "the new cascade is at least as good" in trained, trained
    test = held_out(120 if frames > 100 else 50)
    shipped = evaluate_detector(RobotDetector.from_params(TrackerParams()), test.frames, test.centers, test.diameters)
    mine = RobotDetector.from_params(TrackerParams(cascade=str(tmp / "cascade.xml")))
    retrained = evaluate_detector(mine, test.frames, test.centers, test.diameters)
    print(f"\nshipped: {shipped}\nretrained: {retrained}")
    return Outcome(shipped, retrained, tmp / "cascade.xml", tmp / "run.mcap", poses)


def klt_errors_m(log: Path, poses: list[Pose2D], cascade: str) -> list[float]:
    """Replay the imported log's frames through the pipeline with ``cascade`` ('' = shipped):
    KLT floor position vs the simulated truth, per frame with a track (m)."""
    from sanav_replay.pipeline import Pipeline
    from sanav_replay.replay import load_log
    from sanav_replay.vision.jpeg import gray_from_jpeg

    run = load_log(log)
    pipe = Pipeline(run.config.with_overrides([f"tracker.cascade={cascade}"] if cascade else []), run.calibration,
                    run.task)
    errors = []
    for frame, pose in zip(run.frames, poses, strict=True):
        xy = pipe.step(gray_from_jpeg(frame.data), frame.stamp_ns).track.klt_xy_m
        if xy is not None:
            errors.append(math.hypot(xy[0] - pose.x_m, xy[1] - pose.y_m))
    return errors


RECIPE = {"seed": 3, "samples": {"max_negatives_per_image": 40, "exclusion_fraction": 0.15},
          "boost": {"num_stages": 14, "features_per_stage": 3000, "negatives_per_stage": 1500, "min_negatives": 20,
                    "max_weak_per_stage": 40}}


@pytest.mark.slow
def test_retrained_cascade_finds_another_marker(tmp_path: Path, native_run: Any, bag_writer: Any) -> None:
    """~2.5 min: 210 labelled frames, 120 held-out frames (96 with the robot)."""
    out = label_and_train(tmp_path, native_run, bag_writer, frames=210, recipe=RECIPE, augment=4)
    assert out.retrained.detection_rate >= 0.95
    assert out.retrained.false_positives_per_100_frames <= 1.0
    assert out.shipped.detection_rate < 0.2  # the shipped cascade does not know this marker
    # and the pipeline now tracks that robot in the imported log (the shipped cascade latches on
    # something else: ~7 cm off)
    mine = klt_errors_m(out.log, out.poses, str(out.cascade))
    assert len(mine) >= 0.95 * len(out.poses) and float(np.quantile(mine, 0.95)) < 0.02
    shipped = klt_errors_m(out.log, out.poses, "")
    assert not shipped or float(np.median(shipped)) > 0.03


def test_retrained_cascade_finds_another_marker_small(tmp_path: Path, native_run: Any, bag_writer: Any) -> None:
    """The CI-sized variant: 80 labelled frames, a smaller cascade, 50 held-out frames."""
    recipe = {**RECIPE, "boost": {**RECIPE["boost"], "num_stages": 8, "features_per_stage": 1500}}
    out = label_and_train(tmp_path, native_run, bag_writer, frames=80, recipe=recipe, augment=3)
    assert out.retrained.detection_rate >= 0.9
    assert out.retrained.false_positives_per_100_frames <= 5.0
    assert out.shipped.detection_rate < 0.2

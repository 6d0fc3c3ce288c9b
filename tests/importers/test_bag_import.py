"""Bags in all three formats replay to what the native log of the same simulated run replays to."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sanav_replay.compare import compare_obstacles, compare_paths
from sanav_replay.importers import ImportOptions, import_recording
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader


def _import(tmp_path: Path, run: Any, bag_writer: Any, storage: str, encoding: str, **kw: Any) -> Path:
    bag = bag_writer(tmp_path / f"bag_{storage}_{encoding}", storage, run, encoding)
    out = tmp_path / "imported.mcap"
    result = import_recording([bag], out, ImportOptions(str(run.calib), run.scenario, **kw))  # type: ignore[arg-type]
    assert result.frames == len(run.stamps_ns)
    assert result.commands == len(run.stamps_ns)
    return out


@pytest.mark.parametrize(("storage", "encoding"), [
    ("mcap", "mono8"), ("sqlite3", "bgr8"), ("ros1", "rgba8"), ("mcap", "rgb8"), ("sqlite3", "mono16"),
    ("ros1", "bgra8"), ("mcap", "jpeg"), ("ros1", "png"),
])
def test_lossless_import_replays_identically(tmp_path: Path, native_run: Any, native_replay: Any, bag_writer: Any, replayer: Any,
                                             storage: str, encoding: str) -> None:
    out = _import(tmp_path, native_run, bag_writer, storage, encoding, lossless=True)
    got = replayer(out)
    assert got.obstacles == native_replay.obstacles
    assert got.plans.keys() == native_replay.plans.keys() and got.plans
    for kind, xy in native_replay.plans.items():
        np.testing.assert_array_equal(got.plans[kind], xy)
    np.testing.assert_array_equal(got.klt, native_replay.klt)
    np.testing.assert_array_equal(got.kf, native_replay.kf)
    np.testing.assert_array_equal(got.wheels, native_replay.wheels)
    # the bag's Twist commands become the log's wheel command stream (SPEC 5.7-5.8 inverted)
    np.testing.assert_allclose(got.recorded_wheels, native_replay.recorded_wheels, atol=1e-9)
    with LogReader(out) as reader:
        run = reader.metadata()[t.METADATA_RUN]
        assert run["source"].startswith("bag:") and run["image_topic"].startswith("/camera/image_raw")
        assert run["bag_format"] == ("ros1" if storage == "ros1" else "rosbag2")
        stamps = [m.msg.stamp_ns for m in reader.messages(topics=[t.CAMERA_IMAGE])]
    assert stamps == native_run.stamps_ns  # the original capture stamps


TOL_IOU = 0.9
TOL_PLAN_HAUSDORFF_M = 0.15
TOL_KF_RMS_M = 0.02


@pytest.mark.parametrize(("storage", "encoding"), [
    ("mcap", "bayer_rggb8"), ("ros1", "yuv422"), ("sqlite3", "bgr8"),
])
def test_jpeg_or_debayered_import_replays_within_tolerance(tmp_path: Path, native_run: Any,
                                                           native_replay: Any, bag_writer: Any, replayer: Any, storage: str,
                                                           encoding: str) -> None:
    out = _import(tmp_path, native_run, bag_writer, storage, encoding)  # JPEG q90 storage
    got = replayer(out)
    cmp = compare_obstacles(native_replay.obstacles, got.obstacles)
    assert cmp.recorded_count == cmp.replayed_count
    assert cmp.mean_iou >= TOL_IOU
    for kind, xy in native_replay.plans.items():
        assert compare_paths(kind, xy, got.plans[kind]).hausdorff_m <= TOL_PLAN_HAUSDORFF_M
    ok = np.all(np.isfinite(got.kf), axis=1)
    rms = float(np.sqrt(np.mean(np.sum((got.kf[ok] - native_replay.kf[ok]) ** 2, axis=1))))
    assert rms <= TOL_KF_RMS_M

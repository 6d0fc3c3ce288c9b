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


def _halves(run: Any) -> tuple[Any, Any]:
    n = len(run.stamps_ns) // 2
    cut = [(run.stamps_ns[a:b], run.gray[a:b], run.jpeg[a:b], run.twists[a:b]) for a, b in ((0, n), (n, None))]
    return tuple(type(run)(run.log, run.calib, run.scenario, *c) for c in cut)  # type: ignore[return-value]


def _merge_rosbag2(parts: list[Path], out: Path) -> Path:
    """One rosbag2 directory whose metadata.yaml lists the files of ``parts`` (a split bag, as
    ``ros2 bag record --max-bag-size`` writes it)."""
    from ruamel.yaml import YAML

    yaml = YAML()
    out.mkdir()
    meta = None
    for part in parts:
        info = yaml.load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        for f in info["relative_file_paths"]:
            (part / f).rename(out / f)
        if meta is None:
            meta = info
            continue
        meta["files"] += info["files"]
        meta["relative_file_paths"] += info["relative_file_paths"]
        meta["message_count"] += info["message_count"]
        end = info["starting_time"]["nanoseconds_since_epoch"] + info["duration"]["nanoseconds"]
        meta["duration"]["nanoseconds"] = end - meta["starting_time"]["nanoseconds_since_epoch"]
        counts = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
        for topic in info["topics_with_message_count"]:
            counts[topic["topic_metadata"]["name"]]["message_count"] += topic["message_count"]
    with open(out / "metadata.yaml", "w") as fh:
        yaml.dump({"rosbag2_bagfile_information": meta}, fh)
    return out


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_split_bags_import_as_one_run(tmp_path: Path, native_run: Any, native_replay: Any, bag_writer: Any,
                                      replayer: Any, storage: str) -> None:
    first, second = _halves(native_run)
    parts = [bag_writer(tmp_path / f"part{k}", storage, half, "mono8") for k, half in enumerate((first, second))]
    sources = parts if storage == "ros1" else [_merge_rosbag2(parts, tmp_path / "split")]
    out = tmp_path / "imported.mcap"
    result = import_recording(sources, out, ImportOptions(str(native_run.calib), "case1", lossless=True))
    assert result.frames == result.commands == len(native_run.stamps_ns)
    got = replayer(out)
    for kind, xy in native_replay.plans.items():
        np.testing.assert_array_equal(got.plans[kind], xy)
    np.testing.assert_array_equal(got.kf, native_replay.kf)


def test_twist_stamped_and_odometry(tmp_path: Path, native_run: Any) -> None:
    """TwistStamped commands; nav_msgs/Odometry kept as the reference track (yaw from the quaternion)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ty = ts.types
    bag = tmp_path / "odom"
    stamps = native_run.stamps_ns[:5]
    with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        img = w.add_connection("/cam/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts)
        cmd = w.add_connection("/cmd", "geometry_msgs/msg/TwistStamped", typestore=ts)
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        for k, stamp in enumerate(stamps):
            h = ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](sec=stamp // 10**9,
                                                                                 nanosec=stamp % 10**9), frame_id="c")
            V3 = ty["geometry_msgs/msg/Vector3"]
            w.write(img, stamp, ts.serialize_cdr(ty["sensor_msgs/msg/CompressedImage"](
                header=h, format="jpeg", data=np.frombuffer(native_run.jpeg[k], np.uint8)),
                "sensor_msgs/msg/CompressedImage"))
            twist = ty["geometry_msgs/msg/Twist"](linear=V3(x=0.1 * k, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.2))
            w.write(cmd, stamp + 1000, ts.serialize_cdr(ty["geometry_msgs/msg/TwistStamped"](header=h, twist=twist),
                                                        "geometry_msgs/msg/TwistStamped"))
            yaw = 0.5 + 0.1 * k
            pose = ty["geometry_msgs/msg/Pose"](
                position=ty["geometry_msgs/msg/Point"](x=1.0 + k, y=2.0, z=0.0),
                orientation=ty["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)))
            msg = ty["nav_msgs/msg/Odometry"](
                header=h, child_frame_id="base_link",
                pose=ty["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=ty["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))
            w.write(odom, stamp + 2000, ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
    out = tmp_path / "o.mcap"
    import_recording([bag], out, ImportOptions(str(native_run.calib), "case1"))
    with LogReader(out) as reader:
        ref = [m.msg for m in reader.messages(topics=[t.REFERENCE_ODOM])]
        twists = [m.msg for m in reader.messages(topics=[t.CMD_VEL])]
        frames = [m.msg for m in reader.messages(topics=[t.CAMERA_IMAGE])]
    assert [f.data for f in frames] == native_run.jpeg[:5]  # JPEG frames stored as recorded
    assert [r.theta_rad for r in ref] == pytest.approx([0.5 + 0.1 * k for k in range(5)])
    assert [r.x_m for r in ref] == pytest.approx([1.0 + k for k in range(5)])
    assert [tw.v_m_s for tw in twists] == pytest.approx([0.1 * k for k in range(5)])
    assert [tw.stamp_ns for tw in twists] == stamps

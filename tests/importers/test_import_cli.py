"""`sanav import` and `sanav replay BAG` end to end, and every bad input as one line, exit 3."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader

ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}


def sanav(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sanav_replay.cli", *map(str, args)], capture_output=True,
                          text=True, env=ENV, cwd=cwd, timeout=300)


def one_line_error(proc: subprocess.CompletedProcess[str], code: int, *needles: str) -> str:
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def no_leftovers(directory: Path, name: str) -> None:
    assert not (directory / name).exists()
    assert not [p for p in directory.iterdir() if p.name.endswith(".partial")]


@pytest.fixture(scope="module")
def mcap_bag(tmp_path_factory: pytest.TempPathFactory, native_run: Any, bag_writer: Any) -> Path:
    return bag_writer(tmp_path_factory.mktemp("bags") / "run_mcap", "mcap", native_run, "mono8")


def test_import_then_replay_info_like_any_log(tmp_path: Path, native_run: Any, mcap_bag: Path) -> None:
    out = tmp_path / "run.mcap"
    proc = sanav("import", mcap_bag, "--calib", native_run.calib, "--scenario", "case1", "--out", out, "--lossless")
    assert proc.returncode == 0, proc.stderr
    assert f"{len(native_run.stamps_ns)} frames" in proc.stdout
    rep = sanav("replay", out, "--json")
    assert rep.returncode == 0, rep.stderr
    report = json.loads(rep.stdout)["logs"][0]
    assert report["frames"] == len(native_run.stamps_ns)
    assert report["replayed_plans"]["shape_aware"]
    # the imported Twist commands are the recorded command stream replay compares with
    wheels = next(s for s in report["series"] if s["name"] == "wheel_commands")
    assert wheels["frames_compared"] == len(native_run.stamps_ns)
    assert wheels["max_abs_diff"] < 1e-9
    info = sanav("info", out)
    assert info.returncode == 0
    fps = float(re.search(r"nominal ([0-9.]+) fps", info.stdout).group(1))  # type: ignore[union-attr]
    assert 9.0 < fps < 11.0 and re.search(r"(?<![0-9])0 dropped", info.stdout)  # the bag's own (jittered 10 fps) frame rate
    # never overwritten without --force
    one_line_error(sanav("import", mcap_bag, "--calib", native_run.calib, "--scenario", "case1", "--out", out),
                   2, "already exists", "--force")
    forced = sanav("import", mcap_bag, "--calib", native_run.calib, "--scenario", "case1", "--out", out,
                   "--force", "--start", "1.0", "--end", "2.0")
    assert forced.returncode == 0, forced.stderr
    with LogReader(out) as reader:
        stamps = [m.msg.stamp_ns for m in reader.messages(topics=[t.CAMERA_IMAGE])]
    assert 5 <= len(stamps) <= 15  # one second of a 10 fps run
    assert stamps[0] >= native_run.stamps_ns[0] + 0.9e9


def test_replay_bag_on_the_fly_writes_nothing(tmp_path: Path, native_run: Any, mcap_bag: Path) -> None:
    before = sorted(p.name for p in mcap_bag.parent.iterdir())
    rep = sanav("replay", mcap_bag, "--calib", native_run.calib, "--scenario", "case1", "--json", cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    report = json.loads(rep.stdout)["logs"][0]
    assert report["frames"] == len(native_run.stamps_ns)
    assert report["log"] == str(mcap_bag)
    assert sorted(p.name for p in mcap_bag.parent.iterdir()) == before
    assert list(tmp_path.iterdir()) == []


def test_replay_bag_without_calibration_says_how(native_run: Any, mcap_bag: Path) -> None:
    proc = sanav("replay", next(mcap_bag.glob("*.mcap")))
    assert proc.returncode == 3
    assert "--calib and --scenario" in proc.stderr


def test_bag_without_image_topic_lists_its_topics(tmp_path: Path, native_run: Any) -> None:
    """Like rosbag2's talker test bag: only std_msgs/String and rcl_interfaces/Log."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    bag = tmp_path / "talker"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        chatter = w.add_connection("/topic", "std_msgs/msg/String", typestore=ts)
        rosout = w.add_connection("/rosout", "rcl_interfaces/msg/Log", typestore=ts)
        T = ts.types["builtin_interfaces/msg/Time"]
        for i in range(3):
            w.write(chatter, 1000 + i, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data=f"Hello {i}"),
                                                        "std_msgs/msg/String"))
            log = ts.types["rcl_interfaces/msg/Log"](stamp=T(sec=1, nanosec=i), level=20, name="talker",
                                                     msg=f"Publishing {i}", file="a.cpp", function="f", line=1)
            w.write(rosout, 1000 + i, ts.serialize_cdr(log, "rcl_interfaces/msg/Log"))
    proc = sanav("import", bag, "--calib", native_run.calib, "--scenario", "case1", "--out", tmp_path / "o.mcap")
    one_line_error(proc, 3, "no image topic", "/topic (std_msgs/msg/String, 3)", "/rosout (rcl_interfaces/msg/Log, 3)")
    no_leftovers(tmp_path, "o.mcap")


def _ros1_image_bag(path: Path, topics: dict[str, tuple[str, int]]) -> Path:
    """A ROS 1 bag (rosbags' writer) with one 2x2 Image per topic: {topic: (encoding, bytes per px)}."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as w:
        H, T = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
        for name, (encoding, bpp) in topics.items():
            conn = w.add_connection(name, "sensor_msgs/msg/Image", typestore=ts)
            img = ts.types["sensor_msgs/msg/Image"](header=H(seq=0, stamp=T(sec=1, nanosec=0), frame_id="c"), height=2,
                                                    width=2, encoding=encoding, is_bigendian=0, step=2 * bpp,
                                                    data=np.zeros(4 * bpp, np.uint8))
            w.write(conn, 1000, ts.serialize_ros1(img, "sensor_msgs/msg/Image"))
    return path


def test_unknown_encoding(tmp_path: Path, native_run: Any) -> None:
    bag = _ros1_image_bag(tmp_path / "odd.bag", {"/cam": ("8UC2", 2)})
    proc = sanav("import", bag, "--calib", native_run.calib, "--scenario", "case1", "--out", tmp_path / "o.mcap")
    one_line_error(proc, 3, "'8UC2' is not supported", "bayer_rggb8", "8UC3")
    no_leftovers(tmp_path, "o.mcap")


@pytest.mark.parametrize("encoding", ["32FC1", "16UC1"])
def test_depth_topic_is_refused_naming_the_camera_topics(tmp_path: Path, native_run: Any, encoding: str) -> None:
    bag = _ros1_image_bag(tmp_path / "rgbd.bag", {"/camera/depth/image_raw": (encoding, 4 if encoding == "32FC1" else 2),
                                                  "/camera/color/image_raw": ("bgr8", 3)})
    proc = sanav("import", bag, "--image-topic", "/camera/depth/image_raw", "--calib", native_run.calib,
                 "--scenario", "case1", "--out", tmp_path / "o.mcap")
    one_line_error(proc, 3, f"/camera/depth/image_raw holds depth images ({encoding}), not camera frames",
                   "--image-topic: /camera/color/image_raw")
    no_leftovers(tmp_path, "o.mcap")


def test_missing_calibration_and_wrong_frame_size(tmp_path: Path, native_run: Any, mcap_bag: Path) -> None:
    proc = sanav("import", mcap_bag, "--calib", tmp_path / "nope.json", "--scenario", "case1", "--out",
                 tmp_path / "o.mcap")
    one_line_error(proc, 3, "nope.json does not exist")
    calib = json.loads(native_run.calib.read_text())
    calib["image_size_px"] = [320, 240]
    small = tmp_path / "small.json"
    small.write_text(json.dumps(calib))
    proc = sanav("import", mcap_bag, "--calib", small, "--scenario", "case1", "--out", tmp_path / "o.mcap")
    one_line_error(proc, 3, "640x480 px", "320x240 px")
    no_leftovers(tmp_path, "o.mcap")


def _damage_middle_chunk(bag_dir: Path) -> None:
    """Give the first message record of the middle chunk an impossible length."""
    f = next(bag_dir.glob("*.mcap"))
    with open(f, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    mid = chunks[len(chunks) // 2]
    with open(f, "r+b") as fh:
        fh.seek(mid.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + 8 + 1)
        fh.write((2**40).to_bytes(8, "little"))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3", "ros1"])
def test_bag_damaged_in_the_middle(tmp_path: Path, native_run: Any, bag_writer: Any, storage: str) -> None:
    bag = bag_writer(tmp_path / "bag", storage, native_run, "mono8")
    if storage == "mcap":
        _damage_middle_chunk(bag)
    else:
        f = bag if bag.is_file() else next(bag.glob("*.db3"))
        with open(f, "r+b") as fh:
            fh.seek(f.stat().st_size // 2)
            fh.write(b"\xff" * 4096)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    args = ("import", bag, "--calib", native_run.calib, "--scenario", "case1", "--out", out_dir / "o.mcap")
    strict = sanav(*args, "--strict")
    one_line_error(strict, 3, "lost messages", "damaged", "nothing was written (--strict)")
    no_leftovers(out_dir, "o.mcap")
    proc = sanav(*args)  # the readable part, and one line saying what was lost
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "damaged" in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    with LogReader(out_dir / "o.mcap") as reader:
        assert reader.status.intact
        got = [m.msg.stamp_ns for m in reader.messages(topics=[t.CAMERA_IMAGE])]
        assert "damaged" in reader.run_info()["import_lost"]
    assert 0 < len(got) < len(native_run.stamps_ns)
    assert set(got) <= set(native_run.stamps_ns) and got == sorted(got)  # nothing invented, in order


def test_several_image_topics_are_listed(tmp_path: Path, native_run: Any) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    bag = tmp_path / "two"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/left/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        w.add_connection("/right/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts)
    proc = sanav("import", bag, "--calib", native_run.calib, "--scenario", "case1", "--out", tmp_path / "o.mcap")
    one_line_error(proc, 2, "2 image topics", "/left/image_raw (sensor_msgs/msg/Image, 0)",
                   "/right/image/compressed (sensor_msgs/msg/CompressedImage, 0)", "--image-topic")


def test_ctrl_c_leaves_a_complete_shorter_log(tmp_path: Path, native_run: Any, bag_writer: Any) -> None:
    long_run = type(native_run)(native_run.log, native_run.calib, native_run.scenario,
                                [s + k * 10**10 for k in range(8) for s in native_run.stamps_ns],
                                native_run.gray * 8, native_run.jpeg * 8, native_run.twists * 8)
    bag = bag_writer(tmp_path / "long", "mcap", long_run, "bgr8")
    out = tmp_path / "o.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", "import", str(bag), "--calib",
                             str(native_run.calib), "--scenario", "case1", "--out", str(out), "--lossless"],
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        partial = [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]
        if partial and partial[0].stat().st_size > 3_000_000:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stdout
    with LogReader(out) as reader:
        assert reader.status.intact
        frames = sum(1 for _ in reader.messages(topics=[t.CAMERA_IMAGE]))
    assert 0 < frames < len(long_run.stamps_ns)
    no_leftovers(tmp_path, "x")


def test_video_file_import(tmp_path: Path, native_run: Any) -> None:
    video = tmp_path / "run.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    for gray in native_run.gray:
        writer.write(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    writer.release()
    out = tmp_path / "video.mcap"
    proc = sanav("import", video, "--calib", native_run.calib, "--scenario", "case1", "--out", out)
    assert proc.returncode == 0, proc.stderr
    with LogReader(out) as reader:
        stamps = [m.msg.stamp_ns for m in reader.messages(topics=[t.CAMERA_IMAGE])]
        assert reader.metadata()[t.METADATA_RUN]["source"].startswith("video:")
    assert len(stamps) == len(native_run.gray)
    assert np.allclose(np.diff(stamps), 1e8, atol=1e6)  # the file's 10 fps frame times
    rep = sanav("replay", out, "--json")
    assert rep.returncode == 0, rep.stderr
    assert json.loads(rep.stdout)["logs"][0]["replayed_plans"]["shape_aware"]
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_label_bad_box_and_frame(tmp_path: Path, native_run: Any) -> None:
    one_line_error(sanav("label", native_run.log, "--box", "630,10,40,40", "--out", tmp_path / "l"), 2,
                   "--box 630,10,40,40 is not inside the 640x480 px frame")
    one_line_error(sanav("label", native_run.log, "--box", "10,10,40,40", "--frame", "9999", "--out",
                         tmp_path / "m"), 3, "no frame to start from")
    bad = sanav("label", native_run.log, "--box", "10,10,40", "--out", tmp_path / "n")  # argparse: usage + 1 line
    assert bad.returncode == 2 and "is not X,Y,W,H" in bad.stderr.strip().splitlines()[-1]

"""--foxglove: a WebSocket client speaking the Foxglove protocol subscribes during a simulated
run and decodes image, path and pose messages with the advertised ROS 2 schemas."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from benchmarks.common import free_port
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.codec import CdrCodec, from_ros
from sanav_replay.log.reader import LogReader
from sanav_replay.log.schemas import schema_text
from tests.viewers.conftest import ROOT, foxglove_capture

WANT = {t.CAMERA_IMAGE: 10, t.TRACKING_KF: 10, t.GROUND_TRUTH_POSE: 10, t.PLAN_SMOOTHED: 1, t.PLAN_SHAPE_AWARE: 1}
TYPES = {t.CAMERA_IMAGE: m.CompressedFrame, t.TRACKING_KF: m.PoseCovMsg, t.GROUND_TRUTH_POSE: m.PoseMsg,
         t.PLAN_SMOOTHED: m.PathMsg, t.PLAN_SHAPE_AWARE: m.PathMsg}


def test_foxglove_client_decodes_image_path_and_pose_during_a_run(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", "record", "--source", "sim:case1",
                             "--duration", "6", "--out", str(out), "--quiet", "--foxglove", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        cap = foxglove_capture(port, WANT, timeout_s=120)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert cap.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
    assert {s.name for s in t.TOPICS} <= set(cap.channels), "every log topic is advertised"
    assert f"foxglove ws://127.0.0.1:{port}" in stderr

    with LogReader(out) as reader:
        logged: dict[str, dict[int, object]] = {topic: {} for topic in WANT}
        for item in reader.messages(topics=list(WANT)):
            logged[item.topic][item.msg.stamp_ns] = item.msg
    for topic, n in WANT.items():
        channel = cap.channels[topic]
        spec = t.TOPIC_BY_NAME[topic]
        assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
        assert channel["schemaName"] == spec.msgtype and channel["schema"] == schema_text(spec.msgtype)
        codec = CdrCodec(channel["schemaName"], channel["schema"])  # the advertised schema, not ours
        got = [from_ros(TYPES[topic], codec.decode(payload)) for _, payload in cap.messages[topic]]
        assert len(got) >= n, (topic, len(got))
        for msg in got:  # the very messages the log holds
            assert logged[topic][msg.stamp_ns] == msg, topic

    image = next(msg for msg in (from_ros(m.CompressedFrame, CdrCodec(cap.channels[t.CAMERA_IMAGE]["schemaName"],
                                                                      cap.channels[t.CAMERA_IMAGE]["schema"]).decode(p))
                                 for _, p in cap.messages[t.CAMERA_IMAGE]))
    assert image.format == "jpeg"
    assert cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR).shape == (480, 640, 3)
    path = from_ros(m.PathMsg, CdrCodec("nav_msgs/msg/Path", cap.channels[t.PLAN_SMOOTHED]["schema"])
                    .decode(cap.messages[t.PLAN_SMOOTHED][0][1]))
    assert len(path.xy_m) >= 2 and np.all(path.xy_m >= 0.0)
    assert "0/0 frames shown" not in stderr and "foxglove" in stderr
    frames = int(re.search(r"(\d+) frames over", stdout).group(1))  # type: ignore[union-attr]
    view = re.search(r"view: foxglove \S+: (\d+)/(\d+) frames shown, (\d+) dropped", stderr)
    assert view, stderr
    shown, offered, _ = (int(g) for g in view.groups())
    assert offered == frames and WANT[t.CAMERA_IMAGE] <= shown <= offered  # the client got them while it listened


def test_foxglove_without_a_client_says_no_frame_was_shown(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "sanav_replay.cli", "record", "--source", "sim:case1",
                           "--duration", "1", "--out", str(tmp_path / "run.mcap"), "--quiet",
                           "--foxglove", str(free_port())], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    frames = int(re.search(r"(\d+) frames over", proc.stdout).group(1))  # type: ignore[union-attr]
    assert f": 0/{frames} frames shown, 0 dropped (no client connected)" in proc.stderr

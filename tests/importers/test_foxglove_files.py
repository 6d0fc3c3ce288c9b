"""MCAP files written by foxglove-sdk's own writer: foxglove.CompressedImage / RawImage in
protobuf or JSON encoding, beside a ROS 2 Twist command topic, import like their ROS
counterparts (same frames, same stamps, same commands)."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sanav_replay.importers import ImportOptions, import_recording
from sanav_replay.log import topics as t
from sanav_replay.log.inspect import summarize_log
from sanav_replay.log.reader import LogReader

IMAGE_SCHEMA_JSON = {"type": "object", "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
    "frame_id": {"type": "string"}, "data": {"type": "string", "contentEncoding": "base64"},
    "format": {"type": "string"}}}


def _foxglove_mcap(path: Path, run: Any, kind: str) -> Path:
    """``kind``: 'compressed' / 'raw' (protobuf, the SDK's typed channels) or 'json'
    (foxglove.CompressedImage as JSON); plus /cmd_vel as ROS 2 CDR Twist."""
    import foxglove
    from foxglove.channels import CompressedImageChannel, RawImageChannel
    from foxglove.messages import CompressedImage, RawImage, Timestamp
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    twist_text, _ = ts.generate_msgdef("geometry_msgs/msg/Twist", ros_version=2)
    V3, Twist = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Twist"]
    ctx = foxglove.Context()
    with foxglove.open_mcap(path, context=ctx):
        cmd = foxglove.Channel("/cmd_vel", message_encoding="cdr", context=ctx,
                               schema=foxglove.Schema(name="geometry_msgs/msg/Twist", encoding="ros2msg",
                                                      data=twist_text.encode()))
        if kind == "compressed":
            cam: Any = CompressedImageChannel("/camera/compressed", context=ctx)
        elif kind == "raw":
            cam = RawImageChannel("/camera/raw", context=ctx)
        else:
            cam = foxglove.Channel("/camera/json", message_encoding="json", context=ctx,
                                   schema=foxglove.Schema(name="foxglove.CompressedImage", encoding="jsonschema",
                                                          data=json.dumps(IMAGE_SCHEMA_JSON).encode()))
        for stamp, gray, jpeg, (v, om) in zip(run.stamps_ns, run.gray, run.jpeg, run.twists, strict=True):
            when = Timestamp(sec=stamp // 10**9, nsec=stamp % 10**9)
            if kind == "compressed":
                cam.log(CompressedImage(timestamp=when, frame_id="cam", data=jpeg, format=""), log_time=stamp)
            elif kind == "raw":
                h, w = gray.shape
                cam.log(RawImage(timestamp=when, frame_id="cam", width=w, height=h, encoding="mono8", step=w,
                                 data=gray.tobytes()), log_time=stamp)
            else:
                cam.log({"timestamp": {"sec": stamp // 10**9, "nsec": stamp % 10**9}, "frame_id": "cam",
                         "data": base64.b64encode(jpeg).decode(), "format": "jpeg"}, log_time=stamp)
            twist = Twist(linear=V3(x=v, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=om))
            cmd.log(bytes(ts.serialize_cdr(twist, "geometry_msgs/msg/Twist")), log_time=stamp + 1_000_000)
    return path


@pytest.mark.parametrize("kind", ["compressed", "raw", "json"])
def test_foxglove_images_import_like_ros_ones(tmp_path: Path, native_run: Any, kind: str) -> None:
    src = _foxglove_mcap(tmp_path / f"fox_{kind}.mcap", native_run, kind)
    s = summarize_log(src)
    (frames,) = s.frames
    assert frames.frames == len(native_run.stamps_ns) and frames.time_basis == "header"
    out = tmp_path / "o.mcap"
    result = import_recording([src], out, ImportOptions(str(native_run.calib), "case1", lossless=True))
    assert result.frames == result.commands == len(native_run.stamps_ns) and result.lost == ""
    with LogReader(out) as reader:
        got = [m.msg for m in reader.messages(topics=[t.CAMERA_IMAGE])]
        twists = [(m.msg.v_m_s, m.msg.omega_rad_s) for m in reader.messages(topics=[t.CMD_VEL])]
    assert [f.stamp_ns for f in got] == native_run.stamps_ns  # Foxglove's timestamp is the capture stamp
    assert twists == native_run.twists
    if kind == "raw":
        import cv2  # --lossless: PNG frames

        for frame, gray in zip(got, native_run.gray, strict=True):
            np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_UNCHANGED), gray)
    else:
        assert [f.data for f in got] == native_run.jpeg  # JPEG stored as recorded (format '' read by signature)

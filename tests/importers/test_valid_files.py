"""Never call a valid file damaged: an MCAP bag with the service-event topics rosbag2 Iron+
writes (``pkg/srv/X_Event``, which rosbags' AnyReader cannot deserialize) is summarised and
imported, its service events decoded by our CDR decoder from the file's own schema text."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import pytest

from sanav_replay.importers import ImportOptions, import_recording
from sanav_replay.importers.recording import open_recording
from sanav_replay.importers.summary import summarize_recording

EVENT_TYPE = "example_interfaces/srv/AddTwoInts_Event"
EVENT_SCHEMA = """service_msgs/ServiceEventInfo info
AddTwoInts_Request[<=1] request
AddTwoInts_Response[<=1] response
================================================================================
MSG: service_msgs/ServiceEventInfo
uint8 REQUEST_SENT = 0
uint8 REQUEST_RECEIVED = 1
uint8 RESPONSE_SENT = 2
uint8 RESPONSE_RECEIVED = 3
uint8 event_type
builtin_interfaces/Time stamp
char[16] client_gid
int64 sequence_number
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: example_interfaces/AddTwoInts_Request
int64 a
int64 b
================================================================================
MSG: example_interfaces/AddTwoInts_Response
int64 sum
"""


def _event_cdr(seq: int, a: int, b: int) -> bytes:
    """A request event by the CDR rules, written out by hand (alignment from the payload start)."""
    out = bytearray(b"\x00\x01\x00\x00")  # little-endian CDR

    def pad(n: int) -> None:
        out.extend(b"\x00" * (-(len(out) - 4) % n))

    out += struct.pack("<B", 0)
    pad(4)
    out += struct.pack("<iI", 5, seq)
    out += bytes(range(16))
    pad(8)
    out += struct.pack("<q", seq)
    pad(4)
    out += struct.pack("<I", 1)  # one request
    pad(8)
    out += struct.pack("<qq", a, b)
    out += struct.pack("<I", 0)  # no response
    return bytes(out)


def _iron_bag(tmp_path: Path, native_run: Any) -> Path:
    """A rosbag2-profile MCAP (the mcap package's writer): CompressedImage frames, Twist
    commands (schemas as rosbags writes them) and a service-event topic."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "iron.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="rosbag2_storage_mcap (test)")
        ids = {}
        for name, typ in (("/camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
                          ("/cmd_vel", "geometry_msgs/msg/Twist")):
            text, _ = ts.generate_msgdef(typ, ros_version=2)
            sid = w.register_schema(typ, "ros2msg", text.encode())
            ids[name] = w.register_channel(name, "cdr", sid)
        sid = w.register_schema(EVENT_TYPE, "ros2msg", EVENT_SCHEMA.encode())
        event = w.register_channel("/add_two_ints/_service_event", "cdr", sid)
        T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
        V3, Twist = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Twist"]
        import numpy as np

        for k, (stamp, jpeg, (v, om)) in enumerate(zip(native_run.stamps_ns, native_run.jpeg, native_run.twists, strict=True)):
            img = ts.types["sensor_msgs/msg/CompressedImage"](
                header=H(stamp=T(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="cam"), format="jpeg",
                data=np.frombuffer(jpeg, np.uint8))
            w.add_message(ids["/camera/image_raw/compressed"], log_time=stamp, publish_time=stamp,
                          data=ts.serialize_cdr(img, "sensor_msgs/msg/CompressedImage"))
            twist = Twist(linear=V3(x=v, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=om))
            w.add_message(ids["/cmd_vel"], log_time=stamp + 1000, publish_time=stamp + 1000,
                          data=ts.serialize_cdr(twist, "geometry_msgs/msg/Twist"))
            w.add_message(event, log_time=stamp + 2000, publish_time=stamp + 2000, data=_event_cdr(k, k, 2 * k))
        w.finish()
    return path


def test_service_event_bag_is_valid(tmp_path: Path, native_run: Any) -> None:
    from rosbags.highlevel import AnyReader

    bag = _iron_bag(tmp_path, native_run)
    with AnyReader([bag]) as reader, pytest.raises(KeyError):  # rosbags cannot decode the events: why we decode
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    s = summarize_recording([bag])
    assert s.intact and not s.problems
    counts = {tp.name: tp.count for tp in s.topics}
    assert counts["/add_two_ints/_service_event"] == len(native_run.stamps_ns)
    with open_recording([bag]) as rec:
        decode = rec.decoder("/add_two_ints/_service_event")
        events = [decode(m.data) for m in rec.messages({"/add_two_ints/_service_event"})]
    assert [(e.request[0].a, e.request[0].b, e.info.sequence_number, e.info.stamp.nanosec) for e in events] == \
        [(k, 2 * k, k, k) for k in range(len(events))]
    assert all(e.response == [] and list(e.info.client_gid) == list(range(16)) for e in events)
    result = import_recording([bag], tmp_path / "o.mcap", ImportOptions(str(native_run.calib), "case1"))
    assert result.frames == result.commands == len(native_run.stamps_ns) and result.lost == ""

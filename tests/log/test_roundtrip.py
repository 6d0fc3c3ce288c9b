"""Every topic type survives write -> read; independent decoders read the same fields."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter
from tests.log.conftest import EPOCH_NS, sample_messages

stamps = st.integers(0, 2**31 * 10**9 - 1)
f64 = st.floats(-1e6, 1e6, allow_nan=False)
angles = st.floats(-math.pi + 1e-9, math.pi, allow_nan=False)
text = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=20)


def arrays(shape: Any, elements: Any = f64, dtype: Any = np.float64) -> Any:
    return hnp.arrays(dtype, shape, elements=elements)


@st.composite
def obstacle_arrays(draw: Any) -> m.ObstacleArrayMsg:
    n = draw(st.integers(0, 6))
    return m.ObstacleArrayMsg(
        draw(stamps), draw(arrays(n, st.integers(0, 2**32 - 1), np.int64)), draw(arrays((n, 2))),
        draw(arrays((n, 2))), draw(arrays(n)), draw(arrays((n, 4), st.integers(-2**31, 2**31 - 1), np.int64)),
        draw(arrays(n, st.integers(0, 2**32 - 1), np.int64)))


@st.composite
def grids(draw: Any) -> m.GridMsg:
    rows, cols = draw(st.integers(0, 8)), draw(st.integers(0, 8))
    occ = draw(arrays((rows, cols), st.sampled_from([-1, 0, 100]), np.int8))
    return m.GridMsg(draw(stamps), occ, draw(st.floats(0.01, 1.0)),
                     (draw(f64), draw(f64)))


@st.composite
def paths(draw: Any) -> m.PathMsg:
    n = draw(st.integers(0, 10))
    return m.PathMsg(draw(stamps), draw(arrays((n, 2))), draw(arrays(n, angles)))


@st.composite
def klt(draw: Any) -> m.KltTrackMsg:
    n = draw(st.integers(0, 10))
    return m.KltTrackMsg(draw(stamps), draw(st.sampled_from(t.KLT_STATUSES)), draw(arrays(2)),
                         draw(arrays(2)), draw(st.booleans()),
                         draw(arrays((n, 2), st.floats(-1e4, 1e4, width=32), np.float32)))


MESSAGES: dict[str, Any] = {
    t.CAMERA_IMAGE: st.builds(m.CompressedFrame, stamps, st.binary(max_size=6000),
                              st.sampled_from(["jpeg", "png"])),
    t.CAMERA_INFO: st.builds(m.CameraInfoMsg, stamps, st.integers(0, 4000), st.integers(0, 4000),
                             arrays((3, 3)), arrays(st.integers(0, 8))),
    t.OBSTACLES: obstacle_arrays(),
    t.MAP_GRID: grids(),
    t.PLAN_SMOOTHED: paths(),
    t.CMD_VEL: st.builds(m.TwistMsg, stamps, f64, f64),
    t.WHEELS_COMMAND: st.builds(m.WheelStateMsg, stamps, f64, f64),
    t.WHEELS_DYNAMIXEL: st.builds(m.DynamixelMsg, stamps, st.integers(0, 2047), st.integers(0, 2047),
                                  st.booleans()),
    t.TRACKING_DETECTION: st.builds(m.RobotDetectionMsg, stamps, st.booleans(),
                                    st.tuples(*[st.integers(-2**31, 2**31 - 1)] * 4), f64),
    t.TRACKING_KLT: klt(),
    t.TRACKING_KF: st.builds(m.PoseCovMsg, stamps, f64, f64, angles, arrays((3, 3))),
    t.GROUND_TRUTH_POSE: st.builds(m.PoseMsg, stamps, f64, f64, angles),
    t.EVENTS: st.builds(m.EventMsg, stamps, text, text, st.sampled_from([10, 20, 30, 40, 50])),
}
ANGLE_FIELDS = {"heading_rad", "theta_rad"}  # pass through a quaternion
FLOAT32_FIELDS = {"cell_size_m"}  # nav_msgs/MapMetaData.resolution is float32


def assert_same(a: Any, b: Any) -> None:
    assert type(a) is type(b)
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if name in ANGLE_FIELDS:
            np.testing.assert_allclose(np.cos(x), np.cos(y), atol=1e-12)
            np.testing.assert_allclose(np.sin(x), np.sin(y), atol=1e-12)
        elif name in FLOAT32_FIELDS:
            assert np.float32(x) == np.float32(y)
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y, name


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_every_topic_round_trips_through_a_log(tmp_path: Path, data: st.DataObject) -> None:
    written = {topic: data.draw(strategy, label=topic) for topic, strategy in MESSAGES.items()}
    path = tmp_path / "rt.mcap"
    with LogWriter(path) as w:
        for i, (topic, msg) in enumerate(written.items()):
            w.write(topic, msg, EPOCH_NS + i)
    with LogReader(path) as r:
        read = {lm.topic: lm.msg for lm in r.messages()}
    assert read.keys() == written.keys()
    for topic, msg in written.items():
        assert_same(msg, read[topic])


def _plain(x: Any) -> Any:
    """Decoded message (SimpleNamespace-like or rosbags dataclass) -> nested plain values."""
    if isinstance(x, np.ndarray):
        return [_plain(v) for v in x.tolist()]
    if isinstance(x, bytes | bytearray | memoryview):
        return list(bytes(x))
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, float | int | str | bool | np.generic):
        return x.item() if isinstance(x, np.generic) else x
    names = getattr(x, "__slots__", None) or list(getattr(x, "__dataclass_fields__", {}))
    return {n: _plain(getattr(x, n)) for n in names if not n.startswith("_") and n.islower()}


def _write_sample_log(path: Path) -> Path:
    """One message of every topic, written by our LogWriter."""
    with LogWriter(path) as w:
        for topic, msg in sample_messages().items():
            w.write(topic, msg, EPOCH_NS)
    return path


def test_logs_decode_identically_with_mcap_ros2_and_rosbags(tmp_path: Path) -> None:
    path = _write_sample_log(tmp_path / "ext.mcap")
    store = get_typestore(Stores.EMPTY)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages())
    assert {ch.topic for _, ch, _, _ in decoded} == set(sample_messages())
    for schema, channel, message, ros_msg in decoded:
        store.register(get_types_from_msg(schema.data.decode(), schema.name))
        theirs = store.deserialize_cdr(message.data, schema.name)
        assert _plain(ros_msg) == _plain(theirs), channel.topic
    by_topic = {ch.topic: d for _, ch, _, d in decoded}
    img = by_topic[t.CAMERA_IMAGE]
    assert img.format == "jpeg" and bytes(img.data)[:2] == b"\xff\xd8"
    assert img.header.stamp.sec == EPOCH_NS // 10**9
    assert list(by_topic[t.WHEELS_COMMAND].name) == list(t.WHEEL_JOINT_NAMES)
    assert by_topic[t.TRACKING_KF].pose.covariance[35] == 1e-3
    assert by_topic[t.MAP_GRID].info.width == 30 and by_topic[t.MAP_GRID].info.height == 20
    assert by_topic[t.EVENTS].name == t.EVENT_REPLAN


def test_our_cdr_bytes_equal_rosbags_serialisation(tmp_path: Path) -> None:
    path = _write_sample_log(tmp_path / "bytes.mcap")
    store = get_typestore(Stores.EMPTY)
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            store.register(get_types_from_msg(schema.data.decode(), schema.name))
            again = store.serialize_cdr(store.deserialize_cdr(message.data, schema.name), schema.name)
            assert bytes(again) == message.data, channel.topic

"""Hostile ROS 2 bags: the import decodes ROS 2 payloads with our own checked, budgeted codec
(sanav_replay.importers.decoding), so rosbags never sees a hostile definition."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.writer import Writer

from tests.hostile import corpus
from tests.hostile.conftest import sanav

IMAGE = "sensor_msgs/msg/CompressedImage"


def ros2_bag(path: Path, schema: bytes, payloads: list[bytes], name: str = IMAGE) -> Path:
    """A one-topic rosbag2 MCAP (the mcap package's writer, rosbag2's profile and library)."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="rosbag2.jazzy")
        sid = w.register_schema(name, "ros2msg", schema)
        cid = w.register_channel("/camera/image/compressed", "cdr", sid)
        for i, p in enumerate(payloads):
            w.add_message(cid, 1_000_000_000 + i * 33_000_000, p, 1_000_000_000 + i * 33_000_000)
        w.finish()
    return path


def _image_payload(jpeg: bytes, sec: int = 1) -> bytes:
    """A CompressedImage payload stamped ``sec`` s (an import drops frames with repeated stamps)."""
    head = corpus.CDR + sec.to_bytes(4, "little") + b"\x00\x00\x00\x00" + b"\x01\x00\x00\x00\x00\x00\x00\x00"
    return head + b"\x05\x00\x00\x00jpeg\x00\x00\x00\x00" + len(jpeg).to_bytes(4, "little") + jpeg


HOSTILE = {
    "recursive": (corpus.recursive_sequence().replace("sanav_msgs/Obstacle", "sensor_msgs/Obstacle").encode(),
                  [corpus.empty_header_payload()], "contains itself"),
    "deep": (corpus.deep(3000).encode(), [corpus.empty_header_payload()], "more than 32 deep"),
    "amplifying": (corpus.amplifying().encode(), [corpus.empty_header_payload()], "decode steps"),
    "not_utf8": (b"std_msgs/Header header\n\xff\xfe\n", [corpus.empty_header_payload()], "not UTF-8"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_import_refuses_before_rosbags_and_writes_nothing(case: str, tmp_path: Path, calib: Path) -> None:
    schema, payloads, match = HOSTILE[case]
    bag = ros2_bag(tmp_path / "bag.mcap", schema, payloads)
    out = tmp_path / "out" / "run.mcap"
    out.parent.mkdir()
    run = sanav("import", bag, "--calib", calib, "--scenario", "case1", "--out", out)
    run.assert_refused(match=match)
    assert list(out.parent.iterdir()) == []

"""The embedded ros2msg schemas: complete, rosbag2-formatted, and equal to ROS 2's types."""

from __future__ import annotations

import pytest
from rosbags.typesys import Stores, get_typestore

from sanav_replay.log.codec import parse_schema
from sanav_replay.log.schemas import SEPARATOR, schema_text
from sanav_replay.log.topics import TOPICS

MSGTYPES = sorted({spec.msgtype for spec in TOPICS})
HUMBLE = get_typestore(Stores.ROS2_HUMBLE)


@pytest.mark.parametrize("msgtype", MSGTYPES)
def test_schema_text_carries_every_used_type_including_time(msgtype: str) -> None:
    text = schema_text(msgtype)
    assert f"{SEPARATOR}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec" in text
    structs = parse_schema(msgtype, text)
    for fields in structs.values():
        for f in fields:
            assert f.base in structs or "/" not in f.base, f"{msgtype}: {f.base} not embedded"


@pytest.mark.parametrize("msgtype", [t for t in MSGTYPES if not t.startswith("sanav_msgs/")])
def test_standard_types_match_ros2_humble_field_for_field(msgtype: str) -> None:
    ours = parse_schema(msgtype, schema_text(msgtype))
    for short, fields in ours.items():
        pkg, name = short.split("/")
        theirs = HUMBLE.fielddefs[f"{pkg}/msg/{name}"][1]
        assert [f.name for f in fields] == [name for name, _ in theirs], short

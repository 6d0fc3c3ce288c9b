"""Foxglove's image schemas (``foxglove.CompressedImage``, ``foxglove.RawImage``) in protobuf
or JSON encoding, decoded into the fields of their ROS counterparts.

Foxglove's messages carry ``timestamp`` ({sec, nsec}), ``frame_id`` and, for RawImage,
``width``, ``height``, ``encoding``, ``step``, ``data``; CompressedImage ``data`` and
``format``. They come out as ``header.stamp.sec`` / ``.nanosec`` plus the same fields, so the
importer treats them like ``sensor_msgs/Image`` / ``CompressedImage``. Protobuf messages are
decoded with the FileDescriptorSet the MCAP schema record carries (no compiled classes);
JSON ``bytes`` fields are base64, as Foxglove's JSON encoding has them.
"""

from __future__ import annotations

import base64
import json
from typing import TYPE_CHECKING, Any

from sanav_replay.errors import CorruptLogError

if TYPE_CHECKING:
    from sanav_replay.importers.recording import Decoder, SourceTopic

_IMAGE_FIELDS = ("width", "height", "encoding", "step", "data", "format")


def _normalized(timestamp: Any, fields: dict[str, Any]) -> Any:
    from sanav_replay.importers.recording import Fields

    sec, nsec = 0, 0
    if isinstance(timestamp, dict):
        sec, nsec = int(timestamp.get("sec", 0) or 0), int(timestamp.get("nsec", 0) or 0)
    elif timestamp is not None:
        sec, nsec = int(getattr(timestamp, "seconds", 0)), int(getattr(timestamp, "nanos", 0))
    out = Fields(header=Fields(stamp=Fields(sec=sec, nanosec=nsec), frame_id=fields.get("frame_id", "")))
    for name in _IMAGE_FIELDS:
        if name in fields:
            out[name] = fields[name]
    out.setdefault("is_bigendian", 0)
    return out


def _unusable(topic: SourceTopic, why: str) -> CorruptLogError:
    return CorruptLogError(f"{topic.name} ({topic.msgtype}, {topic.encoding}) cannot be decoded: {why}",
                           hint="pick another topic")


def decoder(topic: SourceTopic) -> Decoder:
    """A decoder of ``topic`` (a Foxglove schema in protobuf or JSON encoding)."""
    if topic.encoding == "json":
        def decode_json(data: bytes | memoryview) -> Any:
            doc = json.loads(bytes(data))
            if not isinstance(doc, dict):
                raise ValueError("a JSON message that is not an object")
            fields = dict(doc)
            if isinstance(fields.get("data"), str):
                fields["data"] = base64.b64decode(fields["data"])
            return _normalized(fields.get("timestamp"), fields)

        return decode_json
    if topic.encoding != "protobuf":
        raise _unusable(topic, f"message encoding {topic.encoding!r} is not protobuf or JSON")
    cls = _protobuf_class(topic)

    def decode_protobuf(data: bytes | memoryview) -> Any:
        msg = cls()
        msg.ParseFromString(bytes(data))
        fields = {f.name: v for f, v in msg.ListFields()}
        fields.setdefault("frame_id", "")
        for name in ("width", "height", "step"):
            fields.setdefault(name, 0)
        for name in ("encoding", "format"):
            fields.setdefault(name, "")
        fields.setdefault("data", b"")
        return _normalized(fields.get("timestamp"), fields)

    return decode_protobuf


def _protobuf_class(topic: SourceTopic) -> Any:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from google.protobuf.message import DecodeError

    if not topic.schema:
        raise _unusable(topic, "the file carries no protobuf schema for it")
    files = descriptor_pb2.FileDescriptorSet()
    try:
        files.ParseFromString(topic.schema)
        pool = descriptor_pool.DescriptorPool()
        for proto in files.file:
            pool.Add(proto)
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(topic.msgtype))
    except (DecodeError, KeyError, TypeError) as err:
        raise _unusable(topic, f"its protobuf schema does not parse ({type(err).__name__}: {err})") from None

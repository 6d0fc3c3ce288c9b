"""Payload decoders for the topics of a recording, from the schema the file carries.

- ROS 2 CDR with a ``ros2msg`` schema: :class:`~sanav_replay.log.codec.CdrCodec` (the
  project's own decoder; it also reads schemas rosbags' parser refuses, such as the
  service-event types rosbag2 Iron+ writes). Without a schema in the file (older SQLite bags,
  ``ros2idl``): rosbags' Humble typestore.
- ROS 1: rosbags' Noetic typestore, with the types the bag's own message definitions declare.
- Foxglove protobuf / JSON schemas: :mod:`sanav_replay.importers.foxglove`.
"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING, Any

from sanav_replay.errors import CorruptLogError

if TYPE_CHECKING:
    from sanav_replay.importers.recording import Decoder, SourceTopic


@cache
def _typestore(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _unusable(topic: SourceTopic, why: str) -> CorruptLogError:
    return CorruptLogError(f"{topic.name} ({topic.msgtype}) cannot be decoded: {why}",
                           hint="pick another topic, or re-record with the type's definition")


def decoder_for(topic: SourceTopic, storage: str) -> Decoder:
    """A function payload -> message (fields as attributes) for ``topic``."""
    from sanav_replay.importers.recording import _fields

    enc = topic.encoding
    if enc in ("protobuf", "json") or topic.msgtype.startswith("foxglove."):
        from sanav_replay.importers import foxglove

        return foxglove.decoder(topic)
    if enc == "ros1":
        return _ros1_decoder(topic)
    if enc != "cdr":
        raise _unusable(topic, f"message encoding {enc!r} is not ROS 2 CDR, ROS 1, protobuf or JSON")
    if topic.schema and topic.schema_encoding == "ros2msg":
        from sanav_replay.log.codec import CdrCodec

        try:
            codec = CdrCodec(topic.msgtype, topic.schema.decode())
        except UnicodeDecodeError as err:
            raise _unusable(topic, f"its schema is not UTF-8 text (byte {err.start})") from None
        except ValueError as err:
            raise _unusable(topic, f"its schema does not parse ({err})") from None

        def decode_cdr(data: bytes | memoryview) -> Any:
            return _fields(codec.decode(data))

        return decode_cdr
    ts = _typestore(False)
    if topic.msgtype not in ts.types:
        raise _unusable(topic, "the file carries no definition of the type and it is not a standard ROS 2 type")

    def decode_store(data: bytes | memoryview) -> Any:
        return ts.deserialize_cdr(bytes(data), topic.msgtype)

    return decode_store


def _ros1_decoder(topic: SourceTopic) -> Decoder:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    base = _typestore(True)
    ts = base
    if topic.msgtype not in base.types and topic.schema:
        ts = get_typestore(Stores.EMPTY)
        try:
            ts.register(get_types_from_msg(topic.schema.decode("utf-8", "replace"), topic.msgtype))
        except Exception as err:  # rosbags raises its own parser errors
            raise _unusable(topic, f"its message definition does not parse ({type(err).__name__})") from None
    if topic.msgtype not in ts.types:
        raise _unusable(topic, "the bag carries no definition of the type")

    def decode(data: bytes | memoryview) -> Any:
        return ts.deserialize_ros1(bytes(data), topic.msgtype)

    return decode

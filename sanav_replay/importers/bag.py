"""Import ROS recordings (rosbag2 MCAP / SQLite, split or single-file, ROS 1 .bag) into a sanav log.

Read through ``rosbags`` (:class:`rosbags.highlevel.AnyReader`): messages are streamed in
receive-time order and deserialized one at a time with the bag's own type definitions, so
memory stays bounded by one message plus the log writer's open chunk.

Streams:

- frames: the one ``sensor_msgs/Image`` or ``CompressedImage`` topic (``--image-topic``
  picks one when there are several); capture stamp = ``header.stamp`` (the bag's receive
  time when the header is zero), receive time = the bag's timestamp.
- commands: ``geometry_msgs/Twist`` or ``TwistStamped`` (``--cmd-topic``; picked
  automatically when there is exactly one). The last command received between a frame and
  the next is the frame's command (``linear.x``, ``angular.z``), held while none arrives;
  stored as ``/cmd_vel`` and as wheel rates.
- ``nav_msgs/Odometry`` (the first such topic): kept as ``/reference/odom``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sanav_replay.errors import (
    BadInputError,
    CorruptLogError,
    MissingTopicError,
    SanavError,
    UsageError,
)
from sanav_replay.importers.images import (
    compressed_format,
    compressed_size_px,
    decode_compressed,
    encode_pixels,
    pixels_from_image,
)
from sanav_replay.importers.output import ImportLog, ImportResult, StopFlag
from sanav_replay.importers.schemas import check_bag_schemas

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
ODOM_TYPE = "nav_msgs/msg/Odometry"
BAG_SUFFIXES = (".bag", ".mcap", ".db3")

Progress = Callable[[int, int], None]
"""Called with (messages read, messages to read)."""


@dataclass(frozen=True)
class FrameOptions:
    """How frames are stored: JPEG at ``jpeg_quality`` (0-100), or PNG when ``lossless``.
    JPEG CompressedImage frames are stored as recorded either way (no re-encoding)."""

    lossless: bool = False
    jpeg_quality: int = 90


DEFAULT_FRAMES = FrameOptions()


def is_bag(path: str | Path) -> bool:
    """A rosbag2 directory (``metadata.yaml``), or a ``.bag`` / ``.db3`` / ``.mcap`` that is a
    ROS recording (an MCAP written by rosbag2, not a sanav log)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix in BAG_SUFFIXES and p.is_file()


def _open(paths: Sequence[Path]) -> Any:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise BadInputError(f"{', '.join(missing)} does not exist", hint="give a bag directory or file")
    try:
        reader = AnyReader(list(paths), default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as err:  # rosbags raises many types for unreadable bags
        raise CorruptLogError(f"{', '.join(map(str, paths))} is damaged or not a ROS bag ({_why(err)})",
                              hint="nothing was written; give a rosbag2 directory, .mcap, .db3 or ROS 1 .bag") from None
    return reader


def _why(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text[:160]}" if text else type(err).__name__


def _topics_text(topics: dict[str, Any]) -> str:
    return ", ".join(f"{name} ({info.msgtype}, {info.msgcount})" for name, info in sorted(topics.items()))


def _choose(topics: dict[str, Any], types: Sequence[str], wanted: str | None, what: str, flag: str,
            *, required: bool) -> str | None:
    if wanted is not None:
        if wanted not in topics:
            raise MissingTopicError(f"the bag has no topic {wanted}", hint=f"its topics: {_topics_text(topics)}")
        if topics[wanted].msgtype not in types:
            raise MissingTopicError(f"{wanted} is {topics[wanted].msgtype}, not {' or '.join(types)}",
                                    hint=f"pick another {flag}")
        return wanted
    found = {n: i for n, i in topics.items() if i.msgtype in types}
    if len(found) == 1:
        return next(iter(found))
    if not found:
        if required:
            raise MissingTopicError(f"the bag has no {what} topic ({' or '.join(types)})",
                                    hint=f"its topics: {_topics_text(topics) or 'none'}")
        return None
    raise UsageError(f"the bag has {len(found)} {what} topics: {_topics_text(found)}", hint=f"pick one with {flag}")


def _stamp_ns(msg: Any, fallback_ns: int) -> int:
    header = getattr(msg, "header", None)
    if header is None:
        return fallback_ns
    stamp = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return stamp if stamp > 0 else fallback_ns


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def import_bag(
    paths: Sequence[str | Path],
    log: ImportLog,
    *,
    image_topic: str | None = None,
    cmd_topic: str | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    frames: FrameOptions = DEFAULT_FRAMES,
    progress: Progress | None = None,
    stop: StopFlag | None = None,
) -> ImportResult:
    """Stream a bag into ``log`` (an open :class:`ImportLog`); ``start_s``/``end_s`` are seconds
    from the bag's first message. Raises a BadInputError subclass for a bag without an image
    topic, an unknown encoding, a frame size that does not match, or a damaged bag."""
    bag_paths = [Path(p) for p in paths]
    checked = check_bag_schemas(p for p in bag_paths if p.exists())  # before rosbags sees a definition
    reader = _open(bag_paths)
    try:
        topics = reader.topics
        image = _choose(topics, IMAGE_TYPES, image_topic, "image", "--image-topic", required=True)
        cmd = _choose(topics, CMD_TYPES, cmd_topic, "velocity command", "--cmd-topic", required=cmd_topic is not None)
        odom = next((n for n, i in sorted(topics.items()) if i.msgtype == ODOM_TYPE), None)
        names = {n for n in (image, cmd, odom) if n is not None}
        connections = [c for c in reader.connections if c.topic in names]
        total = sum(topics[n].msgcount for n in names)
        t0 = reader.start_time
        if topics[image].msgcount > 1 and reader.duration > 0:
            log.set_frame_rate((topics[image].msgcount - 1) / (reader.duration / 1e9))
        lo = t0 + int(start_s * 1e9) if start_s is not None else None
        hi = t0 + int(end_s * 1e9) if end_s is not None else None
        log.run_extra.update({"imported_from": ",".join(map(str, bag_paths)), "image_topic": str(image),
                              "cmd_topic": cmd or "", "bag_format": "ros1" if not reader.is2 else "rosbag2"})
        read = 0
        pending: tuple[float, float, int] | None = None  # latest command since the last frame
        held: tuple[float, float] | None = None
        last_frame_stamp: int | None = None
        stream = reader.messages(connections=connections, start=lo, stop=hi)
        while True:
            if stop is not None and stop.set:
                break
            try:
                item = next(stream, None)
                if item is None:
                    break
                conn, bag_ns, raw = item
                checked.check_message(conn.msgtype, raw, f"{bag_paths[0]}: message {read + 1} on {conn.topic}")
                msg = reader.deserialize(raw, conn.msgtype)
            except SanavError:
                raise
            except Exception as err:  # rosbags / sqlite / mcap / decompression errors
                raise CorruptLogError(f"{bag_paths[0]} is damaged after {read} messages ({_why(err)})",
                                      hint="nothing was written; cut the readable part with --end") from None
            read += 1
            if conn.topic == image:
                if last_frame_stamp is not None:
                    held = _flush_command(log, last_frame_stamp, pending, held)
                    pending = None
                stamp = _stamp_ns(msg, bag_ns)
                data, fmt, size = _frame_bytes(conn.msgtype, msg, frames, first=log.frames == 0)
                log.frame(stamp, data, fmt, size, bag_ns)
                last_frame_stamp = stamp
            elif conn.topic == cmd:
                twist = msg.twist if conn.msgtype.endswith("TwistStamped") else msg
                pending = (float(twist.linear.x), float(twist.angular.z), bag_ns)
            elif conn.topic == odom:
                p = msg.pose.pose
                log.reference_pose(_stamp_ns(msg, bag_ns), float(p.position.x), float(p.position.y),
                                   _yaw(p.orientation), bag_ns)
            if progress is not None:
                progress(read, total)
        if last_frame_stamp is not None:
            _flush_command(log, last_frame_stamp, pending, held)
        if not log.frames:
            raise MissingTopicError(f"no frames of {image} in the chosen part of the bag",
                                    hint="check --start/--end against the bag's length (sanav info)")
        return log.result(messages_read=read, interrupted=bool(stop is not None and stop.set))
    finally:
        reader.close()


def _flush_command(log: ImportLog, frame_stamp_ns: int, pending: tuple[float, float, int] | None,
                   held: tuple[float, float] | None) -> tuple[float, float] | None:
    """Write the frame's command (the pending one, else the held one); return what is held now."""
    if pending is not None:
        log.command(frame_stamp_ns, pending[0], pending[1], pending[2])
        return pending[0], pending[1]
    if held is not None:
        log.command(frame_stamp_ns, held[0], held[1], frame_stamp_ns)
    return held


def _frame_bytes(msgtype: str, msg: Any, options: FrameOptions, *, first: bool) -> tuple[bytes, str, tuple[int, int]]:
    if msgtype.endswith("CompressedImage"):
        fmt = compressed_format(msg.format)
        data = msg.data.tobytes() if hasattr(msg.data, "tobytes") else bytes(msg.data)
        if fmt == "jpeg" or options.lossless:
            if first:  # decodable at all? (later frames: the size from the headers)
                decode_compressed(data)
            return data, fmt, compressed_size_px(data)
        stored = encode_pixels(decode_compressed(data), lossless=False, jpeg_quality=options.jpeg_quality)
    else:
        pixels = pixels_from_image(msg.encoding, int(msg.width), int(msg.height), int(msg.step), msg.data,
                                   is_bigendian=bool(msg.is_bigendian))
        stored = encode_pixels(pixels, lossless=options.lossless, jpeg_quality=options.jpeg_quality)
    return stored.data, stored.format, stored.size_px

"""Import ROS recordings (rosbag2 MCAP / SQLite, split or single-file, ROS 1 .bag) into a sanav log.

Read through :func:`sanav_replay.importers.recording.open_recording`: messages are streamed
in receive-time order and decoded one at a time with the bag's own type definitions, so
memory stays bounded by one message plus the log writer's open chunk. A killed or damaged bag
is read as far as it goes and the import says in one line what was lost (``result.lost``).

Streams:

- frames: the one ``sensor_msgs/Image`` / ``CompressedImage`` or ``foxglove.RawImage`` /
  ``foxglove.CompressedImage`` topic (``--image-topic`` picks one when there are several);
  capture stamp = ``header.stamp`` (the bag's receive time when the header is zero), receive
  time = the bag's timestamp. A frame whose stamp is not later than the last one's is
  dropped and counted; the nominal rate is the frames' own (median interval).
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

from sanav_replay.errors import CorruptLogError, MissingTopicError, SanavError, UsageError
from sanav_replay.importers.images import (
    DepthImageError,
    compressed_format,
    compressed_size_px,
    decode_compressed,
    encode_pixels,
    is_depth,
    pixels_from_image,
)
from sanav_replay.importers.output import ImportLog, ImportResult, StopFlag
from sanav_replay.importers.recording import Recording, SourceTopic

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
FOXGLOVE_IMAGE_TYPES = ("foxglove.RawImage", "foxglove.CompressedImage")
IMAGE_TYPES_ALL = IMAGE_TYPES + FOXGLOVE_IMAGE_TYPES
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


def _open(paths: Sequence[Path]) -> Recording:
    from sanav_replay.importers.recording import open_recording

    return open_recording(list(paths))


def is_compressed(msgtype: str) -> bool:
    return msgtype.endswith("CompressedImage")


def _why(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text[:160]}" if text else type(err).__name__


def _topics_text(topics: dict[str, SourceTopic], counts: dict[str, int] | None = None) -> str:
    def count(name: str) -> str:
        return f", {counts[name]}" if counts and name in counts else ""

    return ", ".join(f"{name} ({info.msgtype}{count(name)})" for name, info in sorted(topics.items()))


def _choose(topics: dict[str, SourceTopic], types: Sequence[str], wanted: str | None, what: str, flag: str,
            *, required: bool, counts: dict[str, int] | None = None) -> str | None:
    if wanted is not None:
        if wanted not in topics:
            raise MissingTopicError(f"the bag has no topic {wanted}", hint=f"its topics: {_topics_text(topics, counts)}")
        if topics[wanted].msgtype not in types:
            if what == "image" and topics[wanted].msgtype in IMAGE_TYPES_ALL:
                return wanted
            raise MissingTopicError(f"{wanted} is {topics[wanted].msgtype}, not {' or '.join(types)}",
                                    hint=f"pick another {flag}")
        return wanted
    found = {n: i for n, i in topics.items() if i.msgtype in types}
    if len(found) == 1:
        return next(iter(found))
    if not found:
        if required:
            raise MissingTopicError(f"the bag has no {what} topic ({' or '.join(types)})",
                                    hint=f"its topics: {_topics_text(topics, counts) or 'none'}")
        return None
    raise UsageError(f"the bag has {len(found)} {what} topics: {_topics_text(found, counts)}", hint=f"pick one with {flag}")


def _stamp_ns(msg: Any, fallback_ns: int) -> int:
    header = getattr(msg, "header", None)
    if header is None:
        return fallback_ns
    stamp = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return stamp if stamp > 0 else fallback_ns


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def loss_line(rec: Recording, read: dict[str, int], names: set[str], last_read_ns: int | None,
              end_ns: int | None, first_ns: int | None = None) -> str:
    """One line naming what of ``names`` could not be read ('' when nothing was lost).

    ``end_ns``: where the requested part ends (None: the end of the recording); ``first_ns``:
    the recording's first receive time (the readable part's end is said relative to it)."""
    parts: list[str] = []
    if rec.problems:
        parts.append("; ".join(rec.problems[:2]) + (f" (+{len(rec.problems) - 2} more)" if len(rec.problems) > 2 else ""))
    elif not rec.complete:
        parts.append("the recording was not closed (no summary or index: killed recording?)")
    if rec.announced is not None and end_ns is None and (rec.problems or not rec.complete):
        missing = {n: rec.announced[n] - read.get(n, 0) for n in sorted(names)
                   if n in rec.announced and rec.announced[n] > read.get(n, 0)}
        if missing:
            parts.append(f"{sum(missing.values())} of {sum(rec.announced.get(n, 0) for n in names)} messages the "
                         "bag announced are missing (" + ", ".join(f"{n}: {k}" for n, k in missing.items()) + ")")
    if parts and last_read_ns is not None:
        into = f" ({(last_read_ns - first_ns) / 1e9:.3f} s into the bag)" if first_ns is not None else ""
        parts.append(f"read up to receive time {last_read_ns / 1e9:.3f} s{into}")
    return "; ".join(parts)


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
    strict: bool = False,
) -> ImportResult:
    """Stream a bag into ``log`` (an open :class:`ImportLog`); ``start_s``/``end_s`` are seconds
    from the bag's first message. What a killed or damaged bag lost is ``result.lost`` (one
    line; with ``strict`` it is raised as CorruptLogError instead). Raises a BadInputError
    subclass for a bag without an image topic, an unknown encoding, a frame size that does not
    match, or a bag with nothing readable."""
    bag_paths = [Path(p) for p in paths]
    rec = _open(bag_paths)
    try:
        topics = rec.topics
        counts = rec.announced
        image = _choose(topics, IMAGE_TYPES_ALL, image_topic, "image", "--image-topic", required=True,
                        counts=counts)
        assert image is not None
        _refuse_depth(rec, image)
        cmd = _choose(topics, CMD_TYPES, cmd_topic, "velocity command", "--cmd-topic", required=cmd_topic is not None,
                      counts=counts)
        odom = next((n for n, i in sorted(topics.items()) if i.msgtype == ODOM_TYPE), None)
        names = {n for n in (image, cmd, odom) if n is not None}
        decoders = {n: rec.decoder(n) for n in names}
        total = sum((counts or {}).get(n, 0) for n in names)
        t0 = _first_time(rec)
        lo = t0 + int(start_s * 1e9) if start_s is not None and t0 is not None else None
        hi = t0 + int(end_s * 1e9) if end_s is not None and t0 is not None else None
        log.run_extra.update({"imported_from": ",".join(map(str, bag_paths)), "image_topic": str(image),
                              "cmd_topic": cmd or "", "bag_format": "ros1" if rec.kind == "ros1" else "rosbag2"
                              if rec.kind == "rosbag2" else rec.kind, "bag_storage": rec.storage})
        read = 0
        per_topic: dict[str, int] = {}
        last_read_ns: int | None = None
        pending: tuple[float, float, int] | None = None  # latest command since the last frame
        held: tuple[float, float] | None = None
        last_frame: tuple[int, int] | None = None  # (capture stamp, receive time) of the last frame
        odom_since_frame: list[tuple[int, float, float, float, int]] = []
        image_type = topics[image].msgtype
        for item in rec.messages(names, lo, hi):
            if stop is not None and stop.set:
                break
            try:
                msg = decoders[item.topic](item.data)
            except SanavError:
                raise
            except Exception as err:  # a payload that does not match its schema
                rec.problems.append(f"a {item.topic} message at receive time {item.log_time_ns / 1e9:.3f} s "
                                    f"does not decode ({_why(err)}): skipped")
                continue
            read += 1
            per_topic[item.topic] = per_topic.get(item.topic, 0) + 1
            last_read_ns = item.log_time_ns
            bag_ns = item.log_time_ns
            if item.topic == image:
                stamp = frame_stamp(msg, bag_ns)
                if not log.accepts(stamp):
                    continue
                if last_frame is not None:
                    held = _flush_command(log, last_frame[0], pending, held, floor_ns=last_frame[1])
                    pending = None
                    _flush_odom(log, odom_since_frame)
                data, fmt, size = _frame_bytes(image_type, msg, frames, first=log.frames == 0, topic=image)
                log.frame(stamp, data, fmt, size, bag_ns)
                last_frame = (stamp, bag_ns)
            elif item.topic == cmd:
                twist = msg.twist if topics[cmd].msgtype.endswith("TwistStamped") else msg
                pending = (float(twist.linear.x), float(twist.angular.z), bag_ns)
            elif item.topic == odom and log.frames:
                p = msg.pose.pose
                odom_since_frame.append((_stamp_ns(msg, bag_ns), float(p.position.x), float(p.position.y),
                                         _yaw(p.orientation), bag_ns))
            if progress is not None:
                progress(read, max(total, read))
        if last_frame is not None:
            # the last frame's command: one that came within a frame interval of it, else the held one
            rate = log.frame_rate
            window_ns = int(1e9 / rate) if rate else 1_000_000_000
            if pending is not None and pending[2] > last_frame[1] + window_ns:
                pending = None
            _flush_command(log, last_frame[0], pending, held, floor_ns=last_frame[1], clamp_ns=last_frame[1] + window_ns)
            _flush_odom(log, [pose for pose in odom_since_frame if pose[4] <= last_frame[1] + window_ns])
        if not log.frames:
            hint = (f"check --start/--end against the bag's length (sanav info {' '.join(map(str, bag_paths))})"
                    if start_s is not None or end_s is not None else
                    f"see what the bag holds: sanav info {' '.join(map(str, bag_paths))}")
            raise MissingTopicError(f"no frames of {image} in the chosen part of the bag", hint=hint)
        log.lost = loss_line(rec, per_topic, names, last_read_ns, hi, t0)
        if strict and log.lost:
            raise CorruptLogError(f"{bag_paths[0]} lost messages: {log.lost}",
                                  hint="nothing was written (--strict); import without --strict to keep the readable part")
        if strict and log.stamp_problems:
            raise CorruptLogError(f"{image}: {log.stamp_problems}",
                                  hint="nothing was written (--strict); import without --strict to drop them")
        return log.result(messages_read=read, interrupted=bool(stop is not None and stop.set))
    finally:
        rec.close()


def _first_time(rec: Recording) -> int | None:
    """The first receive time of the recording (for --start / --end)."""
    for item in rec.messages():
        return item.log_time_ns
    return None


def _flush_odom(log: ImportLog, poses: list[tuple[int, float, float, float, int]]) -> None:
    for stamp, x, y, theta, bag_ns in poses:
        log.reference_pose(stamp, x, y, theta, bag_ns)
    poses.clear()


def _flush_command(log: ImportLog, frame_stamp_ns: int, pending: tuple[float, float, int] | None,
                   held: tuple[float, float] | None, *, floor_ns: int | None = None,
                   clamp_ns: int | None = None) -> tuple[float, float] | None:
    """Write the frame's command (the pending one, else the held one); return what is held now.
    Its log time is kept within [``floor_ns``, ``clamp_ns``] (the frames' span)."""
    if pending is not None:
        at = pending[2] if clamp_ns is None else min(pending[2], clamp_ns)
        at = at if floor_ns is None else max(at, floor_ns)
        log.command(frame_stamp_ns, pending[0], pending[1], at)
        return pending[0], pending[1]
    if held is not None:
        log.command(frame_stamp_ns, held[0], held[1], frame_stamp_ns)
    return held


def frame_stamp(msg: Any, fallback_ns: int) -> int:
    """A frame's capture stamp: ``header.stamp`` (ROS), ``timestamp`` (Foxglove); the receive
    time when it is zero or absent."""
    return _stamp_ns(msg, fallback_ns)


def _refuse_depth(rec: Recording, image: str) -> None:
    """Refuse a depth topic before reading it all: its first message's encoding says so."""
    decode = rec.decoder(image)
    for item in rec.messages({image}):
        try:
            msg = decode(item.data)
        except Exception:  # noqa: BLE001 - the import loop reports undecodable payloads
            return
        text = str(getattr(msg, "format", "")) if is_compressed(rec.topics[image].msgtype) else str(msg.encoding)
        if is_depth(text):
            others = [n for n, tp in sorted(rec.topics.items())
                      if n != image and tp.msgtype in IMAGE_TYPES_ALL and "depth" not in n.lower()]
            raise DepthImageError(
                f"{image} holds depth images ({text}), not camera frames",
                hint=(f"pick a camera topic with --image-topic: {', '.join(others)}" if others
                      else "the bag has no other image topic; a camera topic is needed"))
        return


def _frame_bytes(msgtype: str, msg: Any, options: FrameOptions, *, first: bool,
                 topic: str = "") -> tuple[bytes, str, tuple[int, int]]:
    if is_compressed(msgtype):
        data = msg.data.tobytes() if hasattr(msg.data, "tobytes") else bytes(msg.data)
        fmt = compressed_format(str(msg.format), data)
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

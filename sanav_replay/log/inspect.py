"""What is in a log: the facts behind ``sanav info`` (works on any MCAP file; ROS bags, SQLite
and videos are summarised into the same :class:`LogSummary` by
:mod:`sanav_replay.importers.summary`).

Frame intervals are measured on the image topics (sensor_msgs CompressedImage / Image,
foxglove.CompressedImage / RawImage) from the capture stamp: the message publish time in
sanav logs, the header stamp (Foxglove: ``timestamp``) in other files, or the log time when
a file has neither. Duplicated and out-of-order capture stamps are counted (in arrival order);
the intervals are those of the sorted distinct stamps. Frames missing from the stamps are
estimated against the nominal frame interval 1 / fps (``camera.fps_nominal`` of
``sanav.config``, else the median interval) over the whole span, so a late frame (one long
interval, one short) is not a lost one. What the recorder itself dropped is its own count
(``sanav.recorder`` metadata), shown as such.
"""

from __future__ import annotations

import datetime as dt
import os
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from sanav_replay.log import topics as t
from sanav_replay.log.reader import AttachmentInfo, LogReader, open_log

IMAGE_TYPES = frozenset({
    "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image",
    "sensor_msgs/CompressedImage", "sensor_msgs/Image",
    "foxglove.CompressedImage", "foxglove.RawImage",
})


@dataclass(frozen=True)
class TopicSummary:
    name: str
    msgtype: str
    message_encoding: str
    count: int
    rate_hz: float | None
    """(count - 1) / time span of the topic; None for fewer than 2 messages."""
    known: bool
    first_log_time_ns: int | None
    last_log_time_ns: int | None


@dataclass(frozen=True)
class FrameStats:
    topic: str
    frames: int
    mean_interval_s: float | None
    min_interval_s: float | None
    max_interval_s: float | None
    nominal_fps: float | None
    nominal_from: str
    """"metadata" (camera.fps_nominal) or "median" (of the intervals)."""
    dropped_frames_est: int
    """Frames the stamps miss: the lesser of round(span x nominal fps) + 1 - frames and the
    frames the long intervals leave room for (round(interval x fps) - 1 each), at least 0: a frame
    stamped 1.5 periods late is not a lost frame, nor is a nominal rate a little off."""
    time_basis: str
    """"publish" (capture stamps of a sanav log), "header" (the messages' own stamps) or "log"."""
    encoding: str = ""
    """The first frame's encoding (Image) or format (CompressedImage; its data's signature
    when the format is empty or unknown)."""
    encoding_note: str = ""
    """How the encoding is read when not as named (8UC3 as bgr8) or why not at all (depth)."""
    duplicate_stamps: int = 0
    out_of_order_stamps: int = 0
    """Frames whose capture stamp equals / precedes the one before (arrival order)."""
    announced_frames: int | None = None
    """Frames the file's index, metadata or container announced (None: it does not say)."""
    recorder_dropped: int | None = None
    """Messages of this topic the recorder dropped (its ``sanav.recorder`` metadata), if recorded."""


@dataclass(frozen=True)
class LogSummary:
    path: str
    file_size: int
    complete: bool
    intact: bool
    bytes_readable: int
    problems: tuple[str, ...]
    profile: str
    library: str
    message_count: int
    start_ns: int | None
    end_ns: int | None
    duration_s: float | None
    topics: tuple[TopicSummary, ...]
    frames: tuple[FrameStats, ...]
    metadata: dict[str, dict[str, str]]
    attachments: tuple[AttachmentInfo, ...]
    format: str = "mcap"
    """"mcap", "rosbag2 (mcap)", "rosbag2 (sqlite3)", "ros1" or "video"."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarize_log(path: str | os.PathLike[str]) -> LogSummary:
    """Read (and verify) a log and summarise it. Raises the log errors of LogReader."""
    with open_log(path, verify=True) as reader:
        return summarize_reader(reader)


def summarize_reader(reader: LogReader) -> LogSummary:
    reader.verify()
    ranges = reader.topic_time_ranges_ns()
    topics = []
    for info in reader.topics():
        lo, hi = ranges.get(info.name, (None, None))
        rate = None
        if info.count >= 2 and lo is not None and hi is not None and hi > lo:
            rate = (info.count - 1) / ((hi - lo) / 1e9)
        topics.append(TopicSummary(info.name, info.msgtype, info.message_encoding, info.count,
                                   rate, info.known, lo, hi))
    metadata = reader.metadata()
    fps_text = metadata.get(t.METADATA_CONFIG, {}).get("camera.fps_nominal")
    try:
        fps_meta = float(fps_text) if fps_text else None
    except ValueError:
        fps_meta = None
    recorder = metadata.get(t.METADATA_RECORDER, {})
    frames = tuple(
        replace(_frame_stats(reader, info.name, fps_meta), recorder_dropped=_recorder_dropped(recorder, info.name))
        for info in reader.topics() if info.msgtype in IMAGE_TYPES and info.count
    )
    status = reader.status
    span = reader.time_range_ns()
    return LogSummary(
        path=str(reader.path), file_size=status.file_size, complete=status.complete,
        intact=status.intact, bytes_readable=status.bytes_readable, problems=status.problems,
        profile=reader.profile, library=reader.library, message_count=status.message_count,
        start_ns=span[0] if span else None, end_ns=span[1] if span else None,
        duration_s=(span[1] - span[0]) / 1e9 if span else None,
        topics=tuple(topics), frames=frames, metadata=metadata, attachments=reader.attachments(),
    )


def _frame_stats(reader: LogReader, topic: str, fps_meta: float | None) -> FrameStats:
    info = next((i for i in reader.topics() if i.name == topic), None)
    if info is not None and not info.known and info.message_encoding in ("cdr", "protobuf", "json"):
        return _foreign_frame_stats(reader, topic)
    pub, log = [], []
    for raw in reader.raw_messages([topic]):
        pub.append(raw.publish_time_ns)
        log.append(raw.log_time_ns)
    use_pub = any(pub) and pub != log
    return frame_stats(topic, pub if use_pub else log, "publish" if use_pub else "log", fps_meta)


def _foreign_frame_stats(reader: LogReader, topic: str) -> FrameStats:
    """Frame statistics of a ROS 2 / Foxglove image topic in an MCAP from its messages' own stamps."""
    from sanav_replay.importers.recording import SourceTopic
    from sanav_replay.importers.summary import ImageStamps

    schema = reader.schema_of(topic)
    name, s_enc, s_data, m_enc = schema if schema else ("", "", b"", "")
    stamps = ImageStamps(SourceTopic(topic, name, m_enc, s_enc, s_data))
    for raw in reader.raw_messages([topic]):
        stamps.add(raw.data, raw.log_time_ns)
    return stamps.stats(None)


def frame_stats(topic: str, stamps_ns: list[int] | np.ndarray, basis: str, fps_meta: float | None, *,
                encoding: str = "", encoding_note: str = "", announced: int | None = None) -> FrameStats:
    """Frame statistics of capture stamps in arrival order (ns); ``basis`` names their clock."""
    arrival = np.asarray(stamps_ns, dtype=np.int64)
    steps = np.diff(arrival)
    duplicates, backwards = int((steps == 0).sum()), int((steps < 0).sum())
    times = np.unique(arrival)
    extra: dict[str, Any] = {"encoding": encoding, "encoding_note": encoding_note, "duplicate_stamps": duplicates,
                             "out_of_order_stamps": backwards, "announced_frames": announced}
    intervals_s = np.diff(times) / 1e9
    if len(intervals_s) == 0:
        return FrameStats(topic, len(arrival), None, None, None, fps_meta,
                          "metadata" if fps_meta else "median", 0, basis, **extra)
    median = float(np.median(intervals_s))
    nominal: float | None
    if fps_meta:
        nominal, source = fps_meta, "metadata"
    else:
        nominal, source = (1.0 / median if median > 0 else None), "median"
    dropped = 0
    if nominal:
        # a frame counts as missing only where an interval leaves room for it AND the whole span
        # lacks it: one late frame (a long interval, then a short one) and a nominal rate a little
        # off over many jittered intervals are not lost frames
        span_periods = (times[-1] - times[0]) / 1e9 * nominal
        by_span = max(0, int(np.rint(span_periods)) + 1 - len(times))
        by_interval = int(np.clip(np.rint(intervals_s * nominal) - 1, 0, None).sum())
        dropped = min(by_span, by_interval)
    return FrameStats(topic, len(arrival), float(intervals_s.mean()), float(intervals_s.min()),
                      float(intervals_s.max()), nominal, source, dropped, basis, **extra)


def stamp_line(f: FrameStats) -> str:
    """One line naming duplicated and out-of-order capture stamps ('' when there are none)."""
    parts = []
    if f.duplicate_stamps:
        parts.append(f"{f.duplicate_stamps} duplicated")
    if f.out_of_order_stamps:
        parts.append(f"{f.out_of_order_stamps} out of order")
    return f"{f.topic}: capture stamps {' and '.join(parts)} (import drops those frames)" if parts else ""


def _recorder_dropped(recorder: dict[str, str], topic: str) -> int | None:
    """The recorder's drop count of ``topic`` (0 when it recorded a total but none for the topic)."""
    if "dropped_total" not in recorder:
        return None
    try:
        return int(recorder.get(f"dropped.{topic}", "0"))
    except ValueError:
        return None


def _drops_text(f: FrameStats) -> str:
    """'0 dropped (recorder)', plus the stamps' count when they miss frames; '~N dropped (stamps)'
    for a log without the recorder's count."""
    if f.recorder_dropped is None:
        return f"~{f.dropped_frames_est} dropped (from the stamps)"
    source = f"; ~{f.dropped_frames_est} missing by the stamps" if f.dropped_frames_est else ""
    return f"{f.recorder_dropped} dropped (recorder){source}"


def _when(ns: int | None) -> str:
    if ns is None:
        return "-"
    stamp = dt.datetime.fromtimestamp(ns / 1e9, tz=dt.UTC)
    return f"{stamp.isoformat(timespec='milliseconds').replace('+00:00', 'Z')}  ({ns / 1e9:.3f} s)"


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return f"{n} B"


def status_line(s: LogSummary) -> str:
    """One line: complete / truncated / damaged, and how much is readable."""
    if s.intact:
        return "complete"
    pct = 100.0 * s.bytes_readable / s.file_size if s.file_size else 0.0
    if s.format == "video":
        return f"CUT SHORT or damaged; {s.problems[0] if s.problems else 'fewer frames than announced'}"
    missing = "summary" if "mcap" in s.format else "index"
    state = "complete but DAMAGED" if s.complete else f"TRUNCATED (no {missing}: killed recording?)"
    last = f"{s.end_ns / 1e9:.3f} s" if s.end_ns is not None else "-"
    line = (f"{state}; {s.message_count} messages readable, last at log time {last}; "
            f"{_size(s.bytes_readable)} of {_size(s.file_size)} readable ({pct:.1f} %)")
    if s.format != "mcap" and s.problems:
        line += f"; {s.problems[0]}"
    return line


def format_summary(s: LogSummary) -> str:
    """The human table of ``sanav info``."""
    lines = [
        f"log         {s.path}  ({_size(s.file_size)})" if s.format == "mcap" else
        f"recording   {s.path}  ({_size(s.file_size)}, {s.format})",
        f"status      {status_line(s)}",
        f"writer      {s.library or '-'}  profile {s.profile or '-'}",
        f"start       {_when(s.start_ns)}",
        f"end         {_when(s.end_ns)}",
        f"duration    {s.duration_s:.3f} s" if s.duration_s is not None else "duration    -",
        f"messages    {s.message_count}",
        "",
    ]
    from sanav_replay.text_table import format_table

    lines.append(format_table(  # on a narrow terminal the schema, then the rate column are hidden
        ["topic", "type", "count", "rate Hz", "schema"],
        [[tp.name, tp.msgtype, str(tp.count), f"{tp.rate_hz:.2f}" if tp.rate_hz is not None else "-",
          "sanav" if tp.known else "foreign"] for tp in s.topics],
        right_align_from=2, drop_order=(4, 3)))
    for f in s.frames:
        lines.append("")
        if f.mean_interval_s is None:
            lines.append(f"frames {f.topic}: {f.frames} frame(s), no intervals"
                         + (f"; encoding {f.encoding}" if f.encoding else "")
                         + (f": {f.encoding_note}" if f.encoding_note else ""))
            continue
        assert f.min_interval_s is not None and f.max_interval_s is not None
        nominal = f"{f.nominal_fps:.2f} fps ({f.nominal_from})" if f.nominal_fps else "-"
        lines.append(
            f"frames {f.topic}: {f.frames} frames; interval mean {1e3 * f.mean_interval_s:.1f} ms "
            f"(min {1e3 * f.min_interval_s:.1f}, max {1e3 * f.max_interval_s:.1f}) on {f.time_basis} "
            f"time; nominal {nominal}; {_drops_text(f)}")
        if f.encoding:
            lines.append(f"  encoding {f.encoding}" + (f": {f.encoding_note}" if f.encoding_note else ""))
        if stamp_line(f):
            lines.append(f"  {stamp_line(f)}")
        if f.announced_frames is not None and f.announced_frames > f.frames:
            lines.append(f"  {f.announced_frames - f.frames} of the {f.announced_frames} frames announced are missing")
    if s.metadata:
        lines += ["", "metadata"]
        for name, values in s.metadata.items():
            if name == t.METADATA_CONFIG:
                lines.append(f"  {name}: {len(values)} parameters")
            else:
                lines.append(f"  {name}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    if s.attachments:
        lines += ["", "attachments"]
        for a in s.attachments:
            lines.append(f"  {a.name}  {a.media_type}  {_size(a.size_bytes)}")
    if s.problems:
        lines += ["", "problems"]
        lines += [f"  - {p}" for p in s.problems]
    return "\n".join(lines)

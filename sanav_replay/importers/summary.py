"""``sanav info`` for recordings other tools wrote: rosbag2 directories, ``.db3``, ROS 1 bags
and videos, summarised into the same :class:`~sanav_replay.log.inspect.LogSummary` as an
MCAP log (topics, types, counts, time range, rates, the camera topics' frame statistics and
what is damaged or missing).

Counts and times are those of the messages actually readable (every message is visited, as
``ros2 bag info`` cannot do for a killed bag); where the bag's own metadata or index announced
more, the shortfall is one of the problems.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sanav_replay.importers.recording import Decoder, Recording, SourceTopic, open_recording
from sanav_replay.log.inspect import IMAGE_TYPES, FrameStats, LogSummary, TopicSummary, frame_stats

_CDR_STAMP = struct.Struct("<iI")
_ROS1_STAMP = struct.Struct("<II")


class ImageStamps:
    """Collects an image topic's capture stamps (arrival order) and its first frame's encoding.

    The stamp is read straight from the payload where the layout is fixed (``std_msgs/Header``
    first: CDR after the 4-byte encapsulation header, ROS 1 after ``seq``); otherwise the
    payload is decoded."""

    def __init__(self, topic: SourceTopic, decode: Decoder | None = None, *, raw_payload: bool = True) -> None:
        self.topic = topic
        self._decode = decode
        self.stamps: list[int] = []
        self.encoding = ""
        self.note = ""
        self._fixed = (_CDR_STAMP if topic.encoding == "cdr" else _ROS1_STAMP if topic.encoding == "ros1"
                       else None) if raw_payload else None
        self._basis = "header"

    def _decoder(self) -> Decoder:
        if self._decode is None:
            from sanav_replay.importers.decoding import decoder_for

            self._decode = decoder_for(self.topic, "")
        return self._decode

    def add(self, data: bytes | memoryview, log_time_ns: int) -> None:
        msg = None
        if not self.stamps and not self.encoding:
            msg = self._first(data)
        stamp = 0
        if self._fixed is not None and msg is None:
            try:
                sec, nsec = self._fixed.unpack_from(data, 4)
                stamp = sec * 1_000_000_000 + nsec
            except struct.error:
                stamp = 0
        else:
            try:
                msg = msg if msg is not None else self._decoder()(data)
                stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            except Exception:  # noqa: BLE001 - an undecodable payload counts at its receive time
                stamp = 0
        self.stamps.append(stamp if stamp > 0 else log_time_ns)
        if stamp <= 0:
            self._basis = "log" if len(self.stamps) == 1 or self._basis == "log" else "header/log"

    def _first(self, data: bytes | memoryview) -> Any:
        from sanav_replay.importers.encodings import data_signature, encoding_note

        try:
            msg = self._decoder()(data)
        except Exception as err:  # noqa: BLE001 - reported as the encoding
            self.encoding = f"undecodable ({type(err).__name__})"
            return None
        if self.topic.msgtype.endswith("CompressedImage"):
            fmt = str(getattr(msg, "format", ""))
            found = data_signature(bytes(memoryview(msg.data)[:8]) if msg.data is not None else b"")
            self.encoding = fmt or "(empty format)"
            self.note = encoding_note(fmt)
            if found and found not in fmt.lower() and not self.note:
                self.note = f"read as {found} by its data's signature"
        else:
            enc = str(getattr(msg, "encoding", ""))
            self.encoding = f"{enc} {getattr(msg, 'width', '?')}x{getattr(msg, 'height', '?')}"
            self.note = encoding_note(enc)
        return msg

    def stats(self, fps_meta: float | None, *, announced: int | None = None) -> FrameStats:
        return frame_stats(self.topic.name, self.stamps, self._basis, fps_meta, encoding=self.encoding,
                           encoding_note=self.note, announced=announced)


def summarize_recording(sources: Sequence[str | Path]) -> LogSummary:
    """Read every readable message of a recording and summarise it (a one-line BadInputError
    subclass when nothing of it is readable)."""
    rec = open_recording(list(sources))
    try:
        return _summarize(rec, sources)
    finally:
        rec.close()


def _summarize(rec: Recording, sources: Sequence[str | Path]) -> LogSummary:
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    images = {name: ImageStamps(tp, rec.decoder(name), raw_payload=not rec.message_compression)
              for name, tp in rec.topics.items() if tp.msgtype in IMAGE_TYPES}
    for item in rec.messages():
        name, ns = item.topic, item.log_time_ns
        n = counts.get(name, 0)
        counts[name] = n + 1
        if not n:
            first[name] = ns
        last[name] = ns
        stamps = images.get(name)
        if stamps is not None:
            stamps.add(item.data, ns)
    problems = list(rec.problems)
    announced = rec.announced
    if announced is not None:
        missing = {n: k - counts.get(n, 0) for n, k in sorted(announced.items()) if k > counts.get(n, 0)}
        if missing:
            problems.append(f"{sum(missing.values())} of the {sum(announced.values())} messages the bag announced "
                            "are missing (" + ", ".join(f"{n}: {k}" for n, k in missing.items()) + ")")
    if not rec.complete and not problems:
        problems.append("the recording was not closed (no index or summary: killed recording?)")
    topics = []
    for name, tp in sorted(rec.topics.items()):
        n = counts.get(name, 0)
        lo, hi = first.get(name), last.get(name)
        rate = (n - 1) / ((hi - lo) / 1e9) if n >= 2 and lo is not None and hi is not None and hi > lo else None
        topics.append(TopicSummary(name, tp.msgtype, tp.encoding, n, rate, False, lo, hi))
    frames = tuple(images[n].stats(None, announced=(announced or {}).get(n))
                   for n in sorted(images) if counts.get(n))
    start = min(first.values()) if first else None
    end = max(last.values()) if last else None
    fmt = rec.kind if rec.kind == "ros1" else f"{rec.kind} ({rec.storage})" if rec.kind == "rosbag2" else rec.kind
    return LogSummary(
        path=", ".join(map(str, sources)), file_size=rec.file_size, complete=rec.complete,
        intact=rec.complete and not problems, bytes_readable=min(rec.bytes_readable, rec.file_size),
        problems=tuple(problems), profile="ros1" if rec.kind == "ros1" else "ros2", library=rec.library,
        message_count=sum(counts.values()), start_ns=start, end_ns=end,
        duration_s=(end - start) / 1e9 if start is not None and end is not None else None,
        topics=tuple(topics), frames=frames, metadata={}, attachments=(), format=fmt)


def summarize_video(path: str | Path) -> LogSummary:
    """A video's frames as one image topic: the container's figures, and every frame decoded
    (a cut file: fewer than announced, named as a problem)."""
    import cv2

    from sanav_replay.importers.video import probe_video, shortfall

    p = Path(path)
    probe = probe_video(p)
    cap = cv2.VideoCapture(str(p))
    stamps: list[int] = []
    try:
        while cap.grab():
            stamps.append(int(round(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e6)))
    finally:
        cap.release()
    lost = shortfall(probe.frames, len(stamps))
    topic = "video"
    n = len(stamps)
    span = (stamps[-1] - stamps[0]) if n >= 2 else 0
    rate = (n - 1) / (span / 1e9) if span > 0 else None
    frames = frame_stats(topic, stamps, "container", probe.fps or None,
                         encoding=f"{probe.codec or '?'} {probe.width}x{probe.height}", announced=probe.frames or None)
    size = p.stat().st_size
    return LogSummary(
        path=str(p), file_size=size, complete=not lost, intact=not lost, bytes_readable=size,
        problems=(lost,) if lost else (), profile="video", library=f"{probe.codec} video", message_count=n,
        start_ns=stamps[0] if stamps else None, end_ns=stamps[-1] if stamps else None,
        duration_s=span / 1e9 if stamps else None,
        topics=(TopicSummary(topic, probe.codec, "video", n, rate, False, stamps[0] if stamps else None,
                             stamps[-1] if stamps else None),),
        frames=(frames,) if n else (), metadata={}, attachments=(), format="video")

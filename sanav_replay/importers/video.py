"""Import a video file (anything OpenCV's FFmpeg backend opens) into a sanav log.

Frames come through the recorder's :class:`recorder.sources.VideoFileSource`; capture stamps
are the file's own frame times after a start time (default: the file's modification time,
so importing the same file twice gives the same log). A video has no commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from sanav_replay.errors import BadInputError, CorruptLogError, MissingTopicError

if TYPE_CHECKING:  # the import's modules load the pipeline's parameters; `sanav info` needs none
    from sanav_replay.importers.bag import FrameOptions, Progress
    from sanav_replay.importers.output import ImportLog, ImportResult, StopFlag

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v", ".mjpeg", ".mjpg")


def is_video(path: str | Path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


@dataclass(frozen=True)
class VideoProbe:
    """What a video's container announces (before any frame is decoded)."""

    frames: int
    """Frame count the container announces (0: it does not say)."""
    fps: float
    width: int
    height: int
    codec: str


def probe_video(path: str | Path) -> VideoProbe:
    """The container's own figures; BadInputError when OpenCV's FFmpeg backend cannot open it."""
    import cv2

    from recorder.sources import quiet_opencv

    quiet_opencv()
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise BadInputError(f"video file {path} cannot be opened (damaged, or a codec FFmpeg lacks)",
                                hint="check the file with another player")
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC))
        codec = "".join(chr((fourcc >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00 ") if fourcc else ""
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        return VideoProbe(max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0), fps if math.isfinite(fps) and fps > 0 else 0.0,
                          int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), codec)
    finally:
        cap.release()


def shortfall(announced: int, decoded: int) -> str:
    """One line when fewer frames decoded than the container announced ('' otherwise)."""
    if announced and decoded < announced:
        return (f"the video is cut short or damaged: {decoded} of the {announced} frames its container "
                f"announced decode ({announced - decoded} missing)")
    return ""


def import_video(
    path: str | Path,
    log: ImportLog,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    frames: FrameOptions | None = None,
    start_ns: int | None = None,
    progress: Progress | None = None,
    stop: StopFlag | None = None,
    strict: bool = False,
) -> ImportResult:
    """Stream a video into ``log``; ``start_s``/``end_s`` are seconds from the first frame.
    Fewer frames than the container announced is ``result.lost`` (CorruptLogError with
    ``strict``)."""
    from recorder.sources import VideoFileSource
    from sanav_replay.importers.bag import DEFAULT_FRAMES
    from sanav_replay.importers.images import encode_pixels

    frames = frames or DEFAULT_FRAMES
    p = Path(path)
    if not p.is_file():
        raise BadInputError(f"video file {p} does not exist", hint="check the path")
    if start_ns is None:
        start_ns = p.stat().st_mtime_ns
    probe = probe_video(p)
    total = probe.frames
    log.set_frame_rate(probe.fps)
    source = VideoFileSource(str(p), start_ns=start_ns)
    read = 0
    ended_early = False
    log.run_extra.update({"imported_from": str(p)})
    try:
        for frame in source.frames():
            if stop is not None and stop.set:
                ended_early = True
                break
            read += 1
            offset_s = (frame.stamp_ns - start_ns) / 1e9
            if progress is not None:
                progress(read, max(total, read))
            if start_s is not None and offset_s < start_s:
                continue
            if end_s is not None and offset_s >= end_s:
                ended_early = True
                break
            if not log.accepts(frame.stamp_ns):
                continue
            stored = encode_pixels(frame.image_bgr, lossless=frames.lossless, jpeg_quality=frames.jpeg_quality)
            log.frame(frame.stamp_ns, stored.data, stored.format, stored.size_px, frame.stamp_ns)
    finally:
        source.close()
    if not log.frames:
        raise MissingTopicError(f"no frames of {p} in the chosen part",
                                hint=f"check --start/--end and the codec (sanav info {p})")
    if not ended_early:
        log.lost = shortfall(total, read)
    if strict and log.lost:
        raise CorruptLogError(f"{p}: {log.lost}", hint="nothing was written (--strict); import without --strict "
                              "to keep the frames that decode")
    return log.result(messages_read=read, interrupted=bool(stop is not None and stop.set))

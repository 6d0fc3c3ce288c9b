"""Import a video file (anything OpenCV's FFmpeg backend opens) into a sanav log.

Frames come through the recorder's :class:`recorder.sources.VideoFileSource`; capture stamps
are the file's own frame times after a start time (default: the file's modification time,
so importing the same file twice gives the same log). A video has no commands.
"""

from __future__ import annotations

from pathlib import Path

from sanav_replay.errors import BadInputError, MissingTopicError
from sanav_replay.importers.bag import DEFAULT_FRAMES, FrameOptions, Progress
from sanav_replay.importers.images import encode_pixels
from sanav_replay.importers.output import ImportLog, ImportResult, StopFlag

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v", ".mjpeg", ".mjpg")


def is_video(path: str | Path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def import_video(
    path: str | Path,
    log: ImportLog,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    frames: FrameOptions = DEFAULT_FRAMES,
    start_ns: int | None = None,
    progress: Progress | None = None,
    stop: StopFlag | None = None,
) -> ImportResult:
    """Stream a video into ``log``; ``start_s``/``end_s`` are seconds from the first frame."""
    import cv2

    from recorder.sources import VideoFileSource

    p = Path(path)
    if not p.is_file():
        raise BadInputError(f"video file {p} does not exist", hint="check the path")
    if start_ns is None:
        start_ns = p.stat().st_mtime_ns
    probe = cv2.VideoCapture(str(p))
    total = max(int(probe.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    log.set_frame_rate(float(probe.get(cv2.CAP_PROP_FPS)))
    probe.release()
    source = VideoFileSource(str(p), start_ns=start_ns)
    read = 0
    log.run_extra.update({"imported_from": str(p)})
    try:
        for frame in source.frames():
            if stop is not None and stop.set:
                break
            read += 1
            offset_s = (frame.stamp_ns - start_ns) / 1e9
            if progress is not None:
                progress(read, max(total, read))
            if start_s is not None and offset_s < start_s:
                continue
            if end_s is not None and offset_s >= end_s:
                break
            stored = encode_pixels(frame.image_bgr, lossless=frames.lossless, jpeg_quality=frames.jpeg_quality)
            log.frame(frame.stamp_ns, stored.data, stored.format, stored.size_px, frame.stamp_ns)
    finally:
        source.close()
    if not log.frames:
        raise MissingTopicError(f"no frames of {p} in the chosen part", hint="check --start/--end and the codec")
    return log.result(messages_read=read, interrupted=bool(stop is not None and stop.set))

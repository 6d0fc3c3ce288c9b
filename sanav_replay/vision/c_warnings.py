"""Warnings C decoders print on fd 2 (libjpeg's "Corrupt JPEG data: 12 extraneous bytes ..."),
caught and counted instead of flooding the terminal with hundreds of lines.

libjpeg (inside OpenCV) writes its warnings straight to file descriptor 2, past Python. Every
image decode runs through :func:`decode_quietly`, which points fd 2 at a private memory file
for the call and counts the decodes that wrote anything there; the CLI prints one line at the
end of a successful command (:func:`summary`): "41 frames had corrupt JPEG data; what decoded
was used". Redirecting costs ~3 us per decode (four system calls), against 0.2-2 ms of decoding.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Callable
from typing import TypeVar

_T = TypeVar("_T")
_LOCK = threading.Lock()
_SINK: list[int] = []
_COUNT = [0]


def _sink() -> int:
    if not _SINK:
        if hasattr(os, "memfd_create"):
            fd = os.memfd_create("sanav-c-warnings", os.MFD_CLOEXEC)
        else:  # pragma: no cover - not Linux
            fd = os.dup(tempfile.TemporaryFile().fileno())  # noqa: SIM115 - kept for the process
        _SINK.append(fd)
    return _SINK[0]


def decode_quietly(decode: Callable[[], _T]) -> _T:
    """``decode()`` with fd 2 caught; a call that wrote to it counts as one corrupt frame."""
    with _LOCK:
        sink = _sink()
        with contextlib.suppress(Exception):
            sys.stderr.flush()  # Python's own pending output goes where it was meant to
        saved = os.dup(2)
        os.dup2(sink, 2)
        try:
            return decode()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if os.lseek(sink, 0, os.SEEK_CUR):
                _COUNT[0] += 1
                os.ftruncate(sink, 0)
                os.lseek(sink, 0, os.SEEK_SET)


def corrupt_frames() -> int:
    """Decodes since the start (or :func:`reset`) that printed a warning."""
    return _COUNT[0]


def reset() -> None:
    _COUNT[0] = 0


def summary() -> str | None:
    """The one line for the end of a command, None when no frame was corrupt."""
    n = _COUNT[0]
    if not n:
        return None
    return f"{n} frame{'s' if n != 1 else ''} had corrupt JPEG data; what decoded was used"

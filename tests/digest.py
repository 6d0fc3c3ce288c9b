"""A canonical SHA-256 of replay outputs: every field of every :class:`StepResult`, floats and
arrays bit for bit, types tagged (pickle is no good for this: it also encodes which dtype
objects are shared, which differs between equal arrays)."""

from __future__ import annotations

import dataclasses
import hashlib
import struct
from typing import Any

import numpy as np

from sanav_replay.pipeline import StepResult


def feed(h: Any, obj: Any) -> None:
    """Hash ``obj`` canonically: type tags, exact float bits, array dtype + shape + bytes."""
    if obj is None:
        h.update(b"N")
    elif isinstance(obj, bool | np.bool_):
        h.update(b"b1" if obj else b"b0")
    elif isinstance(obj, int | np.integer):
        h.update(b"i" + str(int(obj)).encode())
    elif isinstance(obj, float | np.floating):
        h.update(b"f" + struct.pack("<d", float(obj)))
    elif isinstance(obj, str):
        h.update(b"s" + obj.encode() + b"\0")
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"a{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(b"D" + type(obj).__name__.encode())
        for f in dataclasses.fields(obj):
            h.update(f.name.encode())
            feed(h, getattr(obj, f.name))
    elif isinstance(obj, list | tuple):
        h.update(b"L" + str(len(obj)).encode())
        for v in obj:
            feed(h, v)
    else:
        raise TypeError(f"cannot hash {type(obj).__name__}")


class StepDigest:
    """``on_step`` hook of a replay that hashes each frame's index and output."""

    def __init__(self) -> None:
        self.sha = hashlib.sha256()
        self.frames = 0

    def __call__(self, frame_index: int, step: StepResult) -> None:
        if frame_index == 0:  # a replay that falls back to memory starts again from frame 0
            self.sha, self.frames = hashlib.sha256(), 0
        feed(self.sha, frame_index)
        feed(self.sha, step)
        self.frames += 1

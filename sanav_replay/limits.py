"""Limits on what an untrusted input may make sanav do (docs/untrusted-input.md).

Every reader of a log, bag, schema or image checks its input against these before it spends
memory or time on it; past a limit the input is refused with a one-line :class:`BadInputError`
(exit 3) that names the environment variable raising it. The defaults are far above what a
real recording needs (the sample logs use less than 1 % of each) and low enough that a
hostile file cannot exhaust a 1 GB process.

Each limit is read from its environment variable when first needed (:func:`limits`), so a
trusted file that needs more is read with, e.g., ``SANAV_MAX_CHUNK_MB=4096 sanav replay big.mcap``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from functools import cache

from sanav_replay.errors import UsageError


@dataclass(frozen=True)
class Limits:
    """The limits in force (see docs/untrusted-input.md for what happens past each)."""

    schema_depth: int = 32
    """Deepest nesting of message types in a schema (the root is depth 1)."""
    fixed_array: int = 1_000_000
    """Largest fixed array size (``T[n]``) a schema may declare."""
    decode_work_per_byte: int = 16
    """Elements (fields, array items, structs, empty or zero-size ones included) one message's
    decode may visit per payload byte; plus :attr:`decode_work_base`."""
    decode_work_base: int = 4096
    """Elements every message's decode may visit whatever its size."""
    image_px: int = 64 * 1024 * 1024
    """Most pixels (width x height, read from the JPEG/PNG header) a frame may claim."""
    image_side_px: int = 16384
    """Widest or tallest frame (px) a header may claim."""
    chunk_mb: int = 256
    """Largest decompressed MCAP chunk, attachment or record read into memory (MiB)."""

    @property
    def chunk_bytes(self) -> int:
        return self.chunk_mb * 1024 * 1024


ENV: dict[str, str] = {
    "schema_depth": "SANAV_MAX_SCHEMA_DEPTH",
    "fixed_array": "SANAV_MAX_FIXED_ARRAY",
    "decode_work_per_byte": "SANAV_DECODE_WORK_PER_BYTE",
    "decode_work_base": "SANAV_DECODE_WORK_BASE",
    "image_px": "SANAV_MAX_IMAGE_PX",
    "image_side_px": "SANAV_MAX_IMAGE_SIDE_PX",
    "chunk_mb": "SANAV_MAX_CHUNK_MB",
}
"""The environment variable of each limit."""


def raise_hint(name: str) -> str:
    """``'if the file is trusted, raise SANAV_MAX_CHUNK_MB (now 256)'`` for a limit's field name."""
    return f"if the file is trusted, raise {ENV[name]} (now {getattr(limits(), name)})"


@cache
def limits() -> Limits:
    """The limits: defaults, each overridden by its environment variable (a positive integer)."""
    values: dict[str, int] = {}
    for f in fields(Limits):
        raw = os.environ.get(ENV[f.name], "").strip()
        if not raw:
            continue
        try:
            value = int(raw)
        except ValueError:
            value = 0
        if value <= 0:
            raise UsageError(f"{ENV[f.name]}={raw!r} is not a positive integer",
                             hint=f"unset it (default {getattr(Limits, f.name)}) or give a larger number")
        values[f.name] = value
    return Limits(**values)

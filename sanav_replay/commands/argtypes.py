"""Argument types shared by the subcommands: a bad value is an argparse usage error (exit 2)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _number(text: str, convert: Callable[[str], float], ok: Callable[[float], bool], need: str) -> float:
    try:
        value = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {need}") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"{text} is not {need}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (sizes, durations, rates)."""
    return _number(text, float, lambda v: v > 0, "a positive number")


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (times from the start of a log)."""
    return _number(text, float, lambda v: v >= 0, "a number >= 0")


def positive_int(text: str) -> int:
    """A whole number >= 1 (counts: trials, processes)."""
    return int(_number(text, int, lambda v: v >= 1, "a whole number >= 1"))

"""Facts about image encodings that need no OpenCV (``sanav info`` reports them without loading it)."""

from __future__ import annotations

import numpy as np

_GENERIC = {"8uc1": "mono8", "8uc3": "bgr8", "8uc4": "bgra8"}
"""OpenCV's generic types (what ``cv_bridge.cv2_to_imgmsg`` writes without an encoding) read
in OpenCV's channel order, as Foxglove (8UC1 = mono8) and Kalibr (8UC3 = BGR) read them."""
DEPTH_ENCODINGS = frozenset({"16uc1", "32fc1", "16sc1", "32sc1", "64fc1", "16uc2", "32fc2"})
"""Single-channel 16/32/64-bit encodings: depth images (or other measurements), not camera frames."""


def encoding_note(encoding: str) -> str:
    """How an encoding is read, for ``sanav info`` (``8UC3 read as bgr8``; '' when as named)."""
    enc = encoding.strip().lower()
    if enc in _GENERIC:
        return f"{encoding} read as {_GENERIC[enc]} (OpenCV's channel order)"
    if enc in DEPTH_ENCODINGS or "compresseddepth" in enc:
        return f"{encoding} is depth: not imported"
    return ""


def is_depth(encoding_or_format: str) -> bool:
    """A depth encoding (``16UC1``, ``32FC1``, ...) or a ``compressedDepth`` CompressedImage format."""
    text = encoding_or_format.strip().lower()
    return text in DEPTH_ENCODINGS or "compresseddepth" in text


def data_signature(data: bytes | memoryview | np.ndarray) -> str | None:
    """``jpeg`` or ``png`` by the data's own magic bytes, None for anything else."""
    head = bytes(memoryview(data)[:8]) if not isinstance(data, np.ndarray) else data[:8].tobytes()
    if head.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    return None



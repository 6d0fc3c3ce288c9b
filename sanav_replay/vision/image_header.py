"""The pixel size a JPEG or PNG claims, read from its header before anything is decoded.

A decoder allocates what the header claims before it reads a pixel: a 10 KB progressive JPEG
whose SOF says 32000 x 32000 px costs 4 GB. Every decode of a frame (replay, import, live)
calls :func:`check_image_size` first; past :attr:`Limits.image_px` or
:attr:`Limits.image_side_px` the frame is refused with one line (exit 3).
"""

from __future__ import annotations

from sanav_replay.errors import ImageSizeError
from sanav_replay.limits import limits, raise_hint

_PNG = b"\x89PNG\r\n\x1a\n"
_SOF = frozenset((0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF))
"""Start-of-frame markers (baseline, extended, progressive, lossless, arithmetic); not DHT
(C4), JPG (C8) or DAC (CC)."""


def size_from_header(data: bytes | memoryview) -> tuple[int, int] | None:
    """(width, height) px a PNG's IHDR or a JPEG's SOF states; None when neither is found
    before the JPEG's scan data (not a JPEG/PNG, or a damaged header: the decoder decides)."""
    if data[:8] == _PNG:
        if len(data) < 24:
            return None
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] != b"\xff\xd8":
        return None
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, 0xD8) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no frame header before it
            return None
        if marker in _SOF:
            if i + 9 > n:
                return None
            return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7], "big")
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


def check_image_size(data: bytes | memoryview, what: str = "a frame") -> tuple[int, int] | None:
    """The header's (width, height), or None; raises ImageSizeError past the limits."""
    size = size_from_header(data)
    if size is None:
        return None
    check_dimensions(*size, what)
    return size


def check_dimensions(w: int, h: int, what: str = "a frame") -> None:
    """Raise ImageSizeError if a ``w`` x ``h`` px image is beyond the limits."""
    lim = limits()
    if w > lim.image_side_px or h > lim.image_side_px:
        raise ImageSizeError(f"{what} claims {w}x{h} px, wider or taller than {lim.image_side_px} px",
                             hint=f"the image data is damaged or hostile; {raise_hint('image_side_px')}")
    if w * h > lim.image_px:
        raise ImageSizeError(f"{what} claims {w}x{h} px, more than {lim.image_px} px",
                             hint=f"the image data is damaged or hostile; {raise_hint('image_px')}")

"""ROS image messages -> 8-bit pixels, and pixels -> the bytes a sanav log stores.

``sensor_msgs/Image`` encodings follow ROS's ``sensor_msgs/image_encodings.hpp`` and the
conversions cv_bridge makes: mono8/mono16 stay one channel (mono16 scaled to 8 bits by
/257, so ``v * 257`` comes back as ``v``); rgb8/bgr8/rgba8/bgra8 become BGR; the bayer
encodings are debayered with OpenCV's bilinear demosaic (ROS ``bayer_rggb8`` is OpenCV's
``BayerBG`` pattern, as in cv_bridge); ``yuv422`` is UYVY and ``yuv422_yuy2`` is YUY2,
both BT.601 studio swing (OpenCV's ``COLOR_YUV2BGR_UYVY`` / ``_YUY2``).

Pixels are (rows, cols) for mono, (rows, cols, 3) BGR otherwise, raw camera frame (x right,
y down), uint8.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sanav_replay.errors import BadInputError
from sanav_replay.importers.encodings import _GENERIC, DEPTH_ENCODINGS, data_signature, is_depth
from sanav_replay.vision.c_warnings import decode_quietly
from sanav_replay.vision.image_header import check_dimensions, check_image_size

# encoding -> (bytes per pixel, cv2 conversion code to BGR or None for mono8/bgr8 as is)
_BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerBG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGR2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGB2BGR,
}
_COLOR = {
    "rgb8": (3, cv2.COLOR_RGB2BGR),
    "bgr8": (3, None),
    "rgba8": (4, cv2.COLOR_RGBA2BGR),
    "bgra8": (4, cv2.COLOR_BGRA2BGR),
    "yuv422": (2, cv2.COLOR_YUV2BGR_UYVY),
    "uyvy": (2, cv2.COLOR_YUV2BGR_UYVY),
    "yuv422_yuy2": (2, cv2.COLOR_YUV2BGR_YUY2),
    "yuyv": (2, cv2.COLOR_YUV2BGR_YUY2),
}
RAW_ENCODINGS: tuple[str, ...] = ("mono8", "mono16", *_COLOR, *_BAYER, "8UC1", "8UC3", "8UC4")
"""Every ``sensor_msgs/Image`` encoding the importer reads."""

COMPRESSED_FORMATS = ("jpeg", "png")


@dataclass(frozen=True)
class StoredFrame:
    """A frame as the log stores it: encoded bytes, their format and the pixel size."""

    data: bytes
    format: str
    """"jpeg" or "png"."""
    size_px: tuple[int, int]
    """(width, height)."""


class DepthImageError(BadInputError):
    """The image topic holds depth images, not camera frames."""


def pixels_from_image(encoding: str, width: int, height: int, step: int, data: np.ndarray | bytes,
                      *, is_bigendian: bool = False) -> np.ndarray:
    """The 8-bit pixels of a ``sensor_msgs/Image``: (h, w) for mono, (h, w, 3) BGR otherwise.

    Raises BadInputError for an unknown encoding or data shorter than ``step * height``.
    """
    enc = encoding.strip().lower()
    enc = _GENERIC.get(enc, enc)
    if enc in DEPTH_ENCODINGS:
        raise DepthImageError(f"image encoding {encoding!r} is a depth image, not a camera frame",
                              hint="pick the camera's image topic with --image-topic")
    check_dimensions(width, height, f"a {encoding} image")
    buf = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes | bytearray | memoryview) else np.asarray(data, np.uint8).ravel()
    if enc == "mono8" or enc in _BAYER:
        rows = _rows(buf, width, height, step, 1, encoding)
        return rows if enc == "mono8" else cv2.cvtColor(rows, _BAYER[enc])
    if enc == "mono16":
        rows16 = _rows(buf, width, height, step, 2, encoding).view(">u2" if is_bigendian else "<u2")
        return np.asarray((rows16.astype(np.uint32) + 128) // 257, dtype=np.uint8)
    if enc not in _COLOR:
        raise BadInputError(f"image encoding {encoding!r} is not supported",
                            hint=f"supported: {', '.join(RAW_ENCODINGS)}")
    channels, code = _COLOR[enc]
    rows = _rows(buf, width, height, step, channels, encoding).reshape(height, width, channels)
    try:
        return rows if code is None else cv2.cvtColor(rows, code)
    except cv2.error as err:  # e.g. an odd width for a 4:2:2 encoding
        raise BadInputError(f"a {width}x{height} {encoding} image cannot be converted ({err.err or 'OpenCV'})",
                            hint="the bag's image data is damaged") from None


def _rows(buf: np.ndarray, width: int, height: int, step: int, bytes_per_px: int, encoding: str) -> np.ndarray:
    """(height, width * bytes_per_px) view of the pixel rows (row padding in ``step`` dropped)."""
    row = width * bytes_per_px
    step = step or row
    if width <= 0 or height <= 0 or step < row or buf.size < step * (height - 1) + row:
        raise BadInputError(f"a {encoding} image of {width}x{height} px (step {step}) holds only {buf.size} bytes",
                            hint="the bag's image data is damaged")
    if buf.size < step * height:  # last row without its padding
        buf = np.concatenate([buf, np.zeros(step * height - buf.size, np.uint8)])
    return buf[: step * height].reshape(height, step)[:, :row]


def compressed_format(fmt: str, data: bytes | memoryview | np.ndarray | None = None) -> str:
    """``jpeg`` or ``png`` of a CompressedImage: the data's signature when there is data (a
    ``format`` field that is empty or nonstandard does not matter then), else from ``format``
    ("jpeg", "rgb8; jpeg compressed bgr8"). A ``compressedDepth`` format is refused as depth."""
    if is_depth(fmt):
        raise DepthImageError(f"compressed image format {fmt!r} is a depth image, not a camera frame",
                              hint="pick the camera's image topic with --image-topic")
    if data is not None:
        found = data_signature(data)
        if found is not None:
            return found
    text = fmt.lower()
    for name, keys in (("jpeg", ("jpeg", "jpg")), ("png", ("png",))):
        if any(k in text for k in keys):
            return name
    raise BadInputError(f"compressed image format {fmt!r} is not supported and the data is neither JPEG nor PNG",
                        hint="supported: jpeg, png")


def decode_compressed(data: bytes | np.ndarray) -> np.ndarray:
    """Decode CompressedImage bytes to 8-bit pixels (mono stays one channel)."""
    buf = np.frombuffer(data, np.uint8) if isinstance(data, bytes | bytearray | memoryview) else np.asarray(data, np.uint8)
    check_image_size(buf.data, "a compressed image")
    try:
        image = decode_quietly(lambda: cv2.imdecode(buf, cv2.IMREAD_UNCHANGED))
    except (cv2.error, MemoryError, ValueError):  # a header claiming more pixels than OpenCV's limit: it raises, not returns None
        image = None
    if image is None:
        raise BadInputError("a compressed image cannot be decoded", hint="the bag's image data is damaged")
    if image.dtype == np.uint16:
        image = np.asarray((image.astype(np.uint32) + 128) // 257, dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


def encode_pixels(image: np.ndarray, *, lossless: bool, jpeg_quality: int) -> StoredFrame:
    """Encode pixels for the log: PNG when ``lossless``, else JPEG at ``jpeg_quality`` (0-100)."""
    if lossless:
        ok, buf = cv2.imencode(".png", image, [int(cv2.IMWRITE_PNG_COMPRESSION), 1])
    else:
        ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)])
    if not ok:
        raise BadInputError(f"a {image.shape} {image.dtype} frame cannot be encoded")
    return StoredFrame(buf.tobytes(), "png" if lossless else "jpeg", (image.shape[1], image.shape[0]))


def compressed_size_px(data: bytes) -> tuple[int, int]:
    """(width, height) of JPEG or PNG bytes, read from the headers only (no decode)."""
    check_image_size(data, "a compressed image")
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    i = 2
    while i + 9 < len(data) and data[:2] == b"\xff\xd8":
        if data[i] != 0xFF:
            break
        marker = data[i + 1]
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7], "big")
        i += 2 + length
    image = decode_compressed(data)  # unusual layout: let OpenCV find out
    return image.shape[1], image.shape[0]

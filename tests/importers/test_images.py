"""ROS image encodings -> pixels: exact where the encoding is lossless, for any size and row padding."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay.errors import BadInputError
from sanav_replay.importers.images import (
    compressed_format,
    compressed_size_px,
    decode_compressed,
    encode_pixels,
    pixels_from_image,
)

sizes = st.tuples(st.integers(1, 40), st.integers(1, 30), st.integers(0, 7), st.integers(0, 2**32 - 1))


def _padded(rows: np.ndarray, pad: int) -> tuple[bytes, int]:
    h = rows.shape[0]
    flat = rows.reshape(h, -1)
    out = np.concatenate([flat, np.full((h, pad), 0xAB, np.uint8)], axis=1)
    return out.tobytes(), out.shape[1]


@settings(max_examples=60, deadline=None)
@given(sizes, st.sampled_from(["bgr8", "rgb8", "rgba8", "bgra8", "mono8"]))
def test_8_bit_encodings_are_exact(size: tuple[int, int, int, int], encoding: str) -> None:
    w, h, pad, seed = size
    bgr = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    src = {"bgr8": bgr, "rgb8": bgr[..., ::-1], "rgba8": cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA),
           "bgra8": cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA), "mono8": bgr[..., 0]}[encoding]
    data, step = _padded(np.ascontiguousarray(src), pad)
    got = pixels_from_image(encoding, w, h, step, data)
    np.testing.assert_array_equal(got, bgr[..., 0] if encoding == "mono8" else bgr)


@settings(max_examples=40, deadline=None)
@given(sizes, st.booleans())
def test_mono16_either_endianness(size: tuple[int, int, int, int], big: bool) -> None:
    w, h, pad, seed = size
    gray = np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)
    data, step = _padded((gray.astype(">u2" if big else "<u2") * 257).view(np.uint8), 2 * pad)
    np.testing.assert_array_equal(pixels_from_image("mono16", w, h, step, data, is_bigendian=big), gray)


def test_bayer_and_uyvy_of_a_flat_gray_image() -> None:
    flat = np.full((8, 8), 120, np.uint8)
    assert np.all(pixels_from_image("bayer_rggb8", 8, 8, 8, flat.tobytes()) == 120)
    uyvy = np.full((8, 8, 2), 128, np.uint8)
    uyvy[..., 1] = 16 + round(120 * 219 / 255)
    assert np.abs(pixels_from_image("yuv422", 8, 8, 16, uyvy.tobytes()).astype(int) - 120).max() <= 1


def test_bayer_pattern_colours() -> None:
    """A red scene in ROS bayer_rggb8: R at even rows/cols only -> debayered red (cv_bridge's mapping)."""
    mosaic = np.zeros((8, 8), np.uint8)
    mosaic[0::2, 0::2] = 200
    bgr = pixels_from_image("bayer_rggb8", 8, 8, 8, mosaic.tobytes())
    assert bgr[2:6, 2:6, 2].min() > 150 and bgr[2:6, 2:6, :2].max() < 60


def test_bad_images() -> None:
    with pytest.raises(BadInputError, match="'32FC1' is a depth image, not a camera frame"):
        pixels_from_image("32FC1", 2, 2, 8, bytes(16))
    with pytest.raises(BadInputError, match="'16UC1' is a depth image"):
        pixels_from_image("16UC1", 2, 2, 4, bytes(8))
    with pytest.raises(BadInputError, match="'8UC2' is not supported"):
        pixels_from_image("8UC2", 2, 2, 4, bytes(8))
    with pytest.raises(BadInputError, match="holds only 10 bytes"):
        pixels_from_image("rgb8", 4, 4, 12, bytes(10))
    with pytest.raises(BadInputError, match="cannot be decoded"):
        decode_compressed(b"not an image")
    ok, buf = cv2.imencode(".jpg", np.zeros((16, 16), np.uint8))
    huge = bytearray(buf.tobytes())
    sof = huge.index(b"\xff\xc0")
    huge[sof + 5:sof + 9] = (40000).to_bytes(2, "big") * 2  # 1.6 Gpx: refused from the header, before OpenCV
    with pytest.raises(BadInputError, match="claims 40000x40000 px, wider or taller than 16384 px"):
        decode_compressed(bytes(huge))
    with pytest.raises(BadInputError, match="not supported and the data is neither JPEG nor PNG"):
        compressed_format("theora")
    with pytest.raises(BadInputError, match="'16UC1; compressedDepth png' is a depth image"):
        compressed_format("16UC1; compressedDepth png", b"\x89PNG\r\n\x1a\n")
    assert compressed_format("rgb8; jpeg compressed bgr8") == "jpeg"


@pytest.mark.parametrize("fmt", ["", "raw", "theora", "bgr8; png compressed"])
def test_compressed_format_by_signature(fmt: str) -> None:
    """An empty or nonstandard format: the data's own signature decides (real JPEG/PNG bytes)."""
    img = np.full((8, 8), 77, np.uint8)
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    png = cv2.imencode(".png", img)[1].tobytes()
    assert compressed_format(fmt, jpeg) == "jpeg"
    assert compressed_format(fmt, png) == "png"


@pytest.mark.parametrize(("generic", "named", "channels"), [("8UC1", "mono8", 1), ("8UC3", "bgr8", 3), ("8UC4", "bgra8", 4)])
def test_generic_opencv_encodings(generic: str, named: str, channels: int) -> None:
    """OpenCV's generic types read as cv_bridge's cv2_to_imgmsg wrote them: OpenCV's channel order."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, (6, 5, channels) if channels > 1 else (6, 5), dtype=np.uint8)
    got = pixels_from_image(generic, 5, 6, 5 * channels, img.tobytes())
    want = pixels_from_image(named, 5, 6, 5 * channels, img.tobytes())
    np.testing.assert_array_equal(got, want)
    if channels == 3:
        np.testing.assert_array_equal(got, img)  # BGR as is


@settings(max_examples=30, deadline=None)
@given(st.integers(8, 700), st.integers(8, 500), st.booleans())
def test_compressed_size_from_headers(w: int, h: int, lossless: bool) -> None:
    img = np.zeros((h, w, 3), np.uint8)
    stored = encode_pixels(img, lossless=lossless, jpeg_quality=80)
    assert compressed_size_px(stored.data) == (w, h) == stored.size_px

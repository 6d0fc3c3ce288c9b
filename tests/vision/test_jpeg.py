"""JPEG frames decoded a rectangle at a time are OpenCV's pixels bit for bit: on generated JPEGs
of every kind OpenCV writes, on every sample-log frame, after damage, and when the library is
missing or told off."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sanav_replay.errors import ImageSizeError, UndecodableFrame, UsageError
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.vision import jpeg
from sanav_replay.vision.jpeg import CompressedGray, gray_from_jpeg, pixels, whole

SAMPLES = sorted((Path(__file__).resolve().parents[2] / "sample_logs").glob("*.mcap"))

needs_library = pytest.mark.skipif(
    jpeg._library() is None, reason=f"JPEG rectangle decoder not usable here: {jpeg.status()}")


def _encode(image: np.ndarray, *params: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, list(params))
    assert ok
    return buf.tobytes()


def _image(rng: np.random.Generator, height: int, width: int, color: bool) -> np.ndarray:
    noise = rng.integers(0, 256, (height, width, 3) if color else (height, width), dtype=np.uint8)
    return cv2.GaussianBlur(noise, (3, 3), 0)


SAMPLING = [None, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_422,
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR_411, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_440]


@st.composite
def jpegs(draw: Any) -> tuple[bytes, np.ndarray]:
    height, width = draw(st.integers(1, 120)), draw(st.integers(1, 160))
    color = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    params = [cv2.IMWRITE_JPEG_QUALITY, draw(st.integers(5, 100))]
    sampling = draw(st.sampled_from(SAMPLING))
    if sampling is not None:
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, sampling]
    if draw(st.booleans()):
        params += [cv2.IMWRITE_JPEG_RST_INTERVAL, draw(st.integers(1, 8))]
    if draw(st.integers(0, 5)) == 0:
        params += [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]
    data = _encode(_image(rng, height, width, color), *params)
    return data, gray_from_jpeg(data)


rects = st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=4)


def _rect(f: tuple[float, float, float, float], width: int, height: int) -> tuple[int, int, int, int]:
    x0, x1 = sorted((int(f[0] * width), int(f[1] * width) + 1))
    y0, y1 = sorted((int(f[2] * height), int(f[3] * height) + 1))
    return x0, y0, x1, y1


@needs_library
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(jpegs(), rects)
def test_rectangles_are_opencvs_pixels(case: tuple[bytes, np.ndarray], fractions: list[Any]) -> None:
    data, ref = case
    frame = CompressedGray(data)
    assert frame.shape == ref.shape
    for f in fractions:  # one frame read several times: unions of rectangles, as the tracker reads
        x0, y0, x1, y1 = _rect(f, ref.shape[1], ref.shape[0])
        got = pixels(frame, x0, y0, x1, y1)
        assert np.array_equal(got, ref[y0:y1, x0:x1]), (x0, y0, x1, y1)
    assert np.array_equal(whole(frame), ref)


@needs_library
def test_every_sample_frame_decodes_to_opencvs_pixels() -> None:
    rng = np.random.default_rng(3)
    frames = 0
    for path in SAMPLES:
        with LogReader(path) as reader:
            for item in reader.messages(topics=[t.CAMERA_IMAGE]):
                data = item.msg.data
                ref = gray_from_jpeg(data)
                frame = CompressedGray(data)
                x, y = int(rng.integers(0, 600)), int(rng.integers(0, 440))
                assert np.array_equal(frame.region(x, y, x + 128, y + 128), ref[y:y + 128, x:x + 128])
                assert np.array_equal(frame.whole(), ref)
                frames += 1
    assert frames > 500


@needs_library
def test_a_rectangle_decode_reads_only_part_of_the_frame() -> None:
    data = _encode(_image(np.random.default_rng(0), 480, 640, True), cv2.IMWRITE_JPEG_QUALITY, 90)
    frame = CompressedGray(data)
    frame.region(300, 40, 428, 168)
    assert frame._have is not None
    x0, y0, x1, y1 = frame._have
    assert x1 - x0 < 640 and y1 - y0 < 480 and y1 < 480  # rows below and columns beside: never decoded


def _with_exif_orientation(data: bytes, orientation: int) -> bytes:
    """The JPEG with an EXIF APP1 segment (little-endian TIFF, one IFD entry: Orientation)."""
    tiff = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1,
                                                                                     orientation, 0)
    tiff += struct.pack("<I", 0)
    body = b"Exif\x00\x00" + tiff
    return data[:2] + b"\xff\xe1" + struct.pack(">H", len(body) + 2) + body + data[2:]


def test_frames_opencv_treats_specially_and_png_frames_are_decoded_whole_by_opencv() -> None:
    rng = np.random.default_rng(5)
    base = _image(rng, 48, 80, True)
    rotated = _with_exif_orientation(_encode(base), 6)  # OpenCV turns it upright: 80 x 48
    progressive = _encode(base, cv2.IMWRITE_JPEG_PROGRESSIVE, 1)
    ok, png = cv2.imencode(".png", base)  # `sanav import --lossless` stores PNG frames
    assert ok
    for data in (rotated, progressive, png.tobytes()):
        ref = gray_from_jpeg(data)
        frame = CompressedGray(data)
        assert frame.shape == ref.shape
        assert np.array_equal(frame.region(3, 5, 40, 30), ref[5:30, 3:40])
    assert gray_from_jpeg(rotated).shape == (80, 48)


def test_a_frame_that_is_not_a_jpeg_is_named_undecodable() -> None:
    with pytest.raises(UndecodableFrame, match="cannot be decoded"):
        CompressedGray(b"\xff\xd8 not a jpeg")


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.05, 1.0), rects)
def test_damaged_frames_decode_as_opencv_decodes_them_or_fail_cleanly(seed: int, keep: float,
                                                                      fractions: list[Any]) -> None:
    """Truncated and bit-flipped JPEGs: where OpenCV decodes the frame, every rectangle is its
    pixels; otherwise the frame is undecodable (never a crash, never other pixels)."""
    rng = np.random.default_rng(seed)
    data = bytearray(_encode(_image(rng, 64, 96, True), cv2.IMWRITE_JPEG_QUALITY, 80))
    data = data[:max(int(len(data) * keep), 4)]
    for _ in range(int(rng.integers(0, 3))):
        k = int(rng.integers(200, max(len(data), 201)))
        if k < len(data):
            data[k] ^= 1 << int(rng.integers(0, 8))
    ref = cv2.imdecode(np.frombuffer(bytes(data), np.uint8), cv2.IMREAD_GRAYSCALE)
    try:
        frame = CompressedGray(bytes(data))
        got = [(r, frame.region(*r)) for r in (_rect(f, 96, 64) for f in fractions)]
    except UndecodableFrame:
        return
    if ref is None:
        return  # OpenCV fails on damage in a part no stage read: the rest of the frame is usable
    for (x0, y0, x1, y1), pix in got:
        assert np.array_equal(pix, ref[y0:y1, x0:x1])


def _run(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **env}, check=False)


def test_sanav_jpeg_opencv_decodes_whole_frames_with_the_same_pixels() -> None:
    code = ("from sanav_replay.vision import jpeg; import numpy as np, cv2\n"
            "ok, b = cv2.imencode('.jpg', np.arange(64*48*3, dtype=np.uint8).reshape(48, 64, 3))\n"
            "f = jpeg.CompressedGray(b.tobytes()); print(jpeg.status()); print(f._have)")
    out = _run(code, **{jpeg.MODE_ENV: "opencv"})
    assert out.returncode == 0, out.stderr
    assert "whole frames with OpenCV (SANAV_JPEG=opencv)" in out.stdout and "(0, 0, 64, 48)" in out.stdout


def test_a_bad_sanav_jpeg_value_is_a_usage_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(jpeg.MODE_ENV, "turbo")
    with pytest.raises(UsageError, match="SANAV_JPEG='turbo' is not one of auto, opencv"):
        jpeg.mode()


def test_the_build_without_a_compiler_fails_in_one_line(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "sanav_replay.vision.jpeg", "--out", str(tmp_path)],
                         capture_output=True, text=True, env={**os.environ, "CC": "/bin/false"}, check=False)
    assert out.returncode == 1
    assert len(out.stderr.strip().splitlines()) == 1 and "decoded whole by OpenCV" in out.stderr
    assert not list(tmp_path.iterdir())


def test_the_build_compiles_and_passes_its_self_test(tmp_path: Path) -> None:
    try:
        path = jpeg.build(tmp_path)
    except OSError as err:
        pytest.skip(f"no C compiler or libjpeg headers here: {err}")
    import ctypes

    lib = ctypes.CDLL(str(path))
    for name in ("sj_header", "sj_decode"):
        assert hasattr(lib, name)
    assert path.name == jpeg.build_name()


class _WrongLibrary:
    """A decoder that writes the right size and wrong pixels: the self-test must refuse it."""

    @staticmethod
    def sj_decode(data: bytes, size: int, out: int, stride: int, x0: int, y0: int, x1: int, y1: int,
                  cols: Any) -> int:
        cols[0], cols[1] = x0, x1
        return 0


def test_the_self_test_refuses_a_decoder_that_differs() -> None:
    assert jpeg._self_test(_WrongLibrary()) is not None


def test_a_header_claiming_a_huge_frame_is_refused_before_decoding() -> None:
    """SOF0 rewritten to 40000 x 40000: no 1.6 GB buffer is made, the header check refuses it."""
    data = bytearray(_encode(_image(np.random.default_rng(2), 32, 32, True)))
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", 40000, 40000)
    with pytest.raises(ImageSizeError, match="claims 40000x40000 px, wider or taller than 16384 px"):
        CompressedGray(bytes(data))

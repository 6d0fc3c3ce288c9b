"""JPEG frames to 8-bit gray: the whole image (OpenCV), or only the rectangles a stage reads.

A replayed frame is a :class:`CompressedGray`: it knows its size from the JPEG header and decodes a
rectangle when a stage first asks for it (:func:`pixels`), with the system's libjpeg-turbo
through a small C library (``jpeg_region.c``; ``make`` builds it, or ``python -m
sanav_replay.vision.jpeg``). The tracker reads a 128 x 128 crop per frame: decoding it costs
27-95 us (the rows above it are entropy-decoded, not transformed; the rows below are never
read) against ~210 us for the whole 640 x 480 frame. The obstacle detector and a whole-frame
search ask for everything (:func:`whole`), which OpenCV decodes as before.

Same bits as ``cv2.imdecode(..., IMREAD_GRAYSCALE)``, which decodes everything else (PNG frames,
lossless or progressive JPEGs): the gray output of a YCbCr or gray JPEG
is its Y component, each 8 x 8 block transformed on its own with libjpeg's exact integer IDCT,
so a rectangle's pixels do not depend on what else is decoded. Only 8-bit sequential Huffman
gray/YCbCr JPEGs without EXIF/Adobe markers (OpenCV may rotate or convert those) are decoded by
rectangle; the library is checked against OpenCV on synthetic frames when it loads, and a frame
libjpeg fails on or warns about (corrupt data it recovers from) is decoded whole by OpenCV
instead, so any doubt falls back to the reference decoder.

``SANAV_JPEG=opencv`` turns rectangle decoding off; without a build (no compiler, no
``libjpeg-dev``) frames are decoded whole, with the same results.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shlex
import subprocess
import sys
import sysconfig
import tempfile
import threading
from pathlib import Path
from typing import Any, TypeAlias

import cv2
import numpy as np

from sanav_replay.errors import UndecodableFrame, UsageError
from sanav_replay.native_build import build_dirs as native_build_dirs
from sanav_replay.native_build import env_mode, install_build, writable_build_dir
from sanav_replay.vision.c_warnings import decode_quietly
from sanav_replay.vision.image_header import check_image_size

MODE_ENV = "SANAV_JPEG"
"""Environment variable: ``auto`` (default: decode rectangles when the library is built) or ``opencv``."""
MODES = ("auto", "opencv")
SOURCE = Path(__file__).resolve().with_name("jpeg_region.c")
PACKAGE_BUILD_DIR = Path(__file__).resolve().parent / "_native"
BUILD_PREFIX = "jpeg_region_"
DECODE_MARGIN_PX = 32
"""A rectangle is decoded with this margin around it (clipped to the image): the next read of
the frame (the tracker's crop around the centre it just measured) then mostly falls inside,
where decoding the union again would cost a second decode. Rows above a rectangle are skipped
and columns outside it are not transformed, so a margin costs little."""

_MAX_RECTANGLE_FRAME_PX = 1 << 26
"""Larger frames (64 Mpx) are left to OpenCV, which has its own limit on what it allocates."""
_UNDECODABLE = "a frame's JPEG data cannot be decoded"
_UNDECODABLE_HINT = "the log's image data is damaged"


def gray_from_jpeg(data: bytes) -> np.ndarray:
    """Decode a JPEG straight to an 8-bit gray image with OpenCV (the reference decoder); the
    size its header claims is checked first (:func:`check_image_size`), libjpeg's warnings are
    counted, not printed (:mod:`sanav_replay.vision.c_warnings`)."""
    check_image_size(data)
    try:
        gray = decode_quietly(lambda: cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE))
    except (cv2.error, MemoryError, ValueError):  # e.g. more pixels than OpenCV's limit (it raises, not returns None)
        gray = None
    if gray is None:
        raise UndecodableFrame(_UNDECODABLE, hint=_UNDECODABLE_HINT)
    return gray


# ------------------------------------------------------------------------------ the library
def mode() -> str:
    return env_mode(MODE_ENV, MODES, what=f"one of {', '.join(MODES)}", hint=f"unset {MODE_ENV} or set it to opencv")


def build_name() -> str:
    """File name of the build matching this code: a hash of the C source and the machine."""
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(platform.machine().encode())
    return f"{BUILD_PREFIX}{h.hexdigest()[:16]}.so"


def build_dirs() -> tuple[Path, ...]:
    """Where builds are looked for: the package's ``_native`` folder, then the user cache."""
    return native_build_dirs(PACKAGE_BUILD_DIR, "native")


def build(out_dir: Path | None = None) -> Path:
    """Compile ``jpeg_region.c`` against libjpeg into ``out_dir`` (default: the package's
    ``_native`` folder if writable, else the user cache); returns its path. Needs a C compiler
    and libjpeg's headers (Debian/Ubuntu: ``libjpeg-dev``, libjpeg-turbo's libjpeg API)."""
    target = out_dir if out_dir is not None else writable_build_dir(build_dirs())
    compiler = shlex.split(os.environ.get("CC") or str(sysconfig.get_config_var("CC") or "cc"))
    with tempfile.TemporaryDirectory(prefix="sanav-jpeg-") as tmp:
        built = Path(tmp) / build_name()
        cmd = [*compiler, "-O2", "-shared", "-fPIC", "-fvisibility=hidden", str(SOURCE), "-o", str(built), "-ljpeg"]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0 or not built.is_file():
            raise OSError(f"{' '.join(cmd[:1])} failed (exit {done.returncode}): {done.stderr.strip()}")
        return install_build(built, target, f"{BUILD_PREFIX}*.so")


_LIB: list[Any] = []
"""The loaded and checked library once looked for (``[None]``: none usable)."""
_WHY_NOT: list[str] = []


def _library() -> Any:
    """The rectangle decoder (ctypes library), or None: not built, not loadable, or not bit for
    bit OpenCV's on the self-test."""
    if _LIB:
        return _LIB[0]
    lib = None
    if mode() == "opencv":
        _WHY_NOT.append(f"{MODE_ENV}=opencv")
    else:
        lib = _load()
    _LIB.append(lib)
    return lib


def _load() -> Any:
    name = build_name()
    for folder in build_dirs():
        path = folder / name
        if not path.is_file():
            continue
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as err:
            _WHY_NOT.append(f"{path} does not load: {err}")
            continue
        lib.sj_header.argtypes = [ctypes.c_char_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_int)]
        lib.sj_header.restype = ctypes.c_int
        lib.sj_decode.argtypes = [ctypes.c_char_p, ctypes.c_ulong, ctypes.c_void_p, ctypes.c_int, ctypes.c_int,
                                  ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.POINTER(ctypes.c_int)]
        lib.sj_decode.restype = ctypes.c_int
        mismatch = _self_test(lib)
        if mismatch is not None:
            _WHY_NOT.append(f"{path} differs from OpenCV: {mismatch}")
            return None
        return lib
    if not _WHY_NOT:
        _WHY_NOT.append("not built (make, or python -m sanav_replay.vision.jpeg)")
    return None


def status() -> str:
    """One line: how frames are decoded in this environment."""
    try:
        lib = _library()
    except UsageError as err:
        return str(err)
    if lib is not None:
        return f"by rectangle with libjpeg ({build_name()})"
    return f"whole frames with OpenCV ({_WHY_NOT[-1]})"


class _Scratch(threading.local):
    """Per-thread output buffer of the C calls (made once, not per frame)."""

    def __init__(self) -> None:
        self.ints = (ctypes.c_int * 3)()


_SCRATCH = _Scratch()


def _decode_rect(lib: Any, data: bytes, out: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> tuple[int, int, int]:
    """(warnings or -1, first column, end column) of decoding a rectangle into ``out`` (H, W)."""
    cols = _SCRATCH.ints
    ret = lib.sj_decode(data, len(data), out.ctypes.data, out.shape[1], x0, y0, x1, y1, cols)
    return int(ret), int(cols[0]), int(cols[1])


def _self_test(lib: Any) -> str | None:
    """None when the library decodes rectangles of OpenCV-encoded frames (gray and YCbCr, 4:2:0
    and 4:4:4, restart markers, sizes not a multiple of the block) exactly as OpenCV decodes them."""
    y, x, c = np.mgrid[0:75, 0:101, 0:3]
    noise = (x * 7919 + y * 104729 + c * 1299709) % 31 - 15  # deterministic, without importing numpy.random
    texture = 3 * x + 2 * y + 40 * np.sin(x / 5.0) * np.cos(y / 7.0) + 40 * c + noise
    bgr = np.clip(texture, 0, 255).astype(np.uint8)
    cases = [
        (bgr, [cv2.IMWRITE_JPEG_QUALITY, 90]),
        (bgr, [cv2.IMWRITE_JPEG_QUALITY, 60, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]),
        (bgr, [cv2.IMWRITE_JPEG_QUALITY, 75, cv2.IMWRITE_JPEG_RST_INTERVAL, 3]),
        (cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), [cv2.IMWRITE_JPEG_QUALITY, 95]),
    ]
    for image, params in cases:
        ok, encoded = cv2.imencode(".jpg", image, params)
        if not ok:
            return "OpenCV could not encode the test frame"
        data = encoded.tobytes()
        ref = gray_from_jpeg(data)
        for x0, y0, x1, y1 in ((13, 7, 61, 50), (0, 21, 101, 75), (40, 0, 101, 30), (0, 0, 9, 9), (77, 60, 101, 75)):
            out = np.zeros_like(ref)
            ret, c0, c1 = _decode_rect(lib, data, out, x0, y0, x1, y1)
            if ret != 0:
                return f"rectangle decode returned {ret}"
            if not (c0 <= x0 and c1 >= x1) or not np.array_equal(out[y0:y1, c0:c1], ref[y0:y1, c0:c1]):
                return f"rectangle {(x0, y0, x1, y1)} of a {image.ndim}-d test frame {params}"
    return None


# ------------------------------------------------------------------------------ frames
class CompressedGray:
    """One compressed frame (a log's ``CompressedFrame`` data) as an 8-bit gray (H, W) image whose
    rectangles are decoded when first read (:func:`pixels`, :func:`whole`); a frame that is not a
    plain JPEG (PNG, progressive, EXIF-rotated) is decoded whole by OpenCV at once. ``shape``,
    ``ndim`` and ``dtype`` are the decoded image's."""

    __slots__ = ("data", "shape", "_pixels", "_have")
    ndim = 2
    dtype = np.dtype(np.uint8)

    def __init__(self, data: bytes) -> None:
        self.data = bytes(data)
        self._pixels: np.ndarray | None = None
        self._have: tuple[int, int, int, int] | None = None
        """(x0, y0, x1, y1) of ``_pixels`` that hold decoded pixels."""
        check_image_size(self.data)
        lib = _library()
        if lib is None:
            self._decode_whole()
            return
        info = _SCRATCH.ints  # width, height, plain
        if (lib.sj_header(self.data, len(self.data), info) != 0 or not info[2]
                or info[0] * info[1] > _MAX_RECTANGLE_FRAME_PX):
            # not a JPEG this libjpeg reads (PNG, lossless JPEG: OpenCV's decoders may), or one
            # OpenCV may treat differently (EXIF orientation, Adobe RGB/CMYK, progressive)
            self._decode_whole()
            return
        self.shape = (int(info[1]), int(info[0]))

    def _decode_whole(self) -> None:
        gray = gray_from_jpeg(self.data)
        self._pixels, self.shape = gray, (int(gray.shape[0]), int(gray.shape[1]))
        self._have = (0, 0, self.shape[1], self.shape[0])

    def region(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Pixels [y0:y1, x0:x1] (clipped to the image), decoding them first if need be."""
        height, width = self.shape
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        have = self._have
        if x1 > x0 and y1 > y0 and (have is None or x0 < have[0] or y0 < have[1] or x1 > have[2] or y1 > have[3]):
            m = DECODE_MARGIN_PX
            x0u, y0u, x1u, y1u = max(x0 - m, 0), max(y0 - m, 0), min(x1 + m, width), min(y1 + m, height)
            if have is not None:  # one rectangle holds both: decode their bounding box
                x0u, y0u, x1u, y1u = min(x0u, have[0]), min(y0u, have[1]), max(x1u, have[2]), max(y1u, have[3])
            self._decode(x0u, y0u, x1u, y1u)
        if self._pixels is None:
            return np.zeros((max(y1 - y0, 0), max(x1 - x0, 0)), dtype=np.uint8)
        return self._pixels[y0:y1, x0:x1]

    def _decode(self, x0: int, y0: int, x1: int, y1: int) -> None:
        if (x0, y0, x1, y1) == (0, 0, self.shape[1], self.shape[0]):
            self._decode_whole()
            return
        if self._pixels is None:
            self._pixels = np.empty(self.shape, dtype=np.uint8)
        ret, c0, c1 = _decode_rect(_library(), self.data, self._pixels, x0, y0, x1, y1)
        if ret != 0:  # libjpeg failed, or recovered from corrupt data: the reference decoder decides
            self._decode_whole()
            return
        self._have = (c0, y0, c1, y1)

    def whole(self) -> np.ndarray:
        return self.region(0, 0, self.shape[1], self.shape[0])


GrayImage: TypeAlias = "np.ndarray | CompressedGray"
"""An 8-bit gray (H, W) frame: an array, or a JPEG frame decoded as it is read."""


def pixels(image: GrayImage, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """``image[y0:y1, x0:x1]`` (0 <= x0, y0) of an array or of a :class:`CompressedGray`."""
    if isinstance(image, CompressedGray):
        return image.region(x0, y0, x1, y1)
    return image[y0:y1, x0:x1]


def whole(image: GrayImage) -> np.ndarray:
    """The whole frame as an array."""
    return image.whole() if isinstance(image, CompressedGray) else image


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m sanav_replay.vision.jpeg",
        description="Build the JPEG rectangle decoder (C, against the system's libjpeg-turbo).")
    parser.add_argument("--out", type=Path, help="folder for the build (default: the package, else the user cache)")
    parser.add_argument("--check", action="store_true", help="only say how frames are decoded (exit 1 if whole)")
    args = parser.parse_args(argv)
    if not args.check:
        try:
            path = build(args.out)
        except OSError as err:
            why = " ".join(str(err).split())
            print(f"JPEG rectangle decoder not built ({why[:300]}); frames are decoded whole by OpenCV",
                  file=sys.stderr)
            return 1
        print(f"JPEG rectangle decoder built: {path}")
        if args.out is not None:
            return 0
    print(f"JPEG frames: {status()}")
    return 0 if _library() is not None else 1


if __name__ == "__main__":
    from sanav_replay.vision.jpeg import main as _main

    raise SystemExit(_main())

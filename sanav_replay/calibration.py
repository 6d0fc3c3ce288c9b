"""Camera calibration: intrinsics + distortion from checkerboards, and the floor homography.

Frames: ``raw`` pixels are what the camera delivers (lens-distorted), ``undistorted`` pixels
are the ideal pinhole image with the same camera matrix K, and ``floor`` is the floor frame
of :mod:`sanav_replay.world` in metres. This module is the ONE place that converts between
pixels and floor metres:

    raw (u, v) --undistort(K, D)--> undistorted (u', v') --H_floor_from_undistorted--> floor (x, y)

The distortion model is OpenCV's (k1, k2, p1, p2, k3) on normalized coordinates
``x = (u - cx) / fx``, ``y = (v - cy) / fy``, ``r^2 = x^2 + y^2``:

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

Pixel coordinates follow OpenCV: the centre of pixel (col, row) is at (col, row).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from sanav_replay.errors import CalibrationError, ImageSizeError

CALIBRATION_FORMAT = "sanav.calibration/1"
"""The ``format`` tag written into calibration JSON files."""

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
"""Iterations for inverting the distortion; converges to ~1e-9 px for realistic lenses."""


def _as_points(values: ArrayLike, what: str) -> np.ndarray:
    """Coerce (2,) or (N, 2) to float64 (N, 2)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{what} must have shape (N, 2) or (2,), got {arr.shape}")
    return arr


def distort_normalized(xy: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    """Apply OpenCV's (k1, k2, p1, p2, k3) distortion to normalized (N, 2) coordinates."""
    k1, k2, p1, p2, k3 = (float(c) for c in dist_coeffs[:5])
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def undistort_pixels(uv_px: ArrayLike, camera_matrix: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    """Raw (distorted) pixels (N, 2) -> undistorted pixels (N, 2) with the same K."""
    pts = _as_points(uv_px, "uv_px")
    if not np.any(dist_coeffs):
        return pts.copy()
    return _undistort(pts, camera_matrix, dist_coeffs)


def _undistort(pts: np.ndarray, camera_matrix: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    out = cv2.undistortPoints(
        pts.reshape(-1, 1, 2), camera_matrix, dist_coeffs, P=camera_matrix, criteria=_UNDISTORT_CRITERIA
    )
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def distort_pixels(uv_px: ArrayLike, camera_matrix: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    """Undistorted pixels (N, 2) -> raw (distorted) pixels (N, 2)."""
    pts = _as_points(uv_px, "uv_px")
    if len(pts) == 1:
        return np.array([_distort_one(float(pts[0, 0]), float(pts[0, 1]), camera_matrix, dist_coeffs)])
    fx, fy = camera_matrix[0, 0], camera_matrix[1, 1]
    cx, cy = camera_matrix[0, 2], camera_matrix[1, 2]
    skew = camera_matrix[0, 1]
    yn = (pts[:, 1] - cy) / fy
    xn = (pts[:, 0] - cx - skew * yn) / fx
    d = distort_normalized(np.stack([xn, yn], axis=1), np.asarray(dist_coeffs, dtype=np.float64))
    return np.stack([fx * d[:, 0] + skew * d[:, 1] + cx, fy * d[:, 1] + cy], axis=1)


def _distort_one(u: float, v: float, camera_matrix: np.ndarray, dist_coeffs: np.ndarray) -> tuple[float, float]:
    """``distort_pixels`` of one point in plain floats: the same IEEE operations in the same
    order as the array code (numpy's elementwise float64 arithmetic rounds exactly like
    Python's), so the same bits, without the per-call cost of a dozen tiny arrays."""
    fx, fy = float(camera_matrix[0, 0]), float(camera_matrix[1, 1])
    cx, cy = float(camera_matrix[0, 2]), float(camera_matrix[1, 2])
    skew = float(camera_matrix[0, 1])
    k1, k2, p1, p2, k3 = (float(c) for c in dist_coeffs[:5])
    y = (v - cy) / fy
    x = (u - cx - skew * y) / fx
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return fx * xd + skew * yd + cx, fy * yd + cy


_SMALL_N = 8
"""Up to this many points, :func:`_apply_h` runs in Python floats (less overhead than arrays)."""


def _apply_h(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N, 2) points through the homography ``H``, in plain IEEE double arithmetic:

        w = H20 x + H21 y + H22,   x' = (H00 x + H01 y + H02) / w,   y' = (H10 x + H11 y + H12) / w

    No BLAS: a matrix product goes to OpenBLAS, whose kernels fuse multiply-adds and differ
    between one point (gemv) and several (gemm), so a point's floor position would depend on
    the points converted with it (and on the CPU's kernel). Small N in Python floats, larger N
    in NumPy, the same operations in the same order (elementwise float64 rounds as Python does)."""
    (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = H.tolist()
    if len(pts) <= _SMALL_N:
        rows = []
        for x, y in pts.tolist():
            w = h20 * x + h21 * y + h22
            rows.append(((h00 * x + h01 * y + h02) / w, (h10 * x + h11 * y + h12) / w))
        return np.array(rows, dtype=np.float64).reshape(len(pts), 2)
    x, y = pts[:, 0], pts[:, 1]
    w = h20 * x + h21 * y + h22
    out = np.empty((len(pts), 2))
    out[:, 0] = (h00 * x + h01 * y + h02) / w
    out[:, 1] = (h10 * x + h11 * y + h12) / w
    return out


@dataclass(frozen=True, eq=False)
class Calibration:
    """What turns raw pixels of one camera into floor metres (and back).

    ``camera_matrix`` K (3, 3) in pixels, ``dist_coeffs`` (5,) OpenCV (k1, k2, p1, p2, k3),
    ``H_floor_from_undistorted`` (3, 3) maps homogeneous undistorted pixels to floor metres,
    ``image_size_px`` is (width, height), ``rms_px`` the reprojection RMS of the intrinsics.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    H_floor_from_undistorted: np.ndarray
    image_size_px: tuple[int, int]
    rms_px: float = 0.0
    _H_undistorted_from_floor: np.ndarray = field(init=False, repr=False, compare=False)
    _distorted: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        K = np.asarray(self.camera_matrix, dtype=np.float64)
        D = np.asarray(self.dist_coeffs, dtype=np.float64).reshape(-1)
        H = np.asarray(self.H_floor_from_undistorted, dtype=np.float64)
        if K.shape != (3, 3):
            raise CalibrationError(f"camera_matrix must be 3x3, got shape {K.shape}")
        if D.shape[0] < 5 or np.any(D[5:] != 0):
            raise CalibrationError(f"dist_coeffs must be 5 values (k1, k2, p1, p2, k3), got {D.shape[0]}")
        if H.shape != (3, 3):
            raise CalibrationError(f"H_floor_from_undistorted must be 3x3, got shape {H.shape}")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D)) and np.all(np.isfinite(H))):
            raise CalibrationError("calibration holds non-finite numbers")
        if abs(np.linalg.det(H)) < 1e-18:
            raise CalibrationError("H_floor_from_undistorted is singular", hint="recompute the floor homography")
        size = tuple(int(v) for v in self.image_size_px)
        if len(size) != 2 or min(size) <= 0:
            raise CalibrationError(f"image_size_px must be (width, height) > 0, got {self.image_size_px}")
        object.__setattr__(self, "camera_matrix", K)
        object.__setattr__(self, "dist_coeffs", D[:5].copy())
        object.__setattr__(self, "H_floor_from_undistorted", H)
        object.__setattr__(self, "image_size_px", size)
        object.__setattr__(self, "rms_px", float(self.rms_px))
        object.__setattr__(self, "_H_undistorted_from_floor", np.linalg.inv(H))
        object.__setattr__(self, "_distorted", bool(np.any(self.dist_coeffs)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Calibration):
            return NotImplemented
        return (
            self.image_size_px == other.image_size_px
            and self.rms_px == other.rms_px
            and np.array_equal(self.camera_matrix, other.camera_matrix)
            and np.array_equal(self.dist_coeffs, other.dist_coeffs)
            and np.array_equal(self.H_floor_from_undistorted, other.H_floor_from_undistorted)
        )

    __hash__ = None  # type: ignore[assignment]

    # -- conversions (the one place pixels and floor metres meet) ---------------------------
    def undistort(self, uv_px: ArrayLike) -> np.ndarray:
        """Raw pixels (N, 2) -> undistorted pixels (N, 2)."""
        if not self._distorted:
            return _as_points(uv_px, "uv_px").copy()
        return _undistort(_as_points(uv_px, "uv_px"), self.camera_matrix, self.dist_coeffs)

    def distort(self, uv_px: ArrayLike) -> np.ndarray:
        """Undistorted pixels (N, 2) -> raw pixels (N, 2)."""
        return distort_pixels(uv_px, self.camera_matrix, self.dist_coeffs)

    def floor_from_pixel(self, uv_px: ArrayLike) -> np.ndarray:
        """Raw (distorted) pixels (N, 2) or (2,) -> floor metres (N, 2)."""
        return _apply_h(self.H_floor_from_undistorted, self.undistort(uv_px))

    def pixel_from_floor(self, xy_m: ArrayLike) -> np.ndarray:
        """Floor metres (N, 2) or (2,) -> raw (distorted) pixels (N, 2)."""
        return self.distort(_apply_h(self._H_undistorted_from_floor, _as_points(xy_m, "xy_m")))

    def undistorted_from_floor(self, xy_m: ArrayLike) -> np.ndarray:
        """Floor metres (N, 2) -> undistorted pixels (N, 2)."""
        return _apply_h(self._H_undistorted_from_floor, _as_points(xy_m, "xy_m"))

    def metres_per_pixel_at(self, uv_px: ArrayLike) -> float:
        """Local scale at one raw pixel: sqrt(|det J|) of floor_from_pixel, metres per pixel."""
        return self.floor_and_scale_at(uv_px)[1]

    def floor_and_scale_at(self, uv_px: ArrayLike) -> tuple[np.ndarray, float]:
        """(floor metres (2,), metres per pixel) at one raw pixel, from one conversion of the
        pixel and its two neighbours. The position is ``floor_from_pixel(uv_px)[0]`` bit for bit:
        each point is undistorted and transformed on its own (tests/test_calibration.py)."""
        u, v = _as_points(uv_px, "uv_px")[0].tolist()
        xy = self.floor_from_pixel(np.array([[u, v], [u + 1.0, v + 0.0], [u + 0.0, v + 1.0]]))  # + 0.0: as p + (1, 0)
        J = (xy[1:] - xy[0]).T  # columns d/du, d/dv
        return xy[0].copy(), float(np.sqrt(abs(np.linalg.det(J))))

    def check_image(self, image: np.ndarray) -> None:
        """Raise ImageSizeError unless the image is ``image_size_px`` (width, height)."""
        h, w = image.shape[:2]
        if (w, h) != self.image_size_px:
            raise ImageSizeError(
                f"image is {w}x{h} px but the calibration is for {self.image_size_px[0]}x{self.image_size_px[1]}",
                hint="use the calibration made for this camera or resize the frames",
            )

    # -- serialisation ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": CALIBRATION_FORMAT,
            "image_size_px": list(self.image_size_px),
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
            "H_floor_from_undistorted": self.H_floor_from_undistorted.tolist(),
            "rms_px": self.rms_px,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Calibration:
        try:
            if data.get("format", CALIBRATION_FORMAT) != CALIBRATION_FORMAT:
                raise CalibrationError(
                    f"calibration format {data.get('format')!r} is not {CALIBRATION_FORMAT!r}",
                    hint="write it with `sanav calibrate`",
                )
            return cls(
                camera_matrix=np.array(data["camera_matrix"], dtype=np.float64),
                dist_coeffs=np.array(data["dist_coeffs"], dtype=np.float64),
                H_floor_from_undistorted=np.array(data["H_floor_from_undistorted"], dtype=np.float64),
                image_size_px=(int(data["image_size_px"][0]), int(data["image_size_px"][1])),
                rms_px=float(data.get("rms_px", 0.0)),
            )
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise CalibrationError(
                f"calibration is invalid ({type(exc).__name__}: {exc})",
                hint="expected keys camera_matrix (3x3), dist_coeffs (5), H_floor_from_undistorted (3x3), image_size_px",
            ) from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_json(cls, text: str) -> Calibration:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"calibration is not valid JSON ({exc})") from None
        if not isinstance(data, dict):
            raise CalibrationError("calibration JSON must be an object")
        return cls.from_dict(data)


def read_calibration(path: str | Path) -> Calibration:
    """Load a calibration JSON file (as written by ``sanav calibrate``); one clear error if it
    is missing, unreadable or invalid."""
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"calibration file {p} does not exist", hint="make one with sanav calibrate")
    try:
        text = p.read_text()
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration {p} ({exc.strerror})") from None
    return Calibration.from_json(text)


# -- checkerboard detection --------------------------------------------------------------------
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
"""findChessboardCorners flags: adaptive threshold and histogram normalisation (uneven light)."""

SECTOR_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
"""findChessboardCornersSB flags, used when the classic detector finds nothing: the sector-based
detector copes with blur, noise and strong distortion that break the quad-based one."""

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
"""cornerSubPix stops after 50 iterations or a step below 1e-4 px."""

WINDOW_FRACTION = 0.3
"""Default cornerSubPix half-window as a fraction of the smallest imaged square side: large
enough to hold the edges that meet at the corner, small enough to keep the next corners out."""

WINDOW_CHOICES: tuple[tuple[float, int], ...] = (
    (0.25, 0), (0.35, 0), (0.5, 0), (0.45, 5), (0.45, 8), (0.45, 11), (0.45, 15),
)
"""The cornerSubPix windows :func:`calibrate_intrinsics` tries, as (fraction, fixed half):
fixed 0 is a half-window of ``fraction`` x the smallest imaged square of each view, else the
fixed half-window (px) capped at ``fraction`` x that square (so it never takes in the next
corners). It keeps the one whose views reproject best (lowest median per-view RMS): sharp
real photographs favour ~0.3 of the square (OpenCV's samples: 0.18 px against 0.29 px at
0.4), blurred ones larger windows; a window that takes in the neighbouring corners shows as
a larger error and loses."""

HALF_WINDOW_RANGE_PX = (2, 25)
"""Smallest and largest cornerSubPix half-window (px); the window is 2 * half + 1 pixels wide."""

AUTO_BOARD_SIZES: tuple[tuple[int, int], ...] = (
    (11, 8), (10, 7), (9, 7), (9, 6), (7, 7), (8, 6), (7, 6), (8, 5), (6, 6),
    (7, 5), (6, 5), (5, 5), (6, 4), (5, 4), (4, 4), (4, 3),
)
"""Inner-corner sizes ``--board auto`` tries with the classic detector when the sector-based one
finds no board of any size, most corners first (a board is never taken for a smaller one)."""


@dataclass(frozen=True)
class BoardView:
    """One checkerboard found in one image.

    ``corners_px`` (cols*rows, 2) raw pixels in findChessboardCorners' order, ``detector``
    ``"classic"`` (findChessboardCorners) or ``"sector"`` (findChessboardCornersSB),
    ``square_px`` the smallest distance between neighbouring corners (px), ``half_window_px``
    the cornerSubPix half-window used (px)."""

    corners_px: np.ndarray
    detector: str
    square_px: float
    half_window_px: int


def _gray(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def imaged_square_px(corners_px: np.ndarray, board: tuple[int, int]) -> float:
    """Smallest distance (px) between neighbouring inner corners along the board's rows and columns."""
    cols, rows = board
    grid = np.asarray(corners_px, dtype=np.float64).reshape(rows, cols, 2)
    along = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    down = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    return float(min(along.min(), down.min()))


def _detect_raw(gray: np.ndarray, board: tuple[int, int], sector_fallback: bool) -> tuple[np.ndarray, str] | None:
    """Unrefined corners (N, 1, 2) float32 and the detector that found them, or None."""
    found, corners = cv2.findChessboardCorners(gray, board, flags=CLASSIC_FLAGS)
    if found and corners is not None:
        return np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2), "classic"
    if sector_fallback:
        found, corners = cv2.findChessboardCornersSB(gray, board, flags=SECTOR_FLAGS)
        if found and corners is not None:
            return np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2), "sector"
    return None


def _refine(gray: np.ndarray, raw: tuple[np.ndarray, str], board: tuple[int, int], fraction: float,
            fixed_half: int = 0) -> BoardView:
    corners, detector = raw
    square = imaged_square_px(corners.reshape(-1, 2), board)
    lo, hi = HALF_WINDOW_RANGE_PX
    half = int(np.clip(round(fraction * square) if not fixed_half else min(fixed_half, int(fraction * square)), lo, hi))
    refined = cv2.cornerSubPix(gray, corners.copy(), (half, half), (-1, -1), SUBPIX_CRITERIA)
    return BoardView(refined.reshape(-1, 2).astype(np.float64), detector, square, half)


def detect_board(image: np.ndarray, board: tuple[int, int], *, sector_fallback: bool = True,
                 window: tuple[float, int] = (WINDOW_FRACTION, 0)) -> BoardView | None:
    """The inner corners of a ``board`` = (cols, rows) checkerboard, refined to sub-pixel with
    the cornerSubPix ``window`` (as in WINDOW_CHOICES) sized to the imaged squares; None when
    neither detector finds it."""
    gray = _gray(image)
    raw = _detect_raw(gray, board, sector_fallback)
    return None if raw is None else _refine(gray, raw, board, *window)


def find_board_corners(image: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners (cols*rows, 2) of a checkerboard, or None when not found."""
    view = detect_board(image, board)
    return None if view is None else view.corners_px


def detect_board_size(images: Sequence[np.ndarray], sizes: Sequence[tuple[int, int]] = AUTO_BOARD_SIZES,
                      *, probe: int = 4) -> tuple[int, int] | None:
    """The inner-corner size (cols >= rows) of the checkerboard in the first ``probe`` images, or None.

    The sector-based detector, asked for any board of at least 3x3 (CALIB_CB_LARGER), reports
    the size it found (~0.2 s an image); the size most images agree on wins (the larger on a
    tie). Where it finds nothing, the classic detector (FAST_CHECK) tries ``sizes`` on the first
    image."""
    votes: dict[tuple[int, int], int] = {}
    for img in images[:probe]:
        ok, _corners, meta = cv2.findChessboardCornersSBWithMeta(
            _gray(img), (3, 3), cv2.CALIB_CB_LARGER | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if ok and meta is not None:
            rows, cols = np.asarray(meta).shape[:2]
            size = (max(rows, cols), min(rows, cols))
            votes[size] = votes.get(size, 0) + 1
    if votes:
        return max(votes, key=lambda s: (votes[s], s[0] * s[1]))
    if images:
        gray = _gray(images[0])
        for size in sizes:
            if cv2.findChessboardCorners(gray, size, flags=CLASSIC_FLAGS | cv2.CALIB_CB_FAST_CHECK)[0]:
                return size
    return None


def board_object_points(board: tuple[int, int], square_m: float) -> np.ndarray:
    """Inner-corner positions (cols*rows, 3) in board metres, row-major as findChessboardCorners."""
    cols, rows = board
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    return np.column_stack([grid * square_m, np.zeros(len(grid))]).astype(np.float32)


# -- intrinsic calibration from checkerboards --------------------------------------------------
OUTLIER_RATIO = 3.0
"""A view is left out when its RMS exceeds this many times the median RMS of the other views ..."""

OUTLIER_MIN_PX = 0.5
"""... and exceeds that median by at least this many pixels (sub-pixel spreads are noise)."""

RECOMMENDED_VIEWS = 8
"""Fewer used views than this draws a warning (OpenCV's guides suggest 10-20)."""

MIN_TILT_DEG = 20.0
"""At least one view should tilt the board this far (deg) from facing the camera, or the focal
length is poorly pinned."""

MAX_FOCAL_STD = 0.01
"""Largest standard deviation of fx, fy as a fraction of their value before a warning."""

MAX_CENTRE_STD = 0.01
"""Largest standard deviation of cx (cy) as a fraction of the image width (height) before a warning."""

_REGIONS = ("top-left", "top", "top-right", "left", "centre", "right", "bottom-left", "bottom", "bottom-right")


@dataclass(frozen=True)
class ViewResult:
    """One board view's part in the calibration.

    ``rms_px`` is its reprojection RMS (px) through the final calibration (for a dropped view,
    its board pose re-fitted to the final intrinsics), ``tilt_deg`` the angle between the board's
    normal and the optical axis, ``used`` False when it was left out as an outlier."""

    index: int
    name: str
    detector: str
    square_px: float
    half_window_px: int
    rms_px: float
    tilt_deg: float
    used: bool


@dataclass(frozen=True)
class Intrinsics:
    """Result of :func:`calibrate_intrinsics` (pixels; ``std_*`` one standard deviation)."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms_px: float
    image_size_px: tuple[int, int]
    used: tuple[int, ...]
    """Indices of the images whose board was found and used."""
    rejected: tuple[int, ...]
    """Indices of the images whose board was not found."""
    dropped: tuple[int, ...] = ()
    """Indices of the views left out because their error stood far from the rest."""
    odd_size: tuple[int, ...] = ()
    """Indices of the images whose size differs from the majority (not used)."""
    views: tuple[ViewResult, ...] = ()
    """Every view whose board was found, used or dropped, in image order."""
    std_camera_px: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """Standard deviations of (fx, fy, cx, cy), px."""
    warnings: tuple[str, ...] = ()
    """What the views cannot pin down and what to shoot next (one line each)."""
    corners: tuple[BoardView, ...] = ()
    """The detected boards of ``views``, in the same order."""
    window: tuple[float, int] = (WINDOW_FRACTION, 0)
    """The cornerSubPix window kept, one of WINDOW_CHOICES (fraction of the square, fixed half px)."""


def majority_size(images: Sequence[np.ndarray], names: Sequence[str]) -> tuple[tuple[int, int], tuple[int, ...]]:
    """The (width, height) most images have and the indices of the others; an ImageSizeError
    naming the files when no size has a majority over every other."""
    sizes = [(int(img.shape[1]), int(img.shape[0])) for img in images]
    counts: dict[tuple[int, int], int] = {}
    for s in sizes:
        counts[s] = counts.get(s, 0) + 1
    ranked = sorted(counts.items(), key=lambda kv: -kv[1])
    if len(ranked) > 1 and ranked[0][1] == ranked[1][1]:
        (a, _), (b, _) = ranked[:2]
        first_a = names[sizes.index(a)]
        first_b = names[sizes.index(b)]
        raise ImageSizeError(
            f"as many calibration images are {a[0]}x{a[1]} px ({first_a}, ...) as {b[0]}x{b[1]} px ({first_b}, ...)",
            hint="all calibration images must come from the same camera mode",
        )
    size = ranked[0][0]
    return size, tuple(i for i, s in enumerate(sizes) if s != size)


def _view_rms(obj: np.ndarray, corners: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
              K: np.ndarray, D: np.ndarray) -> float:
    proj, _ = cv2.projectPoints(obj.astype(np.float64), rvec, tvec, K, D)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - corners) ** 2, axis=1))))


def _tilt_deg(rvec: np.ndarray) -> float:
    R, _ = cv2.Rodrigues(rvec)
    return float(np.degrees(np.arccos(min(1.0, abs(float(R[2, 2]))))))


def _calibrate(obj: np.ndarray, boards: Sequence[BoardView], size: tuple[int, int]) -> tuple[Any, ...]:
    pts = [b.corners_px.astype(np.float32).reshape(-1, 1, 2) for b in boards]
    rms, K, D, rvecs, tvecs, std_in, _std_ex, per_view = cv2.calibrateCameraExtended(
        [obj] * len(pts), pts, size, None, None)  # type: ignore[call-overload]
    return float(rms), np.asarray(K, np.float64), np.asarray(D, np.float64).reshape(-1)[:5], rvecs, tvecs, \
        np.asarray(std_in, np.float64).reshape(-1), np.asarray(per_view, np.float64).reshape(-1)


def calibrate_intrinsics(
    images: Sequence[np.ndarray], board: tuple[int, int], square_m: float, *, min_views: int = 3,
    names: Sequence[str] | None = None, keep_all_views: bool = False,
) -> Intrinsics:
    """Camera matrix and distortion from checkerboard views (inner corners ``board`` = (cols, rows)).

    Images of another size than the majority are listed in ``odd_size``, images whose board is
    not found in ``rejected``. The view with the largest reprojection error is left out and the
    calibration redone while that error exceeds ``OUTLIER_RATIO`` times the others' median and
    ``OUTLIER_MIN_PX`` more (unless ``keep_all_views``, and never below ``min_views``). Fewer than
    ``min_views`` usable views raise CalibrationError. ``names`` (default "image N") name the
    images in messages.
    """
    if not images:
        raise CalibrationError("no calibration images given")
    labels = list(names) if names is not None else [f"image {i}" for i in range(len(images))]
    size, odd = majority_size(images, labels)
    obj = board_object_points(board, square_m)
    raws: list[tuple[int, np.ndarray, tuple[np.ndarray, str]]] = []
    rejected: list[int] = []
    for i, img in enumerate(images):
        if i in odd:
            continue
        gray = _gray(img)
        raw = _detect_raw(gray, board, True)
        if raw is None:
            rejected.append(i)
        else:
            raws.append((i, gray, raw))
    found: list[tuple[int, BoardView]] = []
    window = (WINDOW_FRACTION, 0)
    if len(raws) >= min_views:
        best = np.inf
        for choice in WINDOW_CHOICES:
            trial = [(i, _refine(gray, raw, board, *choice)) for i, gray, raw in raws]
            score = float(np.median(_calibrate(obj, [b for _, b in trial], size)[6]))
            if score < best:
                best, found, window = score, trial, choice
    usable = len(images) - len(odd)
    if len(raws) < min_views:
        raise CalibrationError(
            f"the {board[0]}x{board[1]} board was found in {len(raws)} of {usable} images, need {min_views}",
            hint="check --board (inner corners, cols x rows; --board auto finds it) and take more views of the whole board",
        )
    kept = list(found)
    dropped: list[tuple[int, BoardView]] = []
    while True:
        rms, K, D, rvecs, tvecs, std_in, per_view = _calibrate(obj, [b for _, b in kept], size)
        if keep_all_views or len(kept) <= max(min_views, 3):
            break
        worst = int(np.argmax(per_view))
        others = float(np.median(np.delete(per_view, worst)))
        if per_view[worst] <= max(OUTLIER_RATIO * others, others + OUTLIER_MIN_PX):
            break
        dropped.append(kept.pop(worst))
    views: list[ViewResult] = []
    boards: list[BoardView] = []
    pose = {i: (r, t, e) for (i, _), r, t, e in zip(kept, rvecs, tvecs, per_view, strict=True)}
    for i, b in found:
        if i in pose:
            rvec, _tvec, err = pose[i]
            used = True
        else:
            ok, rvec, tvec = cv2.solvePnP(obj.astype(np.float64), b.corners_px, K, D)
            err = _view_rms(obj, b.corners_px, rvec, tvec, K, D) if ok else float("nan")
            used = False
        views.append(ViewResult(i, labels[i], b.detector, b.square_px, b.half_window_px, float(err),
                                _tilt_deg(rvec), used))
        boards.append(b)
    std = (float(std_in[0]), float(std_in[1]), float(std_in[2]), float(std_in[3]))
    used_boards = [b for (_, b) in kept]
    return Intrinsics(
        camera_matrix=K,
        dist_coeffs=D,
        rms_px=rms,
        image_size_px=size,
        used=tuple(i for i, _ in kept),
        rejected=tuple(rejected),
        dropped=tuple(sorted(i for i, _ in dropped)),
        odd_size=odd,
        views=tuple(views),
        std_camera_px=std,
        warnings=view_warnings(used_boards, [v for v in views if v.used], K, std, size),
        corners=tuple(boards),
        window=window,
    )


def uncovered_regions(boards: Sequence[BoardView], size: tuple[int, int]) -> list[str]:
    """Which of the image's 3x3 regions (top-left ... bottom-right) hold no board corner."""
    w, h = size
    hit = np.zeros((3, 3), dtype=bool)
    for b in boards:
        col = np.clip((b.corners_px[:, 0] * 3 // w).astype(int), 0, 2)
        row = np.clip((b.corners_px[:, 1] * 3 // h).astype(int), 0, 2)
        hit[row, col] = True
    return [_REGIONS[3 * r + c] for r in range(3) for c in range(3) if not hit[r, c]]


def view_warnings(boards: Sequence[BoardView], views: Sequence[ViewResult], K: np.ndarray,
                  std_camera_px: tuple[float, float, float, float], size: tuple[int, int]) -> tuple[str, ...]:
    """One line per thing the used views leave poorly pinned, with what to shoot next."""
    out: list[str] = []
    if len(views) < RECOMMENDED_VIEWS:
        out.append(f"only {len(views)} views used: take {RECOMMENDED_VIEWS}-20, "
                   "the whole board in each, across the image and at different tilts")
    missing = uncovered_regions(boards, size)
    if missing:
        out.append(f"no board corners in the {', '.join(missing)} of the image: the distortion there is "
                   "extrapolated; shoot views with the board in those parts of the image")
    tilt = max((v.tilt_deg for v in views), default=0.0)
    if tilt < MIN_TILT_DEG:
        out.append(f"the board faces the camera within {tilt:.0f} deg in every view: the focal length is "
                   f"poorly pinned; tilt it {MIN_TILT_DEG:.0f}-45 deg towards and away from the camera in a few views")
    sfx, sfy, scx, scy = std_camera_px
    fx, fy = float(K[0, 0]), float(K[1, 1])
    if max(sfx / fx, sfy / fy) > MAX_FOCAL_STD:
        out.append(f"the focal length is uncertain by +-{100 * max(sfx / fx, sfy / fy):.1f} % (one sigma): "
                   "add views tilted in different directions")
    if scx > MAX_CENTRE_STD * size[0] or scy > MAX_CENTRE_STD * size[1]:
        out.append(f"the image centre is uncertain by +-{scx:.1f}, +-{scy:.1f} px (one sigma): "
                   "add views with the board near the image edges and tilted")
    return tuple(out)


# -- the floor homography ----------------------------------------------------------------------
MAX_FLOOR_RESIDUAL_M = 0.02
"""Default limit (m) on any floor point's distance from where the fitted homography puts it."""

COLLINEAR_TOLERANCE = 0.02
"""Three points count as collinear when one lies within this fraction of the point set's
extent from the line through the other two (scale-free: pixels and metres alike)."""

MAX_FLOOR_CONDITION = 1e6
"""Largest condition number of the normalised homography equations (Hartley-normalised DLT)."""


@dataclass(frozen=True)
class FloorFit:
    """A validated floor homography: ``H`` (undistorted px -> floor m), ``residual_m`` (N,) of
    each point through it, ``loo_residual_m`` (N,) of each point through the homography fitted to
    the others (NaN with fewer than 5 points), ``condition`` of the normalised equations,
    ``mirrored`` True when the floor comes out mirror-imaged (x/y swapped?)."""

    H: np.ndarray
    residual_m: np.ndarray
    loo_residual_m: np.ndarray
    condition: float
    mirrored: bool


def _normalising(pts: np.ndarray) -> np.ndarray:
    """Hartley's similarity: centroid to 0, mean distance to sqrt(2)."""
    c = pts.mean(axis=0)
    d = float(np.mean(np.linalg.norm(pts - c, axis=1)))
    s = np.sqrt(2.0) / d if d > 0 else 1.0
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def dlt_condition(src: np.ndarray, dst: np.ndarray) -> float:
    """sigma_1 / sigma_8 of the Hartley-normalised DLT equations of a homography src -> dst:
    near 1-100 for well-spread points, unbounded as they approach a degenerate set (all on a
    line, or all but one on a line)."""
    Ts, Td = _normalising(src), _normalising(dst)
    a = _apply_h(Ts, src)
    b = _apply_h(Td, dst)
    rows = []
    for (x, y), (u, v) in zip(a.tolist(), b.tolist(), strict=True):
        rows.append([-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u])
        rows.append([0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v])
    sv = np.linalg.svd(np.array(rows), compute_uv=False)
    if len(sv) < 8 or sv[7] <= 0:
        return float("inf")
    return float(sv[0] / sv[7])


def collinear_triple(pts: np.ndarray, tolerance: float = COLLINEAR_TOLERANCE) -> tuple[int, int, int] | None:
    """Indices (i, j, k) of three points of which k lies within ``tolerance`` x the set's extent of
    the line through i and j (the closest such triple), or None."""
    extent = float(np.max(np.linalg.norm(pts[:, None] - pts[None], axis=2)))
    if extent == 0:
        return (0, 1, 2) if len(pts) >= 3 else None
    best, best_h = None, tolerance
    n = len(pts)
    for i in range(n):
        for j in range(i + 1, n):
            d = pts[j] - pts[i]
            length = float(np.hypot(*d))
            if length == 0:
                k = next(k for k in range(n) if k not in (i, j))
                return (i, j, k)
            h = np.abs(d[0] * (pts[:, 1] - pts[i, 1]) - d[1] * (pts[:, 0] - pts[i, 0])) / length / extent
            h[[i, j]] = np.inf
            k = int(np.argmin(h))
            if h[k] < best_h:
                best, best_h = (i, j, k), float(h[k])
    return best


def _largest_line(pts: np.ndarray, tolerance: float) -> list[int]:
    """The most points lying on one line (within ``tolerance`` x the set's extent)."""
    extent = float(np.max(np.linalg.norm(pts[:, None] - pts[None], axis=2))) or 1.0
    best: list[int] = []
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            d = pts[j] - pts[i]
            length = float(np.hypot(*d)) or 1.0
            h = np.abs(d[0] * (pts[:, 1] - pts[i, 1]) - d[1] * (pts[:, 0] - pts[i, 0])) / length / extent
            on = [int(k) for k in np.flatnonzero(h < tolerance)]
            if len(on) > len(best):
                best = on
    return best


def _fit_h(und: np.ndarray, xy: np.ndarray) -> np.ndarray | None:
    H, _ = cv2.findHomography(und, xy, 0)
    if H is None or not np.all(np.isfinite(H)) or H[2, 2] == 0:
        return None
    return np.asarray(H / H[2, 2], dtype=np.float64)


def _label(names: Sequence[str] | None, i: int) -> str:
    return names[i] if names is not None else f"floor point {i + 1}"


def fit_floor(
    uv_px: ArrayLike, floor_xy_m: ArrayLike, camera_matrix: np.ndarray, dist_coeffs: np.ndarray, *,
    image_size_px: tuple[int, int] | None = None, max_residual_m: float = MAX_FLOOR_RESIDUAL_M,
    names: Sequence[str] | None = None,
) -> FloorFit:
    """H_floor_from_undistorted from raw-pixel / floor-metre pairs, validated.

    Refused (CalibrationError naming the point): fewer than 4 pairs, a pixel outside the image,
    a degenerate set (4 points with 3 collinear, or all/all but one on a line; in pixels or on
    the floor), a condition number above ``MAX_FLOOR_CONDITION``, or a point further than
    ``max_residual_m`` from where the fitted homography puts it (the message names the point
    without which the others fit best, with its residual). ``names`` label the points in messages."""
    uv = _as_points(uv_px, "uv_px")
    xy = _as_points(floor_xy_m, "floor_xy_m")
    if len(uv) != len(xy):
        raise CalibrationError(f"{len(uv)} pixel points but {len(xy)} floor points", hint="give them in pairs")
    if len(uv) < 4:
        raise CalibrationError(f"the floor homography needs >= 4 point pairs, got {len(uv)}",
                               hint="mark at least 4 floor points spread over the camera's view, no 3 on a line")
    if not (np.all(np.isfinite(uv)) and np.all(np.isfinite(xy))):
        raise CalibrationError("the floor points hold non-finite numbers")
    if image_size_px is not None:
        w, h = image_size_px
        outside = np.flatnonzero((uv[:, 0] < -0.5) | (uv[:, 0] > w - 0.5) | (uv[:, 1] < -0.5) | (uv[:, 1] > h - 0.5))
        if len(outside):
            i = int(outside[0])
            raise CalibrationError(
                f"{_label(names, i)} (pixel {uv[i, 0]:.1f}, {uv[i, 1]:.1f}) is outside the {w}x{h} image",
                hint="pixels are (column, row) in the raw camera image, from the top-left corner")
    und = undistort_pixels(uv, camera_matrix, dist_coeffs)
    for pts, where in ((und, "in the image"), (xy, "on the floor")):
        _refuse_degenerate(pts, where, names)
    condition = dlt_condition(und, xy)
    if not condition <= MAX_FLOOR_CONDITION:
        raise CalibrationError(
            f"the floor points are too close to degenerate (condition number {condition:.3g} > {MAX_FLOOR_CONDITION:.0g})",
            hint="spread at least 4 points over the camera's view, no 3 on a line")
    H = _fit_h(und, xy)
    if H is None:
        raise CalibrationError("the floor points do not determine a homography",
                               hint="use >= 4 points, no 3 collinear")
    residual = np.linalg.norm(_apply_h(H, und) - xy, axis=1)
    loo = np.full(len(uv), np.nan)
    rest = np.full(len(uv), np.inf)  # worst residual of the other points once point i is left out
    if len(uv) >= 5:
        for i in range(len(uv)):
            keep = np.arange(len(uv)) != i
            Hi = _fit_h(und[keep], xy[keep])
            if Hi is not None:
                loo[i] = float(np.linalg.norm(_apply_h(Hi, und[i:i + 1])[0] - xy[i]))
                rest[i] = float(np.linalg.norm(_apply_h(Hi, und[keep]) - xy[keep], axis=1).max())
    if residual.max() > max_residual_m:
        # the culprit: the point without which the others fit best
        worst = int(np.argmin(rest)) if np.any(np.isfinite(rest)) else int(np.argmax(residual))
        others = (f"; {1000 * loo[worst]:.0f} mm from where the other points put it"
                  if np.isfinite(loo[worst]) else "")
        raise CalibrationError(
            f"{_label(names, worst)} (pixel {uv[worst, 0]:.1f}, {uv[worst, 1]:.1f} -> floor {xy[worst, 0]:.3f}, "
            f"{xy[worst, 1]:.3f} m) has residual {1000 * residual[worst]:.1f} mm, over the "
            f"{1000 * max_residual_m:.0f} mm limit{others}",
            hint="check that point's pixel and floor coordinates (x, y in metres, not swapped), or raise --max-floor-residual-mm")
    J = H[:2, :2] - np.outer(_apply_h(H, und[:1])[0], H[2, :2])  # d(floor)/d(pixel) * w at the first point
    return FloorFit(H, residual, loo, condition, bool(np.linalg.det(J) > 0))


def _refuse_degenerate(pts: np.ndarray, where: str, names: Sequence[str] | None) -> None:
    if len(pts) == 4:
        triple = collinear_triple(pts)
        if triple is not None:
            a, b, c = sorted(triple)
            raise CalibrationError(
                f"{_label(names, a)}, {_label(names, b)} and {_label(names, c)} are collinear {where}",
                hint="with 4 points no 3 may lie on a line; move one or add points off the line")
        return
    line = _largest_line(pts, COLLINEAR_TOLERANCE)
    if len(line) >= len(pts) - 1:
        off = len(pts) - len(line)
        listed = ", ".join(_label(names, i) for i in line[:6]) + (", ..." if len(line) > 6 else "")
        raise CalibrationError(
            f"{len(line)} of the {len(pts)} floor points lie on one line {where} ({listed})"
            + (" and only one is off it" if off == 1 else ""),
            hint="a homography needs 4 points no 3 of which are collinear; add points off that line")


def floor_homography(
    uv_px: ArrayLike, floor_xy_m: ArrayLike, camera_matrix: np.ndarray, dist_coeffs: np.ndarray, **checks: Any,
) -> np.ndarray:
    """H_floor_from_undistorted from >= 4 raw-pixel / floor-metre pairs (pixels undistorted
    first), validated as :func:`fit_floor` (``checks`` are its keyword options)."""
    return fit_floor(uv_px, floor_xy_m, camera_matrix, dist_coeffs, **checks).H


def board_floor_points(
    board: tuple[int, int], square_m: float, origin_xy_m: tuple[float, float], angle_rad: float = 0.0
) -> np.ndarray:
    """Floor positions (cols*rows, 2) of the inner corners of a board lying on the floor.

    The first detected corner lies at ``origin_xy_m``; the board's column direction (the first
    ``cols`` corners) points along ``angle_rad`` (CCW from +x) and its rows 90 deg clockwise of it,
    matching the image of a camera that sees the floor with +y up.
    """
    local = board_object_points(board, square_m)[:, :2].astype(np.float64)
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    # board x -> floor direction (c, s); board y (down the rows) -> floor direction (s, -c)
    R = np.array([[c, s], [s, -c]])
    return local @ R.T + np.asarray(origin_xy_m, dtype=np.float64)

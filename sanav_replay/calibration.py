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


# -- intrinsic calibration from checkerboards --------------------------------------------------
@dataclass(frozen=True)
class Intrinsics:
    """Result of :func:`calibrate_intrinsics`."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms_px: float
    image_size_px: tuple[int, int]
    used: tuple[int, ...]
    """Indices of the images whose board was found and used."""
    rejected: tuple[int, ...]
    """Indices of the images whose board was not found."""


def board_object_points(board: tuple[int, int], square_m: float) -> np.ndarray:
    """Inner-corner positions (cols*rows, 3) in board metres, row-major as findChessboardCorners."""
    cols, rows = board
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    return np.column_stack([grid * square_m, np.zeros(len(grid))]).astype(np.float32)


def find_board_corners(image: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners (cols*rows, 2) of a checkerboard, or None when not found."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board, flags=flags)
    if not found or corners is None:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    refined = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
    return refined.reshape(-1, 2).astype(np.float64)


def calibrate_intrinsics(
    images: Sequence[np.ndarray], board: tuple[int, int], square_m: float, *, min_views: int = 3
) -> Intrinsics:
    """Camera matrix and distortion from checkerboard views (inner corners ``board`` = (cols, rows)).

    Images whose board is not found are listed in ``rejected``; fewer than ``min_views`` usable
    views raise CalibrationError.
    """
    if not images:
        raise CalibrationError("no calibration images given")
    size = (images[0].shape[1], images[0].shape[0])
    obj = board_object_points(board, square_m)
    object_points, image_points, used, rejected = [], [], [], []
    for i, img in enumerate(images):
        if (img.shape[1], img.shape[0]) != size:
            raise ImageSizeError(
                f"calibration image {i} is {img.shape[1]}x{img.shape[0]} px, the first is {size[0]}x{size[1]}",
                hint="all calibration images must come from the same camera mode",
            )
        corners = find_board_corners(img, board)
        if corners is None:
            rejected.append(i)
            continue
        object_points.append(obj)
        image_points.append(corners.astype(np.float32).reshape(-1, 1, 2))
        used.append(i)
    if len(used) < min_views:
        raise CalibrationError(
            f"the {board[0]}x{board[1]} board was found in {len(used)} of {len(images)} images, need {min_views}",
            hint="check --board (inner corners, cols x rows) and take more views of the whole board",
        )
    rms, K, D, _, _ = cv2.calibrateCamera(object_points, image_points, size, None, None)
    return Intrinsics(
        camera_matrix=np.asarray(K, dtype=np.float64),
        dist_coeffs=np.asarray(D, dtype=np.float64).reshape(-1)[:5],
        rms_px=float(rms),
        image_size_px=size,
        used=tuple(used),
        rejected=tuple(rejected),
    )


# -- the floor homography ----------------------------------------------------------------------
def floor_homography(
    uv_px: ArrayLike, floor_xy_m: ArrayLike, camera_matrix: np.ndarray, dist_coeffs: np.ndarray
) -> np.ndarray:
    """H_floor_from_undistorted from >= 4 raw-pixel / floor-metre pairs (pixels undistorted first)."""
    uv = _as_points(uv_px, "uv_px")
    xy = _as_points(floor_xy_m, "floor_xy_m")
    if len(uv) != len(xy):
        raise CalibrationError(f"{len(uv)} pixel points but {len(xy)} floor points", hint="give them in pairs")
    if len(uv) < 4:
        raise CalibrationError(f"the floor homography needs >= 4 point pairs, got {len(uv)}")
    und = undistort_pixels(uv, camera_matrix, dist_coeffs)
    H, _ = cv2.findHomography(und, xy, 0)
    if H is None or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-18:
        raise CalibrationError("the floor points do not determine a homography", hint="use >= 4 points, no 3 collinear")
    return np.asarray(H / H[2, 2], dtype=np.float64)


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

"""Shared by the calibration tests (imported as tests.calibration.boards): OpenCV's sample photographs, OpenCV's tutorial recipe, and
checkerboards rendered through a known camera with OpenCV (perspective warp, lens distortion,
blur, noise)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).parent / "data"
OPENCV_VIEWS = sorted((DATA / "opencv").glob("left*.jpg"))
"""OpenCV's samples/data/left*.jpg (9x6 inner corners, 640x480); see data/opencv/README.md."""


def recipe_rms(images: list[np.ndarray], board: tuple[int, int]) -> tuple[float, np.ndarray, tuple[int, ...]]:
    """OpenCV's calibration tutorial, as written there: findChessboardCorners (no flags),
    cornerSubPix((11, 11), criteria EPS + MAX_ITER 30, 0.001), calibrateCamera.
    Returns (RMS px, K, indices of the views used)."""
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
    objp = np.zeros((board[0] * board[1], 3), np.float32)
    objp[:, :2] = np.mgrid[0:board[0], 0:board[1]].T.reshape(-1, 2)
    objpoints, imgpoints, used = [], [], []
    gray = None
    for i, img in enumerate(images):
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        ret, corners = cv2.findChessboardCorners(gray, board, None)
        if ret:
            objpoints.append(objp)
            imgpoints.append(cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria))
            used.append(i)
    assert gray is not None and objpoints, "the recipe found no board"
    rms, K, _d, _r, _t = cv2.calibrateCamera(objpoints, imgpoints, gray.shape[::-1], None, None)
    return float(rms), K, tuple(used)


def barrel_copy(image: np.ndarray, k1: float = -0.6) -> np.ndarray:
    """``image`` as a lens with much stronger barrel distortion would have shot it (the planted
    bad view: the same board, geometry no single camera model shares with the others)."""
    h, w = image.shape[:2]
    f = float(w)
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]])
    mapx, mapy = _distortion_maps(K, np.array([k1, 0.0, 0.0, 0.0, 0.0]), K, (w, h))
    return cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _distortion_maps(K: np.ndarray, D: np.ndarray, K_src: np.ndarray,
                     size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """For every pixel of a distorted (K, D) image, where it comes from in an ideal (K_src) image."""
    w, h = size
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(pts, K, D, R=None, P=K_src,
                                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-10))
    ideal = ideal.reshape(h, w, 2).astype(np.float32)
    return ideal[..., 0], ideal[..., 1]


@dataclass(frozen=True)
class RenderedCamera:
    """A pinhole camera with strong barrel distortion (the truth the rendered views are shot with)."""

    K: np.ndarray
    D: np.ndarray
    size: tuple[int, int]


STRONG_BARREL = RenderedCamera(
    K=np.array([[520.0, 0.0, 331.0], [0.0, 520.0, 236.0], [0.0, 0.0, 1.0]]),
    D=np.array([-0.38, 0.16, 0.0005, -0.0004, -0.03]),
    size=(640, 480),
)


_MAPS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _camera_maps(camera: RenderedCamera) -> tuple[np.ndarray, np.ndarray]:
    key = id(camera)
    if key not in _MAPS:
        _MAPS[key] = _distortion_maps(camera.K, camera.D, camera.K, camera.size)
    return _MAPS[key]


def render_board_view(camera: RenderedCamera, board: tuple[int, int], pose: int, *, square_m: float = 0.04,
                      blur_sigma: float = 1.2, noise_sigma: float = 4.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A checkerboard view rendered with OpenCV: the board texture warped by the view's
    homography onto the ideal image, then the lens distortion applied by remapping, then
    Gaussian blur and noise. Returns (BGR image, true corner pixels (cols*rows, 2))."""
    rng = np.random.default_rng([seed, pose])
    cols, rows = board
    ppm = 4000.0  # texture pixels per board metre
    tex_w, tex_h = round((cols + 3) * square_m * ppm), round((rows + 3) * square_m * ppm)
    yy, xx = np.mgrid[0:tex_h, 0:tex_w]
    sq = square_m * ppm
    texture = np.where(((xx // sq).astype(int) + (yy // sq).astype(int)) % 2 == 0, 235, 25).astype(np.uint8)
    texture[: round(sq), :] = texture[-round(sq):, :] = 235  # white margin round the squares
    texture[:, : round(sq)] = texture[:, -round(sq):] = 235
    # board frame: inner corner (0, 0) at texture pixel (2 sq, 2 sq); metres
    rx, ry, rz = rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(-30, 30)
    R = cv2.Rodrigues(np.radians([rx, ry, 0.0]))[0] @ cv2.Rodrigues(np.radians([0.0, 0.0, rz]))[0]
    span = np.array([(cols - 1) * square_m, (rows - 1) * square_m])
    z = camera.K[0, 0] * span[0] / (rng.uniform(0.42, 0.6) * camera.size[0])  # board spans ~half the width
    off = rng.uniform(-0.17, 0.17, 2) * np.array(camera.size) * z / camera.K[0, 0]
    centre = np.array([off[0], off[1], z])
    t = centre - R @ np.array([span[0] / 2, span[1] / 2, 0.0])
    obj = np.zeros((cols * rows, 3))
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    truth, _ = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, camera.K, camera.D)
    # texture pixel (centre at +0.5) -> board metres -> ideal image (homography K [r1 r2 t])
    T = np.array([[1 / ppm, 0, 0.5 / ppm - 2 * square_m], [0, 1 / ppm, 0.5 / ppm - 2 * square_m], [0, 0, 1]])
    H = camera.K @ np.column_stack([R[:, 0], R[:, 1], t]) @ T
    ideal = cv2.warpPerspective(texture, H, camera.size, flags=cv2.INTER_AREA, borderValue=120)
    mapx, mapy = _camera_maps(camera)
    img = cv2.remap(ideal, mapx, mapy, cv2.INTER_LINEAR, borderValue=120).astype(np.float64)
    img = cv2.GaussianBlur(img, (0, 0), blur_sigma) + rng.normal(0.0, noise_sigma, img.shape)
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return cv2.cvtColor(out, cv2.COLOR_GRAY2BGR), truth.reshape(-1, 2)

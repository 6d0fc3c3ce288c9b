"""The picture ``sanav calibrate --preview`` writes, to see at a glance that a calibration is right.

One image (BGR, uint8): on top the floor panel, the floor image (the ``--floor-board`` image, or
the first used calibration view) with the floor grid projected back through the calibration
(floor metres -> homography -> distortion -> raw pixels) in green, the floor reference points
where they were given (blue circles) and where the calibration puts them (red crosses), the
floor origin (0, 0) and the first board corner ``--floor-origin`` refers to; below it one tile
per board view with the detected corners and the view's reprojection RMS (red title: left out).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sanav_replay.calibration import BoardView, Calibration, ViewResult
from sanav_replay.errors import BadInputError

PANEL_WIDTH_PX = 960
"""Width of the floor panel (and of the whole preview), px."""

TILES_PER_ROW = 4
"""Board-view tiles per row under the floor panel."""

FLOOR_GRID_STEP_M = 0.1
"""Spacing of the projected floor grid lines, metres."""

GREEN, RED, BLUE, YELLOW, WHITE = (0, 200, 0), (0, 0, 255), (255, 120, 0), (0, 220, 255), (255, 255, 255)


@dataclass(frozen=True)
class FloorOverlay:
    """What the floor panel shows: ``image`` (raw camera frame), ``uv_px`` (N, 2) the reference
    pixels, ``xy_m`` (N, 2) their floor positions, ``title`` a caption, ``origin_corner`` the
    index into ``uv_px`` of the board corner ``--floor-origin`` names (None for floor points)."""

    image: np.ndarray
    uv_px: np.ndarray
    xy_m: np.ndarray
    title: str
    origin_corner: int | None = None


def _label(img: np.ndarray, text: str, colour: tuple[int, int, int], scale: float = 0.6) -> None:
    cv2.rectangle(img, (0, 0), (img.shape[1], int(28 * scale / 0.6)), (0, 0, 0), -1)
    cv2.putText(img, text, (6, int(20 * scale / 0.6)), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _inside(pt: np.ndarray, w: int, h: int) -> bool:
    return bool(np.all(np.isfinite(pt)) and -w < pt[0] < 2 * w and -h < pt[1] < 2 * h)


def _draw_floor_grid(img: np.ndarray, calib: Calibration, xy_m: np.ndarray) -> None:
    """Lines of constant x and y every FLOOR_GRID_STEP_M over the visible floor, as the
    calibration maps them into the raw image (curved where the lens distorts)."""
    h, w = img.shape[:2]
    corners = calib.floor_from_pixel(np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float))
    span = np.vstack([corners, xy_m])
    lo = np.floor(span.min(axis=0) / FLOOR_GRID_STEP_M) * FLOOR_GRID_STEP_M
    hi = np.ceil(span.max(axis=0) / FLOOR_GRID_STEP_M) * FLOOR_GRID_STEP_M
    if np.any((hi - lo) / FLOOR_GRID_STEP_M > 400):  # a wild homography; draw what the points span
        lo = np.floor(xy_m.min(axis=0) / FLOOR_GRID_STEP_M) * FLOOR_GRID_STEP_M
        hi = np.ceil(xy_m.max(axis=0) / FLOOR_GRID_STEP_M) * FLOOR_GRID_STEP_M
    samples = np.linspace(0.0, 1.0, 60)
    for axis in (0, 1):
        for value in np.arange(lo[axis], hi[axis] + 1e-9, FLOOR_GRID_STEP_M):
            other = lo[1 - axis] + samples * (hi[1 - axis] - lo[1 - axis])
            line = np.empty((len(samples), 2))
            line[:, axis], line[:, 1 - axis] = value, other
            px = calib.pixel_from_floor(line)
            ok = [p for p in px if _inside(p, w, h)]
            if len(ok) >= 2:
                thick = 2 if abs(value) < 1e-9 else 1
                cv2.polylines(img, [np.round(np.array(ok) * 4).astype(np.int32)], False, GREEN, thick,
                              cv2.LINE_AA, shift=2)
    origin = calib.pixel_from_floor(np.zeros((1, 2)))[0]
    if _inside(origin, w, h):
        o = tuple(int(v) for v in np.round(origin))
        cv2.drawMarker(img, o, YELLOW, cv2.MARKER_CROSS, 24, 2)
        cv2.putText(img, "floor (0,0)", (o[0] + 8, o[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, YELLOW, 1, cv2.LINE_AA)


def floor_panel(overlay: FloorOverlay, calib: Calibration) -> np.ndarray:
    """The floor image with the projected grid, the reference points and the origin corner."""
    img = overlay.image.copy() if overlay.image.ndim == 3 else cv2.cvtColor(overlay.image, cv2.COLOR_GRAY2BGR)
    _draw_floor_grid(img, calib, overlay.xy_m)
    back = calib.pixel_from_floor(overlay.xy_m)
    h, w = img.shape[:2]
    for given, mapped in zip(overlay.uv_px, back, strict=True):
        cv2.circle(img, tuple(int(v) for v in np.round(given)), 6, BLUE, 2, cv2.LINE_AA)
        if _inside(mapped, w, h):
            cv2.drawMarker(img, tuple(int(v) for v in np.round(mapped)), RED, cv2.MARKER_TILTED_CROSS, 10, 1)
    if overlay.origin_corner is not None:
        c = tuple(int(v) for v in np.round(overlay.uv_px[overlay.origin_corner]))
        cv2.circle(img, c, 12, YELLOW, 2, cv2.LINE_AA)
        cv2.putText(img, "first corner (--floor-origin)", (c[0] + 14, c[1] + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    YELLOW, 1, cv2.LINE_AA)
    scale = PANEL_WIDTH_PX / w
    out = cv2.resize(img, (PANEL_WIDTH_PX, round(h * scale)), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    _label(out, overlay.title, WHITE)
    return out


def view_tile(image: np.ndarray, board: tuple[int, int], view: ViewResult, corners: BoardView) -> np.ndarray:
    """One board view with its detected corners (OpenCV's coloured rows) and its RMS."""
    img = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    cv2.drawChessboardCorners(img, board, corners.corners_px.astype(np.float32).reshape(-1, 1, 2), True)
    width = PANEL_WIDTH_PX // TILES_PER_ROW
    tile = cv2.resize(img, (width, round(img.shape[0] * width / img.shape[1])), interpolation=cv2.INTER_AREA)
    status = "" if view.used else " LEFT OUT"
    _label(tile, f"{Path(view.name).name}: {view.rms_px:.2f} px{status}", WHITE if view.used else RED, 0.4)
    return tile


def render_preview(calib: Calibration, overlay: FloorOverlay, board: tuple[int, int],
                   views: Sequence[tuple[np.ndarray, ViewResult, BoardView]]) -> np.ndarray:
    """The whole preview: floor panel on top, the view tiles in rows of TILES_PER_ROW below."""
    rows = [floor_panel(overlay, calib)]
    tiles = [view_tile(img, board, v, c) for img, v, c in views]
    for start in range(0, len(tiles), TILES_PER_ROW):
        chunk = tiles[start:start + TILES_PER_ROW]
        height = max(t.shape[0] for t in chunk)
        row = np.zeros((height, PANEL_WIDTH_PX, 3), np.uint8)
        for k, t in enumerate(chunk):
            x = k * (PANEL_WIDTH_PX // TILES_PER_ROW)
            row[: t.shape[0], x: x + t.shape[1]] = t
        rows.append(row)
    return np.vstack(rows)


def write_preview(path: Path, image: np.ndarray) -> None:
    """Write the preview (format from the suffix: .png, .jpg); one clear error if it cannot be."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        ok = cv2.imwrite(str(path), image)
    except (OSError, cv2.error) as exc:
        raise BadInputError(f"cannot write the preview {path} ({exc})", hint="give a .png or .jpg path") from None
    if not ok:
        raise BadInputError(f"cannot write the preview {path}", hint="give a writable .png or .jpg path")

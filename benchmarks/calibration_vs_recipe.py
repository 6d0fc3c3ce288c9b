"""Reprojection RMS of ``sanav calibrate``'s intrinsics against OpenCV's tutorial recipe
(findChessboardCorners + cornerSubPix((11, 11)) + calibrateCamera), on the same images in the
same run.

    python -m benchmarks.calibration_vs_recipe [DIR[:COLSxROWS] ...]

Sets: OpenCV's sample photographs (tests/calibration/data/opencv), the same with a planted
barrel-distorted copy of left01 (ours leaves it out, the recipe cannot), boards rendered through
a strongly distorting lens (tests/calibration/boards.py; 7x5 sharp-ish, 4x3 large blurred
squares), and any extra folders of *.jpg / *.png given (board found by --board auto unless
given). Prints views used and RMS (px) for both, the ratio ours / recipe, and ours on just the
views the recipe found a board in (the sector-based detector finds harder ones, which raise the
RMS of all views while adding coverage).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

from sanav_replay.calibration import calibrate_intrinsics, detect_board_size
from tests.calibration.boards import (
    OPENCV_VIEWS,
    STRONG_BARREL,
    barrel_copy,
    recipe_rms,
    render_board_view,
)


def _sets(extra: list[str]) -> list[tuple[str, list[np.ndarray], tuple[int, int] | None]]:
    photos = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in OPENCV_VIEWS]
    sets: list[tuple[str, list[np.ndarray], tuple[int, int] | None]] = [
        ("opencv samples (10 photos, 640x480)", photos, (9, 6)),
        ("opencv samples + planted barrel copy", [*photos, barrel_copy(photos[0])], (9, 6)),
        ("rendered 7x5, strong barrel, blur 1.2, noise 4", [render_board_view(STRONG_BARREL, (7, 5), p)[0]
                                                            for p in range(12)], (7, 5)),
        ("rendered 4x3 large squares, blur 2, noise 6",
         [render_board_view(STRONG_BARREL, (4, 3), p, square_m=0.08, blur_sigma=2.0, noise_sigma=6.0)[0]
          for p in range(12)], (4, 3)),
    ]
    for arg in extra:
        folder, _, size = arg.partition(":")
        files = sorted([*Path(folder).glob("*.jpg"), *Path(folder).glob("*.png")])
        board = tuple(int(v) for v in size.split("x")) if size else None
        sets.append((f"{folder} ({len(files)} images)", [cv2.imread(str(f)) for f in files], board))  # type: ignore[arg-type]
    return sets


def main(argv: list[str]) -> None:
    print(f"{'set':52s} {'recipe views':>12s} {'recipe RMS':>10s} {'ours views':>10s} {'ours RMS':>8s} "
          f"{'ratio':>6s} {'ours s':>6s} {'ours on the recipe views':>24s}")
    for name, images, board in _sets(argv):
        size = board or detect_board_size(images)
        assert size is not None, name
        rms, _K, idx = recipe_rms(images, size)
        n = len(idx)
        t = time.perf_counter()
        ours = calibrate_intrinsics(images, size, 0.025)
        dt = time.perf_counter() - t
        note = f" (left out {len(ours.dropped)})" if ours.dropped else ""
        same = ours if ours.used == idx else calibrate_intrinsics([images[i] for i in idx], size, 0.025)
        print(f"{name:52s} {n:12d} {rms:10.3f} {len(ours.used):10d} {ours.rms_px:8.3f} {ours.rms_px / rms:6.2f} "
              f"{dt:6.1f} {same.rms_px:24.3f}{note}  board {size[0]}x{size[1]}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

"""``sanav calibrate``: camera intrinsics from checkerboard images plus the floor homography."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from sanav_replay.commands.argtypes import positive_float, positive_int
from sanav_replay.errors import BadInputError, CalibrationError, UsageError

if TYPE_CHECKING:  # cv2, numpy and the calibration are imported when the command runs (fast --help)
    import numpy as np

HELP = "calibrate the overhead camera from checkerboard images and floor reference points"

EXAMPLES = """\
sanav calibrate boards/*.png --board 9x6 --square 0.025 --floor-points floor.json --out calib.json
sanav calibrate boards/*.png --floor-board floor.png --floor-origin 0.5,0.5,0 --out calib.json
"""

EPILOG = """\
The floor homography (undistorted pixels -> floor metres) needs one of:
  --floor-points FILE   JSON with >= 4 raw-pixel / floor-metre pairs, e.g.
                        {"points": [{"pixel": [u, v], "floor_m": [x, y]}, ...]}
                        (or a plain list [[[u, v], [x, y]], ...]); pixels as seen in the
                        raw camera image, floor in the map frame (origin lower-left, metres).
  --floor-board IMAGE   an image of a checkerboard (same --board) lying flat on the floor,
                        with --floor-origin X,Y[,DEG]: the floor position of the first
                        detected inner corner and the direction (deg CCW from +x) of the
                        board's first row; --floor-square gives its square size.
Images in which the board is not found are listed and skipped; fewer than --min-views
usable images is an error (exit 3).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="checkerboard views")
    parser.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    parser.add_argument("--square", type=positive_float, default=0.025, help="square side in metres (default 0.025)")
    parser.add_argument("--out", type=Path, required=True, help="calibration JSON to write")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    parser.add_argument("--floor-points", type=Path, metavar="FILE", help="JSON of pixel / floor pairs")
    parser.add_argument("--floor-board", type=Path, metavar="IMAGE", help="image of a board lying on the floor")
    parser.add_argument("--floor-origin", metavar="X,Y[,DEG]", help="floor pose of the floor board's first corner")
    parser.add_argument("--floor-square", type=float, help="floor board square side, metres (default --square)")
    parser.add_argument("--min-views", type=positive_int, default=3, help="fewest usable board views (default 3)")


def _parse_board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--board {text!r} is not COLSxROWS", hint="e.g. --board 9x6 (inner corners)") from None
    if cols < 2 or rows < 2:
        raise UsageError(f"--board {text!r} needs at least 2x2 inner corners")
    return cols, rows


def _read_image(path: Path) -> np.ndarray | None:
    import cv2

    if not path.is_file():
        return None
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


def load_floor_points(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(pixels (N, 2), floor metres (N, 2)) from a floor-points JSON file."""
    import numpy as np

    try:
        data = json.loads(path.read_text())
        rows = data["points"] if isinstance(data, dict) else data
        pixels, floor = [], []
        for row in rows:
            if isinstance(row, dict):
                pixels.append([float(v) for v in row["pixel"]])
                floor.append([float(v) for v in row["floor_m"]])
            else:
                pixels.append([float(v) for v in row[0]])
                floor.append([float(v) for v in row[1]])
        uv, xy = np.array(pixels), np.array(floor)
        if uv.ndim != 2 or uv.shape[1] != 2 or xy.shape != uv.shape:
            raise ValueError("each pair needs a 2-value pixel and a 2-value floor point")
    except OSError as exc:
        raise BadInputError(f"cannot read floor points {path} ({exc.strerror})") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, IndexError) as exc:
        raise BadInputError(
            f"floor points {path} are invalid ({type(exc).__name__}: {exc})",
            hint='expected {"points": [{"pixel": [u, v], "floor_m": [x, y]}, ...]}',
        ) from None
    return uv, xy


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from sanav_replay.calibration import (
        Calibration,
        board_floor_points,
        calibrate_intrinsics,
        find_board_corners,
        floor_homography,
    )
    from sanav_replay.log.output import refuse_existing

    refuse_existing(args.out, force=args.force)  # before the work, not after it
    board = _parse_board(args.board)
    if args.square <= 0:
        raise UsageError(f"--square must be positive, got {args.square}")
    if (args.floor_points is None) == (args.floor_board is None):
        raise UsageError(
            "give exactly one of --floor-points FILE or --floor-board IMAGE",
            hint="see `sanav calibrate --help` for the floor reference formats",
        )
    images, names, unreadable = [], [], []
    for path in args.images:
        img = _read_image(path)
        if img is None:
            unreadable.append(str(path))
        else:
            images.append(img)
            names.append(str(path))
    for name in unreadable:
        print(f"skipped {name}: not a readable image")
    if not images:
        raise CalibrationError("none of the calibration images could be read")
    intr = calibrate_intrinsics(images, board, args.square, min_views=args.min_views)
    for i in intr.rejected:
        print(f"skipped {names[i]}: {board[0]}x{board[1]} board not found")

    if args.floor_points is not None:
        uv, xy = load_floor_points(args.floor_points)
        source = f"{len(uv)} floor points from {args.floor_points}"
    else:
        if args.floor_origin is None:
            raise UsageError("--floor-board needs --floor-origin X,Y[,DEG]")
        try:
            parts = [float(v) for v in args.floor_origin.split(",")]
            if len(parts) not in (2, 3):
                raise ValueError
        except ValueError:
            raise UsageError(f"--floor-origin {args.floor_origin!r} is not X,Y[,DEG]") from None
        img = _read_image(args.floor_board)
        if img is None:
            raise BadInputError(f"cannot read the floor board image {args.floor_board}")
        corners = find_board_corners(img, board)
        if corners is None:
            raise CalibrationError(
                f"the {board[0]}x{board[1]} board was not found in {args.floor_board}",
                hint="use larger squares on the floor (>= ~15 px each in the image)",
            )
        uv = corners
        angle = math.radians(parts[2]) if len(parts) == 3 else 0.0
        xy = board_floor_points(board, args.floor_square or args.square, (parts[0], parts[1]), angle)
        source = f"floor board {args.floor_board}"
    H = floor_homography(uv, xy, intr.camera_matrix, intr.dist_coeffs)
    calib = Calibration(intr.camera_matrix, intr.dist_coeffs, H, intr.image_size_px, intr.rms_px)
    residual_m = np.linalg.norm(calib.floor_from_pixel(uv) - xy, axis=1)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(calib.to_json())
    except OSError as exc:
        raise BadInputError(f"cannot write {args.out} ({exc.strerror})") from None
    K = intr.camera_matrix
    print(
        f"calibrated from {len(intr.used)} of {len(args.images)} images: fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} px, "
        f"centre ({K[0, 2]:.1f}, {K[1, 2]:.1f}), reprojection RMS {intr.rms_px:.3f} px"
    )
    print(f"floor homography from {source}: max residual {1000 * residual_m.max():.1f} mm")
    print(f"wrote {args.out}")
    return 0

"""``sanav calibrate``: camera intrinsics from checkerboard images plus the floor homography."""

from __future__ import annotations

import argparse
import glob
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from sanav_replay.errors import BadInputError, CalibrationError, ImageSizeError, UsageError

if TYPE_CHECKING:  # cv2, numpy and the calibration are imported when the command runs (fast --help)
    import numpy as np

    from sanav_replay.calibration import FloorFit, Intrinsics

HELP = "calibrate the overhead camera from checkerboard images and floor reference points"

EXAMPLES = """\
sanav calibrate boards/*.png --board auto --square 0.025 --floor-points floor.json --out calib.json
sanav calibrate boards/*.png --floor-board floor.png --floor-origin 0.5,0.5,0 --out calib.json --preview check.png
"""

USAGE = ("sanav calibrate IMAGE... --out FILE (--floor-points FILE | --floor-board IMAGE --floor-origin X,Y[,DEG]) "
         "[options]")

EPILOG = """\
The floor homography (undistorted pixels -> floor metres) needs one of:
  --floor-points FILE   JSON with >= 4 raw-pixel / floor-metre pairs, e.g.
                        {"points": [{"pixel": [u, v], "floor_m": [x, y]}, ...]}
                        (or a plain list [[[u, v], [x, y]], ...]); pixels as seen in the
                        raw camera image, floor in the map frame (origin lower-left, metres).
  --floor-board IMAGE   an image of a checkerboard (same --board) lying flat on the floor,
                        with --floor-origin X,Y[,DEG]: the floor position of the first
                        detected inner corner (circled in --preview) and the direction (deg
                        CCW from +x) of the board's first row; --floor-square gives its square size.
Floor points are refused (exit 3, naming the point) when fewer than 4, outside the image,
3 of 4 collinear (or all but one on a line), or further than --max-floor-residual-mm from
the fitted homography. A view whose reprojection error stands far from the others is named
and left out (--keep-all-views keeps it). Images in which the board is not found are listed
on stderr and skipped; fewer than --min-views usable images is an error (exit 3).
Guide: docs/calibration.md.
"""


def _option(name: str, convert: Any, ok: Any, need: str) -> Any:
    """An argparse type whose bad value is one usage line naming the option."""
    def parse(text: str) -> Any:
        try:
            value = convert(text)
        except ValueError:
            raise UsageError(f"{name} {text!r} is not {need}", hint="see `sanav calibrate --help`") from None
        if not (math.isfinite(value) and ok(value)):
            raise UsageError(f"{name} {text} is not {need}", hint="see `sanav calibrate --help`")
        return value
    return parse


def _positive(name: str) -> Any:
    return _option(name, float, lambda v: v > 0, "a positive number")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EPILOG
    parser.usage = USAGE
    parser.formatter_class = argparse.RawDescriptionHelpFormatter

    def one_line_error(message: str) -> NoReturn:
        raise UsageError(message, hint="see `sanav calibrate --help`")

    setattr(parser, "error", one_line_error)  # noqa: B010  -- usage mistakes as one stderr line
    parser.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="checkerboard views (files or globs)")
    parser.add_argument("--board", default="9x6",
                        help="inner corners COLSxROWS, or auto to try the common sizes (default 9x6)")
    parser.add_argument("--square", type=_positive("--square"), default=0.025,
                        help="square side in metres (default 0.025)")
    parser.add_argument("--out", type=Path, required=True, help="calibration JSON to write")
    parser.add_argument("--force", action="store_true", help="replace --out (and --preview) if it exists")
    parser.add_argument("--floor-points", type=Path, metavar="FILE", help="JSON of pixel / floor pairs")
    parser.add_argument("--floor-board", type=Path, metavar="IMAGE", help="image of a board lying on the floor")
    parser.add_argument("--floor-origin", metavar="X,Y[,DEG]", help="floor pose of the floor board's first corner")
    parser.add_argument("--floor-square", type=_positive("--floor-square"), metavar="M",
                        help="floor board square side, metres (default --square)")
    parser.add_argument("--max-floor-residual-mm", type=_positive("--max-floor-residual-mm"), default=None,
                        metavar="MM", help="largest floor point residual accepted (default 20)")
    parser.add_argument("--min-views", type=_option("--min-views", int, lambda v: v >= 1, "a whole number >= 1"),
                        default=3, help="fewest usable board views (default 3)")
    parser.add_argument("--keep-all-views", action="store_true",
                        help="keep views whose error stands far from the rest (default: leave them out)")
    parser.add_argument("--preview", type=Path, metavar="FILE",
                        help="write a .png/.jpg with the detected corners, per-view errors and the floor grid")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _parse_board(text: str) -> tuple[int, int] | None:
    """(cols, rows), or None for ``auto``."""
    if text.strip().lower() == "auto":
        return None
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--board {text!r} is not COLSxROWS", hint="e.g. --board 9x6 (inner corners) or --board auto") from None
    if cols < 2 or rows < 2:
        raise UsageError(f"--board {text!r} needs at least 2x2 inner corners")
    return cols, rows


def _parse_origin(text: str) -> tuple[float, float, float]:
    try:
        parts = [float(v) for v in text.split(",")]
        if len(parts) not in (2, 3) or not all(math.isfinite(v) for v in parts):
            raise ValueError
    except ValueError:
        raise UsageError(f"--floor-origin {text!r} is not X,Y[,DEG]", hint="e.g. --floor-origin 0.5,0.5,0") from None
    return parts[0], parts[1], parts[2] if len(parts) == 3 else 0.0


@dataclass(frozen=True)
class Inputs:
    """The readable calibration images (in command-line order, globs expanded) and why others were skipped."""

    names: tuple[str, ...]
    images: tuple[np.ndarray, ...]
    skipped: tuple[tuple[str, str], ...]
    """(file or pattern, reason) for every argument that gave no image."""


_GLOB_CHARS = frozenset("*?[")


def why_not_an_image(path: Path) -> str | None:
    """Why ``path`` cannot be a calibration image (None when it might be): missing, a directory."""
    if path.is_dir():
        return "is a directory (give the images in it, e.g. DIR/*.png)"
    if not path.exists():
        return "no such file"
    return None


def read_image(path: Path, what: str = "image") -> np.ndarray:
    """A BGR image, or BadInputError naming the file and the cause."""
    import cv2

    reason = why_not_an_image(path)
    if reason is None:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is not None:
            return img
        reason = "is not an image OpenCV can read (PNG, JPEG, BMP, TIFF)"
    raise BadInputError(f"{what} {path} {reason}")


def read_inputs(paths: list[Path]) -> Inputs:
    """Expand globs the shell left alone (quoted, or matching nothing) and read every image."""
    import cv2

    names: list[str] = []
    images: list[np.ndarray] = []
    skipped: list[tuple[str, str]] = []
    for path in paths:
        text = str(path)
        if not path.exists() and _GLOB_CHARS & set(text):
            matches = sorted(glob.glob(text))
            if not matches:
                skipped.append((text, "the pattern matched no files"))
                continue
            candidates = [Path(m) for m in matches]
        else:
            candidates = [path]
        for p in candidates:
            reason = why_not_an_image(p)
            img = cv2.imread(str(p), cv2.IMREAD_COLOR) if reason is None else None
            if img is None:
                skipped.append((str(p), reason or "not an image OpenCV can read (PNG, JPEG, BMP, TIFF)"))
            else:
                names.append(str(p))
                images.append(img)
    return Inputs(tuple(names), tuple(images), tuple(skipped))


def load_floor_points(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(pixels (N, 2), floor metres (N, 2)) from a floor-points JSON file."""
    import numpy as np

    reason = why_not_an_image(path)
    if reason is not None:
        raise BadInputError(f"floor points {path} {reason.split(' (')[0]}")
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
    except UnicodeDecodeError:
        raise BadInputError(f"floor points {path} are not a text (JSON) file") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, IndexError) as exc:
        raise BadInputError(
            f"floor points {path} are invalid ({type(exc).__name__}: {exc})",
            hint='expected {"points": [{"pixel": [u, v], "floor_m": [x, y]}, ...]}',
        ) from None
    return uv, xy


def _check_options(args: argparse.Namespace) -> None:
    """Usage mistakes, before any work."""
    if (args.floor_points is None) == (args.floor_board is None):
        raise UsageError("give exactly one of --floor-points FILE or --floor-board IMAGE",
                         hint="see `sanav calibrate --help` for the floor reference formats")
    if args.floor_points is not None:
        for flag, value in (("--floor-origin", args.floor_origin), ("--floor-square", args.floor_square)):
            if value is not None:
                raise UsageError(f"{flag} is for --floor-board, not --floor-points",
                                 hint="the floor points file gives the floor positions itself")
    elif args.floor_origin is None:
        raise UsageError("--floor-board needs --floor-origin X,Y[,DEG]",
                         hint="the floor position of the board's first corner (circled in --preview)")
    if args.preview is not None and args.preview.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise UsageError(f"--preview {args.preview} must end in .png or .jpg")


def _say(line: str) -> None:
    print(line, file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from sanav_replay.calibration import (
        MAX_FLOOR_RESIDUAL_M,
        Calibration,
        board_floor_points,
        calibrate_intrinsics,
        detect_board,
        detect_board_size,
        fit_floor,
    )
    from sanav_replay.log.output import refuse_existing

    board_arg = _parse_board(args.board)
    _check_options(args)
    origin = _parse_origin(args.floor_origin) if args.floor_origin is not None else None
    refuse_existing(args.out, force=args.force)  # before the work, not after it
    if args.preview is not None:
        refuse_existing(args.preview, force=args.force)
    inputs = read_inputs(list(args.images))
    for name, reason in inputs.skipped:
        _say(f"skipped {name}: {reason}")
    if not inputs.images:
        raise CalibrationError(f"none of the {len(args.images)} calibration inputs is a readable image",
                               hint="give PNG or JPEG files of the checkerboard")
    if board_arg is None:
        found = detect_board_size(inputs.images)
        if found is None:
            raise CalibrationError("--board auto found no checkerboard of the common sizes in the first images",
                                   hint="give --board COLSxROWS (inner corners: squares minus one each way)")
        board = found
        _say(f"board: {board[0]}x{board[1]} inner corners (found by --board auto)")
    else:
        board = board_arg
    intr = calibrate_intrinsics(inputs.images, board, args.square, min_views=args.min_views,
                                names=inputs.names, keep_all_views=args.keep_all_views)
    w, h = intr.image_size_px
    for i in intr.odd_size:
        img = inputs.images[i]
        _say(f"skipped {inputs.names[i]}: {img.shape[1]}x{img.shape[0]} px, most images are {w}x{h}")
    for i in intr.rejected:
        _say(f"skipped {inputs.names[i]}: {board[0]}x{board[1]} board not found")
    median = float(np.median([v.rms_px for v in intr.views if v.used]))
    for v in intr.views:
        if not v.used:
            _say(f"left out {v.name}: reprojection RMS {v.rms_px:.2f} px against a median of {median:.2f} px "
                 "for the others (--keep-all-views keeps it)")

    max_residual_m = (args.max_floor_residual_mm / 1000.0 if args.max_floor_residual_mm is not None
                      else MAX_FLOOR_RESIDUAL_M)
    floor_image: np.ndarray
    origin_corner: int | None = None
    if args.floor_points is not None:
        uv, xy = load_floor_points(args.floor_points)
        labels = [f"floor point {k + 1} of {args.floor_points}" for k in range(len(uv))]
        source = f"{len(uv)} floor points from {args.floor_points}"
        floor_image = inputs.images[intr.used[0]]
        floor_title = f"floor points over {Path(inputs.names[intr.used[0]]).name}"
    else:
        assert origin is not None
        floor_image = read_image(args.floor_board, "floor board image")
        if (floor_image.shape[1], floor_image.shape[0]) != intr.image_size_px:
            raise ImageSizeError(
                f"floor board image {args.floor_board} is {floor_image.shape[1]}x{floor_image.shape[0]} px, "
                f"the calibration images are {w}x{h}", hint="shoot it with the same camera mode")
        view = detect_board(floor_image, board, window=intr.window)
        if view is None:
            raise CalibrationError(
                f"the {board[0]}x{board[1]} board was not found in {args.floor_board}",
                hint="use larger squares on the floor (>= ~15 px each in the image)",
            )
        uv = view.corners_px
        xy = board_floor_points(board, args.floor_square or args.square, (origin[0], origin[1]),
                                math.radians(origin[2]))
        labels = [f"corner {k + 1} of the floor board" for k in range(len(uv))]
        source = f"floor board {args.floor_board} ({view.detector} detector)"
        origin_corner = 0
        floor_title = f"floor board {Path(args.floor_board).name}"
    fit = fit_floor(uv, xy, intr.camera_matrix, intr.dist_coeffs, image_size_px=intr.image_size_px,
                    max_residual_m=max_residual_m, names=labels)
    calib = Calibration(intr.camera_matrix, intr.dist_coeffs, fit.H, intr.image_size_px, intr.rms_px)
    warnings = list(intr.warnings)
    if fit.mirrored:
        warnings.append("the floor comes out mirror-imaged (seen from above, +y should be 90 deg counter-clockwise "
                        "of +x): "
                        "check for swapped x and y in the floor coordinates")
    for line in warnings:
        _say(f"warning: {line}")
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(calib.to_json())
    except OSError as exc:
        raise BadInputError(f"cannot write {args.out} ({exc.strerror})") from None
    if args.preview is not None:
        from sanav_replay.calibration_preview import FloorOverlay, render_preview, write_preview

        tiles = [(inputs.images[v.index], v, c) for v, c in zip(intr.views, intr.corners, strict=True)]
        overlay = FloorOverlay(floor_image, uv, xy, floor_title, origin_corner)
        write_preview(args.preview, render_preview(calib, overlay, board, tiles))
    result = result_dict(intr, fit, calib, board, inputs, warnings, args)
    if args.json:
        from sanav_replay.json_output import print_json

        print_json(result)
    else:
        _print_text(intr, fit, board, source, args, len(inputs.images))
    return 0


def result_dict(intr: Intrinsics, fit: FloorFit, calib: Any, board: tuple[int, int], inputs: Inputs,
                warnings: list[str], args: argparse.Namespace) -> dict[str, Any]:
    """The calibration run as JSON-ready data (schema sanav_replay/schemas/calibrate.json)."""
    import numpy as np

    K = intr.camera_matrix
    return {
        "out": str(args.out),
        "preview": None if args.preview is None else str(args.preview),
        "board": list(board),
        "image_size_px": list(intr.image_size_px),
        "images_read": len(inputs.images),
        "views_used": len(intr.used),
        "rms_px": round(intr.rms_px, 4),
        "fx_px": float(K[0, 0]), "fy_px": float(K[1, 1]), "cx_px": float(K[0, 2]), "cy_px": float(K[1, 2]),
        "std_px": {"fx": intr.std_camera_px[0], "fy": intr.std_camera_px[1],
                   "cx": intr.std_camera_px[2], "cy": intr.std_camera_px[3]},
        "dist_coeffs": [float(v) for v in intr.dist_coeffs],
        "views": [{"file": v.name, "used": v.used, "rms_px": round(v.rms_px, 4), "detector": v.detector,
                   "square_px": round(v.square_px, 2), "subpix_window_px": 2 * v.half_window_px + 1,
                   "tilt_deg": round(v.tilt_deg, 2)} for v in intr.views],
        "skipped": [{"file": name, "reason": reason} for name, reason in inputs.skipped]
        + [{"file": inputs.names[i], "reason": f"{board[0]}x{board[1]} board not found"} for i in intr.rejected]
        + [{"file": inputs.names[i], "reason": "image size differs from the others"} for i in intr.odd_size],
        "floor": {"points": len(fit.residual_m),
                  "max_residual_mm": round(1000 * float(fit.residual_m.max()), 3),
                  "rms_residual_mm": round(1000 * float(np.sqrt(np.mean(fit.residual_m ** 2))), 3),
                  "condition": fit.condition, "mirrored": fit.mirrored},
        "warnings": warnings,
    }


def _print_text(intr: Intrinsics, fit: FloorFit, board: tuple[int, int], source: str, args: argparse.Namespace,
                read: int) -> None:
    import numpy as np

    from sanav_replay.text_table import format_table

    rows = [[Path(v.name).name, "used" if v.used else "LEFT OUT", f"{v.rms_px:.3f}", v.detector,
             f"{v.square_px:.0f}", f"{2 * v.half_window_px + 1}", f"{v.tilt_deg:.0f}"] for v in intr.views]
    print(format_table(["view", "status", "RMS px", "detector", "square px", "window px", "tilt deg"], rows,
                       right_align_from=2))
    K = intr.camera_matrix
    sfx, sfy, scx, scy = intr.std_camera_px
    print(
        f"calibrated from {len(intr.used)} of {read} images ({board[0]}x{board[1]} board): "
        f"fx {K[0, 0]:.1f} +-{sfx:.1f} fy {K[1, 1]:.1f} +-{sfy:.1f} px, "
        f"centre ({K[0, 2]:.1f} +-{scx:.1f}, {K[1, 2]:.1f} +-{scy:.1f}), reprojection RMS {intr.rms_px:.3f} px"
    )
    print(f"floor homography from {source}: max residual {1000 * fit.residual_m.max():.1f} mm, "
          f"RMS {1000 * float(np.sqrt(np.mean(fit.residual_m ** 2))):.1f} mm, condition {fit.condition:.0f}")
    print(f"wrote {args.out}" + (f" and {args.preview}" if args.preview is not None else ""))

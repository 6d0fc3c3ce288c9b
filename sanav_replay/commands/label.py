"""`sanav label`: follow the robot through a log from one box and write detector training data."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

HELP = "follow the robot from one box through a log and write positive/negative crops for train-detector"

EXAMPLES = """\
sanav label run.mcap --box 412,230,48,48 --out labels/
sanav label run.mcap --frame 120 --box 400,215,52,50 --tracker kcf --max-frames 300 --out labels2/
"""


def _box(text: str) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(round(float(v))) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,W,H (pixels)") from None
    return x, y, w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from sanav_replay.tracking.label_names import TRACKERS

    parser.add_argument("log", help="a sanav log (e.g. from sanav import)")
    parser.add_argument("--box", required=True, type=_box, metavar="X,Y,W,H",
                        help="box around the robot's top marker on --frame, raw pixels")
    parser.add_argument("--frame", type=int, default=0, metavar="N", help="frame index the box is on (default 0)")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="folder for positives/, negatives/, preview.png and label.json")
    parser.add_argument("--force", action="store_true", help="write into --out even if it holds a label set")
    parser.add_argument("--tracker", choices=TRACKERS, default="csrt", help="OpenCV contrib tracker (default csrt)")
    parser.add_argument("--augment", type=int, default=4, help="jittered crops per frame (default 4)")
    parser.add_argument("--max-frames", type=int, default=None, metavar="N", help="label at most N frames")
    parser.add_argument("--fb-tolerance", type=float, default=0.2,
                        help="stop where the forward-backward error exceeds this x marker size (default 0.2)")


def log_frames(path: str | Path, start: int) -> tuple[object, Iterator[tuple[int, np.ndarray]]]:
    """The log's calibration and its gray frames (index, image) from frame ``start``, streamed."""
    from sanav_replay.calibration import Calibration
    from sanav_replay.errors import MissingTopicError
    from sanav_replay.log import topics as t
    from sanav_replay.log.reader import LogReader
    from sanav_replay.vision.jpeg import gray_from_jpeg

    with LogReader(path) as reader:
        data = reader.calibration_bytes()
    if data is None:
        raise MissingTopicError(f"{path} has no calibration attachment", hint="import it with --calib")
    calibration = Calibration.from_json(data.decode())

    def frames() -> Iterator[tuple[int, np.ndarray]]:
        with LogReader(path) as reader:
            for i, item in enumerate(reader.messages(topics=[t.CAMERA_IMAGE])):
                if i >= start:
                    yield i, gray_from_jpeg(item.msg.data)

    return calibration, frames()


def run(args: argparse.Namespace) -> int:
    from sanav_replay.calibration import Calibration
    from sanav_replay.errors import UsageError
    from sanav_replay.tracking.labeling import LABEL_FILE, LabelParams, label_frames

    if (args.out / LABEL_FILE).exists() and not args.force:
        raise UsageError(f"{args.out} already holds a label set", hint="give another --out or add --force")
    if args.frame < 0:
        raise UsageError(f"--frame {args.frame} must be >= 0")
    calibration, frames = log_frames(args.log, args.frame)
    assert isinstance(calibration, Calibration)
    params = LabelParams(tracker=args.tracker, augment=args.augment, max_frames=args.max_frames,
                         fb_tolerance=args.fb_tolerance)
    result = label_frames(frames, args.box, calibration, args.out, params, source=str(args.log))
    print(f"labelled frames {result.first_frame}..{result.last_frame} ({result.frames_labelled}), "
          f"stopped: {result.stopped}; {result.positives} positives, {result.negatives} negative images, "
          f"{result.negative_crops} negative crops "
          f"in {result.out_dir} (look at {result.out_dir / 'preview.png'})")
    return 0

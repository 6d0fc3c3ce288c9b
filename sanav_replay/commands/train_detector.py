"""``sanav train-detector``: train the robot's Viola-Jones cascade and write OpenCV cascade XML."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

from sanav_replay.errors import BadInputError, UsageError

if TYPE_CHECKING:
    from sanav_replay.tracking.boost import Cascade
    from sanav_replay.tracking.detector import DetectionQuality
    from sanav_replay.tracking.training_data import HeldOutFrames

OWN_ROBOT_FEATURES = 2000
"""Features per stage for own-robot training (``--only``): a third of the shipped recipe's 6000,
so a stage's feature matrix, its sort and the stump search cost a third (docs/own-robot-training.md)."""

CENTRE_SLACK, CENTRE_SLACK_PX = 1.1, 0.25
"""A new cascade is at least as good as the shipped one when it detects the robot on at least
as many held-out frames, with no more false detections, and its centres are off by at most
1.1 x the shipped one's mean error + 0.25 px (what the tracker starts from)."""

HELP = "train the robot's Haar cascade (Viola-Jones) from simulator renders and/or image folders (--only: folders only)"

EXAMPLES = """\
sanav train-detector --out robot_cascade.xml
sanav train-detector --out my_cascade.xml --positives crops/ --negatives empty_floor/
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="cascade XML to write (e.g. robot_cascade.xml)")
    parser.add_argument("--force", action="store_true", help="replace --out (and its _recipe.json) if they exist")
    parser.add_argument("--positives", type=Path, help="folder of robot crops (centred, window framing) to add")
    parser.add_argument("--negatives", type=Path, help="folder of robot-free images to mine negatives from")
    parser.add_argument("--negative-crops", type=Path,
                        help="folder of fixed negative windows (robot-free crops, any size) to train on")
    parser.add_argument("--only", action="store_true",
                        help="train on the given folders only (no simulator renders), e.g. from sanav label")
    parser.add_argument("--window-side", type=float, default=None, metavar="PX",
                        help="the robot's window side in the user's frames, px (default: label.json next to "
                             "--positives)")
    parser.add_argument("--recipe", type=Path,
                        help="training recipe JSON (default: the shipped cascade's recipe)")
    parser.add_argument("--seed", type=int, help="override the recipe's seed")
    parser.add_argument("--features-per-stage", type=int, default=None, metavar="N",
                        help=f"Haar features sampled per stage (default: the recipe's; with --only and the shipped "
                             f"recipe {OWN_ROBOT_FEATURES})")
    parser.add_argument("--keep-worse", action="store_true",
                        help="write the new cascade even when it does worse than the shipped one on the "
                             "held-out frames of a label folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    from importlib import resources

    from tqdm import tqdm

    from sanav_replay.log.output import refuse_existing
    from sanav_replay.tracking.cascade_xml import write_cascade_xml
    from sanav_replay.tracking.detector import SHIPPED_RECIPE
    from sanav_replay.tracking.training_data import (
        TrainingRecipe,
        check_given_data,
        train_from_recipe,
    )

    if args.recipe is not None:
        if not args.recipe.is_file():
            raise BadInputError(f"recipe {args.recipe} does not exist", hint="give a recipe JSON file")
        recipe = TrainingRecipe.from_json(args.recipe.read_text())
    else:
        recipe = TrainingRecipe.from_json((resources.files("sanav_replay") / "data" / SHIPPED_RECIPE).read_text())
    if args.seed is not None:
        recipe = replace(recipe, seed=int(args.seed))
    features = args.features_per_stage or (OWN_ROBOT_FEATURES if args.only and args.recipe is None else None)
    if features is not None:
        if features < 1:
            raise UsageError(f"--features-per-stage {features} must be at least 1")
        recipe = replace(recipe, boost=replace(recipe.boost, features_per_stage=int(features)))
    if args.out.suffix.lower() != ".xml":
        raise UsageError(f"--out {args.out} must end in .xml", hint="OpenCV reads cascades as XML")
    for path in (args.out, args.out.with_name(args.out.stem + "_recipe.json")):
        refuse_existing(path, force=args.force)
    bars: list[tqdm] = []  # drawn at the first stage, after the inputs were checked

    def progress(report: object) -> None:
        if not bars:
            bars.append(tqdm(total=recipe.boost.num_stages, unit="stage", disable=args.no_progress))
        bar = bars[0]
        bar.set_postfix_str(f"weak={report.weak_count} fa={report.false_alarm:.3f}")  # type: ignore[attr-defined]
        bar.update(1)

    start = time.perf_counter()
    window_side = args.window_side
    if window_side is None and args.only and args.positives is not None:
        from sanav_replay.tracking.labeling import read_label_info

        info = read_label_info(args.positives)
        if info is not None and isinstance(info.get("window_side_px"), int | float):
            window_side = float(info["window_side_px"])  # type: ignore[arg-type]
    if args.only:  # what is missing is said before any progress bar is drawn
        check_given_data(args.positives, args.negatives, args.negative_crops, window_side)
    from sanav_replay.tracking.training_data import heldout_frames

    held = (heldout_frames(args.negatives, recipe.samples.marker_fraction)
            if args.only and args.negatives is not None and args.negatives.is_dir() else None)
    cascade, reports = train_from_recipe(recipe, positives_dir=args.positives, negatives_dir=args.negatives,
                                         negative_crops_dir=args.negative_crops, only_given=args.only,
                                         window_side_px=window_side, progress=progress,
                                         exclude=held.keys if held is not None else frozenset())
    for bar in bars:
        bar.close()
    if len(reports) < recipe.boost.num_stages:
        print(f"stopped at {len(reports)}/{recipe.boost.num_stages} stages: mining found fewer than "
              f"{recipe.boost.min_negatives} windows the cascade still accepts (it rejects the rest)")
    verdict = ""
    if held is not None:
        verdict = _compare_with_shipped(cascade, held, keep_worse=args.keep_worse, out=args.out)
    write_cascade_xml(args.out, cascade, {"minHitRate": recipe.boost.min_hit_rate,
                                          "maxFalseAlarm": recipe.boost.max_false_alarm,
                                          "maxWeakCount": recipe.boost.max_weak_per_stage})
    args.out.with_name(args.out.stem + "_recipe.json").write_text(recipe.to_json())
    weak = sum(r.weak_count for r in reports)
    print(f"wrote {args.out}: {len(cascade.stages)} stages, {weak} stumps, "
          f"{len(cascade.features)} features, {time.perf_counter() - start:.1f} s" + verdict)
    return 0


def _compare_with_shipped(cascade: Cascade, held: HeldOutFrames, *, keep_worse: bool, out: Path) -> str:
    """Detection on the held-out frames, new cascade against the shipped one (full frames, the
    tracker's parameters). Raises CheckFailedError (nothing written) when the new one detects
    fewer robots or makes more false detections, unless ``keep_worse``."""
    from sanav_replay.config import TrackerParams
    from sanav_replay.errors import CheckFailedError
    from sanav_replay.tracking.cascade_xml import cascade_to_xml
    from sanav_replay.tracking.detector import (
        RobotDetector,
        evaluate_detector,
        shipped_cascade_text,
    )
    from sanav_replay.tracking.training_data import HELDOUT_EVERY

    params = TrackerParams()
    new, old = (evaluate_detector(RobotDetector(xml, params), held.frames, list(held.centers_px),
                                  list(held.marker_diameters_px))
                for xml in (cascade_to_xml(cascade), shipped_cascade_text()))
    def said(q: DetectionQuality) -> str:
        return (f"{100 * q.detection_rate:.1f} %, {q.false_positives} false, centre off by "
                + ("-" if math.isnan(q.mean_center_error_px) else f"{q.mean_center_error_px:.2f} px"))

    text = (f"on {new.frames_with_robot} held-out frames of this robot (every {HELDOUT_EVERY}th labelled "
            f"frame, not trained on) the new cascade detects {said(new)}; the shipped one {said(old)}")
    better = (new.detection_rate >= old.detection_rate and new.false_positives <= old.false_positives
              and not new.mean_center_error_px > CENTRE_SLACK * old.mean_center_error_px + CENTRE_SLACK_PX)
    print(text + (": the new cascade is at least as good" if better else ": the new cascade is worse"))
    if not better and not keep_worse:
        raise CheckFailedError(f"the new cascade does worse than the shipped one ({text}); {out} not written, "
                               f"the shipped cascade stays", hint="label more frames, or --keep-worse to write it")
    return "" if better else " (worse than the shipped one on the held-out frames: --keep-worse)"

"""``sanav train-detector``: train the robot's Viola-Jones cascade and write OpenCV cascade XML."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sanav_replay.errors import BadInputError, UsageError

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
    if args.out.suffix.lower() != ".xml":
        raise UsageError(f"--out {args.out} must end in .xml", hint="OpenCV reads cascades as XML")
    for path in (args.out, args.out.with_name(args.out.stem + "_recipe.json")):
        refuse_existing(path, force=args.force)
    start = time.perf_counter()
    window_side = args.window_side
    if window_side is None and args.only and args.positives is not None:
        from sanav_replay.tracking.labeling import read_label_info

        info = read_label_info(args.positives)
        if info is not None and isinstance(info.get("window_side_px"), int | float):
            window_side = float(info["window_side_px"])  # type: ignore[arg-type]
    if args.only:  # what is missing is said before any progress bar is drawn
        check_given_data(args.positives, args.negatives, args.negative_crops, window_side)
    bar = tqdm(total=recipe.boost.num_stages, unit="stage", disable=args.no_progress)

    def progress(report: object) -> None:
        bar.set_postfix_str(f"weak={report.weak_count} fa={report.false_alarm:.3f}")  # type: ignore[attr-defined]
        bar.update(1)

    cascade, reports = train_from_recipe(recipe, positives_dir=args.positives, negatives_dir=args.negatives,
                                         negative_crops_dir=args.negative_crops, only_given=args.only,
                                         window_side_px=window_side, progress=progress)
    bar.close()
    write_cascade_xml(args.out, cascade, {"minHitRate": recipe.boost.min_hit_rate,
                                          "maxFalseAlarm": recipe.boost.max_false_alarm,
                                          "maxWeakCount": recipe.boost.max_weak_per_stage})
    args.out.with_name(args.out.stem + "_recipe.json").write_text(recipe.to_json())
    weak = sum(r.weak_count for r in reports)
    print(f"wrote {args.out}: {len(cascade.stages)} stages, {weak} stumps, "
          f"{len(cascade.features)} features, {time.perf_counter() - start:.1f} s")
    return 0

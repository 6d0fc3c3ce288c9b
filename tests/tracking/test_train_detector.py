"""`sanav train-detector` on a reduced recipe: writes a loadable cascade + recipe, reproducibly."""

from __future__ import annotations

import argparse
import json

import pytest

from sanav_replay.commands import train_detector
from sanav_replay.config import TrackerParams
from sanav_replay.errors import BadInputError
from sanav_replay.tracking.detector import RobotDetector
from sanav_replay.tracking.training_data import TrainingRecipe

TINY = {
    "seed": 9,
    "samples": {"cameras": 2, "positives": 200, "negative_frames_empty": 3, "negative_frames_with_robot": 3},
    "boost": {"features_per_stage": 600, "num_stages": 3, "max_weak_per_stage": 6, "negatives_per_stage": 200,
              "min_negatives": 5},
}


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    train_detector.add_arguments(parser)
    return train_detector.run(parser.parse_args(argv))


def test_train_detector_writes_a_reproducible_cascade(tmp_path) -> None:
    recipe = tmp_path / "tiny.json"
    recipe.write_text(json.dumps(TINY))
    out_a, out_b = tmp_path / "a" / "c.xml", tmp_path / "b" / "c.xml"
    out_a.parent.mkdir()
    out_b.parent.mkdir()
    assert _run(["--out", str(out_a), "--recipe", str(recipe), "--no-progress"]) == 0
    assert _run(["--out", str(out_b), "--recipe", str(recipe), "--no-progress"]) == 0
    assert out_a.read_text() == out_b.read_text()
    written = TrainingRecipe.from_json((tmp_path / "a" / "c_recipe.json").read_text())
    assert written.seed == 9 and written.boost.num_stages == 3
    det = RobotDetector.from_params(TrackerParams(cascade=str(out_a)))
    assert det.marker_fraction == pytest.approx(0.8)


def test_missing_recipe_and_folders_fail_clearly(tmp_path) -> None:
    with pytest.raises(BadInputError, match="does not exist"):
        _run(["--out", str(tmp_path / "c.xml"), "--recipe", str(tmp_path / "none.json")])
    recipe = tmp_path / "tiny.json"
    recipe.write_text(json.dumps(TINY))
    with pytest.raises(BadInputError, match="does not exist"):
        _run(["--out", str(tmp_path / "c.xml"), "--recipe", str(recipe), "--negatives", str(tmp_path / "nope"),
              "--no-progress"])


@pytest.mark.slow
def test_shipped_cascade_is_reproduced_by_its_recipe(tmp_path) -> None:
    """The full training (~80 s on 2 cores) with the shipped recipe gives the shipped XML byte for byte."""
    from sanav_replay.tracking.detector import shipped_cascade_text

    out = tmp_path / "robot_cascade.xml"
    assert _run(["--out", str(out), "--no-progress"]) == 0
    assert out.read_text() == shipped_cascade_text()


def test_mined_false_alarm_rate_is_one_before_the_first_stage() -> None:
    """Stage 0 has no cascade yet: every scanned window is a false alarm (was 3.7e-3: the
    numerator was the windows kept after the per-image cap)."""
    from sanav_replay.tracking.training_data import train_from_recipe

    _, reports = train_from_recipe(TrainingRecipe.from_dict(TINY))
    assert reports[0].mined_false_alarm_rate == 1.0
    assert all(0.0 < r.mined_false_alarm_rate < 1.0 for r in reports[1:])
    assert [r.mined_false_alarm_rate for r in reports[1:]] == sorted((r.mined_false_alarm_rate for r in reports[1:]),
                                                                     reverse=True)


def test_only_given_data_needs_both_folders(tmp_path) -> None:
    import cv2
    import numpy as np

    recipe = tmp_path / "tiny.json"
    recipe.write_text(json.dumps(TINY))
    pos = tmp_path / "pos"
    pos.mkdir()
    cv2.imwrite(str(pos / "a.png"), np.full((24, 24), 90, np.uint8))
    with pytest.raises(BadInputError, match="needs positives and negatives"):
        _run(["--out", str(tmp_path / "c.xml"), "--recipe", str(recipe), "--only", "--positives", str(pos),
              "--no-progress"])
    with pytest.raises(BadInputError, match="window side"):
        _run(["--out", str(tmp_path / "c.xml"), "--recipe", str(recipe), "--only", "--positives", str(pos),
              "--negatives", str(pos), "--no-progress"])


def test_a_missing_negative_folder_is_said_before_a_progress_bar(tmp_path, capsys) -> None:
    from sanav_replay.cli import main

    pos = tmp_path / "pos"
    pos.mkdir()
    assert main(["train-detector", "--out", str(tmp_path / "c.xml"), "--only", "--positives", str(pos)]) == 3
    err = capsys.readouterr().err
    assert err.splitlines() == [
        "sanav train-detector: error: training on given data only needs positives and negatives: "
        "give --positives and --negatives or --negative-crops (e.g. from sanav label)"], err  # no bar drawn first


def test_held_out_frames_train_nothing_and_a_worse_cascade_is_not_offered(tmp_path, capsys) -> None:
    """Own-robot training holds out every 5th labelled frame (its positives, negative image and
    crops); a cascade that detects the robot on them worse than the shipped one is not written."""
    from benchmarks.bench_training import make_label_folder
    from sanav_replay.errors import CheckFailedError
    from sanav_replay.tracking.training_data import (
        HELDOUT_EVERY,
        frame_key,
        heldout_frames,
        load_positive_folder,
    )

    label = make_label_folder(tmp_path / "label", 4 * 30)  # 30 frames of the shipped robot
    held = heldout_frames(label / "negatives", 0.8)
    assert held is not None and len(held.frames) == 30 // HELDOUT_EVERY
    assert held.keys == {f"f{k:06d}" for k in range(HELDOUT_EVERY - 1, 30, HELDOUT_EVERY)}
    every = sorted(p for p in (label / "positives").iterdir())
    kept = load_positive_folder(label / "positives", (24, 24), held.keys)
    assert len(kept) == len([p for p in every if frame_key(p) not in held.keys]) == len(every) - 4 * len(held.keys)
    recipe = tmp_path / "tiny.json"
    recipe.write_text(json.dumps({**TINY, "boost": {**TINY["boost"], "num_stages": 2}}))
    out = tmp_path / "mine.xml"
    # trained to find off-centre windows (the negative crops as positives): it cannot find the robot
    argv = ["--out", str(out), "--recipe", str(recipe), "--only", "--positives", str(label / "negative_crops"),
            "--negatives", str(label / "negatives"), "--negative-crops", str(label / "negative_crops"),
            "--no-progress"]
    with pytest.raises(CheckFailedError, match="does worse than the shipped one .*not written, the shipped"):
        _run(argv)
    assert not out.exists()
    printed = capsys.readouterr().out
    assert f"on {len(held.frames)} held-out frames of this robot" in printed and "the shipped one 100.0 %" in printed
    assert _run([*argv, "--keep-worse"]) == 0 and out.is_file()
    assert "worse than the shipped one on the held-out frames" in capsys.readouterr().out

"""``sanav plan``: text and JSON output, NO-PATH exit code, and the --image path."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from sanav_replay.cli import main
from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.planning.shape_aware import plan_paths
from sanav_replay.world import load_scenario


def test_plan_prints_both_plans_and_the_reason(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--scenario", "case2"]) == 0
    out = capsys.readouterr().out
    sc = load_scenario("case2")
    plan = plan_paths(sc.obstacles, sc.map_size_m, sc.start, sc.goal_xy_m, RobotParams(), PlannerParams())
    assert "plain A*: 2.909 m" in out and f"shape-aware: {plan.shape_aware_length_m:.3f} m" in out
    assert 3.6 < plan.shape_aware_length_m < 3.8  # round obstacle 2 through the 0.48 m gap, from the true start
    # the 0.48 m gap leaves room for margin/2 + the tolerance, and the plan keeps it
    assert plan.clearance_m >= PlannerParams().margin_m / 2 + PlannerParams().tolerance_m - 1e-4
    assert f"least clearance {plan.clearance_m:.3f} m = margin/2 + {plan.room_m:.3f} m (tolerance 0.030 m kept)" in out
    assert "re-planned: plain A* path passes the 0.32 m gap between obstacles 1 and 2" in out
    assert re.search(r"^ +1 +0\.40 +0\.50 +\d+ CCW$", out, re.MULTILINE)  # the turn from the start heading


def test_plan_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--scenario", "widegap", "--cell", "0.15", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["cell_size_m"] == 0.15 and data["replanned"] is False
    assert data["shape_aware"]["rotations"] == 0


def test_no_path_exits_1_with_the_reason(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--scenario", "nopath"]) == 1
    assert "goal enclosed: gap of 0.21 m between obstacles 1 and 2" in capsys.readouterr().err


def test_plan_from_an_image(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import cv2

    from sanav_replay.sim import camera as camera_mod
    from sanav_replay.world import load_scenario

    camera = camera_mod.OverheadCamera(load_scenario("case2"), seed=0)
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), camera.render(None, 0.0))
    calib = tmp_path / "calib.json"
    calib.write_text(camera.true_calibration().to_json())
    assert main(["plan", "--scenario", "case2", "--image", str(frame), "--calib", str(calib), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["replanned"] and "between obstacles" in data["reason"]
    # the detected obstacles are named by the scenario's ids: the narrow gap is between 1 and 2, the wide one 2 and 3
    assert re.search(r"0\.3\d m gap between obstacles 1 and 2", data["reason"]), data["reason"]
    widths = {(g["obstacle_a"], g["obstacle_b"]): g["width_m"] for g in data["gaps"]}
    assert widths[(1, 2)] == pytest.approx(0.32, abs=0.02) and widths[(2, 3)] == pytest.approx(0.48, abs=0.02)

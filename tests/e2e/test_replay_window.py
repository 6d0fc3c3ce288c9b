"""Window replay compares like with like: ``--from T`` starts from the run's recorded state at T."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from sanav_replay.replay import load_log, replay_log


def _series(report: object, name: str) -> object:
    return next(s for s in report.series if s.name == name)  # type: ignore[attr-defined]


def test_window_reproduces_the_recorded_plan_and_wheel_commands(case1_log: Path) -> None:
    run = load_log(case1_log)
    stamps = np.array([f.stamp_ns for f in run.frames]) - run.frames[0].stamp_ns
    in_window = int(np.sum((stamps >= 5e9) & (stamps <= 12e9)))
    moving = np.abs(run.wheels_rad_s[(stamps >= 5e9) & (stamps <= 12e9)]).max()
    assert moving > 1.0  # the robot drives in this window: the wheel check is not of zeros
    r = replay_log(case1_log, from_s=5.0, to_s=12.0)
    assert r.frames == in_window and r.seeded_frames == int(np.sum(stamps < 5e9)) > 0
    assert r.plans_identical and all(p.hausdorff_m == 0.0 for p in r.plans)
    wheels = _series(r, "wheel_commands")
    assert wheels.frames_compared == in_window and wheels.max_abs_diff == 0.0  # type: ignore[attr-defined]
    assert _series(r, "kf_track").max_abs_diff == 0.0  # type: ignore[attr-defined]
    assert r.node_errors is not None and r.node_errors.first_node > 0  # the window scores the nodes it passes
    assert r.node_errors.nodes_reached < r.node_errors.nodes_total


def test_replan_starts_fresh_at_T(case1_log: Path) -> None:
    r = replay_log(case1_log, from_s=5.0, to_s=12.0, replan=True)
    assert r.seeded_frames == 0
    assert not r.plans_identical  # planned from the pose at 5 s: a different path by design
    assert _series(r, "wheel_commands").max_abs_diff > 0.5  # type: ignore[attr-defined]


def test_cli_window_says_plans_same(case1_log: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "sanav_replay.cli", "replay", str(case1_log), "--from", "5",
                          "--to", "12"], capture_output=True, text=True, check=True, timeout=300).stdout
    row = out.splitlines()[2].split()
    headers = out.splitlines()[0]
    assert "plans same" in headers and "yes" in row and "0.0000" in row

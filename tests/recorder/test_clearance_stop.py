"""The live pipeline stops the robot before its body would come closer than margin / 2 to a
sensed obstacle: a simulated run on a scenario made here, recorded and read back."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sanav_replay import run_end
from sanav_replay.cli import main
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.replay import load_log, replay_log

# a straight run along y = 1.2 towards a goal 0.20 m short of a box (its face at x = 2.95 m)
SCENARIO = {
    "name": "boxahead",
    "description": "a box just beyond the goal",
    "map_size_m": [3.6, 2.4],
    "obstacles": [{"id": 5, "center_m": [3.1, 1.2], "size_m": [0.3, 0.6]},
                  {"id": 6, "center_m": [1.5, 0.35], "size_m": [0.3, 0.3]}],
    "start": {"xy_m": [0.5, 1.2], "theta_deg": 0.0},
    "goal_xy_m": [2.6, 1.2],
    "duration_s": 25.0,
}


def _simulate(tmp_path: Path, *overrides: str, exit_code: int = 0) -> Path:
    scenario = tmp_path / "boxahead.json"
    scenario.write_text(json.dumps(SCENARIO))
    out = tmp_path / "runs"
    args = ["simulate", "--scenario", str(scenario), "--trials", "1", "--fps", "10", "--out", str(out), "--quiet"]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == exit_code
    return out / "boxahead_trial1.mcap"


def test_a_long_horizon_stops_the_robot_short_of_the_box(tmp_path: Path) -> None:
    # 3 s of the command ahead reach the box before the goal: the run ends stopped by clearance
    log = _simulate(tmp_path, "controller.clearance_horizon_s=3", exit_code=run_end.exit_code(run_end.CLEARANCE))
    with LogReader(log) as reader:
        assert reader.status.intact
        rec = reader.metadata()[t.METADATA_RECORDER]
        assert (rec["stopped_by"], rec["end_state"]) == ("clearance", "stopped")
    run = load_log(log, images=False)
    stops = [e for e in run.events if e.kind == t.EVENT_CLEARANCE_STOP]
    assert len(stops) == 1 and "margin/2 = 0.025 m" in stops[0].text
    assert not any(e.kind == t.EVENT_GOAL_REACHED for e in run.events)
    # the body never came closer than margin / 2 to the true box: it stopped in time
    c = run.clearance()
    assert c is not None and c.source == "ground_truth" and c.ok
    box = next(o for o in c.per_obstacle if o.obstacle_id == 5)
    # ~3 s of driving (0.18 m/s) short of the box, where the goal would have left 0.20 m
    assert 0.4 < box.clearance_m < 0.7
    # the recorded stop is what replay computes: same end state and wheel commands
    report = replay_log(log)
    assert report.state == "stopped"
    assert {s.name: s for s in report.series}["wheel_commands"].max_abs_diff == 0.0


@pytest.mark.slow
def test_the_default_horizon_lets_a_clear_run_reach_the_goal(tmp_path: Path) -> None:
    log = _simulate(tmp_path)
    with LogReader(log) as reader:
        assert reader.metadata()[t.METADATA_RECORDER]["stopped_by"] == "goal"
    c = load_log(log, images=False).clearance()
    assert c is not None and c.ok

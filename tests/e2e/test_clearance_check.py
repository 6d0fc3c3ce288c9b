"""`sanav check` fails a run whose executed clearance falls below margin / 2: a planted violation,
a sample log rewritten with the real log writer so that its true trajectory passes 1 cm from a box."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import shapely
from shapely import affinity
from shapely.geometry import Polygon
from shapely.ops import nearest_points

from sanav_replay.cli import main
from sanav_replay.golden import golden_path
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter
from sanav_replay.replay import load_log

GAP_M = 0.01


def _planted(src: Path, out: Path) -> tuple[int, int]:
    """``src`` copied message by message with the real log writer, the true pose of one frame moved
    towards a box: the frame of the honest run's closest approach to its nearest box, translated
    along the closest-points direction (shapely) until the body is GAP_M from the box.
    Returns (box id, planted frame index)."""
    run = load_log(src, images=False)
    honest = run.clearance()
    assert run.truth is not None and run.obstacles_truth and honest is not None
    near = min(honest.per_obstacle, key=lambda o: o.clearance_m)
    box = next(o for o in run.obstacles_truth if o.id == near.obstacle_id)
    frame = near.frame
    x, y, theta = (float(v) for v in run.truth[frame])
    robot = run.config.robot
    body = affinity.rotate(shapely.box(x - robot.length_m / 2, y - robot.breadth_m / 2, x + robot.length_m / 2,
                                       y + robot.breadth_m / 2), theta, origin=(x, y), use_radians=True)
    on_body, on_box = nearest_points(body, Polygon(box.corners_m()))
    gap = on_body.distance(on_box)
    assert gap > GAP_M
    shift = (gap - GAP_M) / gap
    stamp = int(run.stamps_ns[frame])
    planted = m.PoseMsg(stamp, x + shift * (on_box.x - on_body.x), y + shift * (on_box.y - on_body.y), theta)
    with LogReader(src) as reader, LogWriter(out) as writer:
        for name, data in reader.metadata().items():
            writer.add_metadata(name, data)
        writer.write_calibration(reader.calibration_bytes() or b"", 0)
        for item in reader.messages():
            msg = item.msg
            if item.topic == t.GROUND_TRUTH_POSE and msg.stamp_ns == stamp:
                msg = planted
            writer.write(item.topic, msg, item.log_time_ns)
    return box.id, frame


def test_check_fails_a_planted_violation(sample_logs: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    src = sample_logs / "case1_trial1.mcap"
    log = tmp_path / "planted.mcap"
    box_id, frame = _planted(src, log)
    shutil.copy(golden_path(src), golden_path(log))  # the honest run's golden results
    assert main(["check", str(log)]) == 1
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if "clearance >= margin/2" in line)
    assert "TOO CLOSE" in row and row.split()[:4] == ["GT", "clearance", ">=", "margin/2"]
    assert "too close: clearance 0.0" in out and f"m to obstacle {box_id} at frame " in out
    assert "1 below the clearance limit" in out
    assert main(["check", str(log), "--json"]) == 1
    items = json.loads(capsys.readouterr().out)["items"]
    limit = [i for i in items if i["limit"]]
    assert len(limit) == 1 and not limit[0]["ok"] and limit[0]["golden"] == pytest.approx(0.025)
    assert f"obstacle {box_id} at frame" in limit[0]["detail"] and "ground truth" in limit[0]["detail"]
    assert GAP_M - 0.002 <= limit[0]["now"] <= GAP_M + 1e-6
    # what the replay re-computes is unchanged: the clearance rows fail (the RMSE against the
    # moved true pose may too)
    failed = {i["quantity"] for i in items if not i["ok"]}
    assert {"clearance m (GT)", "GT clearance >= margin/2"} <= failed
    assert failed <= {"clearance m (GT)", "GT clearance >= margin/2", "kf RMSE vs truth m", "klt RMSE vs truth m"}


def test_replay_reports_the_planted_approach(sample_logs: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "planted.mcap"
    box_id, frame = _planted(sample_logs / "case1_trial1.mcap", log)
    assert main(["replay", str(log), "--json"]) == 0
    c = json.loads(capsys.readouterr().out)["logs"][0]["clearance"]
    assert (c["source"], c["closest_to"], c["ok"]) == ("ground_truth", f"obstacle {box_id}", False)
    assert abs(c["closest_frame"] - frame) <= 1 and c["required_m"] == pytest.approx(0.025)
    assert GAP_M - 0.002 <= c["closest_clearance_m"] <= GAP_M + 1e-6
    assert main(["replay", str(log)]) == 0
    assert "GT < 0.025" in capsys.readouterr().out

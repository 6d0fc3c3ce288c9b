"""--view: a headless Rerun server receives what the .rrd of the same run holds, and a viewer
that stops reading costs the run nothing."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from sanav_replay.log.reader import LogReader
from tests.viewers.conftest import DeafServer, RerunServer, rrd_rows, sanav

# Per-frame entities of a pipeline step: a live run streams them on the recorded side, a
# replay's .rrd holds them on the replayed side (error_pct is computed once a replay is done).
STEP_ENTITIES = ("camera/detection", "camera/klt_points", "camera/threshold", "camera/eroded", "camera/clusters",
                 "camera/obstacles", "world/obstacles", "world/grid", "world/blocked_gaps", "world/plan/astar",
                 "world/plan/shape_aware", "world/plan/smoothed", "world/track/kf", "world/track/kf_covariance",
                 "world/track/klt", "world/track/pose_estimate", "plots/wheels/left_rad_s",
                 "plots/wheels/right_rad_s", "plots/velocity_m_per_frame", "events")


def _view_line(stderr: str) -> re.Match[str]:
    match = re.search(r"view: rerun \S+: (\d+)/(\d+) frames shown, (\d+) dropped", stderr)
    assert match, stderr
    return match


def test_simulate_view_streams_the_entities_and_rows_of_the_rrd(rerun_server: RerunServer, tmp_path: Path) -> None:
    watched = sanav("simulate", "--scenario", "case1", "--trials", "1", "--duration", "2", "--out",
                    str(tmp_path / "watched"), "--view", rerun_server.url, "--quiet")
    assert watched.returncode == 0, watched.stderr
    shown, offered, dropped = (int(g) for g in _view_line(watched.stderr).groups())
    assert dropped == 0 and shown == offered > 50
    arrived = rrd_rows(rerun_server.stop())

    # watching does not change the log: the same run unwatched gives the same bytes
    plain = sanav("simulate", "--scenario", "case1", "--trials", "1", "--duration", "2", "--out",
                  str(tmp_path / "plain"), "--quiet")
    assert plain.returncode == 0, plain.stderr
    log = tmp_path / "watched" / "case1_trial1.mcap"
    assert log.read_bytes() == (tmp_path / "plain" / "case1_trial1.mcap").read_bytes()

    rrd = tmp_path / "run.rrd"
    replayed = sanav("replay", str(log), "--rrd", str(rrd))
    assert replayed.returncode == 0, replayed.stderr
    expected = rrd_rows(rrd)
    frames = expected["/camera/image"]
    assert frames == offered  # the update that opens the recording (map, goal, true obstacles) is not a frame
    for path in ("/camera/image", "/world/ground_truth", "/world/map", "/world/goal", "/world/obstacles_truth"):
        assert arrived[path] == expected[path] > 0, path
    for entity in STEP_ENTITIES:
        if expected[f"/replayed/{entity}"]:
            assert arrived[f"/recorded/{entity}"] == expected[f"/replayed/{entity}"], entity
    assert {e for e in STEP_ENTITIES if expected[f"/replayed/{e}"]} >= {"camera/threshold", "world/plan/smoothed",
                                                                        "world/track/kf", "events"}


def test_replay_view_streams_exactly_what_its_rrd_holds(rerun_server: RerunServer, tmp_path: Path) -> None:
    log = Path(__file__).resolve().parents[2] / "sample_logs" / "case1_trial1.mcap"
    rrd = tmp_path / "replay.rrd"
    proc = sanav("replay", str(log), "--to", "5", "--rrd", str(rrd), "--view", rerun_server.url)
    assert proc.returncode == 0, proc.stderr
    assert int(_view_line(proc.stderr).group(3)) == 0
    arrived = rrd_rows(rerun_server.stop())
    expected = rrd_rows(rrd)
    assert expected["/camera/image"] >= 40
    assert {k: v for k, v in arrived.items() if not k.startswith("/__")} == \
        {k: v for k, v in expected.items() if not k.startswith("/__")}


def test_a_viewer_that_stops_reading_costs_the_recorder_nothing(deaf_server: DeafServer, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    t0 = time.monotonic()
    proc = sanav("record", "--source", "sim:case1", "--duration", "4", "--out", str(out), "--quiet",
                 "--view", f"rerun+http://127.0.0.1:{deaf_server.port}/proxy")
    elapsed = time.monotonic() - t0
    assert proc.returncode == 0, proc.stderr
    match = re.search(r"(\d+) frames over [\d.]+ s, (\d+) dropped", proc.stdout)
    assert match, proc.stdout
    frames, recorder_dropped = int(match.group(1)), int(match.group(2))
    assert recorder_dropped == 0 and frames >= 110
    shown, offered, dropped = (int(g) for g in _view_line(proc.stderr).groups())
    assert offered == frames and dropped > 0 and shown + dropped == offered
    assert deaf_server.accepted, "the stream never tried to reach the viewer"
    with LogReader(out) as reader:
        n = sum(1 for _ in reader.messages(topics=["/camera/image/compressed"]))
        assert reader.status.intact
        assert reader.metadata()["sanav.recorder"]["dropped_total"] == "0"
    assert n == frames
    assert elapsed < 120, f"the run took {elapsed:.0f} s: the stalled viewer held it"


@pytest.mark.parametrize(("args", "message"), [
    (["--view", "http://x:1/"], "is not a Rerun gRPC URL"),
    (["--foxglove", "port"], "is not a port"),
])
def test_bad_viewer_options_are_usage_errors(args: list[str], message: str, tmp_path: Path) -> None:
    proc = sanav("simulate", "--scenario", "case1", "--trials", "1", "--out", str(tmp_path), *args)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_a_rerun_server_frozen_mid_run_costs_the_recorder_nothing(rerun_server: RerunServer, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    from tests.viewers.conftest import ROOT

    out = tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", "record", "--source", "sim:case1",
                             "--duration", "8", "--out", str(out), "--quiet", "--view", rerun_server.url],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    time.sleep(8.0)  # start-up and a few seconds of the run
    rerun_server.proc.send_signal(signal.SIGSTOP)  # the viewer stops reading mid-run
    t0 = time.monotonic()
    stdout, stderr = proc.communicate(timeout=180)
    assert proc.returncode == 0, stderr
    assert time.monotonic() - t0 < 60, "the frozen viewer held the run or its exit"
    match = re.search(r"(\d+) frames over [\d.]+ s, (\d+) dropped", stdout)
    assert match and int(match.group(2)) == 0 and int(match.group(1)) >= 230, stdout
    with LogReader(out) as reader:
        assert sum(1 for _ in reader.messages(topics=["/camera/image/compressed"])) == int(match.group(1))
        assert reader.status.intact
    shown, offered, dropped = (int(g) for g in _view_line(stderr).groups())
    assert offered == int(match.group(1)) and shown + dropped == offered

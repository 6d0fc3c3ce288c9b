"""The real-camera path: a video file of the overhead camera goes through the same recorder
and pipeline as the simulator (frames, obstacles, plans, tracking all recorded)."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from sanav_replay.cli import main
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.world import Pose2D, load_scenario


def _write_video(path: Path, n: int) -> OverheadCamera:
    scenario = load_scenario("case1")
    cam = OverheadCamera(scenario, seed=3)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, cam.scenario.camera.image_size_px)
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    start = scenario.start
    for k in range(n):
        pose = Pose2D(start.x_m + 0.005 * k, start.y_m, start.theta_rad)  # creeping forward
        writer.write(cam.render(pose, k / 30.0))
    writer.release()
    return cam


def test_video_file_records_through_the_pipeline(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    video = tmp_path / "run.avi"
    cam = _write_video(video, 45)
    calib = tmp_path / "calib.json"
    calib.write_text(cam.true_calibration().to_json())
    out = tmp_path / "video.mcap"
    code = main(["record", "--source", f"video:{video}", "--calib", str(calib), "--scenario", "case1",
                 "--out", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    with LogReader(out) as reader:
        counts = reader.counts()
        assert reader.status.intact
        assert reader.metadata()[t.METADATA_RUN]["source"] == f"video:{video}"
        assert reader.metadata()[t.METADATA_RUN]["clock"] == "wall"
    assert counts[t.CAMERA_IMAGE] == 45
    assert counts[t.OBSTACLES] == 1 and counts[t.PLAN_SHAPE_AWARE] == 1
    assert counts[t.TRACKING_KF] == 45
    assert t.GROUND_TRUTH_POSE not in counts  # a video has no ground truth


def test_camera_source_needs_calibration_and_task(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    video = tmp_path / "run.avi"
    _write_video(video, 3)
    assert main(["record", "--source", f"video:{video}", "--out", str(tmp_path / "x.mcap")]) == 2
    assert "needs --calib FILE" in capsys.readouterr().err


def test_unopenable_video_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["record", "--source", f"video:{tmp_path / 'missing.avi'}", "--out", str(tmp_path / "x.mcap")]) == 3
    err = capsys.readouterr().err
    assert "cannot be opened" in err and "Traceback" not in err

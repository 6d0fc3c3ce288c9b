"""sanav label's core: follow the robot from one box, stop where unsure, write the training folders."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sanav_replay.errors import UsageError
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.tracking.labeling import Followed, LabelParams, follow, label_frames, montage
from sanav_replay.tracking.training_data import ROBOTS_FILE, negative_folder_exclusions
from sanav_replay.world import Pose2D, load_scenario


def _run(n: int, *, vanish_at: int | None = None, marker: str = "bullseye"):  # type: ignore[no-untyped-def]
    cam = OverheadCamera(load_scenario("case1"), seed=2, marker=marker)
    poses = [Pose2D(0.6 + 0.03 * k, 0.5 + 0.01 * k, 0.3 + 0.02 * k) for k in range(n)]
    frames = [(k, cam.render(None if vanish_at is not None and k >= vanish_at else p, 0.1 * k)[:, :, 0].copy())
              for k, p in enumerate(poses)]
    return cam, poses, frames


def test_follows_the_robot_through_the_frames() -> None:
    cam, poses, frames = _run(25)
    out = list(follow(frames, cam.robot_box_px(poses[0]), cam.true_calibration(), LabelParams()))
    assert out[-1] == "end of log"
    followed = [f for f in out if isinstance(f, Followed)]
    assert [f.index for f in followed] == list(range(25))
    for f, pose in zip(followed, poses, strict=True):
        truth = cam.project([pose.x_m, pose.y_m])[0]
        d = (cam.robot_box_px(pose)[2] + cam.robot_box_px(pose)[3]) / 2
        assert math.hypot(f.center_px[0] - truth[0], f.center_px[1] - truth[1]) < 0.15 * d
        assert abs(f.diameter_px / d - 1) < 0.1  # the size follows the calibration


def test_stops_where_the_robot_is_gone() -> None:
    cam, poses, frames = _run(20, vanish_at=12)
    out = list(follow(frames, cam.robot_box_px(poses[0]), cam.true_calibration(), LabelParams()))
    followed = [f for f in out if isinstance(f, Followed)]
    assert isinstance(out[-1], str) and ("unsure at frame" in out[-1] or "lost" in out[-1]), out[-1]
    assert 0 < len(followed) <= 13
    assert followed[-1].index <= 12


def test_box_outside_the_frame() -> None:
    cam, _, frames = _run(2)
    with pytest.raises(UsageError, match="is not inside the 640x480 px frame"):
        list(follow(frames, (630, 10, 40, 40), cam.true_calibration(), LabelParams()))


def test_label_frames_writes_the_training_folders(tmp_path: Path) -> None:
    cam, poses, frames = _run(12)
    params = LabelParams(augment=3, negative_every=4)
    result = label_frames(frames, cam.robot_box_px(poses[0]), cam.true_calibration(), tmp_path / "l", params)
    assert result.frames_labelled == 12 and result.positives == 36 and result.negatives == 3
    pos = sorted((tmp_path / "l" / "positives").glob("*.png"))
    assert len(pos) == 36 and cv2.imread(str(pos[0]), cv2.IMREAD_GRAYSCALE).shape == (24, 24)
    # the un-jittered crop of frame 0 is the detector's framing: the light ring at the window's rim
    first = cv2.imread(str(tmp_path / "l" / "positives" / "f000000_0.png"), cv2.IMREAD_GRAYSCALE).astype(float)
    assert first[12, 12] > first[12, 6] and first[12, 2] > first[12, 6]  # dot, dark ring, light ring
    robots = json.loads((tmp_path / "l" / "negatives" / ROBOTS_FILE).read_text())
    assert sorted(robots) == ["f000000.png", "f000004.png", "f000008.png"]
    excl = negative_folder_exclusions(tmp_path / "l" / "negatives")
    truth = cam.project([poses[4].x_m, poses[4].y_m])[0]
    assert excl[1][0][:2] == pytest.approx(tuple(truth), abs=3.0)
    assert len(list((tmp_path / "l" / "negative_crops").glob("*.png"))) == 12 * params.off_centre
    info = json.loads((tmp_path / "l" / "label.json").read_text())
    assert info["window_side_px"] == pytest.approx(result.window_side_px) and info["tracker"] == "csrt"
    assert (tmp_path / "l" / "preview.png").is_file()


def test_montage_layout() -> None:
    wins = [np.full((24, 24), k, np.uint8) for k in range(13)]
    img = montage(wins, columns=5, zoom=2)
    assert img.shape == (3 * 50, 5 * 50)
    assert img[50 + 10, 50 * 2 + 10] == 7

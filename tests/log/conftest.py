"""Shared helpers of the log tests: sample messages, JPEG frames, sample logs, CLI runner."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import strategies as st

from sanav_replay.cli import main as cli_main
from sanav_replay.config import PipelineConfig
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.writer import LogWriter

REPO = Path(__file__).resolve().parents[2]
EPOCH_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333


def jpeg_frame(i: int = 0, seed: int = 0) -> bytes:
    """A small noisy JPEG (160x120) so tests stay fast."""
    rng = np.random.default_rng(seed + i)
    img = np.clip(rng.normal(70, 8, (120, 160, 3)), 0, 255).astype(np.uint8)
    cv2.rectangle(img, (20 + i % 50, 30), (60, 70), (235, 235, 235), -1)
    ok, jpg = cv2.imencode(".jpg", img)
    assert ok
    return bytes(jpg.tobytes())


def sample_messages(stamp_ns: int = EPOCH_NS) -> dict[str, object]:
    """One representative message per sanav topic."""
    return {
        t.CAMERA_IMAGE: m.CompressedFrame(stamp_ns, jpeg_frame()),
        t.CAMERA_INFO: m.CameraInfoMsg(stamp_ns, 640, 480, [[584, 0, 320], [0, 584, 240], [0, 0, 1]],
                                       [-0.12, 0.03, 0, 0, 0]),
        t.OBSTACLES: m.ObstacleArrayMsg(stamp_ns, [1, 2], [[1.0, 0.6], [2.5, 1.8]],
                                        [[0.4, 0.3], [0.6, 0.2]], [0.1, -0.4],
                                        [[100, 80, 60, 50], [300, 200, 90, 40]], [2900, 3500]),
        t.OBSTACLES_TRUTH: m.ObstacleArrayMsg(stamp_ns, [1], [[1.0, 0.6]], [[0.4, 0.3]], [0.1]),
        t.MAP_GRID: m.GridMsg.from_bool(stamp_ns, np.eye(20, 30, dtype=bool), 0.12),
        t.MAP_BLOCKED_GAPS: m.GridMsg.from_bool(stamp_ns, np.zeros((20, 30), bool), 0.12),
        t.PLAN_ASTAR: m.PathMsg(stamp_ns, [[0.3, 0.3], [0.42, 0.42]], [0.0, np.pi / 4]),
        t.PLAN_SHAPE_AWARE: m.PathMsg(stamp_ns, [[0.3, 0.3], [0.42, 0.3]], [0.0, 0.0]),
        t.PLAN_SMOOTHED: m.PathMsg(stamp_ns, [[0.3, 0.3], [0.35, 0.31], [0.4, 0.33]], [0.0, 0.2, 0.4]),
        t.CMD_VEL: m.TwistMsg(stamp_ns, 0.166, -1.107),
        t.WHEELS_COMMAND: m.WheelStateMsg(stamp_ns, 3.25, 3.5),
        t.WHEELS_DYNAMIXEL: m.DynamixelMsg(stamp_ns, 300, 1324, False),
        t.TRACKING_DETECTION: m.RobotDetectionMsg(stamp_ns, True, (300, 200, 40, 40), 0.8),
        t.TRACKING_KLT: m.KltTrackMsg(stamp_ns, "ok", [320.5, 240.25], [1.8, 1.2], True,
                                      np.array([[310, 230], [330.5, 250]], np.float32)),
        t.TRACKING_KF: m.PoseCovMsg(stamp_ns, 1.8, 1.2, 0.3, np.diag([1e-4, 1e-4, 1e-3])),
        t.TRACKING_POSE_ESTIMATE: m.PoseCovMsg(stamp_ns, 1.81, 1.19, 0.31),
        t.GROUND_TRUTH_POSE: m.PoseMsg(stamp_ns, 1.8, 1.2, 0.3),
        t.EVENTS: m.EventMsg(stamp_ns, t.EVENT_REPLAN, "gap 1-2 closed"),
    }


def write_sample_log(path: Path, n_frames: int = 30, **writer_kwargs: object) -> Path:
    """A complete log: run info, config, calibration, every topic once, n frames + commands."""
    with LogWriter(path, **writer_kwargs) as w:  # type: ignore[arg-type]
        w.write_run_info(scenario="case1", trial=1, seed=7, start_time_ns=EPOCH_NS,
                         clock=t.CLOCK_SIMULATED, source="simulator")
        w.write_config(PipelineConfig())
        w.write_calibration(b'{"rms_px": 0.1}', EPOCH_NS)
        for topic, msg in sample_messages().items():
            w.write(topic, msg, EPOCH_NS)
        for i in range(n_frames):
            stamp = EPOCH_NS + (i + 1) * FRAME_NS
            w.write_frame(m.CompressedFrame(stamp, jpeg_frame(i)), stamp + 1_000_000)
            w.write_cmd_vel(m.TwistMsg(stamp, 0.166, 0.0), stamp + 2_000_000)
    return path


@pytest.fixture
def sample_log(tmp_path: Path) -> Path:
    return write_sample_log(tmp_path / "sample.mcap")


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``sanav`` in-process; returns (exit code, stdout, stderr)."""
    code = cli_main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def subprocess_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


PYTHON = sys.executable


PAYLOAD_EDITS = st.lists(st.tuples(st.sampled_from(["set", "cut", "append"]), st.integers(0, 10_000),
                                   st.integers(0, 255)), max_size=4)
"""Damage to a message payload: set a byte, cut the tail, append bytes (position, value)."""


def edited(payload: bytes, changes: list[tuple[str, int, int]]) -> bytes:
    """``payload`` with the :data:`PAYLOAD_EDITS` ``changes`` applied in order."""
    enc = bytearray(payload)
    for op, pos, value in changes:
        if op == "set" and enc:
            enc[pos % len(enc)] = value
        elif op == "cut":
            del enc[pos % (len(enc) + 1):]
        elif op == "append":
            enc += bytes([value]) * (pos % 5)
    return bytes(enc)

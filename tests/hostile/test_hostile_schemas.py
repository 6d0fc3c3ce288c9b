"""Hostile schemas and payloads through every command that reads a log, under 1 GiB and a timeout."""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from sanav_replay.log import topics as t
from tests.hostile import corpus
from tests.hostile.conftest import Run, sanav

OBS = t.OBSTACLES
GOLDEN = corpus.REPO / "sample_logs" / "case1_trial1.golden.json"

CASES: dict[str, tuple[dict[str, tuple[str, bytes]], dict[str, Callable[[int, bytes], bytes]], str]] = {
    # name: (schemas replaced, payloads replaced, what the one line says)
    "recursive_root": ({OBS: (corpus.OBSTACLE_TYPE, corpus.recursive_root().encode())}, {}, "contains itself"),
    "recursive_sequence": ({OBS: (corpus.OBSTACLE_TYPE, corpus.recursive_sequence().encode())}, {}, "contains itself"),
    "recursive_indirect": ({OBS: (corpus.OBSTACLE_TYPE, corpus.recursive_indirect().encode())}, {}, "contains itself"),
    "deep": ({OBS: (corpus.OBSTACLE_TYPE, corpus.deep().encode())}, {}, "nests types more than 32 deep"),
    "amplifying": ({OBS: (corpus.OBSTACLE_TYPE, corpus.amplifying().encode())},
                   {OBS: lambda _i, _d: corpus.empty_header_payload()}, "decode steps"),
    "quadratic": ({OBS: (corpus.OBSTACLE_TYPE, corpus.quadratic().encode())},
                  {OBS: lambda _i, _d: corpus.quadratic_payload()}, "decode steps"),
    "not_utf8": ({OBS: (corpus.OBSTACLE_TYPE, b"std_msgs/Header header\n\xff\xfe uint8 x\n")}, {}, "not UTF-8"),
    "odd_type_name": ({OBS: (corpus.OBSTACLE_TYPE, (corpus.recursive_root().split("\n")[0] + "\nsanav_msgs/B b\n"
                                                     + corpus.sep("sanav_msgs/B$x", "uint8 y")).encode())},
                      {}, "not a ROS 2 type name"),
    "unparsable_line": ({OBS: (corpus.OBSTACLE_TYPE, b"std_msgs/Header header\n{{{ }}}\n")}, {}, "cannot parse line"),
    "inf_stamp": ({t.CAMERA_IMAGE: ("sensor_msgs/msg/CompressedImage", corpus.float_time(math.inf)[0].encode())},
                  {t.CAMERA_IMAGE: corpus.float_time(math.inf)[1]}, "cannot decode"),
    "nan_stamp": ({t.CAMERA_IMAGE: ("sensor_msgs/msg/CompressedImage", corpus.float_time(math.nan)[0].encode())},
                  {t.CAMERA_IMAGE: corpus.float_time(math.nan)[1]}, "cannot decode"),
    "lying_sequence": ({}, {OBS: corpus.lying_sequence}, "runs past the end"),
    "foreign_type_on_sanav_topic": ({OBS: ("evil_msgs/msg/Thing", b"uint8 x\n")}, {}, "not sanav_msgs/msg/ObstacleArray"),
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory, base: corpus.Base) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hostile_schemas")
    out = {}
    for name, (schemas, payloads, _) in CASES.items():
        path = corpus.write_log(d / f"{name}.mcap", base, schemas=schemas, payload=payloads)
        shutil.copy(GOLDEN, d / f"{name}.golden.json")
        out[name] = path
    return out


def _no_output(run: Run, out: Path) -> None:
    assert not out.exists(), (run.code, run.stderr[-500:])
    assert not list(out.parent.glob(f".{out.name}*")), list(out.parent.iterdir())


@pytest.mark.parametrize("case", sorted(CASES))
def test_replay_and_check_refuse_in_one_line(case: str, logs: dict[str, Path], tmp_path: Path) -> None:
    match = CASES[case][2]
    sanav("replay", logs[case]).assert_refused(match=match)
    if case in SOME:
        sanav("check", logs[case]).assert_refused(match=match)


SOME = ("recursive_sequence", "deep", "amplifying", "inf_stamp", "not_utf8")
"""The cases every other command is run on (all of them: the slow test below)."""


def _all_or_some() -> list[object]:
    return [c if c in SOME else pytest.param(c, marks=pytest.mark.slow) for c in sorted(CASES)]


@pytest.mark.parametrize("case", _all_or_some())
def test_stats_refuses_and_writes_nothing(case: str, logs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "report"
    run = sanav("stats", logs[case], "--out", out)
    run.assert_refused(match=CASES[case][2])
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("case", _all_or_some())
def test_info_and_recover_stay_bounded(case: str, logs: dict[str, Path], tmp_path: Path) -> None:
    """``info`` lists the topic (it decodes no message of it); ``recover`` copies messages
    undecoded: both end within the limits, without a traceback, saying what is wrong."""
    info = sanav("info", logs[case])
    assert info.code == 0 and "Traceback" not in info.stderr, info.stderr[-2000:]
    fixed = tmp_path / "fixed.mcap"
    rec = sanav("recover", logs[case], fixed)
    assert "Traceback" not in rec.stderr, rec.stderr[-2000:]
    if rec.code != 0:
        rec.assert_refused()
        _no_output(rec, fixed)

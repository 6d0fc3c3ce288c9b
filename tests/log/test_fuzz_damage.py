"""Damage anywhere in a log: the reader either reads what survives or raises one of the
project's errors — never another exception (which the CLI would show as a traceback)."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sanav_replay.config import PipelineConfig
from sanav_replay.errors import SanavError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    path = tmp_path_factory.mktemp("fuzz") / "small.mcap"
    with LogWriter(path, chunk_size_bytes=4096, flush_interval_s=None) as w:
        w.write_run_info(scenario="fuzz", trial=1, seed=0, start_time_ns=1, clock="simulated", source="test")
        w.write_config(PipelineConfig())
        w.write_calibration(b'{"x": 1}', 1)
        for i in range(40):
            stamp = 1_000_000_000 + i * 100_000_000
            w.write(t.CAMERA_IMAGE, m.CompressedFrame(stamp, bytes([i]) * 700), stamp)
            w.write(t.TRACKING_KF, m.PoseCovMsg(stamp, 0.1 * i, 1.0, 0.0, np.eye(3)), stamp)
            w.write(t.EVENTS, m.EventMsg(stamp, "tick", f"frame {i}"), stamp)
    return path.read_bytes()


def _read_everything(path: Path) -> None:
    with LogReader(path) as reader:
        reader.topics()
        reader.metadata()
        reader.counts()
        reader.time_range_ns()
        for _ in reader.messages():
            pass
        _ = reader.status


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_damage_is_read_or_a_project_error(small_log: bytes, tmp_path: Path, data: st.DataObject) -> None:
    buf = bytearray(small_log)
    kind = data.draw(st.sampled_from(["flip", "truncate", "zero_run"]))
    if kind == "flip":
        for _ in range(data.draw(st.integers(1, 4))):
            pos = data.draw(st.integers(0, len(buf) - 1))
            buf[pos] ^= 1 << data.draw(st.integers(0, 7))
    elif kind == "truncate":
        del buf[data.draw(st.integers(0, len(buf) - 1)):]
    else:
        start = data.draw(st.integers(0, len(buf) - 1))
        length = data.draw(st.integers(1, 64))
        buf[start:start + length] = bytes(min(length, len(buf) - start))
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(buf))
    with contextlib.suppress(SanavError):  # a project error is fine; anything else fails the test
        _read_everything(path)

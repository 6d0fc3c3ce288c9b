"""Streaming replay is bit-identical to the reference: every frame in memory, sorted by stamp,
decoded with ``cv2.imdecode`` and stepped through a fresh :class:`Pipeline` (the replay of
before streaming and the optimisations). A SHA-256 over every per-frame output (every field of
every :class:`StepResult`, floats and arrays bit for bit) must match on every sample log, and
on logs whose frames were written out of stamp order (the reorder window and the in-memory
fallback)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from sanav_replay import replay as replay_module
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter
from sanav_replay.pipeline import Pipeline
from sanav_replay.replay import ReplayReport, load_log, replay_log
from tests.digest import StepDigest

SAMPLES = sorted((Path(__file__).resolve().parents[2] / "sample_logs").glob("*.mcap"))


def reference_digest(path: Path) -> StepDigest:
    """The reference replay: all frames in memory, full-frame cv2 decode, a default Pipeline."""
    run = load_log(path)
    pipeline = Pipeline(run.config, run.calibration, run.task, truth_obstacles=run.obstacles_truth)
    digest = StepDigest()
    for i, frame in enumerate(run.frames):
        gray = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_GRAYSCALE)
        digest(i, pipeline.step(gray, frame.stamp_ns))
    return digest


def streamed_digest(path: Path) -> tuple[StepDigest, ReplayReport]:
    digest = StepDigest()
    report = replay_log(path, on_step=digest)
    return digest, report


def _comparable(report: ReplayReport) -> dict[str, Any]:
    data = report.to_dict(with_timing=False)
    data.pop("log")
    return data


@pytest.mark.parametrize("log", SAMPLES, ids=[p.stem for p in SAMPLES])
def test_streaming_replay_is_bit_identical_to_the_reference(log: Path) -> None:
    ref = reference_digest(log)
    got, report = streamed_digest(log)
    assert got.frames == ref.frames == report.frames > 0
    assert got.sha.hexdigest() == ref.sha.hexdigest()


def _rewrite_with_log_order(src: Path, dst: Path, order: list[int]) -> None:
    """Copy ``src`` writing its frames in ``order`` (frame k gets the log time of slot k), so
    capture stamps arrive out of order; every other message is copied as it was."""
    with LogReader(src) as reader, LogWriter(dst, flush_clock="log_time") as writer:
        for name, data in reader.metadata().items():
            writer.add_metadata(name, data)
        writer.write_calibration(reader.calibration_bytes() or b"", 0)
        items = list(reader.messages())
        frames = [it for it in items if it.topic == t.CAMERA_IMAGE]
        slots = [it.log_time_ns for it in frames]
        retimed = {id(frames[j]): slots[k] for k, j in enumerate(order)}
        out = [(retimed.get(id(it), it.log_time_ns), n, it) for n, it in enumerate(items)]
        for log_time, _, it in sorted(out, key=lambda x: (x[0], x[1])):
            writer.write(it.topic, it.msg, log_time)


@pytest.mark.parametrize("shuffle", ["swap_neighbours", "reverse"])
def test_frames_logged_out_of_stamp_order_replay_as_sorted(shuffle: str, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Neighbours swapped: within the reorder window (streamed). Reversed: far beyond it (the
    in-memory fallback). Both replay exactly as the reference (frames sorted by stamp)."""
    src = SAMPLES[0]
    with LogReader(src) as reader:
        n = reader.counts()[t.CAMERA_IMAGE]
    order = list(range(n))
    if shuffle == "swap_neighbours":
        for k in range(0, n - 1, 2):
            order[k], order[k + 1] = order[k + 1], order[k]
    else:
        order.reverse()
    shuffled = tmp_path / "shuffled.mcap"
    _rewrite_with_log_order(src, shuffled, order)
    fallbacks = []
    real = replay_module._replay

    def spy(*args: Any, **kwargs: Any) -> ReplayReport:
        fallbacks.append(kwargs["in_memory"])
        return real(*args, **kwargs)

    monkeypatch.setattr(replay_module, "_replay", spy)
    got, report = streamed_digest(shuffled)
    assert fallbacks == ([False] if shuffle == "swap_neighbours" else [False, True])
    assert got.sha.hexdigest() == reference_digest(shuffled).sha.hexdigest() == reference_digest(src).sha.hexdigest()
    assert _comparable(report) == _comparable(replay_log(src))


def test_replay_keeps_no_per_frame_filter_history(monkeypatch: pytest.MonkeyPatch) -> None:
    """The tracker's RTS history grows with the run; replay turns it off (flat memory)."""
    pipelines: list[Pipeline] = []
    real_init = Pipeline.__init__

    def init(self: Pipeline, *args: Any, **kwargs: Any) -> None:
        real_init(self, *args, **kwargs)
        pipelines.append(self)

    monkeypatch.setattr(Pipeline, "__init__", init)
    report = replay_log(SAMPLES[0])
    assert report.frames > 50 and len(pipelines) == 1
    assert pipelines[0].tracker.history_cv == [] and pipelines[0].tracker.history_ekf == []

"""The Rerun sink's file recordings: the small per-frame streams kept as columns and the
whole-run series sent column-wise hold exactly the rows the frame-by-frame calls write, and a
file recording's chunks end at the sink's periodic flush (not on the SDK's clock), so the chunk
count, which the file sink indexes in memory until it closes, grows with frames /
FLUSH_EVERY_FRAMES (images) and frames / COLUMN_FRAMES (the rest) only."""

from __future__ import annotations

import json
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay import rerun_adapter
from sanav_replay.rerun_adapter import RECORDED, RerunSink
from sanav_replay.world import Pose2D

T0_NS = 1_767_225_600_000_000_000
PERIOD_NS = 33_333_333


def _rows(rrd: Path) -> dict[str, list[str]]:
    """Per entity of the recording, its rows (timelines and components, not the random row
    ids) as sorted JSON lines; the blueprint and the recording properties are left out."""
    import rerun.chunk as rc

    rows: dict[str, list[str]] = defaultdict(list)
    for chunk in rc.RrdReader(rrd).stream():
        if not str(chunk.entity_path).startswith(("/camera", "/world", f"/{RECORDED}", "/replayed")):
            continue
        batch = chunk.to_record_batch()
        names = sorted(n for n in batch.schema.names if "RowId" not in n)
        columns = {n: batch.column(n).cast("int64").to_pylist() if n == "log_time" else batch.column(n).to_pylist()
                   for n in names}
        for i in range(batch.num_rows):
            rows[str(chunk.entity_path)].append(json.dumps({n: columns[n][i] for n in names}, sort_keys=True))
    return {entity: sorted(r) for entity, r in rows.items()}


def _chunks(rrd: Path) -> Counter[str]:
    import rerun.chunk as rc

    return Counter(str(chunk.entity_path) for chunk in rc.RrdReader(rrd).stream())


finite_or_nan = st.one_of(st.floats(-5.0, 5.0, allow_nan=False), st.just(float("nan")))


@settings(max_examples=8, deadline=None)
@given(data=st.lists(st.tuples(finite_or_nan, finite_or_nan, finite_or_nan), min_size=1, max_size=40),
       first=st.integers(0, 1000))
def test_series_sent_column_wise_hold_the_rows_of_frame_by_frame_logging(
        tmp_path_factory: pytest.TempPathFactory, data: list[tuple[float, float, float]], first: int) -> None:
    values = np.array(data, dtype=np.float64)
    frames = np.arange(first, first + len(values))
    times = T0_NS + frames * PERIOD_NS
    ok = np.all(np.isfinite(values[:, :2]), axis=1)
    out = tmp_path_factory.mktemp("series")

    by_frame = RerunSink(out / "by_frame.rrd", column_frames=0)
    for i, (frame, stamp) in enumerate(zip(frames, times, strict=True)):
        by_frame.set_frame(int(frame), int(stamp))
        by_frame.log_scalar(RECORDED, "error_pct/kf", values[i, 2])
        if ok[i]:
            by_frame.log_wheels(RECORDED, values[i, 0], values[i, 1])
            by_frame.log_kf_point(RECORDED, values[i, :2])
            by_frame.log_truth(Pose2D(values[i, 0], values[i, 1], 0.0))
    by_frame.close()

    columns = RerunSink(out / "columns.rrd")
    with mock.patch.object(rerun_adapter, "COLUMN_FRAMES", 7):  # sent 7 rows at a time
        columns.log_scalar_series(RECORDED, "error_pct/kf", frames, times, values[:, 2])
        columns.log_wheels_series(RECORDED, frames[ok], times[ok], values[ok, :2])
        columns.log_kf_series(RECORDED, frames[ok], times[ok], values[ok, :2])
        columns.log_truth_series(frames[ok], times[ok], values[ok, :2])
    columns.close()

    expected = _rows(out / "by_frame.rrd")
    assert _rows(out / "columns.rrd") == expected
    assert len(expected.get(f"/{RECORDED}/world/track/kf", [])) == int(ok.sum())
    assert len(expected.get(f"/{RECORDED}/plots/error_pct/kf", [])) == int(np.isfinite(values[:, 2]).sum())


def _log_frames(sink: RerunSink, frames: list[dict[str, Any]], *, sleep_s: float = 0.0) -> None:
    for i, f in enumerate(frames):
        sink.set_frame(i, T0_NS + i * PERIOD_NS)
        sink.log_image(f["jpeg"])
        sink.log_track("replayed", detection_box_px=f["box"], klt_points_px=f["klt_px"], klt_xy_m=f["klt_m"],
                       kf_xy_m=f["kf"], kf_cov_xy=f["cov"], estimate=f["estimate"])
        sink.log_wheels("replayed", *f["wheels"])
        sink.log_scalar("replayed", "velocity_m_per_frame", f["speed"])
        time.sleep(sleep_s)
    sink.close()


coord = st.floats(-3.0, 3.0, allow_nan=False)
frame_st = st.fixed_dictionaries({
    "jpeg": st.binary(min_size=1, max_size=64),
    "box": st.none() | st.tuples(coord, coord, st.floats(0.0, 50.0), st.floats(0.0, 50.0)),
    "klt_px": st.lists(st.tuples(coord, coord), max_size=5).map(lambda p: np.array(p, dtype=float).reshape(-1, 2)),
    "klt_m": st.none() | st.just(np.array([np.nan, np.nan])) | st.tuples(coord, coord).map(np.array),
    "kf": st.tuples(coord, coord).map(np.array),
    "cov": st.tuples(st.floats(0.0, 1.0), st.floats(-0.5, 0.5), st.floats(0.0, 1.0)).map(
        lambda c: np.array([[c[0], c[1]], [c[1], c[2]]])),
    "estimate": st.none() | st.tuples(coord, coord, st.floats(-3.2, 3.2)).map(lambda p: Pose2D(*p)),
    "wheels": st.tuples(coord, coord),
    "speed": finite_or_nan,
})


@settings(max_examples=8, deadline=None)
@given(frames=st.lists(frame_st, min_size=1, max_size=30), every=st.integers(1, 12))
def test_per_frame_streams_kept_as_columns_hold_the_rows_logged_one_by_one(
        tmp_path_factory: pytest.TempPathFactory, frames: list[dict[str, Any]], every: int) -> None:
    out = tmp_path_factory.mktemp("columns")
    _log_frames(RerunSink(out / "rows.rrd", column_frames=0), frames)
    _log_frames(RerunSink(out / "columns.rrd", column_frames=every), frames)
    expected = _rows(out / "rows.rrd")
    assert _rows(out / "columns.rrd") == expected
    assert len(expected["/replayed/camera/detection"]) == len(frames)
    assert len(expected["/replayed/world/track/kf_covariance"]) == len(frames)


def test_file_recording_chunks_end_at_the_periodic_flush_not_on_a_clock(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """400 frames over >= 1.2 s: the SDK's default 200 ms tick would cut every entity into six
    chunks or more; the file recording cuts the images at every FLUSH_EVERY_FRAMES frames and
    sends each small stream every ``column_frames`` frames."""
    monkeypatch.setattr(RerunSink, "FLUSH_EVERY_FRAMES", 200)
    frame = {"jpeg": bytes(range(256)) * 8, "box": None, "klt_px": np.zeros((3, 2)), "klt_m": np.array([0.5, 0.5]),
             "kf": np.array([0.5, 0.5]), "cov": np.eye(2) * 0.01, "estimate": Pose2D(0.5, 0.5, 0.0),
             "wheels": (0.1, -0.1), "speed": 0.01}
    start = time.monotonic()
    _log_frames(RerunSink(tmp_path / "run.rrd", column_frames=150), [frame] * 400, sleep_s=0.003)
    assert time.monotonic() - start >= 1.2
    chunks = _chunks(tmp_path / "run.rrd")
    # images: the flushes before frames 199 and 399 and the one at close (frames 0-198, 199-398, 399)
    assert chunks["/camera/image"] == 3, chunks
    # the rest: sent before frames 150 and 300 and at close
    for entity in ("/replayed/plots/wheels/left_rad_s", "/replayed/world/track/kf", "/replayed/camera/detection",
                   "/replayed/camera/klt_points", "/replayed/world/track/pose_estimate"):
        assert chunks[entity] == 3, (entity, chunks)

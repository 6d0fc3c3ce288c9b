"""The replay engine on real logs: determinism, agreement with the recording, Rerun output,
damaged logs, overrides, and the CLI around it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sanav_replay.cli import main
from sanav_replay.errors import MissingTopicError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter
from sanav_replay.replay import load_log, replay_log


def test_two_replays_are_identical_and_match_the_recording(case1_log: Path) -> None:
    a = replay_log(case1_log)
    b = replay_log(case1_log)
    assert a.to_dict(with_timing=False) == b.to_dict(with_timing=False)
    with LogReader(case1_log) as reader:
        assert a.state == reader.metadata()[t.METADATA_RECORDER]["end_state"]  # how the live run ended
    assert all(p.identical for p in a.plans), a.plans
    series = {s.name: s for s in a.series}
    assert series["wheel_commands"].frames_compared == a.frames
    assert series["wheel_commands"].max_abs_diff == 0.0
    assert series["klt_track"].max_abs_diff <= 1e-6
    assert series["kf_track"].max_abs_diff <= 1e-6
    assert a.obstacles is not None and a.obstacles.matched == a.obstacles.recorded_count == 2
    assert a.obstacles.min_iou > 0.999
    nodes = len(a.replayed_plans["shape_aware"])
    assert a.node_errors is not None and a.node_errors.nodes_total == nodes
    assert len(a.node_errors.klt_pct) == (nodes if a.state == "done" else a.node_errors.nodes_reached) >= 1
    # against simulator ground truth the tracks are centimetre-accurate
    assert a.node_errors.kf_truth_rmse_m < 0.02


def test_rrd_holds_expected_entities_and_verifies(case1_log: Path, tmp_path: Path) -> None:
    import rerun.chunk as rc

    rrd = tmp_path / "case1.rrd"
    report = replay_log(case1_log, rrd_path=rrd)
    reader = rc.RrdReader(rrd)
    assert len(reader.blueprints()) == 1, "the file opens on its own layout"
    rows: Counter[str] = Counter()
    for chunk in reader.stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    n = report.frames
    for path in ("/camera/image", "/replayed/world/track/kf", "/replayed/world/track/klt",
                 "/recorded/world/track/kf", "/world/ground_truth", "/replayed/plots/wheels/left_rad_s",
                 "/replayed/plots/velocity_m_per_frame", "/replayed/plots/error_pct/kf"):
        assert rows[path] >= n - 1, (path, rows[path])
    for path in ("/replayed/world/plan/astar", "/replayed/world/plan/shape_aware", "/replayed/world/plan/smoothed",
                 "/recorded/world/plan/smoothed", "/replayed/world/grid", "/replayed/world/blocked_gaps",
                 "/replayed/camera/threshold", "/replayed/camera/eroded", "/replayed/camera/clusters",
                 "/world/map", "/world/obstacles_truth"):
        assert rows[path] >= 1, path
    rerun = Path(sys.executable).with_name("rerun")
    proc = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def _rrd_components(rrd: Path, entity: str) -> dict[str, list[object]]:
    """Every component column of one entity of an .rrd, rows in file order (frame sorted)."""
    import rerun.chunk as rc

    out: dict[str, list[tuple[int, object]]] = {}
    for chunk in rc.RrdReader(rrd).stream():
        if str(chunk.entity_path) != entity:
            continue
        batch = chunk.to_record_batch()
        frames = batch.column("frame").to_pylist() if "frame" in batch.schema.names else [0] * batch.num_rows
        for name in batch.schema.names:
            out.setdefault(name, []).extend(zip(frames, batch.column(name).to_pylist(), strict=True))
    return {name: [v for _, v in sorted(rows, key=lambda fv: fv[0])] for name, rows in out.items()}


def test_rrd_recorded_side_holds_what_the_log_recorded(case1_log: Path, tmp_path: Path) -> None:
    """The ``recorded/`` side beside the replayed one: the log's own detection boxes, KLT points
    and track, grid and blocked cells, read back from the .rrd and compared with the log."""
    rrd = tmp_path / "case1.rrd"
    replay_log(case1_log, rrd_path=rrd)
    with LogReader(case1_log) as reader:
        det = [msg for _, msg in sorted((i.msg.stamp_ns, i.msg) for i in reader.messages(topics=[t.TRACKING_DETECTION]))]
        klt = [msg for _, msg in sorted((i.msg.stamp_ns, i.msg) for i in reader.messages(topics=[t.TRACKING_KLT]))]
        grid = next(i.msg for i in reader.messages(topics=[t.MAP_GRID]))
        blocked = next(i.msg for i in reader.messages(topics=[t.MAP_BLOCKED_GAPS]))
    boxes = _rrd_components(rrd, "/recorded/camera/detection")["Boxes2D:half_sizes"]
    assert len(boxes) == len(det) == json.loads(case1_log.with_name("case1_trial1.golden.json").read_text())["frames"]
    for got, msg in zip(boxes, det, strict=True):
        assert (len(got) if got else 0) == int(msg.found)  # no detection: the box is cleared
        if msg.found:
            assert np.allclose(np.asarray(got[0]) * 2, msg.bbox_px[2:])
    points = _rrd_components(rrd, "/recorded/camera/klt_points")["Points2D:positions"]
    assert [len(p or ()) for p in points] == [len(k.points_px) for k in klt]
    assert np.allclose(np.asarray(points[100]), klt[100].points_px)
    track = _rrd_components(rrd, "/recorded/world/track/klt")["Points2D:positions"]
    valid = [k for k in klt if k.valid]
    assert len(track) == len(valid) and np.allclose(np.asarray(track[50][0]) * [1, -1], valid[50].position_floor_m)
    for entity, msg in (("grid", grid), ("blocked_gaps", blocked)):
        (cells,) = _rrd_components(rrd, f"/recorded/world/{entity}")["Boxes2D:centers"]
        assert len(cells) == int(msg.occupied.sum()) > 0, entity
    (rec_gaps,) = _rrd_components(rrd, "/recorded/world/closed_gaps")["LineStrips2D:labels"]
    (rep_gaps,) = _rrd_components(rrd, "/replayed/world/closed_gaps")["LineStrips2D:labels"]
    widths = [sorted(label.split(" (")[0] for label in labels) for labels in (rec_gaps, rep_gaps)]
    assert widths[0] == widths[1] and all(w.endswith(" m") for w in widths[0]) and widths[0]


def test_rrd_of_a_run_without_a_path_shows_why(sample_logs: Path, tmp_path: Path) -> None:
    """No plan, so no grid in the log: both sides still draw the grid, the cells the closed gaps
    fill and each closed gap labelled with its width -- the gaps the report names."""
    from analysis.collect import tables_from_log

    log = sample_logs / "nopath_trial1.mcap"
    rrd = tmp_path / "nopath.rrd"
    report = replay_log(log, rrd_path=rrd)
    assert report.no_path_reason
    _, geometry = tables_from_log(log)
    widths = sorted(f"{g.width_m:.2f} m" for g in geometry.blocked_gaps)
    assert widths
    for side in ("recorded", "replayed"):
        for entity in ("grid", "blocked_gaps"):
            (cells,) = _rrd_components(rrd, f"/{side}/world/{entity}")["Boxes2D:centers"]
            assert len(cells) > 0, (side, entity)
        (labels,) = _rrd_components(rrd, f"/{side}/world/closed_gaps")["LineStrips2D:labels"]
        assert sorted(label.split(" (")[0] for label in labels) == widths, side


def _rrd_rows(rrd: Path) -> tuple[Counter[str], dict[int, set[int]]]:
    """Rows per entity of an .rrd's recording, and the ``log_time`` values (ns) seen per frame."""
    import rerun.chunk as rc

    rows: Counter[str] = Counter()
    times: dict[int, set[int]] = {}
    for chunk in rc.RrdReader(rrd).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
        batch = chunk.to_record_batch()
        if "frame" in batch.schema.names and "log_time" in batch.schema.names:
            stamps = batch.column("log_time").cast("int64").to_pylist()
            for frame, stamp in zip(batch.column("frame").to_pylist(), stamps, strict=True):
                times.setdefault(frame, set()).add(stamp)
    return rows, times


def test_rrd_rows_per_entity_are_exact_and_log_time_is_the_logs_clock(case1_log: Path, tmp_path: Path) -> None:
    """Every entity's row count (per-frame streams one row a frame, whole-run series one a
    frame, context once) and the ``log_time`` timeline: the log time of each frame, the same
    for every entity (not the wall clock of the replay)."""
    rrd = tmp_path / "case1.rrd"
    report = replay_log(case1_log, rrd_path=rrd)
    rows, times = _rrd_rows(rrd)
    with LogReader(case1_log) as reader:
        frame_log_times = [item.log_time_ns for item in reader.messages(topics=[t.CAMERA_IMAGE])]
        recorded_events = sum(1 for _ in reader.messages(topics=[t.EVENTS]))
    n = report.frames
    assert n == len(frame_log_times) == json.loads(case1_log.with_name("case1_trial1.golden.json").read_text())["frames"]
    per_frame = ["/camera/image", "/world/ground_truth",
                 *(f"/{side}/camera/{e}" for side in ("replayed", "recorded") for e in ("detection", "klt_points")),
                 *(f"/{side}/world/track/{e}" for side in ("replayed", "recorded") for e in ("kf", "klt")),
                 *(f"/replayed/world/track/{e}" for e in ("kf_covariance", "pose_estimate")),
                 *(f"/{side}/plots/{e}" for side in ("replayed", "recorded")
                   for e in ("wheels/left_rad_s", "wheels/right_rad_s", "error_pct/kf")),
                 "/replayed/plots/clearance/body_m", "/replayed/plots/clearance/required_m"]
    once = ["/world/map", "/world/goal", "/world/obstacles_truth", "/__properties",
            *(f"/replayed/camera/{e}" for e in ("threshold", "eroded", "clusters", "obstacles")),
            *(f"/{side}/world/{e}" for side in ("replayed", "recorded")
              for e in ("obstacles", "plan/astar", "plan/shape_aware", "plan/smoothed", "grid", "blocked_gaps",
                        "closed_gaps"))]
    expected = {**dict.fromkeys(per_frame, n), **dict.fromkeys(once, 1),
                "/replayed/plots/velocity_m_per_frame": n - 1, "/recorded/plots/velocity_m_per_frame": n - 1,
                "/replayed/events": len(report.events), "/recorded/events": recorded_events}
    recording = {e: c for e, c in rows.items() if e in expected or not e.startswith(("/view", "/container"))
                 and e not in ("/viewport", "/time_panel", "/selection_panel", "/blueprint_panel", "/top_panel")}
    assert recording == expected
    assert sorted(times) == list(range(n))
    assert all(times[i] == {frame_log_times[i]} for i in range(n)), "log_time must be the log's time of the frame"


def test_override_that_blocks_every_gap_reports_no_path(case1_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["replay", str(case1_log), "--set", "planner.margin_m=0.5"])
    out = capsys.readouterr().out
    assert code == 0
    assert "no_path" in out and "no path:" in out and "narrower than robot 0.30 m + margin 0.50 m" in out


def test_unknown_override_is_a_usage_error(case1_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(case1_log), "--set", "planner.nope=1"]) == 2
    err = capsys.readouterr().err
    assert "unknown parameter 'planner.nope'" in err and "planner.margin_m" in err
    assert "Traceback" not in err


def test_json_output_has_timing_under_its_own_key(case1_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(case1_log), "--json", "--to", "3"]) == 0
    data = json.loads(capsys.readouterr().out)
    log = data["logs"][0]
    assert set(log["timing"]) >= {"decode_s", "pipeline_s", "frames_per_s"}
    assert log["frames"] < 40  # --to 3 s at 10 fps


def test_truncated_log_replays_what_is_readable(case1_log: Path, tmp_path: Path) -> None:
    data = case1_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    report = replay_log(cut)
    full = load_log(case1_log)
    assert 0 < report.frames < len(full.frames)
    assert not report.complete_log and "no summary" in report.damage
    assert all(p.identical for p in report.plans)


def test_bit_flipped_chunk_is_skipped_and_reported(case1_log: Path, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    data = bytearray(case1_log.read_bytes())
    with case1_log.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    middle = chunks[len(chunks) // 2]
    data[middle.chunk_start_offset + middle.chunk_length // 2] ^= 0xFF  # inside a chunk's records
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(data))
    report = replay_log(flipped)
    assert report.damage and report.frames < len(load_log(case1_log).frames)


@pytest.mark.parametrize("content", [b"", b"not an mcap file at all", None])
def test_unusable_logs_exit_3_with_one_line(case1_log: Path, tmp_path: Path, content: bytes | None,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(case1_log.read_bytes()[:200] if content is None else content)
    assert main(["replay", str(bad)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.mcap" in err[0] and "Traceback" not in err[0]


def test_log_without_frames_is_a_clear_error(case1_log: Path, tmp_path: Path) -> None:
    empty = tmp_path / "noframes.mcap"
    with LogReader(case1_log) as reader, LogWriter(empty) as writer:
        for name, data in reader.metadata().items():
            writer.add_metadata(name, data)
        writer.write_calibration(reader.calibration_bytes() or b"", 0)
        writer.write(t.EVENTS, m.EventMsg(1, "note", "no camera"), 1)
    with pytest.raises(MissingTopicError, match="has no camera frames"):
        load_log(empty)


def test_batch_replay_with_jobs_matches_serial(sample_logs: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    logs = [sample_logs / "case1_trial1.mcap", sample_logs / "nopath_trial1.mcap"]
    assert main(["replay", *map(str, logs), "--json"]) == 0
    serial = json.loads(capsys.readouterr().out)
    assert main(["replay", *map(str, logs), "--json", "--jobs", "2"]) == 0
    parallel = json.loads(capsys.readouterr().out)
    for a, b in zip(serial["logs"], parallel["logs"], strict=True):
        a.pop("timing"), b.pop("timing")
        assert a == b


def test_sanav_check_passes_on_sample_logs_and_fails_when_golden_moves(
        sample_logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(sample_logs), "--jobs", "2"]) == 0
    assert "0 moved" in capsys.readouterr().out
    work = tmp_path / "logs"
    work.mkdir()
    shutil.copy(sample_logs / "case1_trial1.mcap", work)
    golden = json.loads((sample_logs / "case1_trial1.golden.json").read_text())
    golden["node_errors"]["kf_pct"][-1] += 0.5
    golden["plans"]["shape_aware"][-1][0] += 0.01
    (work / "case1_trial1.golden.json").write_text(json.dumps(golden))
    assert main(["check", str(work)]) == 1
    out = capsys.readouterr().out
    assert "MOVED" in out and "kf error %" in out and "plan shape_aware" in out


def test_check_without_golden_is_bad_input(case1_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shutil.copy(case1_log, tmp_path / "x.mcap")
    assert main(["check", str(tmp_path)]) == 3
    assert "--update-golden" in capsys.readouterr().err


def test_recorded_streams_align_with_frames(case1_log: Path) -> None:
    run = load_log(case1_log)
    assert len(run.frames) == len(run.wheels_rad_s) == len(run.klt_status)
    assert run.truth is not None and np.isfinite(run.truth).all()
    stamps = [f.stamp_ns for f in run.frames]
    assert stamps == sorted(stamps)


SAMPLE_TRIALS = [f"case{c}_trial{t}" for c in (1, 2) for t in (1, 2, 3)]
KF_TOLERANCE_OVER_KLT = 1.15
"""In any one trial the KF's RMSE may exceed raw KLT's by at most 15 %: the frame-rate claim is
statistical (KF <= KLT in >= 90 % of the validation trials, tests/tracking/test_tracker_fps.py),
so a single trial may go either way, but never by much."""


def _truth_rmse_m(log: Path) -> tuple[float, float]:
    """(KLT, KF) RMSE against the recorded truth, metres."""
    from sanav_replay import metrics

    run = load_log(log)
    assert run.truth is not None
    return metrics.rmse_m(run.klt_xy_m, run.truth[:, :2]), metrics.rmse_m(run.kf_xy_m, run.truth[:, :2])


@pytest.mark.parametrize("name", SAMPLE_TRIALS)
def test_tracking_against_ground_truth_on_sample_logs(sample_logs: Path, name: str) -> None:
    """Issue 5's bar on the shipped trials: KLT <= 2 % and KF <= 1 % of sqrt(U V) at every node
    against ground truth, and the KF within ``KF_TOLERANCE_OVER_KLT`` of raw KLT over the run."""
    from sanav_replay import metrics

    run = load_log(sample_logs / f"{name}.mcap")
    assert run.truth is not None
    nodes = run.plans["shape_aware"]
    klt = metrics.truth_node_errors(nodes, run.klt_xy_m, run.truth[:, :2], run.task.map_size_m)
    kf = metrics.truth_node_errors(nodes, run.kf_xy_m, run.truth[:, :2], run.task.map_size_m)
    assert np.nanmax(klt.error_pct) <= 2.0
    assert np.nanmax(kf.error_pct) <= 1.0
    klt_rmse, kf_rmse = _truth_rmse_m(sample_logs / f"{name}.mcap")
    assert kf_rmse <= KF_TOLERANCE_OVER_KLT * klt_rmse, (kf_rmse, klt_rmse)


def test_kf_is_closer_to_the_truth_than_klt_in_most_sample_trials(sample_logs: Path) -> None:
    """Over the six shipped trials the KF beats raw KLT (RMSE against truth) in at least four,
    and on average: the filter earns its place on the data a user first sees."""
    pairs = [_truth_rmse_m(sample_logs / f"{name}.mcap") for name in SAMPLE_TRIALS]
    wins = sum(kf < klt for klt, kf in pairs)
    assert wins >= 4, pairs
    assert sum(kf for _, kf in pairs) < sum(klt for klt, _ in pairs), pairs


def test_frames_of_the_wrong_size_are_one_clear_error(case1_log: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """A log whose frames do not match its calibration's image size (e.g. the camera was
    switched to 320x240 after calibrating): exit 3 and one line naming both sizes."""
    import cv2

    small = tmp_path / "small_frames.mcap"
    with LogReader(case1_log) as reader, LogWriter(small) as writer:
        for name, data in reader.metadata().items():
            writer.add_metadata(name, data)
        writer.write_calibration(reader.calibration_bytes() or b"", 0)
        for item in reader.messages(topics=[t.CAMERA_IMAGE]):
            gray = cv2.imdecode(np.frombuffer(item.msg.data, np.uint8), cv2.IMREAD_GRAYSCALE)
            ok, buf = cv2.imencode(".jpg", cv2.resize(gray, (320, 240)))
            writer.write(t.CAMERA_IMAGE, m.CompressedFrame(item.msg.stamp_ns, buf.tobytes()), item.log_time_ns)
    assert main(["replay", str(small)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "320x240" in err[0] and "640x480" in err[0], err


def test_load_log_without_images_keeps_every_stream_but_the_jpegs(case1_log: Path) -> None:
    full = load_log(case1_log)
    light = load_log(case1_log, images=False)
    assert light.frames == [] and len(full.frames) == len(light.stamps_ns) > 50
    assert np.array_equal(light.stamps_ns, [f.stamp_ns for f in full.frames])
    assert light.frame_log_times_ns == full.frame_log_times_ns
    for name in ("wheels_rad_s", "klt_xy_m", "kf_xy_m", "truth"):
        assert np.array_equal(getattr(light, name), getattr(full, name), equal_nan=True), name
    assert light.klt_status == full.klt_status and light.events == full.events
    assert light.plans.keys() == full.plans.keys()


def test_an_undecodable_frame_names_itself_and_leaves_no_rrd(
        case1_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A JPEG that passes the CRC but does not decode: exit 3, one line naming the frame; nothing
    is left under the .rrd's name, nor beside it (docs/untrusted-input.md, "Outputs")."""
    bad = tmp_path / "bad_frame.mcap"
    with LogReader(case1_log) as reader, LogWriter(bad) as writer:
        for name, data in reader.metadata().items():
            writer.add_metadata(name, data)
        writer.write_calibration(reader.calibration_bytes() or b"", 0)
        k = 0
        for item in reader.messages():
            msg = item.msg
            if item.topic == t.CAMERA_IMAGE:
                if k == 40:
                    msg = m.CompressedFrame(msg.stamp_ns, b"\xff\xd8 not a jpeg")
                k += 1
            writer.write(item.topic, msg, item.log_time_ns)
    rrd = tmp_path / "bad.rrd"
    assert main(["replay", str(bad), "--rrd", str(rrd)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frame 40 (at " in err[0] and "cannot be decoded" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad_frame.mcap"]

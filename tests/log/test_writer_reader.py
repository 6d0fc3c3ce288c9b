"""Writer and reader: metadata, config, calibration, filters, order, determinism, foreign files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.writer import Writer

from sanav_replay.config import PipelineConfig
from sanav_replay.errors import MissingTopicError, RecorderError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.inspect import summarize_log
from sanav_replay.log.reader import ForeignMessage, LogReader
from sanav_replay.log.writer import LogWriter, flatten_config
from tests.log.conftest import EPOCH_NS, FRAME_NS, jpeg_frame, run_cli, write_sample_log


def test_metadata_config_and_calibration_read_back(sample_log: Path) -> None:
    with LogReader(sample_log) as r:
        assert r.status.intact
        run = r.run_info()
        assert run["scenario"] == "case1" and run["clock"] == "simulated" and run["seed"] == "7"
        assert r.config() == PipelineConfig()
        assert r.calibration_bytes() == b'{"rms_px": 0.1}'
        assert [a.media_type for a in r.attachments()] == [t.MEDIA_TYPE_JSON]
        assert r.counts()[t.CAMERA_IMAGE] == 31 and r.counts()[t.CMD_VEL] == 31
        assert all(info.known for info in r.topics())


def test_non_default_config_survives_flattening(tmp_path: Path) -> None:
    cfg = PipelineConfig().with_overrides(["planner.margin_m=0.08", "tracker.kalman_model=unicycle",
                                           "planner.shape_aware=false", "detection.threshold=180"])
    flat = flatten_config(cfg)
    assert flat["planner.margin_m"] == "0.08" and all(isinstance(v, str) for v in flat.values())
    with LogWriter(tmp_path / "c.mcap") as w:
        w.write_config(cfg)
    with LogReader(tmp_path / "c.mcap") as r:
        assert r.config() == cfg


def test_messages_are_in_log_time_order_and_filter_by_topic_and_time(sample_log: Path) -> None:
    with LogReader(sample_log) as r:
        times = [lm.log_time_ns for lm in r.messages()]
        assert times == sorted(times)
        frames = list(r.messages([t.CAMERA_IMAGE], start_ns=EPOCH_NS + 5 * FRAME_NS,
                                 end_ns=EPOCH_NS + 10 * FRAME_NS))
    assert [f.msg.stamp_ns for f in frames] == [EPOCH_NS + i * FRAME_NS for i in range(5, 10)]
    assert all(isinstance(f.msg, m.CompressedFrame) for f in frames)


def test_out_of_order_log_times_come_back_sorted(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "o.mcap", chunk_size_bytes=200) as w:
        for ns in (50, 10, 40, 20, 30, 5):
            w.write_event(m.EventMsg(ns, "k"), ns)
    with LogReader(tmp_path / "o.mcap") as r:
        assert [lm.log_time_ns for lm in r.messages()] == [5, 10, 20, 30, 40, 50]


def test_log_time_flushing_is_deterministic(tmp_path: Path) -> None:
    a = write_sample_log(tmp_path / "a.mcap", flush_clock="log_time", flush_interval_s=0.1)
    b = write_sample_log(tmp_path / "b.mcap", flush_clock="log_time", flush_interval_s=0.1)
    assert a.read_bytes() == b.read_bytes()
    with LogReader(a) as r:
        assert r.status.intact and r.message_count == 18 + 2 * 30
        assert len([b for b in r._blocks]) >= 8  # a chunk per 0.1 s of log time


def test_header_is_on_disk_at_open_and_chunks_flush_on_a_timer(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    w = LogWriter(path, flush_interval_s=0.05)
    try:
        assert path.stat().st_size > 8
        w.write_frame(m.CompressedFrame(EPOCH_NS, jpeg_frame()), EPOCH_NS)
        size = path.stat().st_size
        import time

        deadline = time.monotonic() + 2.0
        while path.stat().st_size == size and time.monotonic() < deadline:
            time.sleep(0.01)
        with LogReader(path) as r:  # the idle producer's frame is on disk without close()
            assert not r.status.complete and r.message_count == 1
    finally:
        w.close()


def test_writer_rejects_wrong_types_and_bad_metadata(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "x.mcap") as w:
        with pytest.raises(MissingTopicError, match="carries CompressedFrame"):
            w.write(t.CAMERA_IMAGE, m.TwistMsg(0, 0.0, 0.0), 0)
        with pytest.raises(MissingTopicError, match="not a sanav log topic"):
            w.write("/nope", m.TwistMsg(0, 0.0, 0.0), 0)
        with pytest.raises(RecorderError, match="not strings"):
            w.add_metadata("x", {"a": 1})  # type: ignore[dict-item]
        with pytest.raises(RecorderError, match="clock"):
            w.write_run_info(scenario="s", trial=1, seed=1, start_time_ns=0, clock="cpu", source="x")
    with pytest.raises(RecorderError, match="cannot create"):
        LogWriter(tmp_path / "missing" / "x.mcap")


def test_foreign_mcap_is_listed_and_readable(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        sid = w.register_schema("Pose", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/pose", "json", sid)
        for i in range(10):
            w.add_message(cid, log_time=i * 10**8, publish_time=i * 10**8, data=json.dumps({"i": i}).encode())
        w.finish()
    with LogReader(path) as r:
        (info,) = r.topics()
        assert (info.name, info.msgtype, info.count, info.known) == ("/pose", "Pose", 10, False)
        msgs = list(r.messages())
        assert isinstance(msgs[3].msg, ForeignMessage) and json.loads(msgs[3].msg.data) == {"i": 3}
    summary = summarize_log(path)
    assert summary.intact and summary.topics[0].rate_hz == pytest.approx(10.0)
    code, out, _ = run_cli(["info", str(path), "--json"], capsys)
    assert code == 0 and json.loads(out)["topics"][0]["name"] == "/pose"


def test_info_drop_count_is_the_recorders_and_jitter_is_no_drop(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A live source's capture stamps jitter (one interval 1.6 periods, the next 0.4): no frame is
    lost, and the recorder counted 0 drops; ``info`` must say 0, not one per long interval."""
    path = tmp_path / "jitter.mcap"
    offsets = [0.0, 1.0, 2.6, 3.0, 4.0, 5.6, 6.0, 7.0, 8.55, 9.0]  # 10 frames over 9 periods
    with LogWriter(path) as w:
        w.write_config(PipelineConfig())
        for k in offsets:
            stamp = EPOCH_NS + int(k * FRAME_NS)
            w.write_frame(m.CompressedFrame(stamp, b"jpg"), stamp + 3_000_000)
        w.add_metadata(t.METADATA_RECORDER, {"frames": "10", "dropped_total": "0"})
    code, out, _ = run_cli(["info", str(path)], capsys)
    assert code == 0 and "0 dropped (recorder)" in out and "~" not in out.split("nominal")[1].split("\n")[0]
    (frames,) = json.loads(run_cli(["info", str(path), "--json"], capsys)[1])["frames"]
    assert frames["dropped_frames_est"] == 0 and frames["recorder_dropped"] == 0
    # what the recorder dropped is its count, the stamps' shortfall beside it
    path2 = tmp_path / "drops_recorded.mcap"
    with LogWriter(path2) as w:
        w.write_config(PipelineConfig())
        for i in [0, 1, 2, 3, 5, 6, 9, 10]:
            stamp = EPOCH_NS + i * FRAME_NS
            w.write_frame(m.CompressedFrame(stamp, b"jpg"), stamp + 3_000_000)
        w.add_metadata(t.METADATA_RECORDER, {"dropped_total": "2", f"dropped.{t.CAMERA_IMAGE}": "2"})
    out = run_cli(["info", str(path2)], capsys)[1]
    assert "2 dropped (recorder); ~3 missing by the stamps" in out


def test_info_reports_frames_rates_and_drops(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "drops.mcap"
    with LogWriter(path) as w:
        w.write_config(PipelineConfig())
        for i in [0, 1, 2, 3, 5, 6, 9, 10]:  # 1 + 2 frames missing at 30 fps
            stamp = EPOCH_NS + i * FRAME_NS
            w.write_frame(m.CompressedFrame(stamp, b"jpg"), stamp + 3_000_000)
    code, out, _ = run_cli(["info", str(path)], capsys)
    assert code == 0
    assert "~3 dropped" in out and "nominal 30.00 fps (metadata)" in out and "publish time" in out
    data = json.loads(run_cli(["info", str(path), "--json"], capsys)[1])
    (frames,) = data["frames"]
    assert frames["dropped_frames_est"] == 3
    assert frames["max_interval_s"] == pytest.approx(3 * FRAME_NS / 1e9)

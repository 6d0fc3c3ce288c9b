"""Logs in object storage: a real S3 endpoint on loopback (moto's standalone server), read with
ranged reads; a missing key and truncated objects are reported per log, the batch goes on."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stderr, redirect_stdout
from typing import Any

import pytest

pytest.importorskip("s3fs")
boto3 = pytest.importorskip("boto3")

from sanav_replay.batch import find_logs, run_batch  # noqa: E402
from sanav_replay.cli import main  # noqa: E402
from sanav_replay.commands.replay import replay_item  # noqa: E402
from sanav_replay.errors import BadInputError, SanavError  # noqa: E402
from sanav_replay.log import remote  # noqa: E402
from sanav_replay.log.reader import LogReader  # noqa: E402

from .conftest import BUCKET, SAMPLE_LOGS  # noqa: E402

GOOD = ["case1_trial1", "nopath_trial1"]
STUB_BYTES = 20_000  # cut before the first camera frame


@pytest.fixture(scope="module")
def bucket(s3_endpoint: str | None) -> str:
    if s3_endpoint is None:
        pytest.skip("moto[server] is not installed")
    s3 = boto3.client("s3", endpoint_url=s3_endpoint)
    s3.create_bucket(Bucket=BUCKET)
    for name in GOOD:
        for suffix in (".mcap", ".golden.json"):
            s3.upload_file(str(SAMPLE_LOGS / f"{name}{suffix}"), BUCKET, f"runs/{name}{suffix}")
    data = (SAMPLE_LOGS / "case1_trial1.mcap").read_bytes()
    s3.put_object(Bucket=BUCKET, Key="runs/cut.mcap", Body=data[:len(data) // 2])  # cut mid-file: the first ~half of its chunks are intact
    s3.put_object(Bucket=BUCKET, Key="runs/stub.mcap", Body=data[:STUB_BYTES])
    return f"s3://{BUCKET}/runs"


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _no_log(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "log"}


def test_find_logs_lists_prefix_and_glob(bucket: str) -> None:
    names = ["case1_trial1.mcap", "cut.mcap", "nopath_trial1.mcap", "stub.mcap"]
    assert find_logs([bucket]) == [f"{bucket}/{n}" for n in names]
    assert find_logs([f"{bucket}/c*.mcap"]) == [f"{bucket}/case1_trial1.mcap", f"{bucket}/cut.mcap"]
    assert find_logs([f"{bucket}/missing.mcap"]) == [f"{bucket}/missing.mcap"]  # reported per log


def test_reads_are_ranged(bucket: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(remote, "BLOCK_SIZE_BYTES", 64 * 1024)
    with LogReader(f"{bucket}/case1_trial1.mcap") as reader:
        size = reader.file_size
        assert reader.complete and reader.message_count > 0
        assert reader.calibration_bytes() is not None
        opened = reader._ranged
        assert opened is not None and opened.requests >= 2
        # the header, footer, summary and metadata records: not the whole object
        assert opened.bytes_fetched < size
        n_frames = sum(1 for _ in reader.raw_messages(["/camera/image/compressed"]))
        assert n_frames > 0 and opened.bytes_fetched == size  # now every chunk was needed


def test_s3_batch_reports_missing_and_truncated(bucket: str) -> None:
    urls = [f"{bucket}/{n}.mcap" for n in (*GOOD, "missing", "stub", "cut")]
    rc, out, err = _cli(["replay", *urls, "--jobs", "2", "--json"])
    assert rc == 3
    got = json.loads(out)
    failed = {f["log"]: f["error"] for f in got["failed"]}
    assert set(failed) == {urls[2], urls[3]}
    assert "no such object" in failed[urls[2]]
    assert "no summary (a killed recording?)" in failed[urls[3]] and "no camera frames" in failed[urls[3]]
    by_log = {d["log"]: d for d in got["logs"]}
    assert set(by_log) == {urls[0], urls[1], urls[4]}
    assert "no summary" in by_log[urls[4]]["damage"]
    local = run_batch(replay_item, [(SAMPLE_LOGS / f"{n}.mcap", None) for n in GOOD], progress=False)
    for url, rep in zip(urls[:2], local, strict=True):
        want = _no_log(json.loads(json.dumps(rep.to_dict(with_timing=False))))
        d = dict(by_log[url])
        d.pop("timing")
        assert _no_log(d) == want
    assert "5 logs, 3 ok, 2 failed" in err

    rc, out, _ = _cli(["replay", *urls, "--jobs", "2"])
    assert rc == 3
    rows = {line.split()[0]: line for line in out.splitlines() if line.split() and line.split()[0].endswith(".mcap")}
    assert "FAILED" in rows["missing.mcap"] and "no such object" in rows["missing.mcap"]
    assert "FAILED" in rows["stub.mcap"] and "no camera frames" in rows["stub.mcap"]
    assert "FAILED" not in rows["cut.mcap"] and "cut.mcap: damaged log, replayed what is readable" in out


def test_truncated_object_reads_like_the_truncated_file(bucket: str, tmp_path: Any) -> None:
    cut = tmp_path / "cut.mcap"
    data = (SAMPLE_LOGS / "case1_trial1.mcap").read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    a, b = run_batch(replay_item, [(cut, None), (f"{bucket}/cut.mcap", None)], progress=False)
    assert not isinstance(a, SanavError) and not isinstance(b, SanavError)
    assert _no_log(a.to_dict(with_timing=False)) == _no_log(b.to_dict(with_timing=False))


def test_s3_on_cluster_equals_local_pool(bucket: str, cluster: Any) -> None:
    items = [(f"{bucket}/{n}.mcap", None) for n in (*GOOD, "missing", "cut")]
    local = run_batch(replay_item, items, jobs=2, progress=False)
    remote_ = run_batch(replay_item, items, scheduler=cluster.scheduler_address, progress=False)
    assert [str(r) if isinstance(r, SanavError) else r.to_dict(with_timing=False) for r in local] == [
        str(r) if isinstance(r, SanavError) else r.to_dict(with_timing=False) for r in remote_]
    assert isinstance(remote_[2], BadInputError) and "no such object" in str(remote_[2])


def test_check_reads_goldens_beside_the_objects(bucket: str) -> None:
    rc, out, _ = _cli(["check", *(f"{bucket}/{n}.mcap" for n in GOOD), "--jobs", "2"])
    assert rc == 0, out
    assert "2 logs checked" in out and "0 moved, 0 logs failed" in out


def test_unreachable_endpoint_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    import fsspec.config

    monkeypatch.setitem(fsspec.config.conf, "s3", {"endpoint_url": "http://127.0.0.1:9"})
    monkeypatch.setenv("AWS_MAX_ATTEMPTS", "1")
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")
    with pytest.raises(BadInputError, match=r"cannot read s3://nowhere/run.mcap: EndpointConnectionError"):
        LogReader("s3://nowhere/run.mcap")

"""Batch replay/check/stats on a real dask.distributed LocalCluster (2 worker processes):
the same results as the local process pool, bit for bit, and a worker killed mid-batch costs
a rerun of its task, not the batch."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import pickle
import signal
import threading
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed")

from sanav_replay.batch import find_logs, run_batch  # noqa: E402
from sanav_replay.cli import main  # noqa: E402
from sanav_replay.commands.replay import replay_item, summary_table  # noqa: E402
from sanav_replay.errors import SanavError  # noqa: E402

from .conftest import SAMPLE_LOGS  # noqa: E402

LOGS = [SAMPLE_LOGS / n for n in ("case1_trial1.mcap", "case2_trial2.mcap", "nopath_trial1.mcap")]


def _dicts(results: list[Any]) -> list[Any]:
    return [r if isinstance(r, SanavError) else r.to_dict(with_timing=False) for r in results]


def _table(reports: list[Any]) -> str:
    """The results table with timing removed (its frames/s column shows '-'); the rest must match exactly."""
    return summary_table([r if isinstance(r, SanavError) else dataclasses.replace(r, timing={}) for r in reports])


@pytest.fixture(scope="module")
def local_results() -> list[Any]:
    return run_batch(replay_item, [(p, None) for p in LOGS], jobs=2, progress=False)


def test_cluster_replay_equals_local_pool(cluster: Any, local_results: list[Any]) -> None:
    remote = run_batch(replay_item, [(p, None) for p in LOGS], scheduler=cluster.scheduler_address,
                       progress=False)
    assert _dicts(remote) == _dicts(local_results)
    assert _table(remote) == _table(local_results)


def test_cluster_stats_tables_equal_local_pool(cluster: Any) -> None:
    import pandas.testing as pdt

    from analysis.study import _collect

    local = run_batch(_collect, LOGS, jobs=2, progress=False)
    remote = run_batch(_collect, LOGS, scheduler=cluster.scheduler_address, progress=False)
    for (lt, lg, ls), (rt, rg, rs) in zip(local, remote, strict=True):
        assert ls == rs
        assert pickle.dumps(lg) == pickle.dumps(rg)  # map geometry (arrays), bit for bit
        for name in ("node_errors", "frames", "paths", "headings", "runs"):
            pdt.assert_frame_equal(getattr(lt, name), getattr(rt, name), check_exact=True)


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def test_cli_replay_and_check_on_cluster(cluster: Any, local_results: list[Any]) -> None:
    addr = cluster.scheduler_address
    rc, out, err = _cli(["replay", *map(str, LOGS), "--scheduler", addr, "--json"])
    assert rc == 0, err
    got = json.loads(out)
    for d in got["logs"]:
        d.pop("timing")
    want = [r.to_dict(with_timing=False) for r in local_results]
    assert got["logs"] == json.loads(json.dumps(want))
    assert got["failed"] == []
    assert "3 logs, 3 ok, 0 failed" in err and f"dask {addr}" in err
    rc, out, _ = _cli(["check", *map(str, LOGS[:2]), "--scheduler", addr])
    assert rc == 0 and "2 logs checked" in out and "0 moved, 0 logs failed" in out


def test_bad_log_among_many_on_cluster(cluster: Any, tmp_path: Path) -> None:
    bad = tmp_path / "not_a_log.mcap"
    bad.write_bytes(b"hello, this is not MCAP at all")
    rc, out, err = _cli(["replay", str(LOGS[2]), str(bad), "--scheduler", cluster.scheduler_address])
    assert rc == 3
    row = next(line for line in out.splitlines() if line.startswith("not_a_log.mcap"))
    assert "FAILED" in row and "is not an MCAP file" in row
    assert any(line.startswith("nopath_trial1.mcap") and "no_path" in line for line in out.splitlines())
    assert "1 failed" in err


def test_worker_killed_mid_batch(cluster: Any, local_results: list[Any]) -> None:
    from distributed import Client

    items = [(p, None) for p in LOGS] * 4  # 12 tasks on 2 workers: both busy when one is killed
    killed: dict[str, Any] = {}
    with Client(cluster.scheduler_address, set_as_default=False) as client:
        pids = client.run(os.getpid)

        def kill_busy_worker() -> None:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                busy = [w for w, tasks in client.processing().items() if tasks]
                if len(busy) == 2:
                    killed["worker"], killed["pid"] = busy[0], pids[busy[0]]
                    killed["tasks"] = client.processing()[busy[0]]
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    return
                time.sleep(0.05)

        killer = threading.Timer(0.8, kill_busy_worker)
        killer.start()
        try:
            results = run_batch(replay_item, items, scheduler=cluster.scheduler_address, progress=False)
        finally:
            killer.join()
        assert killed, "no worker was busy to kill"
        assert killed["tasks"], "the killed worker held a task"
        assert _dicts(results) == _dicts(local_results) * 4
        client.wait_for_workers(2, timeout=30)  # the nanny restarted the killed worker
        assert killed["pid"] not in client.run(os.getpid).values()


def test_find_logs_file_urls() -> None:
    urls = find_logs([f"file://{SAMPLE_LOGS}"])
    assert [u.rsplit("/", 1)[-1] for u in urls] == sorted(p.name for p in SAMPLE_LOGS.glob("*.mcap"))
    assert all(isinstance(u, str) and u.startswith("file:///") for u in urls)
    assert find_logs([f"file://{SAMPLE_LOGS}/case1_*.mcap"]) == [
        f"file://{SAMPLE_LOGS}/case1_trial{i}.mcap" for i in (1, 2, 3)]

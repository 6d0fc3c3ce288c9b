"""Paths on a cluster: a worker started in another directory opens the client's relative inputs
and writes the client's outputs where the client says (resolved on the client before tasks go
out); an unreachable scheduler and a missing ``file://`` log are one line in their own terms."""

from __future__ import annotations

import io
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from benchmarks.common import free_port  # noqa: E402
from sanav_replay.cli import main  # noqa: E402
from sanav_replay.tracking.detector import shipped_cascade_text  # noqa: E402

from .conftest import ROOT, SAMPLE_LOGS  # noqa: E402


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def elsewhere(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    """A scheduler and one worker process started in a directory of its own: (address, its directory)."""
    from distributed import Client, LocalCluster

    worker_dir = tmp_path_factory.mktemp("worker_home")
    with LocalCluster(n_workers=0, processes=True, dashboard_address=":0", host="127.0.0.1",
                      silence_logs=logging.ERROR) as cluster:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
                                   "--nworkers", "1", "--nthreads", "1", "--no-dashboard", "--no-nanny"],
                                  cwd=worker_dir, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            with Client(cluster.scheduler_address, set_as_default=False) as client:
                client.wait_for_workers(1, timeout=120)
                assert set(client.run(os.getcwd).values()) == {str(worker_dir)}
            yield cluster.scheduler_address, worker_dir
        finally:
            worker.terminate()
            worker.wait(timeout=30)


def test_a_worker_in_another_directory_gets_the_clients_paths(elsewhere: tuple[str, Path], tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    address, worker_dir = elsewhere
    client_dir = tmp_path / "client"
    (client_dir / "sample_logs").mkdir(parents=True)
    for name in ("case1_trial1.mcap", "case1_trial1.golden.json", "nopath_trial1.mcap"):
        shutil.copy(SAMPLE_LOGS / name, client_dir / "sample_logs")
    (client_dir / "my_cascade.xml").write_text(shipped_cascade_text())
    monkeypatch.chdir(client_dir)
    rc, out, err = _cli(["replay", "sample_logs/", "--to", "1.5", "--rrd", "dask_rrd/", "--scheduler", address,
                         "--set", "tracker.cascade=my_cascade.xml"])
    assert rc == 0, out + err
    assert "2 logs, 2 ok, 0 failed" in err
    written = sorted((client_dir / "dask_rrd").glob("*.rrd"))
    assert [p.name for p in written] == ["case1_trial1.rrd", "nopath_trial1.rrd"]
    assert all(p.stat().st_size > 10_000 for p in written)
    assert not list(worker_dir.rglob("*.rrd")), "the worker wrote into its own directory"
    for p in written:  # reported by where they are
        assert f"rerun file: {p} (" in out
    assert "my_cascade.xml" in out  # the --set banner

    rc, out, err = _cli(["check", "sample_logs/case1_trial1.mcap", "--scheduler", address])
    assert rc == 0 and "0 logs failed" in out, out + err


def test_a_missing_file_url_says_file_not_bucket(tmp_path: Path) -> None:
    url = f"file://{tmp_path}/missing.mcap"
    rc, out, err = _cli(["replay", url, str(SAMPLE_LOGS / "nopath_trial1.mcap"), "--to", "0.5"])
    assert rc == 3
    line = next(line for line in err.splitlines() if "missing.mcap" in line)
    assert "no such file" in line and "check the path" in line and "bucket" not in line


@pytest.mark.realtime
def test_an_unreachable_scheduler_is_one_line_at_once() -> None:
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.monotonic()
    rc, out, err = _cli(["replay", str(SAMPLE_LOGS / "case1_trial1.mcap"), "--scheduler", address])
    elapsed = time.monotonic() - t0
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"cannot connect to the dask scheduler at {address} (Connection refused)" in lines[0]
    assert elapsed < 5.0, f"took {elapsed:.1f} s to say so (distributed's own timeout was 10 s)"
    print(f"unreachable scheduler reported in {elapsed:.2f} s")

"""Outputs are only ever regular files of ours: symlinks replaced (never written through),
device nodes / FIFOs / sockets / directories refused, one writer per path, nothing under the
output name when a run fails or is killed. Through the real CLI in subprocesses."""

from __future__ import annotations

import os
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sanav_replay.errors import OutputBusyError, UsageError
from sanav_replay.log.output import claim_output
from tests.hostile import corpus
from tests.hostile.conftest import REPO, Run
from tests.hostile.conftest import sanav as _sanav

SAMPLE = corpus.SAMPLE


def sanav(*argv: str | Path) -> Run:
    """Writers run without the memory limit (it is for hostile input; Rerun maps more)."""
    return _sanav(*argv, memory_limit=False)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory, base: corpus.Base) -> Path:
    return corpus.write_log(tmp_path_factory.mktemp("outputs") / "small.mcap", base)


def _writers(log: Path, out: Path, calib: Path) -> dict[str, list[str | Path]]:
    """A command line per kind of output, each writing ``out`` (``--force`` added by the tests)."""
    return {
        "recover": ["recover", log, out],
        "replay --rrd": ["replay", log, "--rrd", out],
        "import": ["import", _bag(log.parent), "--calib", calib, "--scenario", "case1", "--out", out],
    }


def _bag(d: Path) -> Path:
    from sanav_replay.log.schemas import schema_text
    from tests.hostile.test_hostile_bags import _image_payload, ros2_bag

    bag = d / "ros.mcap"
    if not bag.exists():
        import cv2
        import numpy as np

        ok, enc = cv2.imencode(".jpg", np.full((480, 640), 80, np.uint8))
        assert ok
        ros2_bag(bag, schema_text("sensor_msgs/msg/CompressedImage").encode(), [_image_payload(enc.tobytes(), sec) for sec in (1, 2, 3)])
    return bag


KINDS = ("recover", "replay --rrd", "import")


@pytest.mark.parametrize("kind", KINDS)
def test_a_symlink_is_replaced_never_written_through(kind: str, small_log: Path, calib: Path, tmp_path: Path) -> None:
    outside = tmp_path / "elsewhere" / "precious.txt"
    outside.parent.mkdir()
    outside.write_bytes(b"not yours")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    link = out_dir / f"result{_suffix(kind)}"
    link.symlink_to(outside)
    argv = _writers(small_log, link, calib)[kind]
    sanav(*argv).assert_refused(match="already exists and was kept")
    assert link.is_symlink() and outside.read_bytes() == b"not yours"
    run = sanav(*argv, "--force")
    assert run.code == 0, run.stderr[-2000:]
    assert not link.is_symlink() and stat.S_ISREG(os.lstat(link).st_mode) and link.stat().st_size > 0
    assert outside.read_bytes() == b"not yours"
    assert sorted(p.name for p in out_dir.iterdir()) == [link.name]


def _suffix(kind: str) -> str:
    return ".rrd" if kind == "replay --rrd" else ".mcap"


def _nodes(d: Path, suffix: str = ".mcap") -> dict[str, Path]:
    fifo = d / f"fifo{suffix}"
    os.mkfifo(fifo)
    nodes = {"fifo": fifo, "directory": d / f"dir{suffix}"}
    nodes["directory"].mkdir()
    sock = d / f"sock{suffix}"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(sock))
    s.close()
    nodes["socket"] = sock
    if os.geteuid() == 0:
        null = d / f"null{suffix}"
        os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        nodes["device"] = null
    return nodes


@pytest.mark.parametrize("kind", KINDS)
def test_devices_fifos_sockets_and_directories_are_refused_even_with_force(
        kind: str, small_log: Path, calib: Path, tmp_path: Path) -> None:
    for what, node in _nodes(tmp_path, _suffix(kind)).items():
        before = os.lstat(node)
        for extra in ([], ["--force"]):
            line = sanav(*_writers(small_log, node, calib)[kind], *extra).assert_refused()
            want = {"fifo": "is a FIFO", "directory": "is a directory", "socket": "is a socket",
                    "device": "is a character device"}[what]
            assert want in line, (what, line)
            after = os.lstat(node)
            assert (after.st_ino, after.st_mode, after.st_rdev) == (before.st_ino, before.st_mode, before.st_rdev)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_an_existing_plain_file_with_rrd_force_is_replaced(small_log: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"old")
    sanav("replay", small_log, "--rrd", rrd).assert_refused(match="already exists")
    run = sanav("replay", small_log, "--rrd", rrd, "--force")
    assert run.code == 0 and "Traceback" not in run.stderr, run.stderr[-2000:]
    assert rrd.read_bytes()[:4] == b"RRF2"


def test_two_force_writers_never_share_a_path(small_log: Path, calib: Path, tmp_path: Path) -> None:
    """A run holds the path (here a process holding the claim, as a long import would); every
    other writer with --force is refused, and the holder's file is what ends up there."""
    out = tmp_path / "run.rrd"  # one name every writer accepts
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys
            from sanav_replay.log.output import claim_output
            with claim_output({str(out)!r}, force=True) as claim:
                claim.partial.write_bytes(b"the first writer")
                print("claimed", flush=True)
                sys.stdin.read()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "claimed"
        for argv in _writers(small_log, out, calib).values():
            sanav(*argv, "--force").assert_refused(match="being written by another running sanav process")
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        holder.wait(timeout=60)
    assert out.read_bytes() == b"the first writer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


def test_concurrent_force_imports_one_at_a_time(small_log: Path, calib: Path, tmp_path: Path) -> None:
    """Two `import --force` started together: never both writing; each that succeeds leaves a
    complete log, the one refused says the path is busy."""
    out = tmp_path / "run.mcap"
    argv = [sys.executable, "-m", "sanav_replay.cli", *map(str, _writers(small_log, out, calib)["import"]), "--force"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(2)]
    results = [(p.wait(timeout=120), p.communicate()[1]) for p in procs]
    for code, err in results:
        assert code == 0 or (code == 2 and "being written by another" in err), err
    from sanav_replay.log.reader import LogReader

    with LogReader(out) as r:
        assert r.status.intact and r.counts()["/camera/image/compressed"] == 3


def test_a_killed_run_leaves_nothing_under_the_output_name(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    proc = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", "replay", str(SAMPLE), "--rrd", str(rrd)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".run.rrd.*.partial")) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert list(tmp_path.glob(".run.rrd.*.partial")), "the replay never started writing"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert not rrd.exists()


def test_the_claim_refuses_what_is_not_a_regular_file_in_process(tmp_path: Path) -> None:
    for node in _nodes(tmp_path).values():
        with pytest.raises(UsageError, match="is a "):
            claim_output(node, force=True)
    with claim_output(tmp_path / "a.mcap"), pytest.raises(OutputBusyError):
        claim_output(tmp_path / "a.mcap", force=True)

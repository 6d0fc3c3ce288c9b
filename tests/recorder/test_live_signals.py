"""A real `sanav record` process stopped every way a run ends: SIGKILL, SIGINT, SIGTERM, disk full.

The recordings are real subprocesses (the simulator paced at real time), at most three at a time,
all driven by one test (~11 s):

- SIGKILL at 0.5, 2 and 4 s after the first frames are on disk: ``sanav recover`` gives a
  complete log whose newest message is at most 1.5 s older than the kill (log_time is the
  wall clock in a live run; the writer flushes its open chunk every second);
- SIGINT and SIGTERM: a complete file directly, with the ``sanav.recorder`` record, exit 0;
- a 2 MiB tmpfs that fills: one error line, exit 3, a readable file (skipped unless root
  may mount tmpfs).

Plus the same disk-full end in-process, through ``record_run`` with a writer that raises ENOSPC.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from recorder.live import RunInfo, record_run
from recorder.runs import task_from_scenario
from recorder.sources import SimulatorSource
from recorder.writer import BackgroundRecorder
from sanav_replay import run_end
from sanav_replay.cli import main as cli_main
from sanav_replay.config import PipelineConfig
from sanav_replay.errors import EXIT_INTERRUPTED
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter
from sanav_replay.world import load_scenario

pytestmark = pytest.mark.realtime  # timing-sensitive: run serially, see Makefile

REPO = Path(__file__).resolve().parents[2]
KILL_AFTER_S = (0.5, 2.0, 4.0)
STOP_AFTER_S = 0.5
MAX_LOSS_S = 1.5
TMPFS_SIZE = "2m"
"""Fills after ~2.5 s of recording (~0.8 MB/s of 640x480 JPEG at 30 fps)."""


@dataclass
class _Run:
    name: str
    out: Path
    signum: int | None
    after_s: float | None
    proc: subprocess.Popen[bytes]
    stderr_path: Path
    on_disk_mono: float | None = None
    signal_wall_ns: int | None = None
    signal_mono: float | None = None
    exit_mono: float | None = None

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")


def _frames_on_disk(path: Path) -> bool:
    """Two camera frames are in chunks on disk (the file is still being written): the run is
    past its first frame, whose planning step may outlast the first 1 s flush."""
    try:
        if path.stat().st_size < 20_000:  # header, metadata and calibration only
            return False
        with LogReader(path) as reader:
            return reader.counts().get(t.CAMERA_IMAGE, 0) >= 2
    except Exception:  # noqa: BLE001 - a half-written record while we look: try again
        return False


def _start(name: str, out: Path, duration_s: float, signum: int | None, after_s: float | None,
           *, quiet: bool = True) -> _Run:
    stderr_path = out.with_suffix(".stderr")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    argv = [sys.executable, "-m", "sanav_replay.cli", "record", "--source", "sim:case1",
            "--out", str(out), "--duration", str(duration_s)] + (["--quiet"] if quiet else [])
    with open(stderr_path, "wb") as err:
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, cwd=REPO, env=env)
    return _Run(name, out, signum, after_s, proc, stderr_path)


@contextlib.contextmanager
def _tmpfs(directory: Path) -> Iterator[bool]:
    directory.mkdir()
    mounted = False
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={TMPFS_SIZE}", "tmpfs", str(directory)],
                              capture_output=True)
        mounted = done.returncode == 0
    try:
        yield mounted
    finally:
        if mounted:
            subprocess.run(["umount", str(directory)], capture_output=True)


_Spec = tuple[str, Path, float, "int | None", "float | None", bool]


def _drive(specs: list[_Spec], *, slots: int = 3, deadline_s: float = 60.0) -> list[_Run]:
    """Run the recordings at most ``slots`` at a time (more would starve 2 cores of real
    time), starts 0.3 s apart so imports do not all compete; signal each run ``after_s``
    after its frames reach the disk; wait for all to exit."""
    pending = list(specs)
    running: list[_Run] = []
    done: list[_Run] = []
    deadline = time.monotonic() + deadline_s
    last_start = 0.0
    try:
        while (pending or running) and time.monotonic() < deadline:
            now = time.monotonic()
            if pending and len(running) < slots and now - last_start >= 0.3:
                name, out, duration_s, signum, after_s, quiet = pending.pop(0)
                running.append(_start(name, out, duration_s, signum, after_s, quiet=quiet))
                last_start = now
            for r in list(running):
                now = time.monotonic()
                if r.proc.poll() is not None:
                    r.exit_mono = now
                    running.remove(r)
                    done.append(r)
                    continue
                if r.signum is None or r.signal_mono is not None:
                    continue
                if r.on_disk_mono is None:
                    if _frames_on_disk(r.out):
                        r.on_disk_mono = time.monotonic()
                elif now >= r.on_disk_mono + (r.after_s or 0.0):
                    r.signal_wall_ns = time.time_ns()
                    r.signal_mono = time.monotonic()
                    r.proc.send_signal(r.signum)
            time.sleep(0.02)
    finally:
        for r in running:
            if r.proc.poll() is None:
                r.proc.kill()
            r.proc.wait()
        done += running
    return done


def _specs(base: Path, mounted: bool) -> list[_Spec]:
    kills = {s: (f"kill{s}", base / f"kill{s}.mcap", 30.0, signal.SIGKILL, s, True) for s in KILL_AFTER_S}
    specs: list[_Spec] = [  # longest first
        kills[4.0], kills[2.0],
        ("sigint", base / "sigint.mcap", 30.0, signal.SIGINT, STOP_AFTER_S, True),
        ("sigterm", base / "sigterm.mcap", 30.0, signal.SIGTERM, STOP_AFTER_S, True),
        kills[0.5],
    ]
    if mounted:  # progress on: it must stay plain lines when stderr is a file
        specs.insert(3, ("diskfull", base / "tmpfs" / "full.mcap", 20.0, None, None, False))
    return specs


def test_a_real_recorder_process_stopped_every_way(tmp_path: Path, subtests: pytest.Subtests,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """One test (with subtests) so pytest-xdist never splits the shared recordings."""
    with _tmpfs(tmp_path / "tmpfs") as mounted:
        t0 = time.monotonic()
        runs = {r.name: r for r in _drive(_specs(tmp_path, mounted))}
        print(f"{len(runs)} recordings in {time.monotonic() - t0:.1f} s")
        for after_s in KILL_AFTER_S:
            with subtests.test("SIGKILL, then sanav recover", after_s=after_s):
                _check_kill(runs[f"kill{after_s}"], after_s, tmp_path / f"fixed{after_s}.mcap", capsys)
        for name in ("sigint", "sigterm"):
            with subtests.test("clean stop by signal", signal=name):
                _check_signal_stop(runs[name])
        with subtests.test("tmpfs fills"):
            if not mounted:
                pytest.skip("mounting a tmpfs needs root (mount -t tmpfs)")
            _check_disk_full(runs["diskfull"])


def _check_kill(r: _Run, after_s: float, fixed: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert r.signal_wall_ns is not None, f"never killed; stderr: {r.stderr}"
    assert r.proc.returncode == -signal.SIGKILL
    with LogReader(r.out) as broken:
        assert not broken.status.complete
    assert cli_main(["recover", str(r.out), str(fixed)]) == 0
    assert "recovered" in capsys.readouterr().out
    with LogReader(fixed) as reader:
        assert reader.status.intact
        assert t.METADATA_RUN in reader.metadata()
        assert reader.attachment(t.ATTACHMENT_CALIBRATION) is not None
        frames = reader.counts()[t.CAMERA_IMAGE]
        last_ns = max(raw.log_time_ns for raw in reader.raw_messages())
    loss_s = (r.signal_wall_ns - last_ns) / 1e9
    with capsys.disabled():
        print(f"\nSIGKILL {after_s} s after frames reached the disk: {frames} frames recovered, "
              f"newest message {loss_s:.3f} s before the kill")
    assert 0.0 <= loss_s <= MAX_LOSS_S
    assert frames >= 2


def _check_signal_stop(r: _Run) -> None:
    assert r.signal_mono is not None and r.exit_mono is not None, r.stderr
    assert r.proc.returncode == EXIT_INTERRUPTED, r.stderr  # Ctrl-C and SIGTERM alike
    assert r.exit_mono - r.signal_mono < 2.0  # stops at the next frame, then closes
    with LogReader(r.out) as reader:
        assert reader.status.intact
        meta = reader.metadata()
        frames = reader.counts()[t.CAMERA_IMAGE]
    rec = meta["sanav.recorder"]
    assert rec["stopped_by"] == "signal"
    assert int(rec["frames"]) == frames >= 20  # the first flushes + 0.5 s
    assert rec["dropped_total"] == "0"


def _check_disk_full(r: _Run) -> None:
    assert r.proc.returncode == run_end.exit_code("io_error") == 8, r.stderr
    err = r.stderr
    assert "Traceback" not in err and "\r" not in err
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0].startswith("sanav record: stopped by io_error: writing ")
    assert "No space left on device" in errors[0]
    with LogReader(r.out) as reader:
        assert not reader.status.problems, reader.status.problems  # a clean prefix: nothing damaged
        assert reader.counts()[t.CAMERA_IMAGE] >= 30
        assert t.METADATA_RUN in reader.metadata()


class _SmallDisk(LogWriter):
    """A LogWriter on a disk of ``capacity`` bytes: the write that does not fit raises ENOSPC."""

    capacity = 600_000

    def _write_parts(self, parts: list[bytes]) -> None:
        if self.bytes_written + sum(len(p) for p in parts) > self.capacity:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        super()._write_parts(parts)


def test_disk_full_through_record_run_ends_it_with_one_io_error_line(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    scenario = load_scenario("case1")
    config = PipelineConfig()
    source = SimulatorSource(scenario, config.robot, seed=0, realtime=False, duration_s=4.0)
    rec = BackgroundRecorder(path, deterministic=True,
                             writer=_SmallDisk(path, flush_interval_s=0.25, flush_clock="log_time"))
    summary = record_run(source, path, config=config, calibration=source.camera.true_calibration(),
                         task=task_from_scenario(scenario),
                         run=RunInfo("case1", 1, 0, source.name, source.clock), recorder=rec)
    assert (summary.stopped_by, summary.exit_code) == ("io_error", 8)
    assert summary.error is not None and "\n" not in summary.error
    assert re.search(r"No space left on device; stopped after \d+ frames", summary.error)
    with LogReader(path) as reader:
        assert not reader.status.problems
        frames = reader.counts()[t.CAMERA_IMAGE]
    assert 5 <= frames < 120  # stopped early, what fitted is readable

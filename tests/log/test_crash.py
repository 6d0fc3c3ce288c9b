"""Killed and damaged logs: SIGKILL'd recordings, truncation, bit flips, recover, CLI errors."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from sanav_replay.errors import CorruptLogError, NotMcapError, TruncatedLogError, UsageError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.recover import recover
from sanav_replay.log.writer import LogWriter
from tests.log.conftest import PYTHON, REPO, jpeg_frame, run_cli, subprocess_env, write_sample_log

FLUSH_S = 0.25
CHILD = f"""
import sys, time
from sanav_replay.log.writer import LogWriter
from sanav_replay.log import messages as m
from tests.log.conftest import jpeg_frame
frames = [jpeg_frame(i) for i in range(10)]
with LogWriter(sys.argv[1], flush_interval_s={FLUSH_S}) as w:
    w.write_run_info(scenario="case1", trial=1, seed=1, start_time_ns=time.time_ns(),
                     clock="wall", source="test")
    t0 = time.monotonic()
    for i in range(100000):
        now = time.time_ns()
        w.write_frame(m.CompressedFrame(now, frames[i % 10]), now)
        print(i, now, flush=True)
        time.sleep(max(0.0, t0 + (i + 1) / 30 - time.monotonic()))
"""


def _start(path: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([PYTHON, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True,
                            cwd=REPO, env=subprocess_env())


def test_sigkilled_recording_keeps_everything_older_than_the_flush_interval(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kill_after = {"early": 1, "mid": 12, "late": 30}  # frames written before SIGKILL
    procs = {k: _start(tmp_path / f"{k}.mcap") for k in kill_after}
    written: dict[str, list[int]] = {k: [] for k in procs}
    kill_ns: dict[str, int] = {}
    for key in sorted(procs, key=lambda k: kill_after[k]):  # all run concurrently
        proc = procs[key]
        assert proc.stdout is not None
        while len(written[key]) < kill_after[key]:
            line = proc.stdout.readline()
            assert line, "writer died"
            written[key].append(int(line.split()[1]))
        proc.send_signal(signal.SIGKILL)
        kill_ns[key] = time.time_ns()
    for key, proc in procs.items():
        assert proc.stdout is not None
        rest = proc.stdout.read()  # lines printed before the kill landed
        written[key] += [int(x.split()[1]) for x in rest.splitlines() if x.strip()]
        proc.wait()
    for key in procs:
        path = tmp_path / f"{key}.mcap"
        assert path.stat().st_size > 8  # the header was on disk from the start
        with LogReader(path) as r:
            got = {lm.msg.stamp_ns for lm in r.messages([t.CAMERA_IMAGE])}
            assert not r.status.complete and r.run_info()["clock"] == "wall"
        must_have = [ns for ns in written[key] if ns < kill_ns[key] - (FLUSH_S + 0.2) * 1e9]
        assert set(must_have) <= got, f"{key}: lost {len(set(must_have) - got)} old frames"
        assert len(written[key]) - len(got) <= (FLUSH_S + 0.2) * 30 + 2
    late = tmp_path / "late.mcap"
    code, out, err = run_cli(["info", str(late)], capsys)
    assert code == 3 and "TRUNCATED" in out
    assert err.count("\n") == 1 and "sanav recover" in err and "Traceback" not in err
    report = recover(late, tmp_path / "fixed.mcap")
    with LogReader(tmp_path / "fixed.mcap") as r:
        assert r.status.intact and r.counts()[t.CAMERA_IMAGE] == report.counts[t.CAMERA_IMAGE]
        assert r.run_info()["source"] == "test"
    assert report.bytes_dropped >= 0 and not report.input_complete
    code, _, _ = run_cli(["info", str(tmp_path / "fixed.mcap")], capsys)
    assert code == 0


def _flip(data: bytes, offset: int) -> bytes:
    b = bytearray(data)
    b[offset] ^= 0x40
    return bytes(b)


def test_truncation_at_every_region_reads_the_complete_chunks(tmp_path: Path) -> None:
    full = write_sample_log(tmp_path / "full.mcap", n_frames=60, chunk_size_bytes=20_000).read_bytes()
    with LogReader(tmp_path / "full.mcap") as r:
        total = r.message_count
    counts = []
    for frac in (0.3, 0.6, 0.9, 0.999):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(full[: int(len(full) * frac)])
        with LogReader(cut) as r:
            s = r.status
            assert not s.complete and s.bytes_readable <= s.file_size
            assert len(list(r.messages())) == s.message_count
            counts.append(s.message_count)
    assert counts == sorted(counts) and counts[0] > 0 and counts[-1] == total


def test_a_bit_flipped_chunk_is_skipped_and_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = write_sample_log(tmp_path / "ok.mcap", n_frames=60, chunk_size_bytes=20_000)
    data = src.read_bytes()
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(_flip(data, len(data) // 2))
    with LogReader(bad, verify=True) as r:
        s = r.status
        assert s.complete and not s.intact
        assert "damaged" in s.problems[0] and "skipped" in s.problems[0]
        frames = len(list(r.messages([t.CAMERA_IMAGE])))
    assert 0 < frames < 61
    code, out, err = run_cli(["info", str(bad)], capsys)
    assert code == 3 and "DAMAGED" in out and err.count("\n") == 1
    report = recover(bad, tmp_path / "fixed.mcap")
    assert report.counts[t.CAMERA_IMAGE] == frames and report.problems
    assert bad.read_bytes() == _flip(data, len(data) // 2)  # input untouched


@pytest.mark.parametrize(("content", "error", "message"), [
    (b"", TruncatedLogError, "empty"),
    (b"\x89MCA", TruncatedLogError, "inside the MCAP magic"),
    (b"PK\x03\x04 definitely a zip file", NotMcapError, "not an MCAP file"),
])
def test_unreadable_files_raise_one_line_errors(tmp_path: Path, content: bytes, error: type,
                                                 message: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(error, match=message):
        LogReader(path)
    code, out, err = run_cli(["info", str(path)], capsys)
    assert code == 3 and out == "" and err.count("\n") == 1 and message in err


def test_header_only_and_fully_corrupt_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = write_sample_log(tmp_path / "ok.mcap", n_frames=5).read_bytes()
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:30])
    with pytest.raises(TruncatedLogError, match="nothing is readable"):
        LogReader(head)
    # a killed recording whose only chunk is bit-flipped: nothing intact
    live = tmp_path / "live.mcap"
    with LogWriter(live, flush_interval_s=None) as w:
        for i in range(3):
            w.write_frame(m.CompressedFrame(i + 1, jpeg_frame(i)), i + 1)
        w.flush()
        killed = live.read_bytes()  # what a SIGKILL right now would leave
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(_flip(killed, len(killed) - 300))
    with pytest.raises(CorruptLogError, match="every chunk is damaged"):
        LogReader(bad)
    code, _, err = run_cli(["info", str(bad)], capsys)
    assert code == 3 and err.count("\n") == 1 and "damaged" in err
    for argv in (["info", str(head)], ["recover", str(head), str(tmp_path / "o.mcap")]):
        code, _, err = run_cli(argv, capsys)
        assert code == 3 and err.count("\n") == 1 and "Traceback" not in err


def test_recover_refuses_to_overwrite(tmp_path: Path, sample_log: Path) -> None:
    with pytest.raises(UsageError, match="refusing to overwrite the input"):
        recover(sample_log, sample_log)
    other = tmp_path / "other.mcap"
    other.write_bytes(b"keep")
    with pytest.raises(UsageError, match="already exists"):
        recover(sample_log, other)
    assert other.read_bytes() == b"keep"
    recover(sample_log, other, overwrite=True)
    with LogReader(other) as r:
        assert r.status.intact


def test_cli_as_a_real_subprocess_reports_one_line(tmp_path: Path) -> None:
    path = tmp_path / "junk.mcap"
    path.write_bytes(os.urandom(100))
    proc = subprocess.run([PYTHON, "-m", "sanav_replay.cli", "info", str(path)], capture_output=True,
                          text=True, cwd=REPO, env=subprocess_env(), timeout=60)
    assert proc.returncode == 3 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "not an MCAP file" in proc.stderr

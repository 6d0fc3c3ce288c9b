"""A log is never destroyed: record, simulate and recover keep an existing output byte for byte
without --force; two recorders on one path: the second fails at once, the first is untouched;
`sanav record` without --out picks a fresh timestamped name; closing lines give the file size."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sanav_replay.errors import EXIT_INTERRUPTED, EXIT_USAGE
from sanav_replay.log.reader import LogReader
from tests.log.conftest import run_cli, subprocess_env, write_sample_log

SANAV = [sys.executable, "-m", "sanav_replay.cli"]


def _sanav(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SANAV, *args], cwd=cwd, env=subprocess_env(), capture_output=True, text=True,
                          timeout=300)


def _one_line_error(stderr: str, pattern: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and re.search(pattern, lines[0]), stderr
    assert "Traceback" not in stderr


def test_simulate_and_recover_keep_an_existing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "runs"
    out.mkdir()
    existing = out / "case1_trial1.mcap"
    existing.write_bytes(b"an 11.7 MB run, in spirit")
    code, _, err = run_cli(["simulate", "--scenario", "case1", "--trials", "1", "--duration", "0.3",
                            "--out", str(out), "--quiet"], capsys)
    assert code == EXIT_USAGE and "already exists" in err and "--force" in err
    assert existing.read_bytes() == b"an 11.7 MB run, in spirit"

    broken = write_sample_log(tmp_path / "in.mcap", n_frames=5)
    fixed = tmp_path / "fixed.mcap"
    fixed.write_bytes(b"keep me")
    code, _, err = run_cli(["recover", str(broken), str(fixed)], capsys)
    assert code == EXIT_USAGE and "already exists" in err and fixed.read_bytes() == b"keep me"
    code, out_text, _ = run_cli(["recover", str(broken), str(fixed), "--force"], capsys)
    assert code == 0 and LogReader(fixed).status.intact

    code, text, _ = run_cli(["simulate", "--scenario", "case1", "--trials", "1", "--duration", "0.3",
                             "--out", str(out), "--quiet", "--force"], capsys)
    assert code == 0
    size = existing.stat().st_size
    shown = re.search(r"([\d.]+) (KB|MB)\s*$", text.strip()).groups()  # type: ignore[union-attr]
    assert abs(float(shown[0]) * (1e3 if shown[1] == "KB" else 1e6) - size) <= 0.01 * size


def test_two_recorders_on_one_path_and_a_kept_file(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    first = subprocess.Popen([*SANAV, "record", "--source", "sim:case1", "--duration", "300", "--quiet",
                              "--out", str(out)], cwd=tmp_path, env=subprocess_env(),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out.exists() and out.stat().st_size > 0) and time.monotonic() < deadline:
            assert first.poll() is None, first.communicate()
            time.sleep(0.05)
        for extra in ([], ["--force"]):
            second = _sanav(["record", "--source", "sim:case1", "--duration", "1", "--quiet",
                             "--out", str(out), *extra], tmp_path)
            assert second.returncode == EXIT_USAGE
            _one_line_error(second.stderr, "being written by another running sanav process")
            assert first.poll() is None  # the second failed while the first still records
        first.send_signal(signal.SIGINT)  # stop the first as a user would (Ctrl-C)
        stdout, stderr = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == EXIT_INTERRUPTED, stderr  # Ctrl-C: 130, the log complete
    with LogReader(out, verify=True) as reader:
        assert reader.status.intact and reader.counts()["/camera/image/compressed"] > 0
        assert reader.metadata()["sanav.recorder"]["stopped_by"] == "signal"
    size_line = stdout.strip().splitlines()[-1]
    assert f"{os.path.getsize(out) / 1e6:.2f} MB" in size_line or f"{os.path.getsize(out) / 1e3:.1f} KB" in size_line

    before = out.read_bytes()
    again = _sanav(["record", "--source", "sim:case1", "--duration", "1", "--quiet", "--out", str(out)], tmp_path)
    assert again.returncode == EXIT_USAGE
    _one_line_error(again.stderr, r"already exists and was kept as it is: pass --force")
    assert out.read_bytes() == before


def test_record_without_out_picks_a_timestamped_name(tmp_path: Path) -> None:
    done = _sanav(["record", "--source", "sim:case1", "--duration", "0.5", "--quiet"], tmp_path)
    assert done.returncode == 0, done.stderr
    (made,) = tmp_path.glob("*.mcap")
    assert re.fullmatch(r"sanav_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d(-\d+)?\.mcap", made.name)
    assert done.stdout.startswith(made.name) and LogReader(made).status.intact


@pytest.mark.parametrize("command", ["calibrate", "train-detector", "replay"])
def test_other_writing_commands_keep_an_existing_output(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         command: str) -> None:
    existing = tmp_path / {"calibrate": "calib.json", "train-detector": "c.xml", "replay": "run.rrd"}[command]
    existing.write_bytes(b"keep me")
    argv = {
        "calibrate": ["calibrate", str(tmp_path / "board.png"), "--floor-points", str(tmp_path / "p.json"),
                      "--out", str(existing)],
        "train-detector": ["train-detector", "--out", str(existing), "--no-progress"],
        "replay": ["replay", str(write_sample_log(tmp_path / "run.mcap", n_frames=3)), "--rrd", str(existing)],
    }[command]
    code, _, err = run_cli(argv, capsys)
    assert code == EXIT_USAGE and "already exists and was kept as it is" in err and "--force" in err
    assert existing.read_bytes() == b"keep me"

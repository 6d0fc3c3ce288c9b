"""`sanav simulate` gives the same file bit for bit for the same scenario and seed."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader

REPO = Path(__file__).resolve().parents[2]


def test_same_scenario_and_seed_give_the_same_bytes_in_separate_processes(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    runs = {"a": 0, "b": 0}
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", "sanav_replay.cli", "simulate", "--scenario", "case1", "--trials", "1",
             "--seed", str(seed), "--duration", "3", "--fps", "10", "--out", str(tmp_path / name), "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO, env=env)
        for name, seed in runs.items()
    }
    for proc in procs.values():
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err.decode()
    files = {name: tmp_path / name / "case1_trial1.mcap" for name in runs}
    data = {name: f.read_bytes() for name, f in files.items()}
    assert hashlib.sha256(data["a"]).hexdigest() == hashlib.sha256(data["b"]).hexdigest()
    assert data["a"] == data["b"]
    with LogReader(files["a"]) as reader:
        assert reader.status.intact
        assert reader.metadata()[t.METADATA_RUN]["clock"] == t.CLOCK_SIMULATED
        assert 28 <= reader.counts()[t.CAMERA_IMAGE] <= 32  # 3 s at 10 fps

"""`sanav demo` — what `make demo`, the README's first command, runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sanav_replay.cli import main


def test_demo_writes_rrd_files_and_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rrds = sorted((out / "rrd").glob("*.rrd"))
    assert [p.stem for p in rrds] == sorted(p.stem for p in (Path(__file__).parents[2] / "sample_logs").glob("*.mcap"))
    assert all(p.stat().st_size > 100_000 for p in rrds)
    html = (out / "report" / "report.html").read_text()
    assert len(re.findall(r'src="data:image/png;base64,', html)) >= 5
    assert (out / "report" / "stats.rrd").is_file()
    assert "case1" in printed and "no path:" in printed and "report.html" in printed

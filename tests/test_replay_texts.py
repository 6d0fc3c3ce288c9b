"""What `sanav replay` prints means what it says: the --set banner names the log's own value,
"plans same" is "-" when nothing was recorded to compare, "nodes reached" of a window names the
nodes it scored."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from sanav_replay.cli import main
from sanav_replay.commands.replay import _nodes_reached, _plans_same
from sanav_replay.compare import PathComparison
from sanav_replay.config import PipelineConfig, describe_overrides
from sanav_replay.log.writer import LogWriter
from sanav_replay.replay import NodeErrors, replay_log
from sanav_replay.tracking.detector import shipped_cascade_text

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "case1_trial1.mcap"


def _log_with_threshold(tmp_path: Path, threshold: int) -> Path:
    """A copy of the sample log whose recorded parameters say ``detection.threshold=threshold``."""
    from sanav_replay.log.reader import LogReader

    out = tmp_path / f"t{threshold}.mcap"
    with LogReader(SAMPLE) as reader, LogWriter(out) as writer:
        meta = reader.metadata()
        for name, record in meta.items():
            if name != "sanav.config":
                writer.add_metadata(name, dict(record))
        writer.write_config(PipelineConfig().with_overrides([f"detection.threshold={threshold}"]))
        calib = reader.calibration_bytes()
        assert calib is not None
        first = None
        for item in reader.messages():
            first = item.log_time_ns if first is None else first
            writer.write(item.topic, item.msg, item.log_time_ns)
        writer.write_calibration(calib.decode(), first or 0)
    return out


def test_the_banner_shows_each_logs_own_value(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = _log_with_threshold(tmp_path, 190)
    assert main(["replay", str(log), "--to", "1", "--set", "detection.threshold=180"]) == 0
    assert "with --set detection.threshold=180 (log 190)\n" in capsys.readouterr().out
    assert main(["replay", str(log), str(SAMPLE), "--to", "1", "--set", "detection.threshold=180"]) == 0
    assert "with --set detection.threshold=180 (logs 190, 200)\n" in capsys.readouterr().out
    assert main(["replay", str(log), "--to", "1", "--set", "detection.threshold=180", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["logs"][0]["recorded_values"] == {"detection.threshold": 190}


def test_an_empty_value_shows_as_quotes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert describe_overrides(["tracker.cascade=my.xml"]) == "tracker.cascade=my.xml (default '')"
    cascade = tmp_path / "same.xml"
    cascade.write_text(shipped_cascade_text())
    assert main(["replay", str(SAMPLE), "--to", "1", "--set", f"tracker.cascade={cascade}"]) == 0
    assert f"with --set tracker.cascade={cascade} (log '')\n" in capsys.readouterr().out


def test_plans_same_is_a_dash_without_recorded_plans() -> None:
    report = replay_log(SAMPLE, to_s=1.0)
    assert _plans_same(report) == "yes"
    nothing_recorded = dataclasses.replace(report, plans=tuple(
        dataclasses.replace(p, recorded_nodes=0, identical=False) for p in report.plans))
    assert _plans_same(nothing_recorded) == "-"
    moved = dataclasses.replace(report, plans=(PathComparison("astar", 5, 6, False, 0.1),))
    assert _plans_same(moved) == "no"


@pytest.mark.parametrize(("first", "scored", "text"), [
    (0, 3, "3/4"),      # a whole run: nodes reached of all, the start counted
    (1, 1, "#1/4"),     # a window that scored node 1 only (was "1-1/4")
    (1, 3, "#1-3/4"),
    (2, 0, "-"),        # a window that reached no new node
])
def test_nodes_reached_names_the_scored_nodes(first: int, scored: int, text: str) -> None:
    ne = NodeErrors((0.5,) * scored, (0.5,) * scored, 0.0, 0.0, nodes_total=4, first_node=first)
    assert _nodes_reached(ne) == text
    assert _nodes_reached(None) == "-"

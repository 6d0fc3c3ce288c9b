"""The one table of run ends: README, schemas and the batch rule agree with sanav_replay/run_end.py."""

from __future__ import annotations

from pathlib import Path

from sanav_replay import run_end
from sanav_replay.json_output import schema

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_holds_the_table() -> None:
    assert run_end.markdown_table() in README.read_text()


def test_codes_are_distinct_per_fault_and_clear_of_the_error_codes() -> None:
    faults = [e for e in run_end.RUN_ENDS if e.exit_code not in (0, 1, 130)]
    assert len({e.exit_code for e in faults}) == len(faults) >= 5
    assert not {e.exit_code for e in faults} & {2, 3}  # usage and bad input keep their meaning
    assert run_end.exit_code("goal") == 0 and run_end.exit_code("signal") == 130
    assert run_end.exit_code("from a newer recorder") == 1


def test_the_schemas_list_every_stop_reason_and_code() -> None:
    record = schema("record")["properties"]
    simulate_run = schema("simulate")["$defs"]["run"]["properties"]
    codes = sorted({e.exit_code for e in run_end.RUN_ENDS})
    for props in (record, simulate_run):
        assert props["stopped_by"]["enum"] == list(run_end.STOP_REASONS)
        assert props["exit_code"]["enum"] == codes
    assert schema("simulate")["properties"]["exit_code"]["enum"] == codes


def test_a_batch_exits_130_if_interrupted_else_with_its_first_failure() -> None:
    assert run_end.batch_exit_code([]) == 0
    assert run_end.batch_exit_code([0, 0]) == 0
    assert run_end.batch_exit_code([0, 4, 1]) == 4
    assert run_end.batch_exit_code([1, 4]) == 1
    assert run_end.batch_exit_code([4, 130]) == 130

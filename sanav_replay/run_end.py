"""How a run ended: the stop reasons a recording writes (``sanav.recorder`` ``stopped_by``) and
the one table that maps each to the process exit code of ``sanav record`` / ``sanav simulate``.

A run that did its job exits 0: the goal was reached, or it ran as long as it was asked to
(``--duration``, the scenario's duration, the end of a video file; the end state then says
whether the goal was reached). A run whose planner found no path exits 1, as ``sanav plan``
does without a path: nothing failed, but the robot never went to the goal. A fault that
stopped the robot has its own code (4-8), so a script or CI job can tell which one without
reading the log; Ctrl-C and SIGTERM exit 130 (the run's log is complete either way).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from sanav_replay.errors import EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_OK

GOAL = "goal"
DURATION = "duration"
"""``--duration`` (or the simulator's scenario duration) passed."""
SOURCE_END = "end"
"""The source ran out of frames (a video file's end)."""
NO_PATH = "no_path"
CLEARANCE = "clearance"
"""The pipeline stopped the robot before its body would come closer than margin / 2."""
CAMERA_LOST = "camera_lost"
WHEELS_ERROR = "wheels_error"
BUS_WATCHDOG = "bus_watchdog"
TRACK_LOST = "track_lost"
IO_ERROR = "io_error"
SIGNAL = "signal"
ERROR = "error"
"""An exception in a stage: the process exits with that error's own code."""


@dataclass(frozen=True)
class RunEnd:
    """One row of the exit-code table."""

    stopped_by: str
    exit_code: int
    meaning: str


RUN_ENDS: tuple[RunEnd, ...] = (
    RunEnd(GOAL, EXIT_OK, "goal reached"),
    RunEnd(DURATION, EXIT_OK, "ran for the asked `--duration` (simulate: the scenario's duration) before "
                              "reaching the goal; the end state says where it was"),
    RunEnd(SOURCE_END, EXIT_OK, "the source ended (the end of a video file)"),
    RunEnd(NO_PATH, EXIT_CHECK_FAILED, "the planner found no path (the robot stood; as `sanav plan` without a path)"),
    RunEnd(CLEARANCE, 9, "stopped before the body would come closer than margin/2 to a sensed obstacle "
                         "(`controller.clearance_horizon_s` ahead)"),
    RunEnd(CAMERA_LOST, 4, "camera lost: no frame for `camera_stall_s` or a disconnect, after `camera_reconnects`"),
    RunEnd(WHEELS_ERROR, 5, "a servo stopped answering or refused a command while driving"),
    RunEnd(BUS_WATCHDOG, 6, "a servo's bus watchdog fired while driving (the host was silent for `bus_watchdog_ms`)"),
    RunEnd(TRACK_LOST, 7, "the robot was not tracked for more than `track_lost_s`"),
    RunEnd(IO_ERROR, 8, "the log could not be written (disk full, file system gone); readable up to the failure"),
    RunEnd(SIGNAL, EXIT_INTERRUPTED, "interrupted by Ctrl-C (SIGINT) or SIGTERM; the log is complete"),
)
_BY_REASON = {end.stopped_by: end for end in RUN_ENDS}

STOP_REASONS = tuple(_BY_REASON)


def exit_code(stopped_by: str) -> int:
    """The process exit code for a run that ended with ``stopped_by`` (an unknown reason, e.g. from
    a newer recorder, counts as a fault: 1)."""
    end = _BY_REASON.get(stopped_by)
    return end.exit_code if end is not None else EXIT_CHECK_FAILED


def meaning(stopped_by: str) -> str:
    """The table's text for a stop reason (the reason itself when it is not in the table)."""
    end = _BY_REASON.get(stopped_by)
    return end.meaning if end is not None else stopped_by


def batch_exit_code(codes: Iterable[int]) -> int:
    """A batch (several trials or logs): 130 if any run was interrupted, else the first non-zero
    code in input order, else 0."""
    codes = list(codes)
    if EXIT_INTERRUPTED in codes:
        return EXIT_INTERRUPTED
    return next((c for c in codes if c != EXIT_OK), EXIT_OK)


def markdown_table() -> str:
    """The README's table of run ends (``tests/test_run_end.py`` keeps the README equal to it)."""
    rows = ["| code | `stopped_by` | how the run ended |", "| --- | --- | --- |"]
    rows += [f"| {e.exit_code} | `{e.stopped_by}` | {e.meaning} |" for e in RUN_ENDS]
    return "\n".join(rows)

"""``sanav info RECORDING``: what is in a log or recording, and whether it is complete."""

from __future__ import annotations

import argparse
from pathlib import Path

from sanav_replay.errors import BadInputError, CorruptLogError, SanavError, TruncatedLogError

HELP = ("summarise a log or recording (MCAP, rosbag2 directory, .db3, ROS 1 .bag, video): topics, counts, rates, "
        "frame intervals, metadata, completeness")

EXAMPLES = """\
sanav info sample_logs/case1_trial1.mcap
sanav info run.mcap --json        exit 3 (and the reason) when the log is truncated or damaged
sanav info rosbag2_dir/           a rosbag2 bag (MCAP or SQLite storage, split, compressed)
sanav info a.bag b.bag            ROS 1 bags, read together
sanav info overhead.mp4           a video: its container's figures and every frame decoded
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", nargs="+", metavar="RECORDING",
                        help="an .mcap file, a rosbag2 directory, a .db3 file, ROS 1 .bag file(s) or a video")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def summarize_any(sources: list[str]) -> object:
    """The :class:`~sanav_replay.log.inspect.LogSummary` of any recording."""
    from sanav_replay.log.inspect import summarize_log

    first = Path(sources[0])
    if not first.exists():
        raise BadInputError(f"{first} does not exist", hint="check the path")
    if len(sources) == 1 and first.is_file():
        from sanav_replay.importers.recording import is_recording
        from sanav_replay.importers.video import is_video

        with open(first, "rb") as f:
            mcap = f.read(8).startswith(b"\x89MCAP")
        if is_video(first) and not is_recording(first):
            from sanav_replay.importers.summary import summarize_video

            return summarize_video(first)
        if mcap or not is_recording(first):  # MCAP, or nothing else: the MCAP reader says what is wrong
            return summarize_log(first)
    from sanav_replay.importers.summary import summarize_recording

    return summarize_recording(sources)


def run(args: argparse.Namespace) -> int:
    """Print the summary; a truncated or damaged recording also exits 3 with one line on stderr
    (with ``--json``: the summary object carries the error, hint and exit code)."""
    from sanav_replay.json_output import error_object, print_json
    from sanav_replay.log.inspect import LogSummary, format_summary, status_line
    from sanav_replay.log.reader import RECOVER_HINT
    from sanav_replay.text_table import fit_text

    summary = summarize_any(list(args.log))
    assert isinstance(summary, LogSummary)
    label = " ".join(args.log)
    problem: SanavError | None = None
    if not summary.intact:
        if summary.format == "mcap":
            hint = RECOVER_HINT.format(path=label)
        elif summary.format == "video":
            hint = f"sanav import {label} imports the frames that decode (--strict refuses it)"
        else:
            hint = f"sanav import {label} ... imports the readable part and names what was lost (--strict refuses it)"
        error = TruncatedLogError if not summary.complete else CorruptLogError
        problem = error(f"{label} is {status_line(summary)}", hint=hint)
    if args.json:
        print_json({**summary.to_dict(), **(error_object(problem) if problem else {})})
        return problem.exit_code if problem else 0
    print(fit_text(format_summary(summary)))
    if problem:
        raise problem
    return 0

"""``sanav info LOG``: what is in a log (any MCAP file), and whether it is complete."""

from __future__ import annotations

import argparse

from sanav_replay.errors import CorruptLogError, SanavError, TruncatedLogError

HELP = "summarise an MCAP log: topics, counts, rates, frame intervals, metadata, completeness"

EXAMPLES = """\
sanav info sample_logs/case1_trial1.mcap
sanav info run.mcap --json        exit 3 (and the reason) when the log is truncated or damaged
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="the .mcap file")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    """Print the summary; a truncated or damaged log also exits 3 with one line on stderr
    (with ``--json``: the summary object carries the error, hint and exit code)."""
    from sanav_replay.json_output import error_object, print_json
    from sanav_replay.log.inspect import format_summary, status_line, summarize_log
    from sanav_replay.log.reader import RECOVER_HINT
    from sanav_replay.text_table import fit_text

    summary = summarize_log(args.log)
    problem: SanavError | None = None
    if not summary.intact:
        hint = RECOVER_HINT.format(path=args.log)
        error = TruncatedLogError if not summary.complete else CorruptLogError
        problem = error(f"{args.log} is {status_line(summary)}", hint=hint)
    if args.json:
        print_json({**summary.to_dict(), **(error_object(problem) if problem else {})})
        return problem.exit_code if problem else 0
    print(fit_text(format_summary(summary)))
    if problem:
        raise problem
    return 0

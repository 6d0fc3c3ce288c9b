"""``sanav info LOG``: what is in a log (any MCAP file), and whether it is complete."""

from __future__ import annotations

import argparse
import json

from sanav_replay.errors import CorruptLogError, TruncatedLogError

HELP = "summarise an MCAP log: topics, counts, rates, frame intervals, metadata, completeness"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="the .mcap file")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    """Print the summary; a truncated or damaged log also exits 3 with one line on stderr."""
    from sanav_replay.log.inspect import format_summary, status_line, summarize_log
    from sanav_replay.log.reader import RECOVER_HINT

    summary = summarize_log(args.log)
    if args.json:
        print(json.dumps(summary.to_dict(), indent=2, sort_keys=False))
    else:
        print(format_summary(summary))
    if summary.intact:
        return 0
    hint = RECOVER_HINT.format(path=args.log)
    if not summary.complete:
        raise TruncatedLogError(f"{args.log} is {status_line(summary)}", hint=hint)
    raise CorruptLogError(f"{args.log} is {status_line(summary)}", hint=hint)

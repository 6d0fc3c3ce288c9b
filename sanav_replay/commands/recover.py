"""``sanav recover BROKEN FIXED``: rewrite what is readable of a killed recording."""

from __future__ import annotations

import argparse

HELP = "rewrite every readable message of a killed or damaged MCAP log into a complete one"

EXAMPLES = """\
sanav recover killed.mcap fixed.mcap
sanav recover killed.mcap fixed.mcap --json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("broken", metavar="BROKEN", help="the killed or damaged .mcap (only read)")
    parser.add_argument("fixed", metavar="FIXED", help="the complete .mcap to write")
    parser.add_argument("--force", action="store_true", help="replace FIXED if it exists")
    parser.add_argument("--json", action="store_true", help="print the recovery report as JSON")


def run(args: argparse.Namespace) -> int:
    from sanav_replay.json_output import print_json
    from sanav_replay.log.recover import format_report, recover
    from sanav_replay.text_table import fit_text

    report = recover(args.broken, args.fixed, overwrite=args.force)
    if args.json:
        print_json(report)
    else:
        print(fit_text(format_report(report)))
    return 0

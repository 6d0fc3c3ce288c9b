"""``sanav recover BROKEN FIXED``: rewrite what is readable of a killed recording."""

from __future__ import annotations

import argparse

HELP = "rewrite every readable message of a killed or damaged MCAP log into a complete one"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("broken", metavar="BROKEN", help="the killed or damaged .mcap (only read)")
    parser.add_argument("fixed", metavar="FIXED", help="the complete .mcap to write")
    parser.add_argument("--force", action="store_true", help="replace FIXED if it exists")


def run(args: argparse.Namespace) -> int:
    from sanav_replay.log.recover import format_report, recover

    print(format_report(recover(args.broken, args.fixed, overwrite=args.force)))
    return 0

"""``sanav params [PREFIX]``: every pipeline parameter with its default, unit, range and meaning."""

from __future__ import annotations

import argparse

HELP = "list the pipeline parameters (for --set) with their defaults, units, allowed ranges and meaning"

EXAMPLES = """\
sanav params                      all parameters
sanav params planner --json       the planner's, as JSON
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("prefix", nargs="?", default="", metavar="PREFIX",
                        help="only names starting with this, e.g. planner or detection.threshold")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    import difflib

    from sanav_replay.config import parameter_info, suggest_names
    from sanav_replay.errors import UsageError
    from sanav_replay.json_output import print_json
    from sanav_replay.text_table import format_table

    shown = [p for p in parameter_info() if p.name.startswith(args.prefix)]
    if not shown:
        sections = sorted({p.name.partition(".")[0] for p in parameter_info()})
        close = difflib.get_close_matches(args.prefix, sections, n=1) or suggest_names(args.prefix)
        raise UsageError(f"no parameter starts with {args.prefix!r}",
                         hint=f"did you mean {' or '.join(close)}?" if close else "run `sanav params` for all")
    if args.json:
        print_json({"parameters": [p.to_dict() for p in shown]})
        return 0
    rows = [[p.name, str(p.default) if p.default != "" else '""', p.unit or "-", p.range_text, p.meaning]
            for p in shown]
    print(format_table(["name", "default", "unit", "range", "meaning"], rows, right_align_from=5, drop_order=(3,), free=4))
    return 0

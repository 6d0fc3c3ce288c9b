"""`sanav stats`: repeatability statistics over logs of repeated trials, as tables, figures and a report."""

from __future__ import annotations

import argparse

from sanav_replay.commands.argtypes import positive_int

HELP = "repeatability statistics, figures and a Markdown/HTML report over logs of repeated trials"

EXAMPLES = """\
sanav stats sample_logs/ --out report/
sanav stats runs/ --out report/ --jobs 2 --json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", help="MCAP log files, directories of them or URLs (s3://bucket/run.mcap)")
    parser.add_argument("--out", required=True, help="report directory")
    parser.add_argument("--jobs", type=positive_int, default=1, help="read logs in N processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run each log as a task on this dask.distributed scheduler (e.g. tcp://host:8786; "
                             "needs the [dask] extra); overrides --jobs")
    parser.add_argument("--json", action="store_true",
                        help="print the statistics and the written files as JSON instead of the summary")


def run(args: argparse.Namespace) -> int:
    import sys

    from analysis.study import run_study
    from sanav_replay.batch import find_logs
    from sanav_replay.errors import EXIT_BAD_INPUT
    from sanav_replay.json_output import print_json
    from sanav_replay.text_table import fit_text

    result = run_study(find_logs(args.logs), args.out, jobs=args.jobs, scheduler=args.scheduler)
    if args.json:
        print_json({"statistics": result.stats.to_dict(),
                    "report": {"html": result.files.html, "markdown": result.files.markdown,
                               "stats_json": result.files.stats_json},
                    "stats_rrd": result.stats_rrd,
                    "failed": [{"log": str(p), "error": str(e), "hint": "", "exit_code": EXIT_BAD_INPUT}
                               for p, e in result.failed]})
    else:
        print(fit_text(result.summary))
        print(f"\nreport: {result.files.html}\n        {result.files.markdown}\n"
              f"statistics recording: {result.stats_rrd}")
    for path, err in result.failed:
        print(f"sanav stats: error: {path}: {err}", file=sys.stderr)
    return EXIT_BAD_INPUT if result.failed else 0

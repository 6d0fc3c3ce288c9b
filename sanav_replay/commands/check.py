"""`sanav check`: the regression test for CI — replay logs and compare with golden results."""

from __future__ import annotations

import argparse
import sys

from sanav_replay.commands.argtypes import positive_int

HELP = "replay logs and compare with the golden results stored beside them (exit 1 if anything moved)"

EXAMPLES = """\
sanav check sample_logs/                 exit 1 and a table when a result moved
sanav check my_logs/ --update-golden
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", help="MCAP log files, directories of them or URLs (s3://bucket/run.mcap)")
    parser.add_argument("--update-golden", action="store_true",
                        help="write the current results as the new golden files instead of checking")
    parser.add_argument("--jobs", type=positive_int, default=1, help="replay logs in N processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run each log as a task on this dask.distributed scheduler (e.g. tcp://host:8786; "
                             "needs the [dask] extra); overrides --jobs")
    parser.add_argument("--json", action="store_true", help="print the check items as JSON")
    parser.add_argument("--all", action="store_true", help="list every checked quantity, not only what moved")


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from sanav_replay.batch import find_logs, log_name, run_batch
    from sanav_replay.errors import EXIT_BAD_INPUT, EXIT_CHECK_FAILED, SanavError
    from sanav_replay.golden import compare_golden, read_golden, write_golden
    from sanav_replay.json_output import error_object, print_json
    from sanav_replay.replay import replay_log
    from sanav_replay.text_table import fit_text, format_table, shorten

    logs = find_logs(args.logs)
    if not args.update_golden:
        goldens = {p: read_golden(p) for p in logs}  # fail fast, before replaying anything
    results = run_batch(replay_log, logs, jobs=args.jobs, scheduler=args.scheduler, desc="check", frames=True)
    failures = [(p, r) for p, r in zip(logs, results, strict=True) if isinstance(r, SanavError)]
    reports = [(p, r) for p, r in zip(logs, results, strict=True) if not isinstance(r, SanavError)]
    for p, e in failures:
        print(f"sanav check: error: {p}: {e}", file=sys.stderr)
    if args.update_golden:
        written = [write_golden(r) for _, r in reports]
        if args.json:
            print_json({"logs_checked": 0, "items": [], "moved": 0, "written": written,
                        "failed_logs": [{"log": str(p), **error_object(e)} for p, e in failures]})
        else:
            print("\n".join(f"wrote {w}" for w in written))
        return EXIT_BAD_INPUT if failures else 0
    items = [item for p, r in reports for item in compare_golden(r, goldens[p])]
    moved = [i for i in items if not i.ok]
    if args.json:
        print_json({"logs_checked": len(reports), "items": [asdict(i) for i in items], "moved": len(moved),
                    "failed_logs": [{"log": str(p), **error_object(e)} for p, e in failures]})
    else:
        shown = items if args.all else moved
        for log in dict.fromkeys(i.log for i in shown):  # one table per log, in check order
            print(f"{log}:")
            print(format_table(["quantity", "golden", "now", "tolerance", "status"],
                               [[i.quantity, shorten(i.golden_text, 20), shorten(i.now_text, 20), i.tolerance,
                                 i.status]
                                for i in shown if i.log == log],
                               right_align_from=1, drop_order=(3,)))
            for i in shown:
                if i.log == log and i.limit and not i.ok:
                    print(fit_text(f"  too close: {i.detail}, below margin/2 = {i.golden_text} m"))
        for p, e in failures:
            print(fit_text(f"{log_name(p)}: FAILED: {e}"))
        too_close = sum(1 for i in moved if i.limit)
        print(f"{len(reports)} logs checked, {len(items)} quantities, {len(moved) - too_close} moved, "
              + (f"{too_close} below the clearance limit, " if too_close else "") + f"{len(failures)} logs failed")
    if failures:
        return EXIT_BAD_INPUT
    return EXIT_CHECK_FAILED if moved else 0

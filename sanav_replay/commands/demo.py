"""`sanav demo`: the main job on the shipped sample logs — replay them, write the Rerun files
and the statistics report, print where they are and a summary."""

from __future__ import annotations

import argparse
from pathlib import Path

from sanav_replay.commands.argtypes import positive_int

HELP = "replay the shipped sample logs, write .rrd files and the report under out/demo/"

EXAMPLES = """\
sanav demo
sanav demo --logs runs/ --out out/mine
"""


def default_sample_dir() -> Path:
    """sample_logs/ of the source checkout (the demo runs from a clone)."""
    return Path(__file__).resolve().parents[2] / "sample_logs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--logs", default=None, help="directory of logs (default: the shipped sample_logs/)")
    parser.add_argument("--out", default="out/demo", help="output directory (default out/demo)")
    parser.add_argument("--jobs", type=positive_int, default=2, help="processes (default 2)")


def run(args: argparse.Namespace) -> int:
    import sys

    from analysis.study import run_study
    from sanav_replay.batch import find_logs, log_stem, run_batch
    from sanav_replay.commands.replay import replay_item, summary_table
    from sanav_replay.errors import EXIT_BAD_INPUT, SanavError, UsageError

    logs_dir = Path(args.logs) if args.logs else default_sample_dir()
    if not logs_dir.is_dir():
        raise UsageError(f"sample log directory {logs_dir} does not exist",
                         hint="run from a clone of the repository or give --logs DIR")
    out = Path(args.out)
    logs = find_logs([str(logs_dir)])
    rrd_dir = out / "rrd"
    items = [(p, str(rrd_dir / f"{log_stem(p)}.rrd")) for p in logs]
    print(f"replaying {len(logs)} logs from {logs_dir} ...", flush=True)
    # the demo's own output folder: its recordings are replaced on every run
    results = run_batch(replay_item, items, jobs=args.jobs, desc="replay", frames=True, force_rrd=True)
    reports = [r for r in results if not isinstance(r, SanavError)]
    failed = [(p, r) for p, r in zip(logs, results, strict=True) if isinstance(r, SanavError)]
    print(summary_table(reports))
    for r in reports:
        if r.no_path_reason:
            print(f"{Path(r.log).name}: no path: {r.no_path_reason}")
    print("\ncomputing repeatability statistics ...", flush=True)
    study = run_study([p for p in logs if p not in {f for f, _ in failed}], out / "report", jobs=args.jobs)
    print(study.summary)
    print("\nRerun recordings (open with: rerun FILE):\n  " + "\n  ".join(r for _, r in items))
    print(f"  {study.stats_rrd}")
    print(f"report: {study.files.html}\n        {study.files.markdown}")
    for p, e in failed:
        print(f"sanav demo: error: {p}: {e}", file=sys.stderr)
    return EXIT_BAD_INPUT if failed else 0

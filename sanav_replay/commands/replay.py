"""`sanav replay`: re-execute logs offline, compare with the recording, write Rerun files."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

HELP = "re-run detection, planning and tracking on recorded logs and compare with what was recorded"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", help="MCAP log files, directories of them or URLs (s3://bucket/run.mcap)")
    parser.add_argument("--rrd", default=None,
                        help="write a Rerun recording: a .rrd file for one log, a directory for several")
    parser.add_argument("--force", action="store_true", help="replace .rrd files that exist")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                        help="override a recorded parameter, e.g. detection.threshold=180 (repeatable)")
    parser.add_argument("--from", dest="from_s", type=float, default=None, metavar="T",
                        help="compare from T seconds after the first frame on, starting from the run's recorded "
                             "state at T (the frames before T are run first, not compared)")
    parser.add_argument("--replan", action="store_true",
                        help="with --from: start a fresh pipeline at T instead (senses and plans from the pose at T, "
                             "so plans and wheel commands differ from the recording)")
    parser.add_argument("--to", dest="to_s", type=float, default=None, metavar="T",
                        help="stop at T seconds after the first frame")
    parser.add_argument("--realtime", action="store_true", help="pace frames at their recorded rate")
    parser.add_argument("--jobs", type=int, default=1, help="replay logs in N processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run each log as a task on this dask.distributed scheduler (e.g. tcp://host:8786; "
                             "needs the [dask] extra); overrides --jobs")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    from sanav_replay.commands.import_ import add_source_arguments

    add_source_arguments(parser.add_argument_group("ROS bags and videos, imported on the fly (nothing written)"),
                         cut=False)


def rrd_paths(logs: list[Any], rrd: str | None) -> list[str | None]:
    from sanav_replay.batch import log_stem
    from sanav_replay.errors import UsageError

    if rrd is None:
        return [None] * len(logs)
    target = Path(rrd)
    if len(logs) == 1 and target.suffix == ".rrd":
        return [str(target)]
    if target.suffix == ".rrd":
        raise UsageError(f"--rrd {rrd} is one file but {len(logs)} logs are replayed", hint="give a directory")
    return [str(target / f"{log_stem(p)}.rrd") for p in logs]


def replay_item(item: tuple[Path | str, str | None], **kwargs: Any) -> Any:
    """One log of a batch: (log path or URL, rrd path or None)."""
    from sanav_replay.replay import replay_log

    return replay_log(item[0], rrd_path=item[1], **kwargs)


def _replay_one_with_progress(item: tuple[Path | str, str | None], kwargs: dict[str, Any]) -> Any:
    """One log on a terminal: a frame progress bar while it replays."""
    from tqdm import tqdm

    from sanav_replay.errors import SanavError

    with tqdm(desc=f"replay {Path(item[0]).name}", unit="frame", file=sys.stderr, leave=False) as bar:
        def on_frame(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        try:
            return replay_item(item, on_frame=on_frame, **kwargs)
        except SanavError as err:
            return err


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def summary_table(reports: list[Any], failures: list[tuple[Any, Any]] | None = None) -> str:
    """The results table; ``failures`` ((log, SanavError) pairs) add one row each with the reason."""
    from sanav_replay.batch import log_name
    from sanav_replay.text_table import format_text_table

    rows = []
    for r in reports:
        series = {s.name: s for s in r.series}
        obst = r.obstacles
        ne = r.node_errors
        rows.append([
            log_name(r.log), str(r.frames), r.state,
            (f"{ne.first_node}-{ne.nodes_reached - 1}/{ne.nodes_total}" if ne.first_node
             else f"{ne.nodes_reached}/{ne.nodes_total}") if ne else "-",
            f"{obst.recorded_count}/{obst.replayed_count} {_fmt(obst.mean_iou, 3)}" if obst else "-",
            "yes" if r.plans_identical else "no",
            _fmt(max((p.hausdorff_m for p in r.plans if math.isfinite(p.hausdorff_m)), default=float("nan"))),
            _fmt(series["wheel_commands"].max_abs_diff, 4),
            _fmt(series["kf_track"].rms_diff, 6),
            f"{_fmt(float(sum(ne.klt_pct) / len(ne.klt_pct)), 2)}/{_fmt(max(ne.klt_pct), 2)}" if ne and ne.klt_pct else "-",
            f"{_fmt(float(sum(ne.kf_pct) / len(ne.kf_pct)), 2)}/{_fmt(max(ne.kf_pct), 2)}" if ne and ne.kf_pct else "-",
            _fmt(r.timing.get("frames_per_s"), 0),
        ])
    headers = ["log", "frames", "state", "nodes reached", "obstacles rec/rep IoU", "plans same", "Hausdorff m",
               "wheels max|d| rad/s", "KF rms d m", "KLT err % mean/max", "KF err % mean/max", "frames/s"]
    if failures:
        headers.append("error")
        rows = [[*row, ""] for row in rows]
        rows += [[log_name(p), "-", "FAILED", *["-"] * 9, str(e)] for p, e in failures]
    return format_text_table(headers, rows)


def run(args: argparse.Namespace) -> int:
    from sanav_replay.batch import find_logs, run_batch
    from sanav_replay.config import PipelineConfig
    from sanav_replay.errors import EXIT_BAD_INPUT, SanavError
    from sanav_replay.log.output import file_size_text, refuse_existing

    PipelineConfig().with_overrides(args.overrides)  # validate names and types before any work
    kwargs: dict[str, Any] = {"overrides": tuple(args.overrides), "from_s": args.from_s, "to_s": args.to_s,
                              "realtime": args.realtime, "replan": args.replan}
    if args.calib is not None or args.scenario is not None:  # bags / videos, imported on the fly
        from sanav_replay.commands.import_ import options_from_args

        kwargs["import_options"] = options_from_args(args)
        logs: list[Any] = [Path(p) for p in args.logs]
    else:
        logs = find_logs(args.logs)
    rrds = rrd_paths(logs, args.rrd)
    for rrd in rrds:  # before any replay runs
        if rrd is not None:
            refuse_existing(rrd, force=args.force)
    items = [(p, r) for p, r in zip(logs, rrds, strict=True)]
    if len(items) == 1 and args.scheduler is None and sys.stderr.isatty():
        results = [_replay_one_with_progress(items[0], kwargs)]
    else:
        results = run_batch(replay_item, items, jobs=args.jobs, scheduler=args.scheduler, desc="replay", **kwargs)
    reports = [r for r in results if not isinstance(r, SanavError)]
    failures = [(p, r) for (p, _), r in zip(items, results, strict=True) if isinstance(r, SanavError)]
    if args.json:
        out = {"logs": [r.to_dict() for r in reports],
               "failed": [{"log": str(p), "error": str(e), "exit_code": e.exit_code} for p, e in failures]}
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        if reports or failures:
            print(summary_table(reports, failures))
        for r in reports:
            if r.no_path_reason:
                print(f"{Path(r.log).name}: no path: {r.no_path_reason}")
            if r.damage:
                print(f"{Path(r.log).name}: damaged log, replayed what is readable: {r.damage}")
        for rr_ in rrds:
            if rr_ is not None and any(Path(rp.log).stem == Path(rr_).stem or len(rrds) == 1 for rp in reports):
                size = f" ({file_size_text(rr_)})" if Path(rr_).is_file() else ""
                print(f"rerun file: {rr_}{size}")
        for p, e in failures:
            print(f"sanav replay: error: {p}: {e}", file=sys.stderr)
    if failures:
        return max(e.exit_code for _, e in failures) if not reports else EXIT_BAD_INPUT
    return 0


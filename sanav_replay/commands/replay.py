"""`sanav replay`: re-execute logs offline, compare with the recording, write Rerun files."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from sanav_replay import view_args
from sanav_replay.commands.argtypes import non_negative_float, positive_int

HELP = "re-run detection, planning and tracking on recorded logs and compare with what was recorded"

EXAMPLES = """\
sanav replay sample_logs/case1_trial1.mcap --rrd case1.rrd
sanav replay runs/ --set detection.threshold=180 --jobs 2 --json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", help="MCAP log files, directories of them or URLs (s3://bucket/run.mcap)")
    parser.add_argument("--rrd", default=None,
                        help="write a Rerun recording: a .rrd file for one log, a directory for several")
    parser.add_argument("--force", action="store_true", help="replace .rrd files that exist")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                        help="override a recorded parameter, e.g. detection.threshold=180 (repeatable)")
    parser.add_argument("--from", dest="from_s", type=non_negative_float, default=None, metavar="T",
                        help="compare from T seconds after the first frame on, starting from the run's recorded "
                             "state at T (the frames before T are run first, not compared)")
    parser.add_argument("--replan", action="store_true",
                        help="with --from: start a fresh pipeline at T instead (senses and plans from the pose at T, "
                             "so plans and wheel commands differ from the recording)")
    parser.add_argument("--to", dest="to_s", type=non_negative_float, default=None, metavar="T",
                        help="stop at T seconds after the first frame")
    parser.add_argument("--realtime", action="store_true", help="pace frames at their recorded rate")
    parser.add_argument("--jobs", type=positive_int, default=1, help="replay logs in N processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run each log as a task on this dask.distributed scheduler (e.g. tcp://host:8786; "
                             "needs the [dask] extra); overrides --jobs")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    view_args.add_arguments(parser)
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


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _mean_max(errors: tuple[float, ...]) -> str:
    """'mean/max' of the scored node errors (the start node is not scored), '-' when none."""
    return f"{_fmt(sum(errors) / len(errors), 2)}/{_fmt(max(errors), 2)}" if errors else "-"


def summary_table(reports: list[Any], failures: list[tuple[Any, Any]] | None = None) -> str:
    """The results table; ``failures`` ((log, SanavError) pairs) add one row each with the reason."""
    from sanav_replay.batch import log_name
    from sanav_replay.text_table import format_table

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
            *(_mean_max(ne.scored_pct(tracker) if ne else ()) for tracker in ("klt", "kf")),
            _fmt(r.timing.get("frames_per_s"), 0),
        ])
    headers = ["log", "frames", "state", "nodes reached", "obstacles rec/rep IoU", "plans same", "Hausdorff m",
               "wheels max|d| rad/s", "KF rms d m", "KLT err % mean/max", "KF err % mean/max", "frames/s"]
    if failures:
        headers.append("error")
        rows = [[*row, ""] for row in rows]
        rows += [[log_name(p), "-", "FAILED", *["-"] * 9, str(e)] for p, e in failures]
    # to fit a narrow terminal: hide frames/s, KF rms, wheels, Hausdorff, KF err, obstacles, nodes; errors go
    # under their row
    return format_table(headers, rows, drop_order=(11, 8, 7, 6, 10, 4, 3), free=12 if failures else None)


def run(args: argparse.Namespace) -> int:
    from sanav_replay.batch import find_logs, run_batch
    from sanav_replay.config import PipelineConfig, describe_overrides, override_values
    from sanav_replay.errors import EXIT_BAD_INPUT, SanavError, UsageError
    from sanav_replay.json_output import error_object, print_json
    from sanav_replay.log.output import file_size_text, refuse_existing
    from sanav_replay.text_table import fit_text

    PipelineConfig().with_overrides(args.overrides)  # validate names, types and ranges before any work
    if args.from_s is not None and args.to_s is not None and args.to_s <= args.from_s:
        raise UsageError(f"--to {args.to_s:g} is not after --from {args.from_s:g}",
                         hint="give a time window with --from T1 --to T2, T1 < T2 seconds")
    watched = args.view is not None or args.foxglove is not None
    if watched and (args.jobs > 1 or args.scheduler is not None):
        raise UsageError("--view and --foxglove watch one replay at a time", hint="drop --jobs / --scheduler")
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
    viewers = view_args.open_viewers(args.view, args.foxglove)
    if viewers is not None:
        kwargs["viewers"] = viewers
    try:
        results = run_batch(replay_item, items, jobs=args.jobs, scheduler=args.scheduler, desc="replay",
                            frames=True, **kwargs)
    finally:
        if viewers is not None:
            viewers.report()
    reports = [r for r in results if not isinstance(r, SanavError)]
    failures = [(p, r) for (p, _), r in zip(items, results, strict=True) if isinstance(r, SanavError)]
    if args.json:
        print_json({"overrides": override_values(args.overrides), "logs": [r.to_dict() for r in reports],
                    "failed": [{"log": str(p), **error_object(e)} for p, e in failures]})
    else:
        if args.overrides:
            print(f"with --set {describe_overrides(args.overrides)}")
        if reports or failures:
            print(summary_table(reports, failures))
        for r in reports:
            if r.no_path_reason:
                print(fit_text(f"{Path(r.log).name}: no path: {r.no_path_reason}"))
            if r.damage:
                print(fit_text(f"{Path(r.log).name}: damaged log, replayed what is readable: {r.damage}"))
        for rr_ in rrds:
            if rr_ is not None and any(Path(rp.log).stem == Path(rr_).stem or len(rrds) == 1 for rp in reports):
                size = f" ({file_size_text(rr_)})" if Path(rr_).is_file() else ""
                print(f"rerun file: {rr_}{size}")
        for p, e in failures:
            print(f"sanav replay: error: {p}: {e}", file=sys.stderr)
    if failures:
        return max(e.exit_code for _, e in failures) if not reports else EXIT_BAD_INPUT
    return 0


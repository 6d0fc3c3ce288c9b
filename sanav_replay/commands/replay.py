"""`sanav replay`: re-execute logs offline, compare with the recording, write Rerun files."""

from __future__ import annotations

import argparse
import contextlib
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


def rrd_paths(logs: list[Any], rrd: str | None) -> list[Path | None]:
    from sanav_replay.batch import log_stem
    from sanav_replay.errors import UsageError

    if rrd is None:
        return [None] * len(logs)
    target = Path(rrd)
    if len(logs) == 1 and target.suffix == ".rrd":
        return [target]
    if target.suffix == ".rrd":
        raise UsageError(f"--rrd {rrd} is one file but {len(logs)} logs are replayed", hint="give a directory")
    return [target / f"{log_stem(p)}.rrd" for p in logs]


def _for_cluster(overrides: list[str], import_options: Any) -> tuple[list[str], Any]:
    """The input files named in ``--set tracker.cascade=`` and the import options, absolute: a
    worker opens them from its own directory."""
    import dataclasses

    def absolute(path: str) -> str:
        return path if not path or Path(path).is_absolute() else str(Path.cwd() / path)

    out = []
    for assignment in overrides:
        name, eq, value = assignment.partition("=")
        out.append(f"{name}={absolute(value.strip())}" if eq and name.strip() == "tracker.cascade" else assignment)
    if import_options is not None:
        scenario = import_options.scenario
        import_options = dataclasses.replace(
            import_options, calib=absolute(import_options.calib),
            scenario=absolute(scenario) if Path(scenario).suffix == ".json" else scenario)
    return out, import_options


def replay_item(item: tuple[Path | str, Path | None], **kwargs: Any) -> Any:
    """One log of a batch: (log path or URL, rrd path or None)."""
    from sanav_replay.log.output import claim_output
    from sanav_replay.replay import replay_log

    force = bool(kwargs.pop("force_rrd", False))
    if item[1] is None:
        return replay_log(item[0], rrd_path=None, **kwargs)
    Path(item[1]).parent.mkdir(parents=True, exist_ok=True)
    with claim_output(item[1], force=force) as claim:  # written beside, renamed when complete
        return replay_log(item[0], rrd_path=claim.partial, **kwargs)


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _nodes_reached(ne: Any) -> str:
    """A whole run: nodes reached of all (``3/4``, the start counted). A window (``--from``): the
    nodes it scored, by index: ``#1-3/4``, ``#2/4`` for one, ``-`` when it reached no new node."""
    if ne is None:
        return "-"
    if not ne.first_node:
        return f"{ne.nodes_reached}/{ne.nodes_total}"
    last = ne.nodes_reached - 1
    if last < ne.first_node:
        return "-"
    return f"#{ne.first_node}/{ne.nodes_total}" if last == ne.first_node else f"#{ne.first_node}-{last}/{ne.nodes_total}"


def _plans_same(report: Any) -> str:
    """yes / no; '-' when the log recorded no plan to compare with (an imported bag) but one was replayed."""
    if not any(p.recorded_nodes for p in report.plans) and any(p.replayed_nodes for p in report.plans):
        return "-"
    return "yes" if report.plans_identical else "no"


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
            _nodes_reached(ne),
            (f"{obst.recorded_count}/{obst.replayed_count} {_fmt(obst.mean_iou, 3)}" if obst.recorded_count is not None
             else f"-/{obst.replayed_count}") if obst else "-",
            _plans_same(r),
            _fmt(max((p.hausdorff_m for p in r.plans if math.isfinite(p.hausdorff_m)), default=float("nan"))),
            _fmt(series["wheel_commands"].max_abs_diff, 4),
            _fmt(series["kf_track"].rms_diff, 6),
            *(_mean_max(ne.scored_pct(tracker) if ne else ()) for tracker in ("klt", "kf")),
            clearance_cell(r.clearance),
            _fmt(r.timing.get("frames_per_s"), 0),
        ])
    headers = ["log", "frames", "state", "nodes reached", "obstacles rec/rep IoU", "plans same", "Hausdorff m",
               "wheels max|d| rad/s", "KF rms d m", "KLT err % mean/max", "KF err % mean/max", "clearance m", "frames/s"]
    if failures:
        headers.append("error")
        rows = [[*row, ""] for row in rows]
        rows += [[log_name(p), "-", "FAILED", *["-"] * 10, str(e)] for p, e in failures]
    # to fit a narrow terminal: hide frames/s, KF rms, wheels, Hausdorff, KF err, obstacles, nodes; errors go
    # under their row
    return format_table(headers, rows, drop_order=(12, 8, 7, 6, 10, 4, 3), free=13 if failures else None)


def clearance_cell(c: Any) -> str:
    """Executed clearance for a table cell: metres, where (GT = ground truth, KF = track) and
    ``< margin/2`` when the run came closer than it may."""
    if c is None or not math.isfinite(c.closest_clearance_m):
        return "-"
    source = "GT" if c.source == "ground_truth" else "KF"
    return f"{c.closest_clearance_m:.3f} {source}" + ("" if c.ok else f" < {c.required_m:.3f}")


def _refuse_recordings(paths: list[str]) -> None:
    """A ROS bag or video given without --calib / --scenario: say how it is replayed."""
    from sanav_replay.errors import UsageError
    from sanav_replay.importers.recording import is_recording
    from sanav_replay.importers.video import is_video

    for raw in paths:
        p = Path(raw)
        if not p.exists() or (p.is_dir() and not (p / "metadata.yaml").is_file()):
            continue
        with open(p, "rb") if p.is_file() else contextlib.nullcontext(None) as f:
            mcap = f is not None and f.read(8).startswith(b"\x89MCAP")
        if (is_recording(p) and not mcap) or (p.is_file() and is_video(p)):
            raise UsageError(f"{p} is a recording of another tool, not a sanav log",
                             hint=f"replay it with --calib CALIB.json --scenario NAME|MAP.json (imported on the fly) "
                                  f"or `sanav import` it first; `sanav info {p}` shows what it holds")


def run(args: argparse.Namespace) -> int:
    from sanav_replay.batch import find_logs, run_batch
    from sanav_replay.config import PipelineConfig, describe_overrides, override_values
    from sanav_replay.errors import SanavError, UsageError
    from sanav_replay.json_output import error_object, print_json
    from sanav_replay.log.output import file_size_text, refuse_existing
    from sanav_replay.run_end import batch_exit_code
    from sanav_replay.text_table import fit_text

    config = PipelineConfig().with_overrides(args.overrides)  # names, types and ranges before any work
    if config.tracker.cascade:  # a --set cascade is read before any log or .rrd is touched
        from sanav_replay.tracking.detector import RobotDetector

        RobotDetector.from_params(config.tracker)
    if args.from_s is not None and args.to_s is not None and args.to_s <= args.from_s:
        raise UsageError(f"--to {args.to_s:g} is not after --from {args.from_s:g}",
                         hint="give a time window with --from T1 --to T2, T1 < T2 seconds")
    watched = args.view is not None or args.foxglove is not None
    if watched and (args.jobs > 1 or args.scheduler is not None):
        raise UsageError("--view and --foxglove watch one replay at a time", hint="drop --jobs / --scheduler")
    kwargs: dict[str, Any] = {"overrides": tuple(args.overrides), "from_s": args.from_s, "to_s": args.to_s,
                              "realtime": args.realtime, "replan": args.replan, "force_rrd": args.force}
    if args.calib is not None or args.scenario is not None:  # bags / videos, imported on the fly
        from sanav_replay.commands.import_ import options_from_args

        kwargs["import_options"] = options_from_args(args)
        logs: list[Any] = [Path(p) for p in args.logs]
    else:
        _refuse_recordings(args.logs)
        logs = find_logs(args.logs)
    rrds = rrd_paths(logs, args.rrd)
    if args.scheduler is not None:  # written where the client says, reported where it is
        rrds = [Path.cwd() / r if r is not None and not r.is_absolute() else r for r in rrds]
        kwargs["overrides"], options = _for_cluster(list(args.overrides), kwargs.get("import_options"))
        kwargs["overrides"] = tuple(kwargs["overrides"])
        if options is not None:
            kwargs["import_options"] = options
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
            print(f"with --set {describe_overrides(args.overrides, [r.recorded_values for r in reports])}")
        if reports or failures:
            print(summary_table(reports, failures))
        for r in reports:
            if r.no_path_reason:
                print(fit_text(f"{Path(r.log).name}: no path: {r.no_path_reason}"))
            if r.damage:
                print(fit_text(f"{Path(r.log).name}: damaged log, replayed what is readable: {r.damage}"))
        for rr_ in rrds:
            if rr_ is not None and any(Path(rp.log).stem == rr_.stem or len(rrds) == 1 for rp in reports):
                size = (f" ({file_size_text(rr_)})" if rr_.is_file()
                        else " (written by a worker; not on this machine's file system)")
                print(f"rerun file: {rr_}{size}")
        for p, e in failures:
            print(f"sanav replay: error: {p}: {e}", file=sys.stderr)
    return batch_exit_code(r.exit_code if isinstance(r, SanavError) else 0 for r in results)


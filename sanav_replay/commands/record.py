"""`sanav record`: a live run (camera, video file or simulator at real time) to one MCAP log."""

from __future__ import annotations

import argparse

from sanav_replay import view_args
from sanav_replay.commands.argtypes import positive_float

HELP = "record a live run (camera:INDEX|URL, video:PATH or sim:SCENARIO) to an MCAP log"

EXAMPLES = """\
sanav record --source sim:case1 --out run.mcap --duration 30
sanav record --source camera:0 --calib calib.json --scenario case1 --out run.mcap
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", required=True, help="camera:0, camera:rtsp://..., video:run.mp4 or sim:case1")
    parser.add_argument("--out", default=None,
                        help="output .mcap file (default: sanav_YYYY_MM_DD-HH_MM_SS.mcap here)")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    parser.add_argument("--duration", type=positive_float, default=None, help="stop after this many seconds")
    parser.add_argument("--calib", default=None, help="calibration JSON from sanav calibrate (required for camera/video)")
    parser.add_argument("--scenario", default=None, help="map and goal for camera/video sources (name or .json)")
    parser.add_argument("--trial", type=int, default=1, help="trial number written into the log")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter")
    parser.add_argument("--quiet", action="store_true", help="no live progress line")
    parser.add_argument("--json", action="store_true",
                        help="print how the run ended as JSON (schema record.json); the exit code says it too")
    parser.add_argument("--wheels", default=None, metavar="SPEC",
                        help="drive Dynamixel wheels: dynamixel:/dev/ttyUSB0?ids=1,2&protocol=1&baud=57600&signs=1,-1 "
                             "or a robot .json file")
    parser.add_argument("--safety", action="append", default=[], metavar="NAME=VALUE",
                        help="a stop rule: command_timeout_s, bus_watchdog_ms, track_lost_s, camera_stall_s, "
                             "camera_reconnects, torque_off_at_end, health_period_s, reply_margin_ms")
    view_args.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from recorder.live import Progress
    from recorder.runs import open_live, run_live
    from sanav_replay import run_end
    from sanav_replay.config import PipelineConfig, SafetyParams, describe_overrides
    from sanav_replay.errors import UsageError
    from sanav_replay.log.output import (
        claim_output,
        file_size_text,
        refuse_existing,
        timestamped_path,
    )

    out = Path(args.out) if args.out is not None else timestamped_path()
    if out.exists() and out.is_dir():
        raise UsageError(f"--out {out} is a directory", hint="give a file name such as run.mcap")
    config = PipelineConfig().with_overrides(args.overrides)
    safety = SafetyParams().with_overrides(args.safety)
    refuse_existing(out, force=args.force)  # before the camera and the wheels are opened
    # every input (robot file, calibration, scenario, cascade, source, wheels) before the output is claimed
    setup = open_live(args.source, config=config, duration_s=args.duration, calib_path=args.calib, seed=args.seed,
                      scenario_for_task=args.scenario, wheels=args.wheels, safety=safety)
    with setup:
        if args.overrides and not args.json:
            print(f"with --set {describe_overrides(args.overrides)}")
        viewers = view_args.open_viewers(args.view, args.foxglove)
        try:
            # locked for the whole run; written in place, so a killed recording keeps what it recorded
            with claim_output(out, force=args.force, in_place=True):
                summary = run_live(setup, out, config=config, duration_s=args.duration, trial=args.trial,
                                   seed=args.seed, progress=Progress(enabled=not args.quiet), safety=safety,
                                   viewer=viewers)
        finally:
            if viewers is not None:
                viewers.report()
    if args.json:
        from sanav_replay.json_output import print_json

        print_json(summary.to_dict())
    else:
        dropped = sum(summary.dropped.values())
        print(f"{out}: {summary.frames} frames over {summary.duration_s:.1f} s, {dropped} dropped, "
              f"{file_size_text(out)}, stopped by {summary.stopped_by}, end state {summary.state}")
    if summary.exit_code:
        print(f"sanav record: stopped by {summary.stopped_by}: {summary.error or run_end.meaning(summary.stopped_by)}",
              file=sys.stderr)
    return summary.exit_code

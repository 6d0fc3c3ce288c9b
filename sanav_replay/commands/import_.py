"""`sanav import`: a ROS bag (rosbag2 MCAP/SQLite, ROS 1) or a video file -> a sanav log."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sanav_replay.importers import ImportOptions, ImportResult

HELP = "import a ROS bag (rosbag2 .mcap/.db3 or directory, ROS 1 .bag) or a video file as a sanav log"

EXAMPLES = """\
sanav import run_bag/ --calib calib.json --scenario case1 --out run.mcap
sanav import run.bag --calib calib.json --scenario map.json --image-topic /cam/image_raw --out run.mcap --json
sanav import overhead.mp4 --calib calib.json --scenario case1 --start 2 --end 30 --out run.mcap
"""


def add_source_arguments(parser: Any, *, cut: bool = True) -> None:
    """The options an import needs; `sanav replay` takes the same for bags on the fly."""
    parser.add_argument("--calib", metavar="CALIB.json", default=None,
                        help="calibration of the camera that recorded the source (sanav calibrate)")
    parser.add_argument("--scenario", metavar="NAME|MAP.json", default=None, help="the map and goal (the task)")
    parser.add_argument("--image-topic", default=None, help="image topic (default: the only one)")
    parser.add_argument("--cmd-topic", default=None, help="Twist / TwistStamped topic (default: the only one)")
    if cut:
        parser.add_argument("--start", dest="start_s", type=float, default=None, metavar="S",
                            help="skip the first S seconds of the source")
        parser.add_argument("--end", dest="end_s", type=float, default=None, metavar="S",
                            help="stop S seconds after the start of the source")
    parser.add_argument("--lossless", action="store_true", help="store frames as PNG instead of JPEG")
    parser.add_argument("--quality", type=int, default=90, metavar="Q", help="JPEG quality 1-100 (default 90)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sources", nargs="+", metavar="SOURCE",
                        help="rosbag2 directory, .mcap or .db3 file, ROS 1 .bag file(s), or a video file")
    parser.add_argument("--out", required=True, metavar="RUN.mcap", help="the sanav log to write")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    parser.add_argument("--json", action="store_true", help="print what was imported as JSON")
    parser.add_argument("--strict", action="store_true",
                        help="refuse a source that lost anything (cut, damaged, dropped frames): exit 3, nothing written")
    add_source_arguments(parser)


def options_from_args(args: argparse.Namespace) -> ImportOptions:
    from sanav_replay.errors import UsageError
    from sanav_replay.importers import ImportOptions

    if args.calib is None:
        raise UsageError("importing needs --calib CALIB.json", hint="make one with sanav calibrate")
    if args.scenario is None:
        raise UsageError("importing needs --scenario NAME|MAP.json for the map and goal")
    if not 1 <= args.quality <= 100:
        raise UsageError(f"--quality {args.quality} is not in 1..100")
    return ImportOptions(args.calib, args.scenario, image_topic=args.image_topic, cmd_topic=args.cmd_topic,
                         start_s=getattr(args, "start_s", None), end_s=getattr(args, "end_s", None),
                         lossless=args.lossless, jpeg_quality=args.quality, strict=bool(getattr(args, "strict", False)))


def import_report(result: ImportResult) -> dict[str, Any]:
    """The ``sanav import --json`` document (schema sanav_replay/schemas/import.json)."""
    kind, _, _label = result.source.partition(":")
    details = dict(result.details)
    return {
        "path": str(result.path),
        "size_bytes": result.path.stat().st_size,
        "source_kind": kind,
        "source_format": details.get("bag_format", kind),
        "sources": details.get("imported_from", _label).split(","),
        "image_topic": details.get("image_topic") or None,
        "cmd_topic": details.get("cmd_topic") or None,
        "frame_storage": details.get("frame_storage", "jpeg"),
        "frames": result.frames,
        "commands": result.commands,
        "messages_read": result.messages_read,
        "duration_s": result.duration_s,
        "first_stamp_ns": result.first_stamp_ns,
        "last_stamp_ns": result.last_stamp_ns,
        "interrupted": result.interrupted,
        "lost": result.lost,
        "stamp_problems": result.stamp_problems,
        "nominal_fps": _nominal_fps(result.path),
    }


def _nominal_fps(path: Any) -> float | None:
    from sanav_replay.log import topics as t
    from sanav_replay.log.reader import LogReader

    with LogReader(path) as reader:
        text = reader.metadata().get(t.METADATA_CONFIG, {}).get("camera.fps_nominal")
    return float(text) if text else None


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from sanav_replay.importers import StopFlag, import_recording
    from sanav_replay.log.output import refuse_existing

    options = options_from_args(args)
    out = Path(args.out)
    refuse_existing(out, force=args.force)  # before any work (import_recording claims it for the run)
    stop = StopFlag()
    with tqdm(desc=f"import {out.name}", unit="msg", file=sys.stderr, leave=False,
              disable=not sys.stderr.isatty()) as bar:
        def progress(done: int, total: int) -> None:
            bar.total = total
            if done - bar.n >= 50 or done == total:
                bar.update(done - bar.n)

        with stop.catch_sigint():
            result = import_recording(args.sources, out, options, progress=progress, stop=stop, force=args.force)
    for line in (result.lost, result.stamp_problems):
        if line:
            print(f"sanav import: {args.sources[0] if len(args.sources) == 1 else 'the bags'}: {line}", file=sys.stderr)
    if args.json:
        from sanav_replay.json_output import print_json

        print_json(import_report(result))
        return 130 if result.interrupted else 0
    print(f"{result.path}: {result.frames} frames, {result.commands} commands, {result.duration_s:.2f} s"
          + (" (interrupted: the log is complete up to there)" if result.interrupted else ""))
    return 130 if result.interrupted else 0

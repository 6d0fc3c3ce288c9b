"""`sanav simulate`: closed-loop simulator trials as fast as possible, one log per trial."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from sanav_replay import view_args
from sanav_replay.commands.argtypes import positive_float, positive_int

HELP = "run simulated trials of a scenario as fast as possible, one MCAP log per trial"

EXAMPLES = """\
sanav simulate --scenario case1 --trials 3 --out runs/
sanav simulate --scenario my_map.json --trials 10 --seed 7 --set planner.cell_size_m=0.15 --out runs/
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, help="shipped scenario name (case1, case2, nopath, widegap) or a .json file")
    parser.add_argument("--trials", type=positive_int, default=3, help="number of trials (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="base seed; trial n uses seed + 1000 n")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--force", action="store_true", help="replace trial logs that exist in --out")
    parser.add_argument("--fps", type=positive_float, default=None, help="camera frame rate (default: the scenario's)")
    parser.add_argument("--duration", type=positive_float, default=None, help="longest run in seconds (default: the scenario's)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter, e.g. planner.cell_size_m=0.15")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--json", action="store_true",
                        help="print how each trial ended as JSON (schema simulate.json); the exit code says it too")
    view_args.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from recorder.live import Progress
    from recorder.runs import simulate_trial, trial_seed
    from sanav_replay import run_end
    from sanav_replay.config import PipelineConfig, describe_overrides
    from sanav_replay.errors import EXIT_INTERRUPTED, UsageError
    from sanav_replay.log.output import claim_output, file_size_text, refuse_existing
    from sanav_replay.tracking.detector import RobotDetector
    from sanav_replay.world import load_scenario

    if args.trials < 1:
        raise UsageError(f"--trials {args.trials} must be at least 1")
    scenario = load_scenario(args.scenario)
    config = PipelineConfig().with_overrides(args.overrides)
    detector = RobotDetector.from_params(config.tracker)  # a bad cascade is one line before any file exists
    if args.overrides and not args.json:
        print(f"with --set {describe_overrides(args.overrides)}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file", hint="give a directory for the trial logs")
    paths = [out / f"{scenario.name}_trial{trial}.mcap" for trial in range(1, args.trials + 1)]
    for path in paths:  # refuse before any trial runs, not after the first ones
        refuse_existing(path, force=args.force)
    out.mkdir(parents=True, exist_ok=True)
    viewers = view_args.open_viewers(args.view, args.foxglove)
    trials = []
    interrupted = False
    try:
        for trial, path in enumerate(paths, start=1):
            seed = trial_seed(args.seed, trial)
            with claim_output(path, force=args.force) as claim:  # written beside, renamed when complete
                summary = simulate_trial(scenario, claim.partial, trial=trial, seed=seed, config=config, fps=args.fps,
                                         duration_s=args.duration, progress=Progress(enabled=not args.quiet),
                                         viewer=viewers, detector=detector)
            summary = dataclasses.replace(summary, path=path)  # where it is now, not the partial it was written to
            trials.append(summary)
            if not args.json:
                print(f"{path}: {summary.frames} frames, {summary.duration_s:.1f} s simulated, "
                      f"stopped by {summary.stopped_by}, end state {summary.state}, {file_size_text(path)}",
                      file=sys.stdout)
            if summary.exit_code:
                print(f"sanav simulate: {path}: stopped by {summary.stopped_by}: "
                      f"{summary.error or run_end.meaning(summary.stopped_by)}", file=sys.stderr)
            if summary.stopped_by == run_end.SIGNAL:
                break  # Ctrl-C / SIGTERM ends the batch, not just this trial
    except KeyboardInterrupt:  # between trials (a trial's own run ends by signal): the finished ones stay
        interrupted = True
    finally:
        if viewers is not None:
            viewers.report()
    code = EXIT_INTERRUPTED if interrupted else run_end.batch_exit_code(s.exit_code for s in trials)
    if args.json:
        from sanav_replay.json_output import print_json

        print_json({"scenario": scenario.name, "trials": [s.to_dict() for s in trials],
                    "trials_asked": args.trials, "exit_code": code})
    elif len(paths) > 1 and len(trials) < len(paths):
        print(f"sanav simulate: interrupted after {len(trials)} of {len(paths)} trials", file=sys.stderr)
    return code

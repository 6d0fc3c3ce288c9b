"""Closed-loop clearance benchmark: simulated runs on generated maps, judged on ground truth.

    python -m benchmarks.bench_clearance [--maps 16] [--seeds report|select] [--fps 10]
        [--baseline 68cda52] [--no-baseline] [--set NAME=VALUE ...]

Maps alternate between :func:`benchmarks.mapgen.generate_map` (the planning benchmark's maps:
barriers with 0.30-0.50 m gaps, clutter that the camera sees as boxes a few cm apart) and
:func:`benchmarks.mapgen.generate_closed_loop_map` (gaps just above the rule's limit, offset
corridors with two corners, rotated and touching boxes, merged-looking pairs, starts facing a
wall or a corner). Seeds: ``select`` = 0, 1, 2, ... (where the settings were chosen),
``report`` = 1000, 1001, ... (held out; the default).

Per map:

* whether a path exists for the *true* obstacles (this tree's planner on the scenario's boxes:
  complete for the gap rule); maps without one are listed but not counted;
* one closed-loop run through the pipeline of ``sanav simulate`` (:func:`recorder.runs.simulate_trial`:
  rendered frames, obstacle detection, planning, following, tracking, the simulated robot with
  the default wheel noise and slip) written to a temporary log and read back; success = end
  state ``done``;
* the executed clearance: the body swept along the log's ground-truth poses against the true
  obstacle rectangles and the map's edge, with shapely (:mod:`benchmarks.groundtruth`);
* the plan on the true obstacles, this tree against ``--baseline`` (git archive of that
  revision in a temporary folder, planned in a subprocess in the same run): length ratio and
  warm planning time (median of 5 after one warm-up call) of each.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.groundtruth import executed_clearance
from benchmarks.mapgen import PlanningMap, generate_closed_loop_map, generate_map
from sanav_replay.config import PipelineConfig
from sanav_replay.errors import NoPathError
from sanav_replay.world import Pose2D, Scenario

REPORT_SEED0 = 1000
"""Report seeds start here; selection seeds at 0."""
DURATION_S = 80.0
BASELINE = "68cda52"


@dataclass(frozen=True)
class Row:
    name: str
    truth_path: bool
    state: str = ""
    clearance_m: float = math.nan
    closest: str = ""
    length_m: float = math.nan
    baseline_length_m: float = math.nan
    plan_ms: float = math.nan
    baseline_ms: float = math.nan
    plan_room_m: float = math.nan
    run_s: float = math.nan


def maps(n: int, seeds: str) -> list[tuple[str, PlanningMap]]:
    base = REPORT_SEED0 if seeds == "report" else 0
    out = []
    for k in range(n):
        seed = base + k // 2
        out.append((f"std{seed}", generate_map(seed)) if k % 2 == 0 else (f"cl{seed}", generate_closed_loop_map(seed)))
    return out


def _plan_ms(m: PlanningMap, config: PipelineConfig) -> tuple[Any, float]:
    from sanav_replay.planning.shape_aware import plan_paths

    def once() -> Any:
        return plan_paths(m.obstacles, m.map_size_m, m.start, m.goal_xy_m, config.robot, config.planner)

    plan = once()
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        once()
        times.append(time.perf_counter() - t0)
    return plan, 1000.0 * float(np.median(times))


def _closed_loop(name: str, m: PlanningMap, config: PipelineConfig, fps: float, seed: int) -> tuple[str, list[Pose2D]]:
    from recorder.runs import simulate_trial
    from sanav_replay.log import topics as t
    from sanav_replay.log.reader import LogReader

    scenario = Scenario(name=name, map_size_m=m.map_size_m, obstacles=m.obstacles, start=m.start,
                        goal_xy_m=m.goal_xy_m, duration_s=DURATION_S)
    with tempfile.TemporaryDirectory(prefix="sanav-clearance-") as tmp:
        path = Path(tmp) / f"{name}.mcap"
        summary = simulate_trial(scenario, path, trial=1, seed=seed, config=config, fps=fps)
        with LogReader(path) as reader:
            poses = [Pose2D(x.msg.x_m, x.msg.y_m, x.msg.theta_rad) for x in reader.messages([t.GROUND_TRUTH_POSE])]
    return summary.state, poses


_BASELINE_SCRIPT = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.errors import NoPathError
from sanav_replay.planning.shape_aware import plan_paths
from sanav_replay.world import Obstacle, Pose2D
out = []
for m in json.load(sys.stdin):
    obs = tuple(Obstacle(o[0], tuple(o[1]), tuple(o[2]), o[3]) for o in m["obstacles"])
    args = (obs, tuple(m["map"]), Pose2D(*m["start"]), tuple(m["goal"]), RobotParams(), PlannerParams())
    try:
        plan = plan_paths(*args)
    except NoPathError:
        out.append([None, None])
        continue
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        plan_paths(*args)
        times.append(time.perf_counter() - t0)
    out.append([plan.shape_aware_length_m, 1000.0 * float(np.median(times))])
print(json.dumps(out))
"""


def baseline_plans(revision: str, chosen: list[tuple[str, PlanningMap]]) -> list[tuple[float, float]]:
    """(length m, warm ms) of ``revision``'s planner on each map (NaN when it finds no path)."""
    here = Path(__file__).resolve().parents[1]
    payload = [{"obstacles": [[o.id, list(o.center_xy_m), list(o.size_xy_m), o.angle_rad] for o in m.obstacles],
                "map": list(m.map_size_m), "start": [m.start.x_m, m.start.y_m, m.start.theta_rad],
                "goal": list(m.goal_xy_m)} for _, m in chosen]
    with tempfile.TemporaryDirectory(prefix="sanav-baseline-") as tmp:
        archive = subprocess.run(["git", "-C", str(here), "archive", revision], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        done = subprocess.run([sys.executable, "-c", _BASELINE_SCRIPT, tmp], input=json.dumps(payload),
                              capture_output=True, text=True, check=True, env={"SANAV_KERNELS": "jit",
                                                                              "PATH": "/usr/bin:/bin"})
    return [(math.nan, math.nan) if a is None else (float(a), float(b)) for a, b in json.loads(done.stdout)]


def run(n: int, seeds: str, fps: float, config: PipelineConfig, baseline: str | None) -> list[Row]:
    chosen = maps(n, seeds)
    base = baseline_plans(baseline, chosen) if baseline else [(math.nan, math.nan)] * len(chosen)
    rows: list[Row] = []
    margin_half = config.planner.margin_m / 2.0
    for (name, m), (b_len, b_ms) in zip(chosen, base, strict=True):
        try:
            plan, ms = _plan_ms(m, config)
        except NoPathError:
            rows.append(Row(name, False, baseline_length_m=b_len, baseline_ms=b_ms))
            print(f"{name:8s} no path for the true obstacles", flush=True)
            continue
        t0 = time.perf_counter()
        state, poses = _closed_loop(name, m, config, fps, seed=m.seed)
        run_s = time.perf_counter() - t0
        ec = executed_clearance(poses, m.obstacles, m.map_size_m, config.robot)
        row = Row(name, True, state, ec.clearance_m, ec.closest, plan.shape_aware_length_m, b_len, ms, b_ms,
                  plan.room_m, run_s)
        rows.append(row)
        flag = "" if ec.clearance_m >= margin_half else "  < margin/2"
        print(f"{name:8s} {state:8s} executed clearance {ec.clearance_m:.4f} m ({ec.closest}){flag}; plan room "
              f"{plan.room_m:+.3f} m, length x{row.length_m / b_len:.3f}, {ms:.1f} ms (baseline {b_ms:.1f} ms); "
              f"run {run_s:.1f} s", flush=True)
    summarize(rows, margin_half)
    return rows


def summarize(rows: list[Row], margin_half: float) -> None:
    runs = [r for r in rows if r.truth_path]
    if not runs:
        print("no map with a path")
        return
    done = [r for r in runs if r.state == "done"]
    clear = np.array([r.clearance_m for r in runs])
    ratio = np.array([r.length_m / r.baseline_length_m for r in runs if math.isfinite(r.baseline_length_m)])
    ms = np.array([r.plan_ms for r in runs])
    b_ms = np.array([r.baseline_ms for r in runs if math.isfinite(r.baseline_ms)])
    print(f"{len(rows)} maps, {len(runs)} with a path for the true obstacles")
    print(f"reached the goal: {len(done)}/{len(runs)} = {len(done) / len(runs):.1%}")
    print(f"executed clearance >= margin/2 ({margin_half:.3f} m): {int((clear >= margin_half).sum())}/{len(runs)} = "
          f"{(clear >= margin_half).mean():.1%}; min {clear.min():.4f}, p5 {np.percentile(clear, 5):.4f}, "
          f"p50 {np.median(clear):.4f} m")
    loss = np.array([r.plan_room_m + margin_half - r.clearance_m for r in runs])
    print(f"execution loss (plan clearance on the true boxes - executed clearance): median {np.median(loss) * 1e3:.1f} mm, "
          f"max {loss.max() * 1e3:.1f} mm")
    if len(ratio):
        print(f"plan length vs baseline: median x{np.median(ratio):.3f}, max x{ratio.max():.3f} ({len(ratio)} maps)")
    print(f"planning (warm, true obstacles): median {np.median(ms):.1f} ms, max {ms.max():.1f} ms"
          + (f"; baseline median {np.median(b_ms):.1f} ms, max {b_ms.max():.1f} ms" if len(b_ms) else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=16, help="number of maps (default 16, a few minutes)")
    parser.add_argument("--seeds", choices=("report", "select"), default="report",
                        help="report: held-out seeds 1000+ (default); select: seeds 0+ where settings were chosen")
    parser.add_argument("--fps", type=float, default=10.0, help="camera frame rate of the runs (default 10)")
    parser.add_argument("--baseline", default=BASELINE, help=f"revision planned against (default {BASELINE})")
    parser.add_argument("--no-baseline", action="store_true", help="skip the baseline planner")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args()
    config = PipelineConfig().with_overrides(args.overrides)
    run(args.maps, args.seeds, args.fps, config, None if args.no_baseline else args.baseline)


if __name__ == "__main__":
    main()



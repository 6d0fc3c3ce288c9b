"""Tracker defaults across frame rates: KF against KLT, both against the simulator's truth.

CASE I and CASE II x {10, 15, 30} fps x 5 trials, simulated with the DEFAULT parameters (closed
loop: the tracker's pose drives the robot). Two disjoint seed sets, neither the sample logs'
(base 0: trial seeds 1000, 2000, 3000):

- ``SELECTION_BASE`` (trial seeds 1500 ... 5500): the runs the defaults were chosen on;
- ``VALIDATION_BASE`` (trial seeds 1900 ... 5900): the runs they are validated on.

    python -m benchmarks.tracker_fps --set validation --out /tmp/tracker_fps   # prints the table
    python -m benchmarks.tracker_fps --set selection --out DIR --try tracker.kalman_process_noise=0.02

``--try`` replays the simulated logs with candidate settings (open loop on the recorded frames:
the tracker sees the same images; only the closed-loop feedback differs) to compare candidates
without simulating again.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

SCENARIOS = ("case1", "case2")
FPS = (10, 15, 30)
TRIALS = 5
SELECTION_BASE = 500
VALIDATION_BASE = 900
SEED_SETS = {"selection": SELECTION_BASE, "validation": VALIDATION_BASE}
JPEG_QUALITY = 50
"""As the sample logs (smaller files; the tracker sees the same compression)."""


@dataclass(frozen=True)
class TrialRmse:
    scenario: str
    fps: int
    seed: int
    klt_rmse_m: float
    kf_rmse_m: float

    @property
    def kf_at_least_as_close(self) -> bool:
        return self.kf_rmse_m <= self.klt_rmse_m


def simulate_grid(base_seed: int, out_dir: Path, *, jobs: int = 1) -> list[Path]:
    """Simulate the whole grid with default parameters; returns the logs (existing ones are kept)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = []
    for scenario in SCENARIOS:
        for fps in FPS:
            d = out_dir / f"{scenario}_{fps}fps"
            if len(list(d.glob("*.mcap"))) < TRIALS:
                todo.append([sys.executable, "-m", "sanav_replay.cli", "simulate", "--scenario", scenario,
                             "--trials", str(TRIALS), "--seed", str(base_seed), "--fps", str(fps),
                             "--set", f"camera.jpeg_quality={JPEG_QUALITY}", "--out", str(d), "--quiet"])
    running: list[subprocess.Popen[bytes]] = []
    for cmd in todo:
        while len(running) >= jobs:
            running.pop(0).wait()
        running.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL))
    for p in running:
        if p.wait() != 0:
            raise RuntimeError(f"simulate failed: {p.args}")
    return sorted(out_dir.glob("*/*.mcap"))


def recorded_rmse(log: Path) -> TrialRmse:
    """RMSE of the recorded (live) KLT and KF tracks against the recorded truth."""
    from sanav_replay import metrics
    from sanav_replay.replay import load_log

    run = load_log(log)
    assert run.truth is not None, f"{log} has no ground truth"
    truth = run.truth[:, :2]
    return TrialRmse(run.scenario, round(run.config.camera.fps_nominal), int(run.run.get("seed", "-1")),
                     metrics.rmse_m(run.klt_xy_m, truth), metrics.rmse_m(run.kf_xy_m, truth))


def replayed_rmse(log: Path, overrides: Sequence[str]) -> TrialRmse:
    """The same after replaying the log's frames with ``overrides`` (open loop)."""
    from sanav_replay.replay import load_log, replay_log

    run = load_log(log)
    r = replay_log(log, overrides=overrides)
    assert r.node_errors is not None
    return TrialRmse(run.scenario, round(run.config.camera.fps_nominal), int(run.run.get("seed", "-1")),
                     r.node_errors.klt_truth_rmse_m, r.node_errors.kf_truth_rmse_m)


def table(rows: Sequence[TrialRmse]) -> str:
    """Markdown: per scenario and frame rate, KF <= KLT count, mean RMSEs (mm), worst ratio."""
    lines = ["| scenario | fps | trials | KF <= KLT | KLT RMSE mm (mean) | KF RMSE mm (mean) | worst KF/KLT |",
             "|---|---|---|---|---|---|---|"]
    for scenario in SCENARIOS:
        for fps in FPS:
            g = [r for r in rows if r.scenario == scenario and r.fps == fps]
            if not g:
                continue
            ok = sum(r.kf_at_least_as_close for r in g)
            lines.append(f"| {scenario} | {fps} | {len(g)} | {ok}/{len(g)} "
                         f"| {1000 * sum(r.klt_rmse_m for r in g) / len(g):.2f} "
                         f"| {1000 * sum(r.kf_rmse_m for r in g) / len(g):.2f} "
                         f"| {max(r.kf_rmse_m / r.klt_rmse_m for r in g):.2f} |")
    ok = sum(r.kf_at_least_as_close for r in rows)
    lines.append(f"| all | | {len(rows)} | {ok}/{len(rows)} ({100 * ok / max(len(rows), 1):.0f} %) | | | |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--set", dest="seed_set", choices=sorted(SEED_SETS), default="validation")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--try", dest="overrides", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args(argv)
    logs = simulate_grid(SEED_SETS[args.seed_set], args.out, jobs=args.jobs)
    rows = [replayed_rmse(p, args.overrides) if args.overrides else recorded_rmse(p) for p in logs]
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Own-robot training (`sanav label` folders -> `sanav train-detector --only`): CPU time and peak
memory of this tree against a baseline revision, same run, same label folder, one core.

    python -m benchmarks.bench_training [--positives 600] [--baseline 68cda52] [--label-dir DIR]

The label folder is made once: the simulator renders the shipped robot driving a loop round
case1's obstacles (``positives / augment`` frames), and ``sanav label`` follows it from the box
on frame 0 (its real interface, CSRT and all). Each tree then trains on it in its own process
pinned to one core (``taskset -c 0`` when available); the child's CPU time (user + sys) and
peak resident memory come from ``wait4``. The default (600 positives) is short; the issue's
figure is ``--positives 3000`` (a few minutes for this tree, ~5 for the baseline).
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
AUGMENT = 4


def make_label_folder(out: Path, positives: int) -> Path:
    """A ``sanav label`` output folder with about ``positives`` positives (see the module doc)."""
    from sanav_replay.sim.camera import OverheadCamera
    from sanav_replay.tracking.labeling import LabelParams, label_frames
    from sanav_replay.world import Pose2D, load_scenario

    frames = math.ceil(positives / AUGMENT)
    cam = OverheadCamera(load_scenario("case1"), seed=5)
    poses = []
    s = 0.0
    for _ in range(frames):  # an ellipse round the obstacles, 0.17 m/s at 30 fps
        dx, dy = -1.3 * math.sin(s), 0.98 * math.cos(s)
        poses.append(Pose2D(1.8 + 1.3 * math.cos(s), 1.2 + 0.98 * math.sin(s), math.atan2(dy, dx)))
        s += 0.17 / 30.0 / math.hypot(dx, dy)
    gray = ((k, cam.render(p, k / 30.0)[:, :, 0].copy()) for k, p in enumerate(poses))
    x, y, w, h = cam.robot_box_px(poses[0])
    label_frames(gray, (x, y, w, h), cam.true_calibration(), out, LabelParams(augment=AUGMENT))
    return out


def train(root: Path, label: Path, out: Path) -> tuple[float, float, float, str]:
    """(CPU s, peak RSS MB, wall s, last stdout line) of one `train-detector --only` in ``root``."""
    cmd = [sys.executable, "-m", "sanav_replay.cli", "train-detector", "--only",
           "--positives", str(label / "positives"), "--negatives", str(label / "negatives"),
           "--negative-crops", str(label / "negative_crops"), "--out", str(out), "--force", "--no-progress"]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "0", *cmd]
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as log:
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        log.seek(0)
        lines = log.read().strip().splitlines()
    last = lines[-1] if lines else ""
    if os.waitstatus_to_exitcode(status) not in (0, 1):  # 1: trained, but worse than the shipped one
        raise SystemExit(f"{root}: train-detector failed:\n" + "\n".join(lines[-5:]))
    return usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0, wall, last


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--positives", type=int, default=600, help="positives to train on (default 600; the issue: 3000)")
    ap.add_argument("--baseline", default="68cda52", help="git revision to compare with (default 68cda52)")
    ap.add_argument("--label-dir", type=Path, help="reuse (or keep) the label folder here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="sanav-train-bench-") as tmp:
        label = args.label_dir or Path(tmp) / "label"
        if not (label / "positives").is_dir():
            t0 = time.perf_counter()
            make_label_folder(label, args.positives)
            print(f"label folder: {len(list((label / 'positives').iterdir()))} positives "
                  f"({time.perf_counter() - t0:.0f} s to make)")
        base = Path(tmp) / "baseline"
        base.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive.stdout, check=True)
        results = {}
        for name, root in (("this tree", ROOT), (args.baseline, base)):
            cpu, rss, wall, last = train(root, label, Path(tmp) / f"{name.replace(' ', '_')}.xml")
            results[name] = (cpu, rss)
            print(f"  {name:10s} CPU {cpu:7.1f} s  peak RSS {rss:7.0f} MB  wall {wall:7.1f} s  | {last[:100]}")
        (cpu, rss), (b_cpu, b_rss) = results["this tree"], results[args.baseline]
        print(f"this tree / {args.baseline}: CPU time {cpu / b_cpu:.2f}x, peak memory {rss / b_rss:.2f}x")


if __name__ == "__main__":
    main()

"""Peak memory of replaying a long log against a sample log, in the same run: replay streams.

    python -m benchmarks.bench_memory [--minutes 60] [--fps 30] [--no-rrd] [--keep DIR]

Generates a long log quickly (no rendering): the frames and per-frame streams of
``sample_logs/case1_trial1.mcap`` repeated, re-stamped at ``--fps`` for ``--minutes`` (60 min at
30 fps = 108,000 frames), written with the LogWriter. Then each replay runs in a fresh process
(``sanav replay LOG --json``, with and without ``--rrd``) and its peak RSS is read from the
kernel (``wait4`` rusage of the child). Baseline: the same commands on the sample log itself.
Goal (issue #17): the long log's peak RSS within 100 MB of the sample log's, both with and
without ``--rrd``. Then ``sanav stats`` on each (``--no-stats`` skips it): statistics read the
streams of a log, not its images.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter

SAMPLE = Path(__file__).resolve().parent.parent / "sample_logs" / "case1_trial1.mcap"
PER_FRAME = (t.CAMERA_IMAGE, t.WHEELS_COMMAND, t.TRACKING_KLT, t.TRACKING_KF, t.GROUND_TRUTH_POSE)
ONCE = (t.OBSTACLES, t.OBSTACLES_TRUTH, t.PLAN_ASTAR, t.PLAN_SHAPE_AWARE, t.PLAN_SMOOTHED)


def generate_long_log(source: Path, out: Path, *, minutes: float, fps: float) -> int:
    """Write ``out``: ``source``'s metadata, calibration and first plans/obstacles, then its
    per-frame messages cycled and re-stamped at ``fps`` for ``minutes``. Returns the frame count."""
    with LogReader(source) as reader:
        meta = reader.metadata()
        calib = reader.calibration_bytes() or b""
        by_stamp: dict[int, list[tuple[str, object]]] = {}
        once: list[tuple[str, object]] = []
        for item in reader.messages(topics=[*PER_FRAME, *ONCE]):
            if item.topic in ONCE:
                once.append((item.topic, item.msg))
            else:
                by_stamp.setdefault(item.msg.stamp_ns, []).append((item.topic, item.msg))
    cycle = [by_stamp[s] for s in sorted(by_stamp) if any(topic == t.CAMERA_IMAGE for topic, _ in by_stamp[s])]
    n = int(round(minutes * 60.0 * fps))
    period_ns = int(round(1e9 / fps))
    t0 = 1_000_000_000
    with LogWriter(out, flush_clock="log_time") as writer:
        for name, data in meta.items():
            writer.add_metadata(name, data)
        writer.write_calibration(calib, t0)
        for topic, msg in once:
            writer.write(topic, dataclasses.replace(msg, stamp_ns=t0), t0)  # type: ignore[type-var]
        for k in range(n):
            stamp = t0 + k * period_ns
            for topic, msg in cycle[k % len(cycle)]:
                writer.write(topic, dataclasses.replace(msg, stamp_ns=stamp), stamp)  # type: ignore[type-var]
    return n


def peak_rss_mb(args: list[str]) -> tuple[float, float]:
    """(peak RSS MB, wall s) of ``python -m sanav_replay.cli ARGS`` in a fresh process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", *args], stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"sanav {' '.join(args)} exited {proc.returncode}")
    return usage.ru_maxrss / 1024.0, wall  # Linux: KiB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--no-rrd", action="store_true", help="skip the --rrd replays")
    ap.add_argument("--no-stats", action="store_true", help="skip the sanav stats runs")
    ap.add_argument("--keep", type=Path, default=None, help="write the long log (and .rrd files) here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        long_log = work / f"long_{args.minutes:g}min_{args.fps:g}fps.mcap"
        a = time.perf_counter()
        frames = generate_long_log(SAMPLE, long_log, minutes=args.minutes, fps=args.fps)
        print(f"generated {long_log.name}: {frames} frames, {long_log.stat().st_size / 1e6:.0f} MB "
              f"in {time.perf_counter() - a:.0f} s")
        rows = []
        for rrd in ([False] if args.no_rrd else [False, True]):
            for name, log in (("sample", SAMPLE), ("long", long_log)):
                extra = ["--rrd", str(work / f"{name}.rrd")] if rrd else []
                if rrd:
                    (work / f"{name}.rrd").unlink(missing_ok=True)
                mb, wall = peak_rss_mb(["replay", str(log), "--json", *extra])
                rows.append((name, rrd, mb, wall))
                print(f"{name:8} --rrd {'yes' if rrd else 'no':>3}: peak RSS {mb:6.0f} MB, {wall:7.1f} s", flush=True)
        for rrd in ([False] if args.no_rrd else [False, True]):
            base = next(mb for name, r, mb, _ in rows if name == "sample" and r == rrd)
            long_mb = next(mb for name, r, mb, _ in rows if name == "long" and r == rrd)
            verdict = "MET" if long_mb - base <= 100.0 else "NOT MET"
            print(f"goal (long - sample <= 100 MB, rrd={'yes' if rrd else 'no'}): {verdict} "
                  f"({long_mb - base:+.0f} MB over {frames} frames)")
        if not args.no_stats:  # repeatability statistics read the logs' streams, not their images
            stats = {}
            for name, log in (("sample", SAMPLE), ("long", long_log)):
                out = work / f"stats_{name}"
                mb, wall = peak_rss_mb(["stats", str(log), "--out", str(out)])
                stats[name] = mb
                print(f"{name:8} sanav stats: peak RSS {mb:6.0f} MB, {wall:7.1f} s", flush=True)
            print(f"sanav stats, long - sample: {stats['long'] - stats['sample']:+.0f} MB over {frames} frames")

if __name__ == "__main__":
    main()

"""Replay throughput against a decode-only loop over the same frames, in the same run, on one core.

    python -m benchmarks.bench_replay [LOG ...] [--repeat 3]      (default: sample_logs/*.mcap)

Per log and in total, best of ``--repeat`` runs each (the process is pinned to CPU 0 first):

1. decode-only: read every camera frame from the log (``LogReader.messages``, camera topic
   only), then ``cv2.imdecode`` each to gray; the read and the decode are timed apart;
2. full replay without .rrd: ``replay_log(path)`` wall time, load (reading every stream the
   comparison needs) and the per-frame loop split out;
3. full replay with .rrd state written to a temporary directory.

Goal (issue #7): full replay >= 500 frames/s and <= 2x the decode-only time; the .rrd
costs what it costs (``rrd/full``). One-off costs are printed apart: the process's first
replay (imports, numba cache load) and each log's first frame (obstacle detection + planning).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.replay import ReplayReport, replay_log

SAMPLE_LOGS = Path(__file__).resolve().parent.parent / "sample_logs"


def read_frames(path: Path) -> list[bytes]:
    with LogReader(path) as reader:
        return [item.msg.data for item in reader.messages(topics=[t.CAMERA_IMAGE])]


def decode_all(jpegs: list[bytes]) -> None:
    for data in jpegs:
        cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)


def best(fn: object, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    logs = args.logs or sorted(SAMPLE_LOGS.glob("*.mcap"))
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(f"pinned to CPU {cores}; OpenCV threads {cv2.getNumThreads()}; best of {args.repeat}")

    t0 = time.perf_counter()
    replay_log(logs[0])
    first_replay_s = time.perf_counter() - t0

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for path in logs:
            jpegs = read_frames(path)
            n = len(jpegs)
            read_s = best(lambda p=path: read_frames(p), args.repeat)  # type: ignore[misc]
            dec_s = best(lambda j=jpegs: decode_all(j), args.repeat)  # type: ignore[misc]
            reports: list[ReplayReport] = []

            def full(p: Path = path, out: list[ReplayReport] = reports) -> None:
                out.append(replay_log(p))

            full_s = best(full, args.repeat)
            timing = min(reports, key=lambda r: r.timing["total_s"]).timing
            rrd = Path(tmp) / f"{path.stem}.rrd"
            rrd_s = best(lambda p=path, r=rrd: replay_log(p, rrd_path=r), args.repeat)  # type: ignore[misc]
            rows.append((path.stem, n, read_s, dec_s, full_s, timing, rrd_s, rrd.stat().st_size))

    def ms(x: float, n: int) -> str:
        return f"{1000.0 * x / n:6.3f}"

    print(f"{'log':16} {'frames':>6} | ms/frame: {'read':>6} {'decode':>6} {'load':>6} {'1st fr':>6} "
          f"{'loop':>6} {'full':>6} {'rrd':>6} | {'full fps':>8} | full/decode full/(read+dec) rrd/full")
    tot = np.zeros(8)
    for name, n, read_s, dec_s, full_s, tm, rrd_s, _size in rows:
        loop = tm["decode_s"] + tm["pipeline_s"]
        first = tm.get("first_frame_s", float("nan"))
        print(f"{name:16} {n:6d} | {'':9} {ms(read_s, n)} {ms(dec_s, n)} {ms(tm['load_s'], n)} {ms(first, n)} "
              f"{ms(loop, n)} {ms(full_s, n)} {ms(rrd_s, n)} | {n / full_s:8.0f} | "
              f"{full_s / dec_s:11.2f} {full_s / (read_s + dec_s):14.2f} {rrd_s / full_s:8.2f}")
        tot += (n, read_s, dec_s, tm["load_s"], first, loop, full_s, rrd_s)
    n = int(tot[0])
    read_s, dec_s, load_s, first, loop, full_s, rrd_s = (float(v) for v in tot[1:])
    print(f"{'TOTAL':16} {n:6d} | {'':9} {ms(read_s, n)} {ms(dec_s, n)} {ms(load_s, n)} {ms(first, n)} "
          f"{ms(loop, n)} {ms(full_s, n)} {ms(rrd_s, n)} | {n / full_s:8.0f} | "
          f"{full_s / dec_s:11.2f} {full_s / (read_s + dec_s):14.2f} {rrd_s / full_s:8.2f}")
    print(f"one-off: first replay in this process {1000 * first_replay_s:.1f} ms (imports, numba cache load); "
          f"first frame (obstacles + planning) {1000 * first / len(rows):.1f} ms per log; "
          f"load {1000 * load_s / len(rows):.1f} ms per log")
    print(f"per-frame loop (decode + pipeline, excl. load and first frame): "
          f"{1000 * (loop - first) / (n - len(rows)):.3f} ms/frame = {(n - len(rows)) / (loop - first):.0f} frames/s")
    ok_fps = n / full_s >= 500
    ok_ratio = full_s / dec_s <= 2.0
    print(f"goal: >= 500 frames/s {'MET' if ok_fps else 'NOT MET'} ({n / full_s:.0f}); "
          f"<= 2x decode-only {'MET' if ok_ratio else 'NOT MET'} ({full_s / dec_s:.2f}x decode, "
          f"{full_s / (read_s + dec_s):.2f}x read+decode); .rrd costs {rrd_s / full_s:.2f}x full")


if __name__ == "__main__":
    main()

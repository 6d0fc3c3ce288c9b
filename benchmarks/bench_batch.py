"""Batch replay of the sample logs with 1 and 2 workers: local process pool and dask LocalCluster.

    python -m benchmarks.bench_batch [--repeat 3] [--no-dask]

The batch is the shipped sample_logs/ repeated ``--repeat`` times (so two workers have enough
tasks to share). Baseline, same run: one process (``jobs=1``). Then a local pool with 1 and 2
processes, and a dask LocalCluster (worker processes, 1 thread each) with 1 and 2 workers; the
cluster is started and warmed (imports done on every worker) before timing, as a long-lived
cluster would be. Prints wall time, logs/h and the speed-up of 2 workers over 1.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

from sanav_replay.batch import find_logs, run_batch
from sanav_replay.commands.replay import replay_item
from sanav_replay.errors import SanavError

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def _warm() -> int:
    import sanav_replay.replay  # noqa: F401 - pay the imports (cv2, the planner kernels) before timing

    return os.getpid()


def _time(items: list[tuple[Path | str, None]], **how: object) -> float:
    t0 = time.perf_counter()
    results = run_batch(replay_item, items, progress=False, **how)  # type: ignore[arg-type]
    elapsed_s = time.perf_counter() - t0
    bad = [r for r in results if isinstance(r, SanavError)]
    assert not bad, bad
    return elapsed_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="copies of the sample logs in the batch")
    ap.add_argument("--no-dask", action="store_true", help="local pool only")
    args = ap.parse_args()
    logs = find_logs([str(SAMPLES)])
    items: list[tuple[Path | str, None]] = [(p, None) for p in logs] * args.repeat
    frames = sum(replay_item(it).frames for it in items[:len(logs)]) * args.repeat  # also warms this process
    print(f"batch: {len(items)} logs ({len(logs)} sample logs x {args.repeat}), {frames} frames; "
          f"{os.cpu_count()} cores")
    rows: list[tuple[str, float]] = [("1 process (baseline)", _time(items))]
    for jobs in (1, 2):
        rows.append((f"local pool, {jobs} process{'es' if jobs > 1 else ''}", _time(items, jobs=jobs)))
    if not args.no_dask:
        from distributed import Client, LocalCluster

        for n in (1, 2):
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                              host="127.0.0.1", silence_logs=logging.ERROR) as lc, \
                    Client(lc.scheduler_address, set_as_default=False) as client:
                client.run(_warm)
                rows.append((f"dask LocalCluster, {n} worker{'s' if n > 1 else ''}",
                             _time(items, scheduler=lc.scheduler_address)))
    base = rows[0][1]
    print(f"{'executor':34s} {'wall s':>8s} {'logs/h':>8s} {'frames/s':>9s} {'vs 1 proc':>9s}")
    for name, s in rows:
        print(f"{name:34s} {s:8.2f} {3600 * len(items) / s:8.0f} {frames / s:9.1f} {base / s:9.2f}")
    by = dict(rows)
    print(f"speed-up 2 vs 1 workers: local pool {by['local pool, 1 process'] / by['local pool, 2 processes']:.2f}x",
          end="")
    if not args.no_dask:
        print(f", dask {by['dask LocalCluster, 1 worker'] / by['dask LocalCluster, 2 workers']:.2f}x", end="")
    print()


if __name__ == "__main__":
    main()

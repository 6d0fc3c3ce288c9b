"""Batch replay of the sample logs with 1 and 2 workers: local process pool and dask LocalCluster.

    python -m benchmarks.bench_batch [--repeat 3] [--no-dask] [--baseline REF [--rounds 3]]

The batch is the shipped sample_logs/ repeated ``--repeat`` times (so two workers have enough
tasks to share). Baseline, same run: one process (``jobs=1``). Then a local pool with 1 and 2
processes, and a dask LocalCluster (worker processes, 1 thread each) with 1 and 2 workers; the
cluster is started and warmed (imports done on every worker) before timing, as a long-lived
cluster would be. Prints wall time, logs/h and the speed-up of 2 workers over 1.

``--baseline REF``: logs per hour per core against git revision REF instead: this tree and REF's
(``git archive`` into a temporary folder) each replay their own sample logs in one warm process
pinned to one core (best of 3 passes over the logs, after a warm-up pass that also compiles
REF's numba kernels), alternating ``--rounds`` times.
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


_PER_CORE = """
import os, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
os.sched_setaffinity(0, {0})
from sanav_replay.commands.replay import replay_item
logs = sorted(Path(sys.argv[1], "sample_logs").glob("*.mcap"))
frames = sum(replay_item((p, None)).frames for p in logs)  # warm-up (and numba's JIT for an old tree)


def one_pass():
    t0 = time.perf_counter()
    for p in logs:
        replay_item((p, None))
    return time.perf_counter() - t0


print(len(logs), frames, min(one_pass() for _ in range(3)))
"""


def per_core(baseline: str, rounds: int) -> None:
    """Logs/h per core of this tree against ``baseline``'s, alternating ``rounds`` times."""
    import subprocess
    import sys
    import tempfile

    here = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="sanav-baseline-") as tmp:
        archive = subprocess.run(["git", "-C", str(here), "archive", baseline], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        trees = {"this tree": here, baseline: Path(tmp)}
        rates: dict[str, list[float]] = {name: [] for name in trees}
        for _ in range(rounds):
            for name, root in trees.items():
                out = subprocess.run([sys.executable, "-c", _PER_CORE, str(root)], capture_output=True, text=True,
                                     check=True, cwd=root).stdout.split()
                n, frames, best = int(out[0]), int(out[1]), float(out[2])
                rates[name].append(3600 * n / best)
                print(f"  {name:12s} {n} logs, {frames} frames: {best:.3f} s -> {3600 * n / best:8,.0f} logs/h/core, "
                      f"{frames / best:5.0f} frames/s")
    ratios = sorted(a / b for a, b in zip(rates["this tree"], rates[baseline], strict=True))
    median = ratios[len(ratios) // 2]
    print(f"logs/h per core, this tree / {baseline}, round by round: {', '.join(f'{r:.2f}x' for r in ratios)} "
          f"(goal 2x {'MET' if median >= 2.0 else 'NOT MET'} at the median {median:.2f}x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="copies of the sample logs in the batch")
    ap.add_argument("--no-dask", action="store_true", help="local pool only")
    ap.add_argument("--baseline", help="git revision to compare logs/h per core with (e.g. 1f38790)")
    ap.add_argument("--rounds", type=int, default=3, help="alternations with --baseline")
    args = ap.parse_args()
    if args.baseline:
        per_core(args.baseline, args.rounds)
        return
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

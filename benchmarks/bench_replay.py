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
replay (imports, planner kernels) and each log's first frame (obstacle detection + planning).

Issue #17 adds, in the same run:

4. the per-frame floor: JPEG decode (the whole frame, OpenCV) + the two pyramidal LK passes on
   the crop (the tracker's own points and centres, from the replay) + one Kalman step (both
   filters' predict and update), each timed in its own loop over the same frames, and the three
   again per frame, one after the other ("in turn": what a pipeline doing nothing else would
   cost, caches shared as in a replay); the replay's per-frame loop (after the first frame)
   against the floor (goal <= 1.3x, and >= 1,000 frames/s). Best of 5 interleaved rounds. Then
   the two ``cv2.calcOpticalFlowPyrLK`` calls alone, split into their fixed cost (the same calls
   with one point) and the cost per point: the most an optical flow of our own with OpenCV's
   output bits could save (the second call's pyramids), against the goals;
5. start-up in fresh processes: ``sanav --help``, ``sanav info LOG``, and ``sanav replay LOG
   --json`` (wall time to the first frame's result, from the parent's clock, and to exit),
   against ``python -c pass`` and ``import numpy, cv2`` (goals 0.3 s, 0.3 s, 0.5 s), and the
   replay again with the planner kernels from numba's JIT (``SANAV_KERNELS=jit``) instead of
   the ahead-of-time build (``make kernels``).

``--baseline REF [--rounds N]`` instead: this tree against git revision REF (``git archive`` into a
temporary folder, as ``bench_batch --baseline`` does) replaying the SAME logs (REF's sample logs
unless LOGs are given, so both trees see identical inputs), each tree in its own warm process
pinned to CPU 0 (a warm-up pass first, which also compiles REF's numba kernels when it has no
ahead-of-time build; this tree's native builds are copied in and load where their source hash
matches REF's code), best of ``--repeat`` passes, the trees alternating N rounds; prints the
wall and CPU time per pass (CPU time: ``time.process_time``, which a machine shared with other
work disturbs less) and the ratios this tree / REF per round, without an .rrd (and with one: ``--rrd``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import dataclass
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
    parser.add_argument("--baseline", help="git revision to compare the replay time with (e.g. 68cda52)")
    parser.add_argument("--rounds", type=int, default=3, help="alternations with --baseline")
    parser.add_argument("--rrd", action="store_true", help="with --baseline: also replay writing an .rrd")
    args = parser.parse_args()
    if args.baseline:
        against_baseline(args.baseline, args.logs, args.repeat, args.rounds, rrd=args.rrd)
        return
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
    print(f"one-off: first replay in this process {1000 * first_replay_s:.1f} ms (imports, kernels); "
          f"first frame (obstacles + planning) {1000 * first / len(rows):.1f} ms per log; "
          f"load {1000 * load_s / len(rows):.1f} ms per log")
    print(f"per-frame loop (decode + pipeline, excl. load and first frame): "
          f"{1000 * (loop - first) / (n - len(rows)):.3f} ms/frame = {(n - len(rows)) / (loop - first):.0f} frames/s")
    ok_fps = n / full_s >= 500
    ok_ratio = full_s / dec_s <= 2.0
    print(f"goal: >= 500 frames/s {'MET' if ok_fps else 'NOT MET'} ({n / full_s:.0f}); "
          f"<= 2x decode-only {'MET' if ok_ratio else 'NOT MET'} ({full_s / dec_s:.2f}x decode, "
          f"{full_s / (read_s + dec_s):.2f}x read+decode); .rrd costs {rrd_s / full_s:.2f}x full")

    print("per-frame floor (after the first frame), ms/frame, side by side in this process, best of "
          f"{FLOOR_ROUNDS} interleaved rounds (floor = decode + LK + KF, each in its own loop; in turn = the "
          "three per frame, one after the other):")
    print(f"  {'log':16} {'decode':>7} {'LK':>7} {'KF':>7} {'floor':>7} {'in turn':>7} {'replay':>7} {'ratio':>6} "
          f"{'/turn':>6} {'fps':>6}")
    agg = np.zeros(9)
    for path in logs:
        nf, d, lk_ms, kf_ms, turn_ms, loop_ms, split = floor_ms(path)
        fl = d + lk_ms + kf_ms
        agg += (nf, d * nf, lk_ms * nf, kf_ms * nf, turn_ms * nf, loop_ms * nf, split.calls_ms * nf,
                split.fixed_ms * nf, split.points_per_frame * nf)
        print(f"  {path.stem:16} {d:7.3f} {lk_ms:7.3f} {kf_ms:7.3f} {fl:7.3f} {turn_ms:7.3f} {loop_ms:7.3f} "
              f"{loop_ms / fl:6.2f} {loop_ms / turn_ms:6.2f} {1e3 / loop_ms:6.0f}")
    nf = agg[0]
    d, lk_ms, kf_ms, turn_ms, loop_ms, calls_ms, fixed_ms, points = (float(v) / nf for v in agg[1:])
    split = LkSplit(calls_ms, fixed_ms, points)
    fl = d + lk_ms + kf_ms
    print(f"  {'TOTAL':16} {d:7.3f} {lk_ms:7.3f} {kf_ms:7.3f} {fl:7.3f} {turn_ms:7.3f} {loop_ms:7.3f} "
          f"{loop_ms / fl:6.2f} {loop_ms / turn_ms:6.2f} {1e3 / loop_ms:6.0f}")
    print(f"goal: replay <= 1.3x floor {'MET' if loop_ms / fl <= 1.3 else 'NOT MET'} ({loop_ms / fl:.2f}x; "
          f"{loop_ms / turn_ms:.2f}x the same three stages run in turn); "
          f">= 1,000 frames/s {'MET' if 1e3 / loop_ms >= 1000 else 'NOT MET'} ({1e3 / loop_ms:.0f})")
    # what an optical flow of our own, bit-identical to OpenCV's, could win at most: the second
    # call's fixed cost (its pyramids are the first call's), with the per-point work as fast as OpenCV's
    print(f"the two LK calls: {split.calls_ms:.3f} ms/frame ({split.points_per_frame:.1f} points per frame), "
          f"of which fixed (the same calls with one point: binding, pyramids, derivatives) {split.fixed_ms:.3f}, "
          f"per point and call {split.per_point_us:.2f} us; the floor itself runs at {1e3 / fl:.0f} frames/s; "
          f"the replay with the second call's fixed cost gone: {1e3 / (loop_ms - split.fixed_ms / 2):.0f} frames/s")
    startup(logs[0], args.repeat)


FLOOR_ROUNDS = 5
"""Rounds of the floor measurement; each times every part once, the best of each is kept (the
rounds interleave the parts, so a noisy spell on the machine does not hit one part only)."""


@dataclass(frozen=True)
class LkSplit:
    """What the two ``cv2.calcOpticalFlowPyrLK`` calls of a frame cost, ms per frame: in all, and
    their fixed part (the same two calls with one point: binding, both pyramids, derivatives)."""

    calls_ms: float
    fixed_ms: float
    points_per_frame: float

    @property
    def per_point_us(self) -> float:
        """Each point's share of one call (both calls track every point)."""
        return 1e3 * (self.calls_ms - self.fixed_ms) / (2.0 * self.points_per_frame)


def floor_ms(path: Path) -> tuple[int, float, float, float, float, float, LkSplit]:
    """(frames, decode, LK, KF, the three in turn, replay loop) ms per frame over the frames after
    the first, timed side by side in this process (best of :data:`FLOOR_ROUNDS` rounds), and the
    LK calls' split into fixed and per-point cost."""
    from sanav_replay.config import RobotParams
    from sanav_replay.pipeline import StepResult
    from sanav_replay.tracking.kalman import CvKalman, UnicycleEkf
    from sanav_replay.tracking.klt import crop_for_next, lk_pass, track_points
    from sanav_replay.vision.jpeg import pixels
    from sanav_replay.world import Pose2D

    steps: list[StepResult] = []
    report = replay_log(path, on_step=lambda i, s: steps.append(s))
    jpegs = read_frames(path)
    grays: list[np.ndarray] = [cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_GRAYSCALE) for j in jpegs]
    with LogReader(path) as reader:
        params = reader.config().tracker
    # the tracker's own points and centres: frame k is tracked from frame k - 1
    pairs: dict[int, tuple[np.ndarray, tuple[float, float]]] = {}
    for k in range(1, len(steps)):
        prev = steps[k - 1].track
        if len(prev.klt_points_px) and prev.klt_xy_px is not None:
            pairs[k] = (prev.klt_points_px, prev.klt_xy_px)
    z = np.array([0.01, 0.02])
    # the two LK calls alone, on the tracker's crops: as track_points makes them
    lk_args: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for k, (points, centre) in pairs.items():
        crop = crop_for_next(grays[k - 1], centre, params)
        side = crop.pixels.shape[0]
        b = pixels(grays[k], crop.x0, crop.y0, crop.x0 + side, crop.y0 + side)
        p0 = (points - np.array([crop.x0, crop.y0], dtype=np.float32)).reshape(-1, 1, 2)
        lk_args.append((crop.pixels, b, p0))

    def lk_calls(n_points: int | None) -> None:
        for a, b, p0 in lk_args:
            p1, _ = lk_pass(a, b, p0[:n_points], params)
            lk_pass(b, a, p1, params)

    def filters() -> tuple[CvKalman, UnicycleEkf]:
        return CvKalman(params, np.zeros(2)), UnicycleEkf(params, RobotParams(), Pose2D(0.0, 0.0, 0.0), 0.3)

    def kf_step(cv: CvKalman, ekf: UnicycleEkf) -> None:
        cv.predict(0.1)
        ekf.predict(0.1, (1.0, 1.1))
        cv.update_velocity(z, 0.01)
        ekf.update(z)

    def lk() -> None:
        for k, (points, centre) in pairs.items():
            track_points(grays[k - 1], grays[k], points, centre, params)

    def kf() -> None:
        cv, ekf = filters()
        for _ in range(len(steps) - 1):
            kf_step(cv, ekf)

    def in_turn() -> None:
        cv, ekf = filters()
        prev = cv2.imdecode(np.frombuffer(jpegs[0], np.uint8), cv2.IMREAD_GRAYSCALE)
        for k in range(1, len(steps)):
            gray = cv2.imdecode(np.frombuffer(jpegs[k], np.uint8), cv2.IMREAD_GRAYSCALE)
            if k in pairs:
                track_points(prev, gray, *pairs[k], params)
            kf_step(cv, ekf)
            prev = gray

    def loop() -> float:
        r = replay_log(path)
        return float(r.timing["decode_s"] + r.timing["pipeline_s"] - r.timing["first_frame_s"])

    n = len(steps) - 1
    times = np.array([(best(lambda: decode_all(jpegs[1:]), 1), best(lk, 1), best(kf, 1), best(in_turn, 1), loop(),
                       best(lambda: lk_calls(None), 1), best(lambda: lk_calls(1), 1))
                      for _ in range(FLOOR_ROUNDS)]).min(axis=0)
    assert report.frames == len(steps)
    dec, lk_s, kf_s, turn_s, loop_s, calls_s, fixed_s = (1e3 * float(v) / n for v in times)
    n_points = float(sum(len(a[2]) for a in lk_args))
    return n, dec, lk_s, kf_s, turn_s, loop_s, LkSplit(calls_s, fixed_s, n_points / n)


def _fresh(code: list[str], env: dict[str, str] | None = None) -> tuple[float, float | None]:
    """(wall s to exit, s to the first frame's result or None) of a fresh Python process."""
    import subprocess
    import sys

    t0 = time.time()
    out = subprocess.run([sys.executable, *code], capture_output=True, text=True, check=True,
                         env=None if env is None else {**os.environ, **env}).stdout
    wall = time.time() - t0
    first = next((float(line.split()[1]) - t0 for line in out.splitlines() if line.startswith("FIRST ")), None)
    return wall, first


def _bytecode_state() -> str:
    """How many of our modules have a bytecode cache at least as new as their source (without
    one, and with PYTHONDONTWRITEBYTECODE set, every process compiles them again: ``make``)."""
    import importlib.util

    root = Path(__file__).resolve().parents[1]
    sources = [p for d in ("sanav_replay", "recorder", "analysis") for p in (root / d).rglob("*.py")]
    cached = sum(1 for p in sources if (c := Path(importlib.util.cache_from_source(str(p)))).exists()
                 and c.stat().st_mtime >= p.stat().st_mtime)
    env_state = "set" if os.environ.get("PYTHONDONTWRITEBYTECODE") else "unset"
    return f"bytecode cached for {cached} of {len(sources)} modules (PYTHONDONTWRITEBYTECODE {env_state})"


def startup(log: Path, repeat: int) -> None:
    """Fresh-process start-up times (best of ``repeat``) against the interpreter's own."""
    replay_first = ("import sys, time; from sanav_replay.cli import main; import sanav_replay.replay as r; "
                    "real = r.replay_log\n"
                    "def first(*a, **k):\n"
                    "    seen = []\n"
                    "    def hook(i, s):\n"
                    "        if not seen: seen.append(print('FIRST', time.time(), flush=True))\n"
                    "    return real(*a, on_step=hook, **k)\n"
                    "r.replay_log = first\n"
                    f"main(['replay', {str(log)!r}, '--json'])")
    from sanav_replay.planning import kernels

    built = kernels._load_aot() is not None
    jit = {kernels.MODE_ENV: "jit"}
    rows: list[tuple[str, list[str], float | None, dict[str, str] | None]] = [
        ("python -c pass (baseline)", ["-c", "pass"], None, None),
        ("import numpy, cv2 (baseline)", ["-c", "import numpy, cv2"], None, None),
        ("sanav --help", ["-m", "sanav_replay.cli", "--help"], 0.3, None),
        ("sanav info LOG", ["-m", "sanav_replay.cli", "info", str(log)], 0.3, None),
        ("sanav replay LOG --json", ["-c", replay_first], 0.5, None),
        ("  the same, numba JIT kernels", ["-c", replay_first], None, jit),
    ]
    print(f"start-up, fresh processes, best of {repeat} ({log.name}); planner kernels "
          f"{'compiled ahead of time' if built else 'NOT built ahead of time (run make kernels): numba JIT'}; "
          f"{_bytecode_state()}:")
    for name, code, goal, env in rows:
        runs = [_fresh(code, env) for _ in range(repeat)]
        wall = min(w for w, _ in runs)
        firsts = [f for _, f in runs if f is not None]
        first = f", first frame's result at {min(firsts):.3f} s" if firsts else ""
        target = min(firsts) if firsts else wall
        verdict = "" if goal is None else f"  goal <= {goal} s {'MET' if target <= goal else 'NOT MET'}"
        print(f"  {name:32s} {wall:6.3f} s to exit{first}{verdict}")


_BASELINE = """
import os, sys, tempfile, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
os.sched_setaffinity(0, {0})
from sanav_replay.replay import replay_log
logs = [Path(p) for p in sys.argv[4:]]
repeat, rrd = int(sys.argv[2]), sys.argv[3] == "rrd"
tmp = tempfile.mkdtemp()
frames = sum(replay_log(p).frames for p in logs)  # warm-up (and numba's JIT for an old tree)


def one_pass():
    t0, c0 = time.perf_counter(), time.process_time()
    for i, p in enumerate(logs):
        replay_log(p, rrd_path=Path(tmp, f"{i}.rrd") if rrd else None)
        if rrd:
            Path(tmp, f"{i}.rrd").unlink()
    return time.perf_counter() - t0, time.process_time() - c0


passes = [one_pass() for _ in range(repeat)]
print(frames, min(w for w, _ in passes), min(c for _, c in passes))
"""


def against_baseline(baseline: str, logs: list[Path], repeat: int, rounds: int, *, rrd: bool = False) -> None:
    """Replay time of this tree against ``baseline``'s on the same logs, alternating ``rounds`` times."""
    import shutil
    import subprocess
    import sys

    here = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="sanav-baseline-") as tmp:
        archive = subprocess.run(["git", "-C", str(here), "archive", baseline], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        for native in ("sanav_replay/planning/_aot", "sanav_replay/vision/_native"):
            # this tree's native builds: their names hash their sources, so REF loads one only
            # where it was built from the same code (else REF compiles at run time, as it would)
            if (here / native).is_dir():
                shutil.copytree(here / native, Path(tmp, native), dirs_exist_ok=True)
        inputs = [str(p.resolve()) for p in logs] or sorted(str(p) for p in Path(tmp, "sample_logs").glob("*.mcap"))
        trees = {"this tree": here, baseline: Path(tmp)}
        print(f"{len(inputs)} logs ({'given' if logs else baseline + ' sample_logs'}), best of {repeat} passes, "
              f"{rounds} rounds")
        for mode in ("no rrd", "rrd") if rrd else ("no rrd",):
            times: dict[str, list[float]] = {name: [] for name in trees}
            cpu: dict[str, list[float]] = {name: [] for name in trees}
            for _ in range(rounds):
                for name, root in trees.items():
                    out = subprocess.run([sys.executable, "-c", _BASELINE, str(root), str(repeat),
                                          "rrd" if mode == "rrd" else "-", *inputs],
                                         capture_output=True, text=True, check=True, cwd=root).stdout.split()
                    times[name].append(float(out[1]))
                    cpu[name].append(float(out[2]))
                    print(f"  {mode:6s} {name:12s} {out[0]} frames: {float(out[1]):.3f} s wall, "
                          f"{float(out[2]):.3f} s CPU per pass")
            for what, series in (("wall", times), ("CPU", cpu)):
                ratios = sorted(a / b for a, b in zip(series["this tree"], series[baseline], strict=True))
                print(f"{mode}, {what} time: this tree / {baseline}, round by round (sorted): "
                      f"{', '.join(f'{r:.3f}x' for r in ratios)}; median {ratios[len(ratios) // 2]:.3f}x; "
                      f"best vs best {min(series['this tree']) / min(series[baseline]):.3f}x")


if __name__ == "__main__":
    main()

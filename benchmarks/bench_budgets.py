"""What the untrusted-input checks cost (issue #27): a sample-log replay and `sanav info`,
this tree against a baseline revision, alternating in one run.

    python -m benchmarks.bench_budgets [--baseline 68cda52] [--rounds 5] [--log sample_logs/case1_trial1.mcap]

The baseline is ``git archive``d into a temporary folder, with this tree's native builds (JPEG
rectangle decoder, planner kernels) copied in when their sources are unchanged, so both trees
decode and plan the same way. Per round and tree, in a fresh process each:

- replay: ``replay_item((LOG, None))`` in a warm process, CPU time (``process_time``, less
  disturbed by a busy machine than wall time), best of 3 (the first replay of the process,
  imports and kernel loading, is not timed);
- info: wall time of ``python -m sanav_replay.cli info LOG`` (process start to exit), and
  ``sanav info LOG`` called in the warm replay process (CPU time, best of 20: the reading,
  without the interpreter's start-up, which dominates the first figure).

First, in this tree alone: each added check's cost per frame (header size check, the fd-2
redirect around a decode) against a whole-frame decode, and the budgeted decode of all the
log's other messages in total (an upper bound of what the budget adds).

Prints each tree's best replay time and median info time and the ratios (goal: < 1.03).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

_REPLAY = """
import sys, time
sys.path.insert(0, sys.argv[1])
from sanav_replay.commands.replay import replay_item
log = sys.argv[2]
replay_item((log, None))
best = float("inf")
for _ in range(3):
    t0 = time.process_time()
    replay_item((log, None))
    best = min(best, time.process_time() - t0)
info = float("inf")
import contextlib, io
from sanav_replay.cli import main
for _ in range(20):
    t0 = time.process_time()
    with contextlib.redirect_stdout(io.StringIO()):
        main(["info", log])
    info = min(info, time.process_time() - t0)
print(best, info)
"""


def _copy_builds(root: Path) -> None:
    for folder in ("sanav_replay/vision/_native", "sanav_replay/planning/_aot"):
        src = HERE / folder
        if src.is_dir():
            shutil.copytree(src, root / folder, dirs_exist_ok=True)


def _replay_s(root: Path, log: Path) -> tuple[float, float]:
    """(best replay s, best warm in-process `sanav info` s)."""
    out = subprocess.run([sys.executable, "-c", _REPLAY, str(root), str(log)], capture_output=True, text=True,
                         check=True, cwd=root)
    replay, info = out.stdout.split()[-2:]
    return float(replay), float(info)


def _info_s(root: Path, log: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sanav_replay.cli", "info", str(log)], capture_output=True, check=True,
                   cwd=root)
    return time.perf_counter() - t0


def components(log: Path) -> None:
    """This tree only: what each added check costs per frame / message, against the replay."""
    import cv2
    import numpy as np

    from sanav_replay.log import topics as t
    from sanav_replay.log.reader import LogReader
    from sanav_replay.vision.c_warnings import decode_quietly
    from sanav_replay.vision.image_header import check_image_size

    with LogReader(log) as reader:
        frames = [item.msg.data for item in reader.messages(topics=[t.CAMERA_IMAGE])]
        others = [(reader._codec(raw.channel_id), raw.data) for raw in reader.raw_messages()
                  if raw.topic != t.CAMERA_IMAGE]

    def best(fn: object, n: int = 7) -> float:
        out = float("inf")
        for _ in range(n):
            t0 = time.perf_counter()
            fn()  # type: ignore[operator]
            out = min(out, time.perf_counter() - t0)
        return out

    header = best(lambda: [check_image_size(f) for f in frames])
    quiet = best(lambda: [decode_quietly(lambda: None) for _ in frames])
    decode = best(lambda: [cv2.imdecode(np.frombuffer(f, np.uint8), cv2.IMREAD_GRAYSCALE) for f in frames], 3)
    generic = best(lambda: [c.decode(d) for c, d in others if c is not None])
    n = len(frames)
    print(f"per frame ({n} frames): header size check {header / n * 1e6:.1f} us, fd-2 redirect around a decode "
          f"{quiet / n * 1e6:.1f} us, whole-frame decode {decode / n * 1e6:.0f} us; the {len(others)} other "
          f"messages' budgeted decode {generic * 1e3:.1f} ms in all")


def decode_ratio(baseline_root: Path, log: Path, rounds: int = 15) -> None:
    """The budgeted CDR decode (this tree's codec) against the baseline's codec module loaded
    beside it, on every non-frame message of the log, alternating, best of ``rounds``."""
    import importlib.util

    from sanav_replay.log import codec as this
    from sanav_replay.log import topics as t
    from sanav_replay.log.reader import LogReader
    from sanav_replay.log.schemas import schema_text

    spec = importlib.util.spec_from_file_location("baseline_codec", baseline_root / "sanav_replay/log/codec.py")
    assert spec is not None and spec.loader is not None
    base = importlib.util.module_from_spec(spec)
    sys.modules["baseline_codec"] = base  # dataclasses look their module up
    spec.loader.exec_module(base)
    with LogReader(log) as reader:
        msgs = [(raw.topic, raw.data) for raw in reader.raw_messages() if raw.topic != t.CAMERA_IMAGE]
    codecs = {name: {tp: mod.TopicCodec(t.TOPIC_BY_NAME[tp].dataclass, t.TOPIC_BY_NAME[tp].msgtype,
                                        schema_text(t.TOPIC_BY_NAME[tp].msgtype)) for tp in {m[0] for m in msgs}}
              for name, mod in (("this", this), ("baseline", base))}
    best = {"this": float("inf"), "baseline": float("inf")}
    for _ in range(rounds):
        for name, cs in codecs.items():
            t0 = time.perf_counter()
            for tp, data in msgs:
                cs[tp].decode(data)
            best[name] = min(best[name], time.perf_counter() - t0)
    print(f"decode of the {len(msgs)} non-frame messages: this tree {best['this'] * 1e3:.1f} ms, baseline "
          f"{best['baseline'] * 1e3:.1f} ms (best of {rounds}): ratio {best['this'] / best['baseline']:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="68cda52")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--info-runs", type=int, default=5, help="info runs per round and tree")
    ap.add_argument("--log", type=Path, default=HERE / "sample_logs" / "case1_trial1.mcap")
    args = ap.parse_args()
    log = args.log.resolve()
    components(log)
    with tempfile.TemporaryDirectory(prefix="sanav-baseline-") as tmp:
        archive = subprocess.run(["git", "-C", str(HERE), "archive", args.baseline], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        _copy_builds(Path(tmp))
        decode_ratio(Path(tmp), log)
        trees = {"this tree": HERE, args.baseline: Path(tmp)}
        replay: dict[str, list[float]] = {n: [] for n in trees}
        warm: dict[str, list[float]] = {n: [] for n in trees}
        info: dict[str, list[float]] = {n: [] for n in trees}
        for r in range(args.rounds):
            for name, root in trees.items():
                rep_s, warm_s = _replay_s(root, log)
                replay[name].append(rep_s)
                warm[name].append(warm_s)
                info[name] += [_info_s(root, log) for _ in range(args.info_runs)]
                print(f"  round {r + 1} {name:12s} replay {replay[name][-1]:.3f} s, warm info {warm_s * 1e3:.1f} ms, "
                      f"info median {statistics.median(info[name][-args.info_runs:]) * 1e3:.0f} ms", flush=True)
    base = args.baseline
    rep = {n: min(v) for n, v in replay.items()}
    inf = {n: statistics.median(v) for n, v in info.items()}
    print(f"replay {log.name}: this tree {rep['this tree']:.3f} s, {base} {rep[base]:.3f} s "
          f"(best of {3 * args.rounds}): ratio {rep['this tree'] / rep[base]:.3f} (goal < 1.03)")
    print(f"sanav info: this tree {inf['this tree'] * 1e3:.0f} ms, {base} {inf[base] * 1e3:.0f} ms "
          f"(median of {args.info_runs * args.rounds}): ratio {inf['this tree'] / inf[base]:.3f} (goal < 1.03)")
    per_round = sorted(a / b for a, b in zip(replay["this tree"], replay[base], strict=True))
    print(f"replay, round by round: {', '.join(f'{r:.3f}' for r in per_round)} (median {statistics.median(per_round):.3f})")
    w = {n: min(v) for n, v in warm.items()}
    print(f"sanav info in a warm process: this tree {w['this tree'] * 1e3:.1f} ms, {base} {w[base] * 1e3:.1f} ms "
          f"(best of {20 * args.rounds}): ratio {w['this tree'] / w[base]:.3f} (goal < 1.03)")


if __name__ == "__main__":
    main()

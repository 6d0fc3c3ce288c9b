"""Throughput of the MCAP log on 640x480 JPEG frames vs raw file I/O of the same bytes.

    python -m benchmarks.bench_log [--frames 600] [--compression lz4|zstd|none|all]
    python -m benchmarks.bench_log --read sample_logs/case1_trial1.mcap [--baseline REF]

Raw baseline (same run, same bytes): write every JPEG to one file with ``f.write``; read
it back with one ``f.read`` per frame. Log: LogWriter.write_frame (CDR encode, chunking,
CRC, compression, timed flush) and LogReader.messages (decompress, CRC, CDR decode to
CompressedFrame). Goal: the log costs <= 2x raw I/O.

``--read LOG``: reading one existing log, side by side in one run (best of ``--repeat``,
alternating): raw read of its message bytes (one ``f.read`` per message), LogReader
read+decode (``messages()``) and undecoded (``raw_messages()``), the `mcap` package reading the
same file (``make_reader(...).iter_messages()``, its indexed reader, and ``NonSeekingReader``,
its streaming one), and with ``--baseline REF`` the LogReader of git revision REF (its
reader.py loaded beside this one) doing the same read+decode.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np

from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter


def make_frames(n_distinct: int = 60, seed: int = 0) -> list[bytes]:
    """Realistic overhead frames: dark floor, bright boxes, a robot, sensor noise; JPEG q80."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n_distinct):
        img = np.full((480, 640, 3), 70, np.uint8)
        cv2.rectangle(img, (120, 90), (260, 200), (235, 235, 235), -1)
        cv2.rectangle(img, (380, 260), (520, 330), (235, 235, 235), -1)
        cv2.circle(img, (100 + 7 * i, 300), 19, (165, 165, 165), -1)
        noisy = img.astype(np.float32) + rng.normal(0.0, 9.0, img.shape)
        img = np.clip(noisy, 0, 255).astype(np.uint8)
        ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        assert ok
        frames.append(jpg.tobytes())
    return frames


def bench(frames: list[bytes], n: int, compression: str, tmp: str) -> dict[str, float]:
    data = [frames[i % len(frames)] for i in range(n)]
    total_mb = sum(len(d) for d in data) / 1e6
    raw_path, log_path = os.path.join(tmp, "raw.bin"), os.path.join(tmp, f"log_{compression}.mcap")

    t0 = time.perf_counter()
    with open(raw_path, "wb") as f:
        for d in data:
            f.write(d)
    raw_w = time.perf_counter() - t0

    t0 = time.perf_counter()
    with LogWriter(log_path, compression=compression) as w:  # type: ignore[arg-type]
        for i, d in enumerate(data):
            stamp = 1_700_000_000_000_000_000 + i * 33_333_333
            w.write_frame(m.CompressedFrame(stamp, d), stamp + 2_000_000)
    log_w = time.perf_counter() - t0

    sizes = [len(d) for d in data]
    t0 = time.perf_counter()
    with open(raw_path, "rb") as f:
        for s in sizes:
            f.read(s)
    raw_r = time.perf_counter() - t0

    t0 = time.perf_counter()
    count = 0
    with LogReader(log_path) as r:
        for msg in r.messages([t.CAMERA_IMAGE]):
            count += len(msg.msg.data) > 0
    log_r = time.perf_counter() - t0
    assert count == n
    return {
        "MB": total_mb, "file_MB": os.path.getsize(log_path) / 1e6,
        "raw_w": raw_w, "log_w": log_w, "raw_r": raw_r, "log_r": log_r, "n": n,
    }


def baseline_reader(ref: str) -> ModuleType:
    """The reader module of git revision ``ref`` (its sanav_replay/log/reader.py, importing the
    rest of the package from this checkout)."""
    root = Path(__file__).resolve().parents[1]
    source = subprocess.run(["git", "show", f"{ref}:sanav_replay/log/reader.py"], cwd=root, check=True,
                            capture_output=True, text=True).stdout
    tmp = Path(tempfile.mkdtemp()) / "reader_baseline.py"
    tmp.write_text(source)
    spec = importlib.util.spec_from_file_location("sanav_replay.log._reader_baseline", tmp)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def bench_read(path: str, *, repeat: int, baseline: ModuleType | None) -> dict[str, float]:
    """Seconds (best of ``repeat``, the contenders alternating) to read every message of ``path``."""
    from mcap.reader import NonSeekingReader, make_reader

    raw_path = os.path.join(tempfile.mkdtemp(), "payloads.bin")
    with LogReader(path) as r, open(raw_path, "wb") as out:
        sizes = [out.write(m.data) for m in r.raw_messages()]  # the same bytes, back to back
    n = len(sizes)

    def raw() -> int:
        with open(raw_path, "rb") as f:
            return sum(len(f.read(s)) == s for s in sizes)

    def ours_decoded(reader_cls: Any = LogReader) -> Callable[[], int]:
        def run() -> int:
            with reader_cls(path) as r:
                return sum(1 for _ in r.messages())
        return run

    def ours_raw() -> int:
        with LogReader(path) as r:
            return sum(1 for _ in r.raw_messages())

    def mcap_indexed() -> int:
        with open(path, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages(log_time_order=True))

    def mcap_stream() -> int:
        with open(path, "rb") as f:
            return sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())

    contenders: dict[str, Callable[[], int]] = {"raw read": raw, "LogReader read+decode": ours_decoded(),
                  "LogReader raw_messages": ours_raw, "mcap make_reader (indexed)": mcap_indexed,
                  "mcap NonSeekingReader (CRCs)": mcap_stream}
    if baseline is not None:
        contenders["baseline LogReader read+decode"] = ours_decoded(baseline.LogReader)
    best = {k: float("inf") for k in contenders}
    ratios: list[float] = []
    for _ in range(repeat):
        times = {}
        for name, fn in contenders.items():
            t0 = time.perf_counter()
            count = fn()
            times[name] = time.perf_counter() - t0
            best[name] = min(best[name], times[name])
            assert count == n, f"{name} read {count} of {n} messages"
        if baseline is not None:
            ratios.append(times["LogReader read+decode"] / times["baseline LogReader read+decode"])
    best["n"] = n
    best["MB"] = sum(sizes) / 1e6
    if ratios:
        best["vs baseline"] = float(np.median(ratios))
    return best


def main_read(path: str, repeat: int, ref: str | None, baseline: ModuleType | None = None) -> None:
    if ref and baseline is None:
        baseline = baseline_reader(ref)
    best = bench_read(path, repeat=repeat, baseline=baseline)
    n, mb, raw = int(best.pop("n")), best.pop("MB"), best["raw read"]
    ratio = best.pop("vs baseline", None)
    print(f"{path}: {n} messages, {mb:.1f} MB of payload; best of {repeat}, alternating")
    for name, secs in best.items():
        print(f"  {name:<32} {secs * 1e3:8.1f} ms  {n / secs:8.0f} msg/s  {secs / raw:5.2f}x raw")
    if ratio is not None:
        print(f"  read+decode vs {ref}: {ratio:.3f}x (median over rounds of the time ratio), "
              f"{best['LogReader read+decode'] / best['baseline LogReader read+decode']:.3f}x (best times)")


def _rosbags_store(msgtypes: set[str]) -> Any:
    """rosbags' Humble type store with our own message types added from the schemas we write."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from sanav_replay.log.schemas import schema_text

    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for msgtype in sorted(msgtypes):
        first, *rest = schema_text(msgtype).split("=" * 80)
        found = dict(get_types_from_msg(first, msgtype))
        for part in rest:
            lines = part.strip().splitlines()
            if lines and lines[0].startswith("MSG: "):
                found.update(get_types_from_msg("\n".join(lines[1:]), lines[0][5:].strip()))
        types.update({k: v for k, v in found.items() if k not in store.fielddefs})
    store.register(types)
    return store


def cdr_vs_rosbags(path: str, repeat: int) -> None:
    """Our schema-generated CDR decoders against rosbags' ``Typestore.deserialize_cdr`` on the
    same payloads: every message of the log but its images (CDR to structure only, no dataclass)."""
    from sanav_replay.log.codec import CdrCodec
    from sanav_replay.log.schemas import schema_text

    with LogReader(path) as reader:
        payloads = [(t.topic_spec(item.topic).msgtype, bytes(item.data)) for item in reader.raw_messages()
                    if item.topic != t.CAMERA_IMAGE]
    kinds = {mt for mt, _ in payloads}
    codecs = {mt: CdrCodec(mt, schema_text(mt)) for mt in kinds}
    store = _rosbags_store(kinds)

    def ours() -> None:
        for mt, data in payloads:
            codecs[mt].decode(data)

    def theirs() -> None:
        for mt, data in payloads:
            store.deserialize_cdr(data, mt)

    best = {"ours": math.inf, "rosbags": math.inf}
    for _ in range(repeat):
        for name, fn in (("ours", ours), ("rosbags", theirs)):
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    n = len(payloads)
    print(f"  CDR decode of its {n} other messages: ours {1e6 * best['ours'] / n:.2f} us/message, rosbags "
          f"deserialize_cdr {1e6 * best['rosbags'] / n:.2f} us/message ({best['rosbags'] / best['ours']:.2f}x ours)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--compression", default="all", choices=["lz4", "zstd", "none", "all"])
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs")
    parser.add_argument("--read", metavar="LOG", default=None, help="only time reading this existing log")
    parser.add_argument("--baseline", metavar="REF", default=None,
                        help="also read the log(s) side by side with the LogReader of this git "
                             "revision and the mcap package")
    args = parser.parse_args()
    if args.read:
        main_read(args.read, max(args.repeat, 1), args.baseline)
        cdr_vs_rosbags(args.read, max(args.repeat, 1))
        return
    frames = make_frames()
    print(f"{len(frames)} distinct JPEG frames, mean {np.mean([len(f) for f in frames]) / 1e3:.1f} KB")
    kinds = ["lz4", "zstd", "none"] if args.compression == "all" else [args.compression]
    baseline = baseline_reader(args.baseline) if args.baseline else None
    with tempfile.TemporaryDirectory() as tmp:
        for kind in kinds:
            runs = [bench(frames, args.frames, kind, tmp) for _ in range(args.repeat)]
            if baseline is not None:  # the same log, read side by side with the baseline and mcap
                main_read(os.path.join(tmp, f"log_{kind}.mcap"), 7 * args.repeat, args.baseline, baseline)
            best = {k: min(r[k] for r in runs) for k in runs[0]}
            n, mb = best["n"], best["MB"]
            print(f"\n[{kind}] {n:.0f} frames, {mb:.1f} MB -> log file {best['file_MB']:.1f} MB "
                  f"(ratio {best['file_MB'] / mb:.3f})")
            for op, raw, log in (("write", best["raw_w"], best["log_w"]), ("read+decode", best["raw_r"], best["log_r"])):
                print(f"  {op:<12} raw {n / raw:8.0f} fps {mb / raw:7.0f} MB/s | log {n / log:7.0f} fps "
                      f"{mb / log:6.0f} MB/s | log/raw time {log / raw:5.2f}x")


if __name__ == "__main__":
    main()

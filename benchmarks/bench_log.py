"""Throughput of the MCAP log on 640x480 JPEG frames vs raw file I/O of the same bytes.

    python -m benchmarks.bench_log [--frames 600] [--compression lz4|zstd|none|all]

Raw baseline (same run, same bytes): write every JPEG to one file with ``f.write``; read
it back with one ``f.read`` per frame. Log: LogWriter.write_frame (CDR encode, chunking,
CRC, compression, timed flush) and LogReader.messages (decompress, CRC, CDR decode to
CompressedFrame). Goal: the log costs <= 2x raw I/O.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--compression", default="all", choices=["lz4", "zstd", "none", "all"])
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs")
    args = parser.parse_args()
    frames = make_frames()
    print(f"{len(frames)} distinct JPEG frames, mean {np.mean([len(f) for f in frames]) / 1e3:.1f} KB")
    kinds = ["lz4", "zstd", "none"] if args.compression == "all" else [args.compression]
    with tempfile.TemporaryDirectory() as tmp:
        for kind in kinds:
            runs = [bench(frames, args.frames, kind, tmp) for _ in range(args.repeat)]
            best = {k: min(r[k] for r in runs) for k in runs[0]}
            n, mb = best["n"], best["MB"]
            print(f"\n[{kind}] {n:.0f} frames, {mb:.1f} MB -> log file {best['file_MB']:.1f} MB "
                  f"(ratio {best['file_MB'] / mb:.3f})")
            for op, raw, log in (("write", best["raw_w"], best["log_w"]), ("read+decode", best["raw_r"], best["log_r"])):
                print(f"  {op:<12} raw {n / raw:8.0f} fps {mb / raw:7.0f} MB/s | log {n / log:7.0f} fps "
                      f"{mb / log:6.0f} MB/s | log/raw time {log / raw:5.2f}x")


if __name__ == "__main__":
    main()

"""`sanav info` on a large rosbag2 MCAP bag and a large ROS 1 bag vs a `ros2 bag info`-like
listing with rosbags, and importing a killed bag vs the intact one.

    python -m benchmarks.bench_info [--mb 1024] [--repeats 2] [--import-frames 120]

Bags (generated in a temp dir by rosbags' own writers): raw 640x480 bgr8 Images at 10 fps
(8 distinct simulator renders) with 5 Twists per frame, ``--mb`` MB of each. Every figure is a
child process (wall time, peak RSS from wait4), best of ``--repeats`` after one warm-up run
(page cache warm for both sides).

Baseline (same run, same bag): rosbags' AnyReader opening the bag and iterating every message
to count them per topic, with their time range (what ``ros2 bag info`` shows, counted instead
of read from metadata, so that a killed bag would be counted too). Goals: ``sanav info
--json`` (which also reads every image's header stamp for the frame statistics) <= 1.2x the
baseline, peak RSS < 300 MB.

Import: an MCAP bag of ``--import-frames`` frames and a copy cut at 60 % of its bytes (a
killed recording) imported with ``sanav import``; goal: the killed one costs no more than
the intact one (in total, and per imported frame).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FRAME_BYTES = 640 * 480 * 3
EPOCH_NS = 1_767_225_600_000_000_000
CMDS_PER_FRAME = 5

BASELINE = """
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
counts, lo, hi = {}, None, None
with AnyReader([Path(p) for p in sys.argv[1:]]) as reader:
    for conn, t, _raw in reader.messages():
        counts[conn.topic] = counts.get(conn.topic, 0) + 1
        lo = t if lo is None else min(lo, t)
        hi = t if hi is None else max(hi, t)
    types = {c.topic: c.msgtype for c in reader.connections}
for topic, n in sorted(counts.items()):
    print(topic, types[topic], n)
print("start", lo, "end", hi)
"""


def make_bag(path: Path, mb: float, storage: str) -> Path:
    """A bag of about ``mb`` MB: bgr8 640x480 Images at 10 fps and 5 Twists per frame."""
    import numpy as np
    from rosbags.typesys import Stores, get_typestore

    from sanav_replay.sim.camera import OverheadCamera
    from sanav_replay.world import Pose2D, load_scenario

    ros1 = storage == "ros1"
    frames = max(int(mb * 1e6 / FRAME_BYTES), 2)
    cam = OverheadCamera(load_scenario("case1"), seed=1)
    renders = [cam.render(Pose2D(0.5 + 0.3 * k, 0.6, 0.2 * k), 0.1 * k) for k in range(8)]
    renders = [np.ascontiguousarray(np.repeat(r[..., None], 3, 2)) if r.ndim == 2 else r for r in renders]
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    Image, Header, Time = (ts.types[n] for n in ("sensor_msgs/msg/Image", "std_msgs/msg/Header",
                                                  "builtin_interfaces/msg/Time"))
    V3, Twist = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Twist"]
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    twist = ser(Twist(linear=V3(x=0.17, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.1)), "geometry_msgs/msg/Twist")
    writer: object
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        path = path.with_suffix(".bag")
        writer = Writer1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()  # type: ignore[attr-defined]
    img_c = writer.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=ts)  # type: ignore[attr-defined]
    cmd_c = writer.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=ts)  # type: ignore[attr-defined]
    for k in range(frames):
        stamp = EPOCH_NS + k * 100_000_000
        t = Time(sec=stamp // 10**9, nanosec=stamp % 10**9)
        header = Header(seq=k, stamp=t, frame_id="camera") if ros1 else Header(stamp=t, frame_id="camera")
        msg = Image(header=header, height=480, width=640, encoding="bgr8", is_bigendian=0, step=640 * 3,
                    data=renders[k % len(renders)].reshape(-1))
        writer.write(img_c, stamp, ser(msg, "sensor_msgs/msg/Image"))  # type: ignore[attr-defined]
        for j in range(CMDS_PER_FRAME):
            writer.write(cmd_c, stamp + 1_000_000 + j * 19_000_000, twist)  # type: ignore[attr-defined]
    writer.close()  # type: ignore[attr-defined]
    return path


LAUNCHER = """
import resource, subprocess, sys, time
t0 = time.perf_counter()
code = subprocess.run(sys.argv[1:]).returncode
wall = time.perf_counter() - t0
print(f"{code} {wall} {resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}", file=sys.stderr)
"""
"""Runs the measured command from a small process: a child's ru_maxrss includes the image it was
forked from, so forking it from this (large) process would inflate every peak alike."""


def measured(argv: list[str], repeats: int) -> tuple[float, float, str]:
    """Best wall time and peak RSS (MB) over ``repeats`` runs after a warm-up."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    best, rss, out = float("inf"), 0.0, ""
    for i in range(repeats + 1):
        proc = subprocess.run([sys.executable, "-c", LAUNCHER, *argv], capture_output=True, text=True, env=env)
        out = proc.stdout
        code, wall, maxrss = proc.stderr.strip().splitlines()[-1].split()
        if int(code) not in (0, 3):
            raise SystemExit(f"{' '.join(argv)} failed with exit code {code}")
        if i:  # the first run warms the page cache
            best = min(best, float(wall))
            rss = max(rss, int(maxrss) / 1024)
    return best, rss, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mb", type=float, default=1024.0, help="size of each generated bag (MB)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--import-frames", type=int, default=120)
    args = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="bench-info-") as tmp:
        d = Path(tmp)
        print(f"info vs rosbags AnyReader listing (counting every message), {args.mb:.0f} MB bags, "
              f"best of {args.repeats} after a warm-up")
        for storage, label in (("mcap", "rosbag2 MCAP"), ("ros1", "ROS 1 bag")):
            t0 = time.perf_counter()
            bag = make_bag(d / f"big_{storage}", args.mb, storage)
            size = sum(f.stat().st_size for f in (bag.iterdir() if bag.is_dir() else [bag]))
            made = time.perf_counter() - t0
            ours, ours_rss, out = measured([py, "-m", "sanav_replay.cli", "info", str(bag), "--json"], args.repeats)
            base, base_rss, base_out = measured([py, "-c", BASELINE, str(bag)], args.repeats)
            doc = json.loads(out)
            counts = {tp["name"]: tp["count"] for tp in doc["topics"]}
            base_counts = {line.split()[0]: int(line.split()[2]) for line in base_out.splitlines() if line.startswith("/")}
            same = "counts agree" if counts == base_counts else f"COUNTS DIFFER {counts} vs {base_counts}"
            print(f"  {label}: {size / 1e6:.0f} MB ({sum(counts.values())} messages; written in {made:.0f} s): "
                  f"sanav info {ours:.2f} s, peak {ours_rss:.0f} MB; rosbags {base:.2f} s, peak {base_rss:.0f} MB; "
                  f"ratio {ours / base:.2f}x (goal <= 1.2x, peak < 300 MB); {same}")
            for f in (bag.iterdir() if bag.is_dir() else [bag]):
                f.unlink()
        # import: intact vs killed
        calib = d / "calib.json"
        sample = Path(__file__).resolve().parents[1] / "sample_logs"
        logs = sorted(sample.glob("*.mcap"))
        if not logs:
            print("  import: no sample log to take a calibration from; skipped")
            return
        from sanav_replay.log.reader import LogReader

        with LogReader(logs[0]) as reader:
            calib.write_bytes(reader.calibration_bytes() or b"")
        bag = make_bag(d / "imp", args.import_frames * FRAME_BYTES / 1e6, "mcap")
        data = next(bag.glob("*.mcap"))
        killed = d / "killed"
        killed.mkdir()
        (killed / "metadata.yaml").write_bytes((bag / "metadata.yaml").read_bytes())
        (killed / data.name).write_bytes(data.read_bytes()[: int(data.stat().st_size * 0.6)])
        times = {}
        for name, src in (("intact", bag), ("killed", killed)):
            out_log = d / f"{name}.mcap"
            argv = [py, "-m", "sanav_replay.cli", "import", str(src), "--calib", str(calib), "--scenario", "case1",
                    "--out", str(out_log), "--force", "--json"]
            wall, rss, out = measured(argv, args.repeats)
            frames = json.loads(out)["frames"]
            times[name] = (wall, frames, rss)
        (ti, fi, ri), (tk, fk, rk) = times["intact"], times["killed"]
        print(f"  import {args.import_frames} frames: intact {ti:.2f} s ({fi} frames, {1e3 * ti / fi:.1f} ms/frame, "
              f"peak {ri:.0f} MB); killed at 60 % {tk:.2f} s ({fk} frames, {1e3 * tk / fk:.1f} ms/frame, peak {rk:.0f} MB); "
              f"killed/intact total {tk / ti:.2f}x, per frame {(tk / fk) / (ti / fi):.2f}x (goal <= 1.0x)")


if __name__ == "__main__":
    main()

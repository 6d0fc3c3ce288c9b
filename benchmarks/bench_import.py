"""`sanav import` of a rosbag2 MCAP bag of raw 640x480 bgr8 Images (+ Twist) vs its floor.

    python -m benchmarks.bench_import [--frames 300] [--rss-gb 1.0]

Baseline (same run, same bag): rosbags' AnyReader reading every message, deserializing it
with the bag's typestore and JPEG-encoding every frame (cv2.imencode, quality 90) — the work
an import cannot avoid. Import: ``import_recording`` (read, deserialize, encode, check size,
Twist -> wheel rates, write the sanav log). Goal: import <= 1.5x the baseline.

Memory: a generated bag of ``--rss-gb`` GB imported in a child process; its peak RSS
(ru_maxrss) next to a child that only imports the same modules. Goal: < 300 MB.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

FRAME_BYTES = 640 * 480 * 3
EPOCH_NS = 1_767_225_600_000_000_000


def make_bag(path: Path, frames: int) -> Path:
    """A rosbag2 MCAP bag: ``frames`` bgr8 Images at 10 fps (8 distinct simulator renders)
    and a Twist 1 ms after each."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from sanav_replay.sim.camera import OverheadCamera
    from sanav_replay.world import Pose2D, load_scenario

    cam = OverheadCamera(load_scenario("case1"), seed=1)
    renders = [cam.render(Pose2D(0.5 + 0.3 * k, 0.6, 0.2 * k), 0.1 * k) for k in range(8)]
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image, Header, Time = (ts.types[n] for n in ("sensor_msgs/msg/Image", "std_msgs/msg/Header",
                                                  "builtin_interfaces/msg/Time"))
    V3, Twist = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Twist"]
    twist = ts.serialize_cdr(Twist(linear=V3(x=0.17, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.1)),
                             "geometry_msgs/msg/Twist")
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        img_c = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        cmd_c = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=ts)
        for k in range(frames):
            stamp = EPOCH_NS + k * 100_000_000
            msg = Image(header=Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="camera"),
                        height=480, width=640, encoding="bgr8", is_bigendian=0, step=640 * 3,
                        data=renders[k % len(renders)].reshape(-1))
            w.write(img_c, stamp, ts.serialize_cdr(msg, "sensor_msgs/msg/Image"))
            w.write(cmd_c, stamp + 1_000_000, twist)
    return path


def baseline_s(bag: Path) -> float:
    """rosbags read + deserialize every message + JPEG-encode every frame."""
    from rosbags.highlevel import AnyReader

    t0 = time.perf_counter()
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == "sensor_msgs/msg/Image":
                img = np.asarray(msg.data).reshape(msg.height, msg.width, 3)  # type: ignore[attr-defined]
                ok, _ = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), 90])
                assert ok
    return time.perf_counter() - t0


def import_s(bag: Path, out: Path, calib: Path) -> float:
    from sanav_replay.importers import ImportOptions, import_recording

    t0 = time.perf_counter()
    import_recording([bag], out, ImportOptions(str(calib), "case1"))
    return time.perf_counter() - t0


def child_peak_rss_mb(setup: str, work: str) -> tuple[float, float, float]:
    """A fresh Python child runs ``setup`` then ``work``; returns (peak RSS over the whole
    child, RSS after ``setup``, peak RSS during ``work``) in MB. The peak during ``work``
    comes from VmHWM after resetting it (``/proc/self/clear_refs`` = 5, Linux)."""
    code = f"""{setup}
import resource
def status(key):
    for line in open('/proc/self/status'):
        if line.startswith(key):
            return int(line.split()[1])
base = status('VmRSS:')
open('/proc/self/clear_refs', 'w').write('5')
{work}
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, base, status('VmHWM:'))
"""
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    total, base, work_peak = (int(v) / 1024.0 for v in out.split()[-3:])
    return total, base, work_peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300, help="frames in the throughput bag")
    parser.add_argument("--rss-gb", type=float, default=1.0, help="size of the memory bag, GB (0: skip)")
    args = parser.parse_args()
    from sanav_replay.sim.camera import OverheadCamera
    from sanav_replay.world import load_scenario

    with tempfile.TemporaryDirectory(prefix="bench-import-") as tmp:
        d = Path(tmp)
        calib = d / "calib.json"
        calib.write_text(OverheadCamera(load_scenario("case1"), seed=1).true_calibration().to_json())
        bag = make_bag(d / "bag", args.frames)
        mb = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
        import_s(bag, d / "warm.mcap", calib)  # module imports and page cache, untimed
        bases, ours_s = [], []
        for k in range(3):  # interleaved, best of 3 (the machine is shared)
            bases.append(baseline_s(bag))
            ours_s.append(import_s(bag, d / f"out{k}.mcap", calib))
        base, ours = min(bases), min(ours_s)
        print(f"bag: {args.frames} bgr8 frames + {args.frames} Twist, {mb:.0f} MB")
        print(f"rosbags read+deserialize + JPEG encode: {base:6.2f} s  {args.frames / base:6.1f} frames/s")
        print(f"sanav import:                           {ours:6.2f} s  {args.frames / ours:6.1f} frames/s")
        print(f"import / baseline: {ours / base:.2f}x (goal <= 1.5x)")
        if args.rss_gb > 0:
            frames = int(args.rss_gb * 1e9 / FRAME_BYTES)
            big = make_bag(d / "big", frames)
            gb = sum(f.stat().st_size for f in big.iterdir()) / 1e9
            setup = ("from sanav_replay.importers import ImportOptions, import_recording\n"
                     "import rosbags.highlevel, cv2, sanav_replay.world")
            work = f"import_recording([{str(big)!r}], {str(d / 'big.mcap')!r}, ImportOptions({str(calib)!r}, 'case1'))"
            total, base, peak = child_peak_rss_mb(setup, work)
            print(f"importing a {gb:.2f} GB bag ({frames} frames): peak RSS {total:.0f} MB over the whole process "
                  f"(goal < 300 MB); {base:.0f} MB after the imports, peak {peak:.0f} MB during the import")


if __name__ == "__main__":
    main()

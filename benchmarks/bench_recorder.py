"""Sustained recorder throughput against 30 fps real time, and its CPU share at 30 fps.

    python -m benchmarks.bench_recorder [--frames 600] [--realtime-s 10] [--cores 1]

The process is pinned to ``--cores`` CPUs (default one: the goal is >= 10x real time on ONE
core). Frames are 640x480 BGR from the simulator, pre-rendered once from a closed-loop run
(the robot moves through them), so the simulator's rendering can be counted or left out:

- ``render``            the simulator's OverheadCamera.render alone (part of the sim source)
- ``capture->disk``     JPEG encode at capture + BackgroundRecorder -> LogWriter -> file
- ``+pipeline``         the live loop record_run: encode, decode, Pipeline.step (detect,
                        plan on the first frame, track, filter, control), every stream to disk
- ``sim+pipeline``      the same with the simulator rendering each frame (``sanav simulate``)

Throughput runs are as fast as possible on the simulated clock, with the recorder in its
blocking mode, so frames/s includes draining the queue to disk (close() is timed). Ratios
are against 30 fps. CPU share at 30 fps: a real-time recording of ``--realtime-s`` seconds
(with the simulator and with pre-rendered frames paced at 30 fps), process CPU time (all
threads, time.process_time) over wall time.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np

from recorder.live import RunInfo, record_run
from recorder.runs import simulate_trial, task_from_scenario
from recorder.sources import SIM_EPOCH_NS, CapturedFrame, SimulatorSource
from recorder.writer import BackgroundRecorder
from sanav_replay.config import PipelineConfig
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.world import Pose2D, Scenario, load_scenario

REAL_TIME_FPS = 30.0


class _Recording:
    """Wraps the simulator source: forwards wheel commands, keeps each frame and pose."""

    def __init__(self, source: SimulatorSource) -> None:
        self.source = source
        self.name, self.clock = source.name, source.clock
        self.images: list[np.ndarray] = []
        self.poses: list[tuple[Pose2D | None, float]] = []

    def frames(self) -> Iterator[CapturedFrame]:
        for f in self.source.frames():
            self.images.append(f.image_bgr)
            self.poses.append((f.truth, (f.stamp_ns - SIM_EPOCH_NS) / 1e9))
            yield f

    def send_wheel_rates(self, left_rad_s: float, right_rad_s: float) -> None:
        self.source.send_wheel_rates(left_rad_s, right_rad_s)

    def stop(self) -> None:
        self.source.stop()

    def close(self) -> None:
        self.source.close()


class PreRenderedSource:
    """Pre-rendered frames, cycled: as fast as possible on the simulated clock, or paced at
    ``fps`` with wall-clock stamps (``realtime=True``, for the CPU share at 30 fps)."""

    def __init__(self, images: list[np.ndarray], n: int, *, fps: float = REAL_TIME_FPS,
                 realtime: bool = False) -> None:
        self.images, self.n, self.fps, self.realtime = images, n, fps, realtime
        self.name = "prerendered"
        self.clock = t.CLOCK_WALL if realtime else t.CLOCK_SIMULATED

    def frames(self) -> Iterator[CapturedFrame]:
        wall0, mono0 = time.time_ns(), time.monotonic()
        for i in range(self.n):
            t_s = i / self.fps
            if self.realtime:
                delay = mono0 + t_s - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                stamp = wall0 + int(t_s * 1e9)
            else:
                stamp = SIM_EPOCH_NS + int(t_s * 1e9)
            yield CapturedFrame(i, stamp, self.images[i % len(self.images)])

    def close(self) -> None:
        return None


def _timed(fn: Callable[[], int]) -> tuple[int, float, float]:
    """(frames, wall s, process CPU s) of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    n = fn()
    return n, time.perf_counter() - w0, time.process_time() - c0


def _run_pipeline(source: object, path: Path, scenario: Scenario, config: PipelineConfig, *,
                  calibration: object, deterministic: bool) -> int:
    summary = record_run(
        source, path, config=config, calibration=calibration,  # type: ignore[arg-type]
        task=task_from_scenario(scenario), run=RunInfo(scenario.name, 1, 0, "bench", source.clock),  # type: ignore[attr-defined]
        recorder=BackgroundRecorder(path, deterministic=deterministic))
    assert not summary.dropped, summary.dropped
    return summary.frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--frames", type=int, default=600, help="frames per throughput run (default 600 = 20 s)")
    ap.add_argument("--realtime-s", type=float, default=10.0, help="length of each 30 fps run for the CPU share")
    ap.add_argument("--cores", type=int, default=1, help="pin the process to this many CPUs (0: no pinning)")
    ap.add_argument("--scenario", default="case1")
    args = ap.parse_args()

    if args.cores and hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, set(allowed[: args.cores]))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    scenario = load_scenario(args.scenario)
    config = PipelineConfig()
    quality = [int(cv2.IMWRITE_JPEG_QUALITY), config.camera.jpeg_quality]

    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        # pre-render: one closed-loop run so the robot moves through the frames
        sim = SimulatorSource(scenario, config.robot, seed=0, realtime=False,
                              duration_s=args.frames / REAL_TIME_FPS)
        stash = _Recording(sim)
        calibration = sim.camera.true_calibration()
        _run_pipeline(stash, tmpdir / "prerender.mcap", scenario, config, calibration=calibration,
                      deterministic=True)
        images, poses = stash.images, stash.poses
        jpeg_kb = np.mean([len(cv2.imencode(".jpg", im, quality)[1]) for im in images[:30]]) / 1e3
        print(f"{len(images)} pre-rendered 640x480 frames (JPEG q{config.camera.jpeg_quality} ~{jpeg_kb:.0f} KB), "
              f"pinned to {cores} core(s), goal >= 10x real time ({REAL_TIME_FPS:.0f} fps)\n")

        camera = sim.camera

        def render_only() -> int:
            for pose, t_s in poses:
                camera.render(pose, t_s)
            return len(poses)

        def capture_to_disk() -> int:
            rec = BackgroundRecorder(tmpdir / "capture.mcap", deterministic=True)
            for i, image in enumerate(images):
                ok, buf = cv2.imencode(".jpg", image, quality)
                assert ok
                stamp = SIM_EPOCH_NS + int(i / REAL_TIME_FPS * 1e9)
                rec.submit(t.CAMERA_IMAGE, m.CompressedFrame(stamp, buf.tobytes()), stamp)
            rec.close()
            assert rec.error is None and not rec.stats.dropped
            return len(images)

        def with_pipeline() -> int:
            return _run_pipeline(PreRenderedSource(images, len(images)), tmpdir / "pipeline.mcap", scenario,
                                 config, calibration=calibration, deterministic=True)

        def sim_with_pipeline() -> int:
            return simulate_trial(scenario, tmpdir / "sim.mcap", trial=1, seed=0, config=config,
                                  duration_s=len(images) / REAL_TIME_FPS).frames

        print(f"{'throughput':<28} {'frames':>6} {'fps':>8} {'x 30 fps':>9} {'ms/frame':>9} {'CPU/wall':>9}")
        for label, fn in (("render (simulator only)", render_only), ("capture->disk", capture_to_disk),
                          ("capture+pipeline->disk", with_pipeline), ("sim+pipeline->disk", sim_with_pipeline)):
            n, wall, cpu = _timed(fn)
            print(f"{label:<28} {n:6d} {n / wall:8.1f} {n / wall / REAL_TIME_FPS:8.1f}x {1e3 * wall / n:9.2f} "
                  f"{cpu / wall:9.2f}")

        n_rt = int(args.realtime_s * REAL_TIME_FPS)
        print(f"\nCPU share at {REAL_TIME_FPS:.0f} fps ({args.realtime_s:.0f} s real-time recordings, "
              f"whole process incl. writer thread)")

        def realtime_sim() -> int:
            s = simulate_trial(scenario, tmpdir / "rt_sim.mcap", trial=1, seed=0, config=config,
                               duration_s=args.realtime_s, realtime=True)
            assert not s.dropped, s.dropped
            return s.frames

        def realtime_prerendered() -> int:
            return _run_pipeline(PreRenderedSource(images, n_rt, realtime=True), tmpdir / "rt_pre.mcap",
                                 scenario, config, calibration=calibration, deterministic=False)

        for label, fn in (("sim:case1 (with rendering)", realtime_sim),
                          ("pre-rendered (no rendering)", realtime_prerendered)):
            n, wall, cpu = _timed(fn)
            print(f"  {label:<30} {n} frames in {wall:5.2f} s wall, {cpu:5.2f} s CPU -> "
                  f"{100 * cpu / wall:5.1f} % of one core ({n / wall:.1f} fps, 0 dropped)")


if __name__ == "__main__":
    main()

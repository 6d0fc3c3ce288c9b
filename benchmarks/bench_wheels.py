"""Frame arrival -> wheel command bytes on the wire, at 30 fps on one core.

    python -m benchmarks.bench_wheels [--seconds 8] [--cores 1]

The host process is pinned to ``--cores`` CPUs (default one); the servos are an emulated
bus in their own process (``recorder.dynamixel_emulator``, as real servos are separate
hardware). Frames are 640x480 renders of a closed-loop simulator run, pre-rendered, then
delivered at 30 fps on the wall clock to the live loop ``record_run`` (JPEG encode at capture,
decode, Pipeline.step, every stream to the MCAP writer, then the wheel command).

Latency per frame = the moment the source hands the frame over -> the moment the command's
SYNC_WRITE bytes were handed to the serial port (``os.write`` on the pty returned). Rows:

- ``null sink``        baseline: the same loop, the command goes nowhere (pipeline + recorder)
- ``dynamixel P1/P2``  the Dynamixel sink: conversion, sync write of both wheels, watchdog thread
- ``in the sink``      of that, the time inside the sink's send (conversion, lock, SYNC_WRITE)
- ``sync write alone`` a bare dynamixel-sdk GroupSyncWrite.txPacket() of two wheels

The first frame (obstacle detection + planning) is reported separately as ``first``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from recorder.dynamixel import DynamixelSink, parse_wheels
from recorder.dynamixel_emulator import EmulatorProcess
from recorder.live import RunInfo, record_run
from recorder.runs import task_from_scenario
from recorder.sources import CapturedFrame, NullWheelSink, SimulatorSource, WheelSink
from sanav_replay.config import PipelineConfig, SafetyParams
from sanav_replay.world import Scenario, load_scenario

FPS = 30.0
SAFETY = SafetyParams(bus_watchdog_ms=1000, reply_margin_ms=1500.0)
"""Long bus watchdog and reply timeouts: on a shared, loaded machine one pinned core may be taken from us."""


class _Paced:
    """Pre-rendered frames at FPS on the wall clock; notes each frame's hand-over time."""

    name = "bench:paced"
    clock = "wall"

    def __init__(self, images: list[np.ndarray]) -> None:
        self.images = images
        self.arrivals: list[int] = []

    def frames(self) -> Iterator[CapturedFrame]:
        start = time.monotonic()
        for i, image in enumerate(self.images):
            delay = start + i / FPS - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.arrivals.append(time.perf_counter_ns())
            yield CapturedFrame(i, time.time_ns(), image)

    def close(self) -> None:
        return None


class _Timed:
    """Forwards to a sink and notes when each command left (the sink's own write stamp if it has one)."""

    def __init__(self, sink: WheelSink) -> None:
        self.sink = sink
        self.called: list[int] = []
        self.sent: list[int] = []

    def _note(self) -> None:
        self.sent.append(getattr(self.sink, "last_write_ns", 0) or time.perf_counter_ns())

    def send_wheel_rates(self, left_rad_s: float, right_rad_s: float) -> None:
        self.called.append(time.perf_counter_ns())
        self.sink.send_wheel_rates(left_rad_s, right_rad_s)
        self._note()

    def stop(self) -> None:
        self.called.append(time.perf_counter_ns())
        self.sink.stop()
        self._note()


def _render(scenario: Scenario, config: PipelineConfig, seconds: float) -> list[np.ndarray]:
    source = SimulatorSource(scenario, config.robot, seed=0, realtime=False, duration_s=seconds, fps=FPS)
    images = []
    frames = source.frames()
    for frame in frames:
        images.append(frame.image_bgr)
        source.send_wheel_rates(3.0, 3.2)  # a gentle arc, so the tracker follows a moving robot
    return images


def _run(images: list[np.ndarray], sink: WheelSink, scenario: Scenario, config: PipelineConfig,
         out: Path) -> tuple[np.ndarray, np.ndarray]:
    """(frame handed over -> bytes written, sink called -> bytes written), ms per frame."""
    source = _Paced(images)
    timed = _Timed(sink)
    cal = SimulatorSource(scenario, config.robot, seed=0, realtime=False).camera.true_calibration()
    record_run(source, out, config=config, calibration=cal, task=task_from_scenario(scenario),
               run=RunInfo(scenario.name, 1, 0, source.name, source.clock), sink=timed)
    n = min(len(source.arrivals), len(timed.sent))
    sent = np.asarray(timed.sent[:n])
    return (sent - np.asarray(source.arrivals[:n])) / 1e6, (sent - np.asarray(timed.called[:n])) / 1e6


def _sync_write_alone(port: str, protocol: int, n: int = 600) -> np.ndarray:
    import dynamixel_sdk as sdk

    handler = sdk.PortHandler(port)
    handler.openPort()
    ph = sdk.PacketHandler(float(protocol))
    size, address = (2, 32) if protocol == 1 else (4, 104)
    times = []
    try:
        for k in range(n):
            group = sdk.GroupSyncWrite(handler, ph, address, size)
            group.addParam(1, list((k % 100).to_bytes(size, "little")))
            group.addParam(2, list((k % 100).to_bytes(size, "little")))
            t0 = time.perf_counter_ns()
            group.txPacket()
            times.append(time.perf_counter_ns() - t0)
            time.sleep(0.001)
    finally:
        handler.closePort()
    return np.asarray(times) / 1e6


def _row(label: str, ms: np.ndarray) -> str:
    rest = ms[1:] if len(ms) > 1 else ms
    return (f"{label:<18} {len(ms):6d} {np.percentile(rest, 50):8.2f} {np.percentile(rest, 99):8.2f} "
            f"{rest.max():8.2f} {ms[0]:9.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each paced run")
    ap.add_argument("--cores", type=int, default=1, help="pin the host process to this many CPUs (0 = no pinning)")
    args = ap.parse_args()
    # the servos are other hardware: start the emulated buses before pinning, so they keep their own CPUs
    buses = {protocol: EmulatorProcess(protocol) for protocol in (1, 2)}
    if args.cores and hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, set(allowed[: args.cores]))
    scenario = load_scenario("case1")
    config = PipelineConfig()
    images = _render(scenario, config, args.seconds)
    print(f"load average {os.getloadavg()[0]:.1f}; {len(images)} frames at {FPS:.0f} fps per run; host pinned to {args.cores or 'all'} core(s); "
          f"latency = frame handed over -> command bytes written to the serial port (ms)")
    print(f"{'sink':<18} {'frames':>6} {'p50':>8} {'p99':>8} {'max':>8} {'first':>9}")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            _run(images[:30], NullWheelSink(), scenario, config, Path(tmp) / "warm.mcap")  # JIT, caches
            base, _ = _run(images, NullWheelSink(), scenario, config, Path(tmp) / "null.mcap")
            print(_row("null sink", base), flush=True)
            for protocol, bus in buses.items():
                spec = f"dynamixel:{bus.port}?protocol={protocol}&baud=1000000"
                with DynamixelSink(parse_wheels(spec), safety=SAFETY) as motors:
                    lat, own = _run(images, motors, scenario, config, Path(tmp) / f"p{protocol}.mcap")
                print(_row(f"dynamixel P{protocol}", lat) + f"   p99 / null p99 = "
                      f"{np.percentile(lat[1:], 99) / np.percentile(base[1:], 99):.2f}", flush=True)
                print(_row("  in the sink", own), flush=True)
                alone = _sync_write_alone(bus.port, protocol)
                print(f"{'sync write alone':<18} {len(alone):6d} {np.percentile(alone, 50):8.3f} "
                      f"{np.percentile(alone, 99):8.3f} {alone.max():8.3f}", flush=True)
    finally:
        for bus in buses.values():
            bus.close()


if __name__ == "__main__":
    main()

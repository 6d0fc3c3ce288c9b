"""Recorder headroom at 30 fps with a live viewer, side by side with no viewer.

    python -m benchmarks.bench_view [--frames 300] [--cores 0]

The live loop (record_run: JPEG encode, decode, Pipeline.step, every stream to disk) runs as
fast as it can over pre-rendered 640x480 simulator frames, three ways in the same process:

- ``no viewer``     the baseline
- ``--view``        streaming to a headless ``rerun --port N --save FILE`` server (started here)
- ``--foxglove``    serving the topics, with one WebSocket client subscribed to every channel

Headroom = frames/s / 30. A viewer that cannot keep up with a run this fast drops viewer
frames (counted; the recorder never drops): the "viewer got" column says how many arrived.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import rerun_cli

from benchmarks.bench_recorder import REAL_TIME_FPS, PreRenderedSource, _Recording
from benchmarks.common import free_port, wait_for_port
from recorder.live import RunInfo, record_run
from recorder.runs import task_from_scenario
from recorder.sources import SimulatorSource
from recorder.writer import BackgroundRecorder
from sanav_replay.config import PipelineConfig
from sanav_replay.live_view import FoxgloveServer, LiveViewers, RerunStream
from sanav_replay.world import load_scenario


def _subscribe_all(port: int, stop: threading.Event, counts: dict[str, int]) -> None:
    """A Foxglove client subscribed to every channel, reading as fast as it can."""
    import websockets

    async def run() -> None:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                      max_size=None) as ws:
            while not stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": ch["id"], "channelId": ch["id"]} for ch in msg["channels"]]}))
                else:
                    counts["messages"] = counts.get("messages", 0) + 1

    with contextlib.suppress(websockets.ConnectionClosed):  # the server stops at the end of the run
        asyncio.run(run())


def _children_cpu_s() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--frames", type=int, default=300, help="frames per run (default 300 = 10 s at 30 fps)")
    ap.add_argument("--cores", type=int, default=0, help="pin the process to this many CPUs (0: no pinning)")
    ap.add_argument("--scenario", default="case1")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the best of each is shown")
    args = ap.parse_args()
    if args.cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: args.cores]))
    scenario = load_scenario(args.scenario)
    config = PipelineConfig()
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        sim = SimulatorSource(scenario, config.robot, seed=0, realtime=False, duration_s=args.frames / REAL_TIME_FPS)
        stash = _Recording(sim)
        calibration = sim.camera.true_calibration()
        task = task_from_scenario(scenario)

        def run(label: str, viewers: LiveViewers | None) -> tuple[int, float, float]:
            path = tmpdir / f"{label}.mcap"
            t0, c0 = time.perf_counter(), time.process_time()
            summary = record_run(PreRenderedSource(stash.images, len(stash.images)), path, config=config,
                                 calibration=calibration, task=task, run=RunInfo(scenario.name, 1, 0, "bench",
                                                                                 "simulated"),
                                 recorder=BackgroundRecorder(path, deterministic=True), viewer=viewers)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            assert not summary.dropped, summary.dropped
            return summary.frames, wall, cpu

        # pre-render (and warm the pipeline up)
        record_run(stash, tmpdir / "prerender.mcap", config=config, calibration=calibration, task=task,
                   run=RunInfo(scenario.name, 1, 0, "bench", "simulated"),
                   recorder=BackgroundRecorder(tmpdir / "prerender.mcap", deterministic=True))
        print(f"{len(stash.images)} pre-rendered 640x480 frames, {len(os.sched_getaffinity(0))} core(s); "
              f"goal: >= 5x real time ({REAL_TIME_FPS:.0f} fps) with a viewer\n")

        rerun_port = free_port()
        server = subprocess.Popen([str(Path(rerun_cli.__file__).parent / "rerun"), "--port", str(rerun_port),
                                   "--save", str(tmpdir / "arrived.rrd")],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        labels = ("no viewer", "--view (headless rerun server)", "--foxglove (1 client, all topics)")
        best: dict[str, tuple[float, float, float, str]] = {}
        try:
            wait_for_port(rerun_port)
            for _ in range(args.rounds):  # interleaved rounds, best of each: the machine is shared
                for label in labels:
                    fps, cpu_fps, child_cpu, got = _one(label, run, rerun_port)
                    old = best.get(label)
                    best[label] = (max(fps, old[0] if old else 0.0), max(cpu_fps, old[1] if old else 0.0),
                                   child_cpu if old is None else min(child_cpu, old[2]), got)
        finally:
            server.send_signal(signal.SIGINT)
            try:
                server.wait(timeout=20)
            except subprocess.TimeoutExpired:
                server.kill()
        base = best[labels[0]]
        title = f"run (best of {args.rounds})"
        print(f"{title:<34} {'wall fps':>8} {'x 30':>6} {'vs none':>7} "
              f"{'CPU fps':>8} {'x 30':>6} {'vs none':>7} {'stream CPU ms/frame':>20}  viewer got")
        for label in labels:
            fps, cpu_fps, child_cpu, got = best[label]
            print(f"{label:<34} {fps:8.1f} {fps / REAL_TIME_FPS:5.1f}x {fps / base[0]:6.2f}x "
                  f"{cpu_fps:8.1f} {cpu_fps / REAL_TIME_FPS:5.1f}x {cpu_fps / base[1]:6.2f}x "
                  f"{1e3 * child_cpu / args.frames:20.1f}  {got}")
        print("\nwall fps: frames / wall time; CPU fps: frames / the run process's CPU time (all its threads),"
              " i.e. the headroom on an idle core; stream CPU: the Rerun stream process, per frame")


def _one(label: str, run: Any, rerun_port: int) -> tuple[float, float, float, str]:
    viewers: LiveViewers | None = None
    stop = threading.Event()
    counts: dict[str, int] = {}
    client = None
    if label.startswith("--view"):
        viewers = LiveViewers(RerunStream(f"rerun+http://127.0.0.1:{rerun_port}/proxy"))
        time.sleep(3.0)  # let the stream process start, as it does while a real run starts up
    elif label.startswith("--foxglove"):
        viewers = LiveViewers(foxglove=FoxgloveServer("127.0.0.1", 0))
        assert viewers.foxglove is not None
        client = threading.Thread(target=_subscribe_all, args=(viewers.foxglove.port, stop, counts), daemon=True)
        client.start()
        time.sleep(1.0)
    children0 = _children_cpu_s()
    n, wall, cpu = run(label.split()[0], viewers)
    got = ""
    if viewers is not None:
        stats = viewers.close()[0]
        got = f"{stats.frames - stats.dropped}/{stats.frames} frames"
        if counts:
            got += f", client read {counts.get('messages', 0)} messages"
        stop.set()
        if client is not None:
            client.join(2.0)
    return n / wall, n / cpu, _children_cpu_s() - children0, got


if __name__ == "__main__":
    main()

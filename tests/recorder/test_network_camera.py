"""Network cameras: MJPEG over HTTP on loopback, served from frames our simulator renders, recorded
through ``camera:http://...`` (OpenCV's FFmpeg backend). A stall or a disconnect mid-run ends
the run cleanly (wheels stopped, log complete, ``stopped_by=camera_lost``); with reconnects the
recording continues on a new connection; OpenCV's own warnings never reach the terminal."""

from __future__ import annotations

import http.server
import socketserver
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import pytest

from recorder.dynamixel_emulator import EmulatorProcess
from recorder.runs import record_live
from sanav_replay import run_end
from sanav_replay.config import PipelineConfig, SafetyParams
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.world import load_scenario

pytestmark = pytest.mark.realtime  # timing-sensitive: run serially, see Makefile

FPS = 30.0
SCENARIO = "case1"


@dataclass(frozen=True)
class Script:
    """What the server does on each connection: send ``frames`` frames, then stall for
    ``stall_s`` (keeping the connection open) or hang up."""

    frames: tuple[int, ...]
    stall_s: float = 0.0


@pytest.fixture(scope="module")
def jpegs() -> list[bytes]:
    scenario = load_scenario(SCENARIO)
    camera = OverheadCamera(scenario, seed=3)
    return [cv2.imencode(".jpg", camera.render(scenario.start, i / FPS))[1].tobytes() for i in range(8)]


@contextmanager
def mjpeg_server(jpegs: list[bytes], script: Script, sent: list[float] | None = None) -> Iterator[str]:
    """Serve ``script`` on 127.0.0.1 (a free port); ``sent`` collects each frame's send time (monotonic s)."""
    connections = iter(script.frames)
    sent = [] if sent is None else sent

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *_args: object) -> None:
            return None

        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            count = next(connections, 0)
            if count == 0:
                self.send_error(503)
                return
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.end_headers()
            try:
                for i in range(count):
                    jpeg = jpegs[i % len(jpegs)]
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                                     % len(jpeg) + jpeg + b"\r\n")
                    self.wfile.flush()
                    sent.append(time.monotonic())
                    time.sleep(1.0 / FPS)
                time.sleep(script.stall_s)
            except (BrokenPipeError, ConnectionResetError):
                pass

    class Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
        daemon_threads = True

    server = Server(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/stream.mjpg"
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture(scope="module")
def calib(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("calib") / "calibration.json"
    path.write_text(OverheadCamera(load_scenario(SCENARIO), seed=3).true_calibration().to_json())
    return path


def _record(url: str, out: Path, calib: Path, safety: SafetyParams, wheels: str | None = None) -> tuple[str, int]:
    summary = record_live(f"camera:{url}", out, config=PipelineConfig(), duration_s=None, calib_path=str(calib),
                          trial=1, seed=0, scenario_for_task=SCENARIO, progress=None, wheels=wheels, safety=safety)
    return summary.stopped_by, summary.frames


def _complete(out: Path) -> dict[str, str]:
    with LogReader(out) as reader:
        assert not reader.status.problems
        meta = reader.metadata()
        return {**meta["sanav.recorder"], "images": str(reader.counts()[t.CAMERA_IMAGE])}


def test_a_stall_ends_the_run_with_the_wheels_stopped(jpegs: list[bytes], calib: Path, tmp_path: Path) -> None:
    safety = SafetyParams(camera_stall_s=0.5, bus_watchdog_ms=2000, reply_margin_ms=1500.0)
    sent: list[float] = []
    with EmulatorProcess(2) as bus, mjpeg_server(jpegs, Script((45,), stall_s=3.0), sent) as url:
        started = time.monotonic()
        stopped_by, frames = _record(url, tmp_path / "stall.mcap", calib, safety,
                                     wheels=f"dynamixel:{bus.port}?protocol=2")
        elapsed = time.monotonic() - started
        snap = bus.snapshot()
    assert stopped_by == "camera_lost"
    assert 40 <= frames <= 45
    assert elapsed < 45 / FPS + 3.0  # ended at the stall timeout, not when the server gave up
    assert all(s["goal"] == 0 and s["present"] == 0 and not s["torque"] for s in snap.values())
    meta = _complete(tmp_path / "stall.mcap")
    assert meta["stopped_by"] == "camera_lost" and int(meta["images"]) == frames
    served_fps = (len(sent) - 1) / (sent[-1] - sent[0])
    assert float(meta["camera_fps_measured"]) == pytest.approx(served_fps, rel=0.25)  # the rate it was served at
    assert float(meta["command_latency_ms.p50"]) > 0.0


def test_a_disconnect_ends_the_run_and_reconnects_continue_it(jpegs: list[bytes], calib: Path,
                                                              tmp_path: Path) -> None:
    with mjpeg_server(jpegs, Script((30,))) as url:
        stopped_by, frames = _record(url, tmp_path / "drop.mcap", calib, SafetyParams(camera_stall_s=1.0))
    assert stopped_by == "camera_lost"
    assert 26 <= frames <= 30  # every frame sent (FFmpeg may drop the last one or two at the hang-up)
    assert _complete(tmp_path / "drop.mcap")["stopped_by"] == "camera_lost"
    with mjpeg_server(jpegs, Script((30, 20))) as url:
        stopped_by, frames = _record(url, tmp_path / "again.mcap", calib,
                                     SafetyParams(camera_stall_s=1.0, camera_reconnects=2))
    assert stopped_by == "camera_lost"
    assert 45 <= frames <= 50  # both connections' frames, then the third connection is refused


def test_opencv_warnings_do_not_reach_the_terminal(jpegs: list[bytes], calib: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli.mcap"
    with mjpeg_server(jpegs, Script((20,), stall_s=4.0)) as url:
        proc = subprocess.run([sys.executable, "-m", "sanav_replay.cli", "record", "--source", f"camera:{url}",
                               "--calib", str(calib), "--scenario", SCENARIO, "--out", str(out), "--quiet",
                               "--safety", "camera_stall_s=0.5"],
                              capture_output=True, text=True, timeout=60)
    assert proc.returncode == run_end.exit_code("camera_lost") == 4, proc.stderr  # a camera lost mid-run: exit 4
    # one line saying why, and no "[ WARN:0@...] ... Stream timeout triggered"
    assert proc.stderr.splitlines() == [f"sanav record: stopped by camera_lost: {run_end.meaning('camera_lost')}"]
    assert "stopped by camera_lost" in proc.stdout

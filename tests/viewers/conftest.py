"""Viewers for the live-view tests: a headless Rerun server that saves what it receives,
a TCP server that accepts and never reads, a Foxglove WebSocket client, free ports."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import warnings
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import rerun_cli

from benchmarks.common import free_port, wait_for_port

ROOT = Path(__file__).resolve().parents[2]
RERUN = Path(rerun_cli.__file__).parent / "rerun"
"""The viewer binary itself (the `rerun` script would leave it running when killed)."""


def sanav(*args: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sanav_replay.cli", *args], capture_output=True, text=True,
                          timeout=timeout_s, cwd=ROOT)


def rrd_rows(path: Path) -> Counter[str]:
    """Rows per entity path of an .rrd file (every recording in it)."""
    import rerun.chunk as rc

    rows: Counter[str] = Counter()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")  # a server's streamed file
        for chunk in rc.RrdReader(path).stream():
            rows[str(chunk.entity_path)] += chunk.num_rows
    return rows


@dataclass
class RerunServer:
    """``rerun --port N --save FILE``: a headless gRPC server writing what arrives to a file."""

    url: str
    path: Path
    proc: subprocess.Popen[bytes]

    def stop(self) -> Path:
        """Stop the server (it finishes the file) and return the file."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.path


@pytest.fixture
def rerun_server(tmp_path: Path) -> Iterator[RerunServer]:
    port = free_port()
    path = tmp_path / "arrived.rrd"
    proc = subprocess.Popen([str(RERUN), "--port", str(port), "--save", str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for_port(port)
        yield RerunServer(f"rerun+http://127.0.0.1:{port}/proxy", path, proc)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)
            proc.kill()
            proc.wait()


class DeafServer:
    """Accepts TCP connections and never reads a byte: a viewer that stopped reading."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = int(self.sock.getsockname()[1])
        self.accepted: list[socket.socket] = []
        self._thread = threading.Thread(target=self._accept, daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.accepted.append(conn)

    def close(self) -> None:
        self.sock.close()
        for c in self.accepted:
            c.close()


@pytest.fixture
def deaf_server() -> Iterator[DeafServer]:
    server = DeafServer()
    try:
        yield server
    finally:
        server.close()


@dataclass
class FoxgloveCapture:
    """What a Foxglove WebSocket client saw: subprotocol, advertised channels, messages."""

    subprotocol: str = ""
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    """topic -> the advertised channel (id, encoding, schemaName, schemaEncoding, schema)."""
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    """topic -> (log time ns, CDR payload) in arrival order."""


def foxglove_capture(port: int, want: dict[str, int], *, timeout_s: float) -> FoxgloveCapture:
    """Connect (retrying until the server is up), subscribe to the topics of ``want``, collect
    until each has its number of messages, the server goes away or ``timeout_s`` passes."""
    import websockets

    cap = FoxgloveCapture()

    async def run() -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                              subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                                              max_size=None)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)
        sub_topic: dict[int, str] = {}
        async with ws:
            cap.subprotocol = ws.subprotocol or ""
            while time.monotonic() < deadline:
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
                except (TimeoutError, websockets.ConnectionClosed):
                    return
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            cap.channels[ch["topic"]] = ch
                            if ch["topic"] in want:
                                sid = len(sub_topic) + 1
                                sub_topic[sid] = ch["topic"]
                                subs.append({"id": sid, "channelId": ch["id"]})
                        if subs:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                if frame[0] != 0x01:  # message data: opcode, u32 subscription, u64 log time, payload
                    continue
                sid, log_time = struct.unpack_from("<IQ", frame, 1)
                cap.messages.setdefault(sub_topic[sid], []).append((log_time, bytes(frame[13:])))
                if all(len(cap.messages.get(t, [])) >= n for t, n in want.items()):
                    return

    asyncio.run(run())
    return cap

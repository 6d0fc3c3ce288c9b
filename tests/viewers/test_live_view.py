"""The viewer plumbing: a bounded queue that never blocks the run, option parsing, zero cost
without a viewer."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.common import free_port
from sanav_replay.errors import UsageError
from sanav_replay.live_view import BoundedFeed, foxglove_address, open_viewers, rerun_url
from tests.viewers.conftest import ROOT


def test_a_handler_that_blocks_forever_never_blocks_the_producer() -> None:
    release = threading.Event()
    handled: list[int] = []

    def stuck(item: int) -> None:
        release.wait()
        handled.append(item)

    feed = BoundedFeed("test-feed", stuck, maxsize=8)
    t0 = time.perf_counter()
    accepted = sum(feed.offer(i) for i in range(1000))
    offer_s = time.perf_counter() - t0
    assert accepted in (8, 9)  # eight queued (and one taken by the stuck handler, if it got there)
    assert feed.offered == 1000 and feed.dropped == 1000 - accepted
    t0 = time.perf_counter()
    assert not feed.close(timeout_s=5.0, stall_s=0.3)  # the handler is still stuck: close gives up in time
    assert time.perf_counter() - t0 < 5.0
    assert feed.dropped == feed.frames_dropped == 1000 and offer_s < 5.0  # queued and stuck ones included
    release.set()


@settings(max_examples=25, deadline=None)
@given(n=st.integers(0, 200), maxsize=st.integers(1, 32), fail_at=st.integers(0, 250))
def test_every_item_is_handled_or_counted_as_dropped(n: int, maxsize: int, fail_at: int) -> None:
    handled: list[int] = []
    called: list[int] = []

    def handler(item: int) -> None:
        called.append(item)
        if item == fail_at:
            raise ConnectionResetError("viewer went away")
        handled.append(item)

    feed = BoundedFeed("test-feed", handler, maxsize=maxsize)
    for i in range(n):
        feed.offer(i)
    assert feed.close(timeout_s=10.0)
    assert len(handled) + feed.dropped == n == feed.offered
    assert handled == sorted(handled) and all(i < fail_at for i in handled)
    assert (feed.error != "") == (fail_at in called)  # a failed viewer: all later items dropped


def test_view_and_foxglove_values() -> None:
    assert rerun_url("9876") == "rerun+http://127.0.0.1:9876/proxy"
    assert rerun_url("rerun+http://10.0.0.2:9000/proxy") == "rerun+http://10.0.0.2:9000/proxy"
    assert foxglove_address("8765") == ("127.0.0.1", 8765)
    assert foxglove_address("0.0.0.0:9001") == ("0.0.0.0", 9001)
    with pytest.raises(UsageError, match="is not a Rerun gRPC URL"):
        rerun_url("rerun+http://host:1/other")
    with pytest.raises(UsageError, match="is not a port"):
        foxglove_address("host:99999")


def test_view_without_a_viewer_or_display_is_a_one_line_usage_error(monkeypatch: pytest.MonkeyPatch) -> None:
    port = free_port()  # nothing listens there
    with pytest.raises(UsageError, match=f"no Rerun viewer at rerun\\+http://127.0.0.1:{port}/proxy.*rerun --serve-grpc"):
        open_viewers(str(port), None)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(UsageError, match="no display.*--view rerun\\+http://HOST:PORT/proxy"):
        open_viewers("", None)


def test_no_viewer_costs_nothing(tmp_path: Path) -> None:
    code = (
        "import sys, threading\n"
        "from sanav_replay.cli import main\n"
        f"assert main(['simulate', '--scenario', 'case1', '--trials', '1', '--duration', '0.5', '--out', {str(tmp_path)!r},"
        " '--quiet']) == 0\n"
        "loaded = [m for m in ('sanav_replay.live_view', 'rerun', 'foxglove') if m in sys.modules]\n"
        "threads = [t.name for t in threading.enumerate() if t.name.startswith('sanav-view')]\n"
        "print(loaded, threads)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[] []"

"""Find logs and run one function over many of them, with a progress bar.

The per-log work is a plain, picklable function ``fn(item, **kwargs)``; one code path computes a
log's results and the executor is the only thing that changes:

- one process (``jobs=1``), or a local process pool (``jobs=N``, the default way to go wide);
- an existing ``dask.distributed`` cluster (``scheduler="tcp://host:8786"``, the ``[dask]``
  extra): each log is one task, submitted with ``retries``; a worker lost mid-task has its
  task rerun elsewhere by the scheduler (``distributed.scheduler.allowed-failures`` times).

A log that fails with a :class:`SanavError` yields that error in its slot instead of stopping
the batch. Logs are local paths or fsspec URLs (``s3://bucket/run.mcap``, ``file://...``);
on a cluster every worker must be able to open them (use URLs or a shared filesystem). Before
tasks go to a cluster every local path in them (``Path`` objects: logs, ``.rrd`` outputs) is
made absolute on the client, since a worker runs in its own directory; a scheduler that does
not answer is one line within :data:`CONNECT_TIMEOUT_S`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, TypeVar

from tqdm import tqdm

from sanav_replay.errors import BadInputError, SanavError, UsageError
from sanav_replay.log.remote import is_url, storage_error, url_filesystem

R = TypeVar("R")
LogRef = Path | str
"""A log: a local path, or an fsspec URL kept as a string."""

TASK_RETRIES = 2
"""Reruns of a cluster task whose function raised (a lost worker is rerun by the scheduler)."""

CONNECT_TIMEOUT_S = 1.5
"""How long the client waits for the scheduler's port to accept a connection (then for its
handshake) before it says the scheduler cannot be reached."""


def absolute_paths(obj: Any) -> Any:
    """``obj`` with every :class:`~pathlib.Path` in it (nested in tuples, lists, dicts) made
    absolute against this process's directory; URLs (strings) and other values unchanged."""
    if isinstance(obj, Path):
        return obj if obj.is_absolute() else Path.cwd() / obj
    if isinstance(obj, tuple):
        return tuple(absolute_paths(v) for v in obj)
    if isinstance(obj, list):
        return [absolute_paths(v) for v in obj]
    if isinstance(obj, dict):
        return {k: absolute_paths(v) for k, v in obj.items()}
    return obj


def log_name(log: LogRef) -> str:
    """The file name of a log path or URL (``run.mcap``)."""
    return PurePosixPath(str(log).split("://", 1)[-1]).name if is_url(log) else Path(log).name


def log_stem(log: LogRef) -> str:
    """The file name without its suffix (``run``)."""
    return PurePosixPath(log_name(log)).stem


def _glob_chars(s: str) -> bool:
    return any(c in s for c in "*?[")


def _find_url(url: str) -> list[str]:
    """URLs of the logs an input URL names: one object, a glob, or a "directory" prefix."""
    proto = url.split("://", 1)[0]
    if url.endswith(".mcap") and not _glob_chars(url):
        return [url]  # one log: opened (and any failure reported) by the worker, not here
    fs, fpath = url_filesystem(url)
    try:
        if _glob_chars(fpath):
            found = fs.glob(fpath)
        elif fs.isdir(fpath):
            found = [p for p in fs.find(fpath) if p.endswith(".mcap")]
        else:
            fs.info(fpath)  # an object without the .mcap suffix: raises if missing
            found = [fpath]
    except Exception as err:  # noqa: BLE001 - listing failures are one line
        raise storage_error(url, err) from None

    def unstrip(p: str) -> str:
        return fs.unstrip_protocol(p) if proto != "file" else "file://" + p  # type: ignore[no-any-return]

    return sorted(unstrip(p) for p in found)


def find_logs(inputs: Sequence[str]) -> list[LogRef]:
    """Expand files, directories (recursively, ``*.mcap``) and URLs (an object, a glob such as
    ``s3://bucket/runs/*.mcap``, or a prefix) into a list of logs, sorted per input."""
    logs: list[LogRef] = []
    for item in inputs:
        if is_url(item):
            logs.extend(_find_url(item))
            continue
        p = Path(item)
        if p.is_dir():
            logs.extend(sorted(q for q in p.rglob("*.mcap") if q.is_file()))
        elif p.exists():
            logs.append(p)
        else:
            raise BadInputError(f"{p} does not exist", hint="give .mcap files or directories that hold them")
    if not logs:
        raise UsageError(f"no .mcap logs found in {', '.join(inputs)}")
    return logs


_FRAME_SINK: Callable[[int, int, int], None] | None = None
"""Where ``(item index, frames done, frames total)`` reports go in this process (None: nowhere)."""


def _queue_sink(queue: Any) -> None:
    """Pool worker initializer: frame reports go to the parent through ``queue``."""
    global _FRAME_SINK
    _FRAME_SINK = lambda i, done, total: queue.put((i, done, total))  # noqa: E731


@dataclass(frozen=True)
class _FrameReporting:
    """Picklable wrapper: runs ``fn(item, on_frame=...)`` on an ``(index, item)`` pair, reporting
    frames to this process's sink (every ``every``-th frame and the last)."""

    fn: Callable[..., Any]
    every: int = 10

    def __call__(self, indexed: tuple[int, Any], **kwargs: Any) -> Any:
        index, item = indexed
        sink = _FRAME_SINK
        if sink is not None:
            def on_frame(done: int, total: int) -> None:
                if done % self.every == 0 or done == total:
                    sink(index, done, total)

            kwargs["on_frame"] = on_frame
        return self.fn(item, **kwargs)


class _FrameBar:
    """One bar over the frames of a whole batch; logs not started yet count as the mean known length."""

    def __init__(self, bar: Any, n: int) -> None:
        import threading

        self.bar, self.n = bar, n
        self.done: dict[int, int] = {}
        self.total: dict[int, int] = {}
        self._lock = threading.Lock()  # reports come from the queue listener thread too

    def report(self, index: int, done: int, total: int) -> None:
        with self._lock:
            self.done[index], self.total[index] = done, total
            known = sum(self.total.values())
            self.bar.total = known + round(known / len(self.total) * (self.n - len(self.total)))
            self.bar.update(sum(self.done.values()) - self.bar.n)

    def finished(self, index: int, outcome: Any) -> None:
        frames = getattr(outcome, "frames", None)  # a log replayed where no frames were reported
        if index not in self.total and isinstance(frames, int):
            self.report(index, frames, frames)

    @property
    def frames(self) -> int:
        return sum(self.done.values())


def _guard(fn: Callable[..., R], item: Any, kwargs: dict[str, Any]) -> R | SanavError:
    try:
        return fn(item, **kwargs)
    except SanavError as err:
        return err


Outcome = Any  # R | SanavError, one per item


class _Serial:
    label = "1 process"

    def run(self, fn: Callable[..., Any], items: Sequence[Any], kwargs: dict[str, Any]
            ) -> Iterator[tuple[int, Outcome]]:
        for i, item in enumerate(items):
            yield i, _guard(fn, item, kwargs)


@dataclass(frozen=True)
class _LocalPool:
    jobs: int

    @property
    def label(self) -> str:
        return f"{self.jobs} local processes"

    def run(self, fn: Callable[..., Any], items: Sequence[Any], kwargs: dict[str, Any],
            frame_queue: Any = None) -> Iterator[tuple[int, Outcome]]:
        pool_ = (ProcessPoolExecutor(max_workers=self.jobs) if frame_queue is None
                 else ProcessPoolExecutor(max_workers=self.jobs, initializer=_queue_sink, initargs=(frame_queue,)))
        with pool_ as pool:
            futures = {pool.submit(_guard, fn, item, kwargs): i for i, item in enumerate(items)}
            for fut in as_completed(futures):
                yield futures[fut], fut.result()


@dataclass(frozen=True)
class _Dask:
    address: str
    retries: int

    @property
    def label(self) -> str:
        return f"dask {self.address}"

    def run(self, fn: Callable[..., Any], items: Sequence[Any], kwargs: dict[str, Any]
            ) -> Iterator[tuple[int, Outcome]]:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise UsageError("--scheduler needs dask.distributed",
                             hint="pip install 'sanav-replay[dask]'") from None
        _check_scheduler_reachable(self.address)
        try:
            client = Client(self.address, timeout=f"{CONNECT_TIMEOUT_S * 2:g}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            raise _unreachable(self.address, " ".join(str(err).split())[:160]) from None
        items, kwargs = absolute_paths(list(items)), absolute_paths(kwargs)  # a worker runs elsewhere
        try:
            futures = [client.submit(_guard, fn, item, kwargs, pure=False, retries=self.retries,
                                     key=f"sanav-{i}-{_token()}") for i, item in enumerate(items)]
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in dask_completed(futures, loop=client.loop):
                i = index[fut.key]
                try:
                    yield i, fut.result()
                except Exception as err:
                    if type(err).__name__ not in ("KilledWorker", "CancelledError", "FutureCancelledError"):
                        raise
                    yield i, SanavError(f"its task failed on the cluster ({type(err).__name__}: "
                                        f"{' '.join(str(err).split())[:160]})",
                                        hint="it killed or lost its worker repeatedly; replay it alone")
                finally:
                    fut.release()
        finally:
            client.close()


def _unreachable(address: str, why: str) -> UsageError:
    return UsageError(f"cannot connect to the dask scheduler at {address} ({why})",
                      hint="start it with `dask scheduler` / `dask worker ADDRESS`, or drop --scheduler")


def _check_scheduler_reachable(address: str) -> None:
    """Fail within :data:`CONNECT_TIMEOUT_S` when nothing accepts connections at a ``tcp://`` /
    ``tls://`` / ``HOST:PORT`` address (distributed's own connect retries for its whole timeout)."""
    import socket
    from urllib.parse import urlsplit

    scheme, sep, _ = address.partition("://")
    if sep and scheme not in ("tcp", "tls"):
        return  # inproc://, ucx://, ws://: distributed checks those itself
    parts = urlsplit(address if sep else f"tcp://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise UsageError(f"--scheduler {address} is not HOST:PORT", hint="give e.g. tcp://127.0.0.1:8786")
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except TimeoutError:
        raise _unreachable(address, f"no answer within {CONNECT_TIMEOUT_S:g} s") from None
    except OSError as err:
        raise _unreachable(address, err.strerror or type(err).__name__) from None


def _token() -> str:
    import uuid

    return uuid.uuid4().hex[:12]


def make_executor(jobs: int = 1, scheduler: str | None = None, retries: int = TASK_RETRIES) -> Any:
    """The executor for ``--jobs`` / ``--scheduler`` (a scheduler address wins over jobs)."""
    if scheduler:
        return _Dask(scheduler, retries)
    return _LocalPool(jobs) if jobs > 1 else _Serial()


def run_batch(
    fn: Callable[..., R],
    items: Sequence[Any],
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    desc: str = "logs",
    frames: bool = False,
    **kwargs: Any,
) -> list[R | SanavError]:
    """``fn(item, **kwargs)`` for every item (a log, or a tuple with one), results in input
    order; a failing log yields its :class:`SanavError` instead of stopping the batch.

    ``scheduler`` (a dask.distributed address) runs each item as a task on that cluster,
    otherwise ``jobs`` local processes do. With ``progress`` the bar shows logs done, failed,
    remaining and throughput, and a one-line summary goes to stderr at the end of a batch.

    ``frames``: ``fn`` takes ``on_frame(done, total)`` (as :func:`~sanav_replay.replay.replay_log`
    does); the bar then counts frames across the whole batch, also for a single log (local
    processes report through a queue; on a cluster a log's frames count when it finishes).
    """
    global _FRAME_SINK
    executor = make_executor(jobs, scheduler)
    n = len(items)
    on_tty = progress and sys.stderr.isatty()
    bar = tqdm(total=None if frames else n, desc=desc, unit="frame" if frames else "log",
               disable=not on_tty or (n < 2 and not frames), file=sys.stderr, leave=False)
    frame_bar = _FrameBar(bar, n)
    results: list[R | SanavError | None] = [None] * n
    failed = done = 0
    t0 = time.perf_counter()
    run_fn, run_items, queue, listener = fn, items, None, None
    if frames:
        run_fn, run_items = _FrameReporting(fn), list(enumerate(items))
        if isinstance(executor, _LocalPool) and on_tty:
            queue, listener = _frame_listener(frame_bar)
        elif isinstance(executor, _Serial) and on_tty:
            _FRAME_SINK = frame_bar.report
    try:
        outcomes = (executor.run(run_fn, run_items, kwargs, queue) if queue is not None
                    else executor.run(run_fn, run_items, kwargs))
        for i, outcome in outcomes:
            results[i] = outcome
            done += 1
            failed += isinstance(outcome, SanavError)
            if frames:
                frame_bar.finished(i, outcome)
                bar.set_postfix(logs=f"{done}/{n}", failed=failed)
            else:
                bar.set_postfix(failed=failed, left=n - done,
                                logs_per_min=f"{60.0 * done / max(time.perf_counter() - t0, 1e-9):.1f}")
                bar.update()
    finally:
        _FRAME_SINK = None
        if queue is not None and listener is not None:
            queue.put(None)
            listener.join(timeout=5)
        bar.close()
    if progress and n >= 2:
        elapsed_s = time.perf_counter() - t0
        counted = f", {frame_bar.frames} frames ({frame_bar.frames / max(elapsed_s, 1e-9):.0f}/s)" if frame_bar.frames else ""
        print(f"{desc}: {n} logs, {n - failed} ok, {failed} failed{counted} in {elapsed_s:.1f} s "
              f"({3600.0 * n / max(elapsed_s, 1e-9):.0f} logs/h) on {executor.label}", file=sys.stderr)
    return results  # type: ignore[return-value]


def _frame_listener(frame_bar: _FrameBar) -> tuple[Any, Any]:
    """A queue the pool workers report frames to, and the thread that moves them onto the bar."""
    import multiprocessing
    import threading

    queue = multiprocessing.get_context().Queue()

    def drain() -> None:
        while (msg := queue.get()) is not None:
            frame_bar.report(*msg)

    thread = threading.Thread(target=drain, name="sanav-frame-progress", daemon=True)
    thread.start()
    return queue, thread

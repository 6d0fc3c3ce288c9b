"""Find logs and run one function over many of them, with a progress bar.

The per-log work is a plain, picklable function ``fn(item, **kwargs)``; one code path computes a
log's results and the executor is the only thing that changes:

- one process (``jobs=1``), or a local process pool (``jobs=N``, the default way to go wide);
- an existing ``dask.distributed`` cluster (``scheduler="tcp://host:8786"``, the ``[dask]``
  extra): each log is one task, submitted with ``retries``; a worker lost mid-task has its
  task rerun elsewhere by the scheduler (``distributed.scheduler.allowed-failures`` times).

A log that fails with a :class:`SanavError` yields that error in its slot instead of stopping
the batch. Logs are local paths or fsspec URLs (``s3://bucket/run.mcap``, ``file://...``);
on a cluster every worker must be able to open them (use URLs or a shared filesystem).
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

from sanav_replay.errors import SanavError, UsageError
from sanav_replay.log.remote import is_url, storage_error, url_filesystem

R = TypeVar("R")
LogRef = Path | str
"""A log: a local path, or an fsspec URL kept as a string."""

TASK_RETRIES = 2
"""Reruns of a cluster task whose function raised (a lost worker is rerun by the scheduler)."""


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
            raise UsageError(f"{p} does not exist", hint="give .mcap files or directories that hold them")
    if not logs:
        raise UsageError(f"no .mcap logs found in {', '.join(inputs)}")
    return logs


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

    def run(self, fn: Callable[..., Any], items: Sequence[Any], kwargs: dict[str, Any]
            ) -> Iterator[tuple[int, Outcome]]:
        with ProcessPoolExecutor(max_workers=self.jobs) as pool:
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
        try:
            client = Client(self.address, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            raise UsageError(f"cannot connect to the dask scheduler at {self.address} ({err})",
                             hint="start it with `dask scheduler` / `dask worker ADDRESS`, or drop --scheduler"
                             ) from None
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
    **kwargs: Any,
) -> list[R | SanavError]:
    """``fn(item, **kwargs)`` for every item (a log, or a tuple with one), results in input
    order; a failing log yields its :class:`SanavError` instead of stopping the batch.

    ``scheduler`` (a dask.distributed address) runs each item as a task on that cluster,
    otherwise ``jobs`` local processes do. With ``progress`` the bar shows logs done, failed,
    remaining and throughput, and a one-line summary goes to stderr at the end of a batch.
    """
    executor = make_executor(jobs, scheduler)
    n = len(items)
    bar = tqdm(total=n, desc=desc, unit="log",
               disable=not progress or n < 2 or not sys.stderr.isatty(),
               file=sys.stderr, leave=False)
    results: list[R | SanavError | None] = [None] * n
    failed = done = 0
    t0 = time.perf_counter()
    try:
        for i, outcome in executor.run(fn, items, kwargs):
            results[i] = outcome
            done += 1
            failed += isinstance(outcome, SanavError)
            bar.set_postfix(failed=failed, left=n - done,
                            logs_per_min=f"{60.0 * done / max(time.perf_counter() - t0, 1e-9):.1f}")
            bar.update()
    finally:
        bar.close()
    if progress and n >= 2:
        elapsed_s = time.perf_counter() - t0
        print(f"{desc}: {n} logs, {n - failed} ok, {failed} failed in {elapsed_s:.1f} s "
              f"({3600.0 * n / max(elapsed_s, 1e-9):.0f} logs/h) on {executor.label}", file=sys.stderr)
    return results  # type: ignore[return-value]

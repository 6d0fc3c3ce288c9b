"""Find logs and run one function over many of them, in processes, with a progress bar.

The per-log work is a plain function (picklable); the executor is the only thing that
changes between one process, a local pool (``jobs``) and, later, a cluster.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, TypeVar

from tqdm import tqdm

from sanav_replay.errors import SanavError, UsageError

R = TypeVar("R")


def find_logs(inputs: Sequence[str]) -> list[Path]:
    """Expand files and directories (recursively, ``*.mcap``) into a sorted list of logs."""
    logs: list[Path] = []
    for item in inputs:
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


def run_batch(
    fn: Callable[..., R],
    items: Sequence[Any],
    *,
    jobs: int = 1,
    progress: bool = True,
    desc: str = "logs",
    **kwargs: Any,
) -> list[R | SanavError]:
    """``fn(item, **kwargs)`` for every item (a log path, or a tuple with one), results in
    input order; a failing log yields its :class:`SanavError` instead of stopping the batch."""
    bar = tqdm(total=len(items), desc=desc, unit="log",
               disable=not progress or len(items) < 2 or not sys.stderr.isatty(),
               file=sys.stderr, leave=False)
    results: list[R | SanavError | None] = [None] * len(items)
    failed = 0
    try:
        if jobs <= 1:
            for i, p in enumerate(items):
                results[i] = _guard(fn, p, kwargs)
                failed += isinstance(results[i], SanavError)
                bar.set_postfix(failed=failed)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(_guard, fn, p, kwargs): i for i, p in enumerate(items)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    failed += isinstance(results[futures[fut]], SanavError)
                    bar.set_postfix(failed=failed)
                    bar.update()
    finally:
        bar.close()
    return results  # type: ignore[return-value]

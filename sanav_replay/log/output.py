"""Claiming an output file: an existing file is never replaced by accident, two runs never
write one file at once.

Every command that writes a file calls :func:`claim_output` before writing and holds the
claim for the whole run::

    with claim_output(args.out, force=args.force):
        ...  # write args.out (LogWriter(args.out), open(args.out, "wb"), ...)

The claim creates the file exclusively (``O_CREAT | O_EXCL``: of two runs started together
exactly one wins) and holds an exclusive advisory lock on it (``fcntl.flock``) until it is
released; the kernel drops the lock when the process dies, so a killed run leaves nothing
locked. An existing file is refused unless ``force``; a file another run is still writing
(locked) is refused even with ``force``. A claim that ends with an exception before anything
was written removes the empty file it created.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import os
from pathlib import Path
from types import TracebackType

from sanav_replay.errors import OutputBusyError, OutputExistsError, UsageError


class OutputClaim:
    """An output path created (or, with ``force``, taken over) and locked by this process."""

    def __init__(self, path: Path, fd: int, *, created: bool) -> None:
        self.path = path
        self.fd = fd
        """The locked file descriptor (open for writing); closed by :meth:`release`."""
        self.created = created
        """True if the claim created the file (False: an existing file taken with ``force``)."""

    def release(self, *, remove_if_empty: bool = False) -> None:
        """Unlock and close (idempotent); ``remove_if_empty``: delete a file this claim created
        and nothing has written to."""
        if self.fd < 0:
            return
        try:
            if remove_if_empty and self.created and os.fstat(self.fd).st_size == 0:
                with contextlib.suppress(OSError):
                    os.unlink(self.path)
        finally:
            os.close(self.fd)  # closing the last descriptor releases the flock
            self.fd = -1

    def __enter__(self) -> OutputClaim:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release(remove_if_empty=exc is not None)


def _busy(path: Path) -> OutputBusyError:
    return OutputBusyError(f"{path} is being written by another running sanav process",
                           hint="wait for it to finish or choose another output path")


def _locked_elsewhere(path: Path) -> bool:
    """True if another open file description holds a flock on ``path`` (reads nothing)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # also drops the probe's own lock
    return False


def refuse_existing(path: str | os.PathLike[str], *, force: bool, flag: str = "--force") -> Path:
    """Check an output written by another library (that opens the file itself): an existing
    file is refused unless ``force``, a locked one always. Returns the path."""
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"output {out} is a directory", hint="give a file name")
    if out.exists():
        if _locked_elsewhere(out):
            raise _busy(out)
        if not force:
            raise OutputExistsError(f"{out} already exists and was kept as it is",
                                    hint=f"pass {flag} to replace it, or choose another output path")
    return out


def claim_output(path: str | os.PathLike[str], *, force: bool = False, truncate: bool = True,
                 flag: str = "--force") -> OutputClaim:
    """Create ``path`` exclusively and lock it for this run (see the module docstring).

    Args:
        force: take over an existing file (not one another run has locked).
        truncate: with ``force``, empty the existing file once locked; ``False`` leaves its
            bytes for a caller that replaces it atomically (write a sibling, ``os.replace``).
        flag: the command-line flag named in the error.
    Raises:
        OutputExistsError: the file exists and ``force`` is False (the file is not touched).
        OutputBusyError: another process holds the file's lock (a run still writing it).
        UsageError: the path is a directory or cannot be created.
    """
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"output {out} is a directory", hint="give a file name")
    created = True
    try:
        fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
    except FileExistsError:
        if _locked_elsewhere(out):
            raise _busy(out) from None
        if not force:
            raise OutputExistsError(f"{out} already exists and was kept as it is",
                                    hint=f"pass {flag} to replace it, or choose another output path") from None
        created = False
        try:
            fd = os.open(out, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as err:
            raise UsageError(f"cannot open {out} for writing: {err.strerror}",
                             hint="check the path is writable") from None
    except OSError as err:
        raise UsageError(f"cannot create {out}: {err.strerror}",
                         hint="check the directory exists and is writable") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)  # another run won the race (it created or took the file first)
        raise _busy(out) from None
    if not created and truncate:
        os.ftruncate(fd, 0)
    return OutputClaim(out, fd, created=created)


def timestamped_path(directory: str | os.PathLike[str] = ".", *, prefix: str = "sanav",
                     suffix: str = ".mcap", now: dt.datetime | None = None) -> Path:
    """A fresh output name from the local time, as ``ros2 bag record`` names its bags:
    ``sanav_2026_12_15-15_40_51.mcap``; ``-2``, ``-3`` ... are appended if that name exists.
    (The name is only a proposal: :func:`claim_output` still creates it exclusively.)"""
    stamp = (now or dt.datetime.now()).strftime("%Y_%m_%d-%H_%M_%S")
    base = Path(directory) / f"{prefix}_{stamp}"
    candidate = base.with_name(base.name + suffix)
    n = 1
    while candidate.exists():
        n += 1
        candidate = base.with_name(f"{base.name}-{n}{suffix}")
    return candidate


def file_size_text(path: str | os.PathLike[str]) -> str:
    """The size of the file on disk for closing lines: ``'812.4 KB'``, ``'11.70 MB'``."""
    size = os.path.getsize(path)
    if size < 1_000_000:
        return f"{size / 1e3:.1f} KB"
    return f"{size / 1e6:.2f} MB"

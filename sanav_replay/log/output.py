"""Opening outputs: one rule for every command that writes a file.

An output is only ever a regular file of ours, written under a temporary name beside it and
renamed onto its name when complete::

    with claim_output(args.out, force=args.force) as claim:
        ...  # write claim.partial (LogWriter(claim.partial), open(claim.partial, "wb"), ...)
    # a normal exit renames claim.partial onto args.out; an exception removes it

The rules (docs/untrusted-input.md, "Outputs"):

- An existing output is refused unless ``force``; with ``force`` it is *replaced* by the
  rename: a symlink is replaced by our file, never written through (its target is untouched).
- Device nodes, FIFOs, sockets and directories under the output name are refused, even with
  ``force``: sanav writes regular files only.
- Two runs never write one output at once: the claim holds an exclusive ``flock`` on
  ``.<name>.lock`` beside the output for the whole run (even with ``force``, the second run is
  refused); the kernel drops it when the process dies, so a killed run leaves nothing locked.
- Nothing appears under the output name until the run has finished writing it: a run that
  fails, or is killed by any signal, leaves the name as it was (at most a
  ``.<name>.<pid>.partial`` beside it, after SIGKILL).

``in_place=True`` (``sanav record`` only) writes the output itself instead of a partial file,
so a recording killed mid-run keeps what it recorded under its name (for ``sanav recover``);
the other rules hold for it too.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import os
import stat
from pathlib import Path
from types import TracebackType

from sanav_replay.errors import OutputBusyError, OutputExistsError, UsageError

_KINDS = ((stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"), (stat.S_ISFIFO, "FIFO"),
          (stat.S_ISSOCK, "socket"))


class OutputClaim:
    """An output path claimed by this process: locked, checked, and written at :attr:`partial`."""

    def __init__(self, path: Path, partial: Path, lock_path: Path, lock_fd: int, *, existed: bool,
                 in_place: bool) -> None:
        self.path = path
        self.partial = partial
        """Where to write: ``.<name>.<pid>.partial`` beside the output (the output itself
        ``in_place``); created empty by the claim."""
        self.lock_path = lock_path
        self.fd = lock_fd
        """The locked descriptor of the lock file; closed by :meth:`release`."""
        self.existed = existed
        """True if something (a file or a symlink) was under the output name and ``force`` took it."""
        self.in_place = in_place
        self.committed = False

    @property
    def created(self) -> bool:
        return not self.existed

    def commit(self) -> None:
        """Rename the written partial file onto the output name (no-op ``in_place``)."""
        if self.committed or self.in_place:
            self.committed = True
            return
        try:
            _check_target(self.path)  # a directory or device made meanwhile is not replaced
            os.replace(self.partial, self.path)
        except OSError as err:
            raise UsageError(f"cannot write {self.path}: {err.strerror}",
                             hint="check the directory is writable") from None
        self.committed = True

    def release(self, *, remove_if_empty: bool = False, ok: bool = False) -> None:
        """Unlock (idempotent). Without ``ok`` the partial file is removed (``in_place``: only
        if the claim created it and nothing was written, or with ``remove_if_empty``)."""
        if self.fd < 0:
            return
        try:
            if not self.committed:
                if not self.in_place:
                    with contextlib.suppress(OSError):
                        os.unlink(self.partial)
                elif not ok or remove_if_empty:
                    with contextlib.suppress(OSError):
                        if self.created and os.lstat(self.path).st_size == 0:
                            os.unlink(self.path)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(self.lock_path)  # while still locked: a waiter re-checks and retries
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> OutputClaim:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            if exc is None and (self.in_place or os.path.exists(self.partial)):
                self.commit()
        finally:
            self.release(ok=exc is None)


def _busy(path: Path) -> OutputBusyError:
    return OutputBusyError(f"{path} is being written by another running sanav process",
                           hint="wait for it to finish or choose another output path")


def lock_path_of(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def _check_target(out: Path) -> os.stat_result | None:
    """What is under the output name (``lstat``: a symlink is not followed), None if nothing;
    refuses a directory, device node, FIFO or socket."""
    try:
        st = os.lstat(out)
    except FileNotFoundError:
        return None
    except OSError as err:
        raise UsageError(f"cannot check output {out}: {err.strerror}", hint="choose another output path") from None
    if stat.S_ISDIR(st.st_mode):
        raise UsageError(f"output {out} is a directory", hint="give a file name")
    for test, kind in _KINDS:
        if test(st.st_mode):
            raise UsageError(f"output {out} is a {kind}, not a regular file",
                             hint="sanav writes regular files only; choose another output path")
    return st


def _locked_elsewhere(path: Path) -> bool:
    """True if another process holds the output's lock (reads nothing, creates nothing)."""
    try:
        fd = os.open(lock_path_of(path), os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)  # also drops the probe's own lock
    return False


def _exists_error(out: Path, flag: str) -> OutputExistsError:
    return OutputExistsError(f"{out} already exists and was kept as it is",
                             hint=f"pass {flag} to replace it, or choose another output path")


def refuse_existing(path: str | os.PathLike[str], *, force: bool, flag: str = "--force") -> Path:
    """Check an output before a run that claims it later (or a library that writes it): the
    rules of :func:`claim_output` without taking the lock. Returns the path."""
    out = Path(path)
    st = _check_target(out)
    if _locked_elsewhere(out):
        raise _busy(out)
    if st is not None and not force:
        raise _exists_error(out, flag)
    return out


def _lock(out: Path) -> tuple[Path, int]:
    """Take ``.<name>.lock`` (created if need be) with an exclusive flock; OutputBusyError if
    another process holds it."""
    lock = lock_path_of(out)
    for _ in range(100):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
        except OSError as err:
            raise UsageError(f"cannot create the lock {lock} of {out}: {err.strerror}",
                             hint="check the directory is writable; remove the lock path if it is not a file") from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise UsageError(f"the lock {lock} of {out} is not a regular file", hint="remove it")
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _busy(out) from None
        except BaseException:
            os.close(fd)
            raise
        try:  # the holder before us may have unlinked the file we locked: then lock the new one
            same = os.path.samestat(os.fstat(fd), os.lstat(lock))
        except FileNotFoundError:
            same = False
        if same:
            return lock, fd
        os.close(fd)
    raise _busy(out)


def claim_output(path: str | os.PathLike[str], *, force: bool = False, truncate: bool = True,
                 flag: str = "--force", in_place: bool = False) -> OutputClaim:
    """Claim ``path`` for this run (see the module docstring): lock it, check what is under
    its name, create the file to write (:attr:`OutputClaim.partial`).

    Args:
        force: replace an existing file or symlink (not one another run has locked).
        truncate: ignored (kept for callers of the former in-place claim).
        flag: the command-line flag named in the error.
        in_place: write the output itself (``sanav record``), not a partial file beside it.
    Raises:
        OutputExistsError: something is under the name and ``force`` is False (it is not touched).
        OutputBusyError: another process holds the output's lock (a run still writing it).
        UsageError: the name is a directory, device node, FIFO or socket, or cannot be created.
    """
    del truncate
    out = Path(path)
    st = _check_target(out)
    if _locked_elsewhere(out):
        raise _busy(out)
    if st is not None and not force:
        raise _exists_error(out, flag)
    lock, fd = _lock(out)
    try:
        st = _check_target(out)  # again, now that no other sanav run can change it
        if st is not None and not force:
            raise _exists_error(out, flag)
        partial = out if in_place else out.with_name(f".{out.name}.{os.getpid()}.partial")
        if in_place and st is not None:
            os.unlink(out)  # a file or a symlink: replaced, never written through
        elif not in_place:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(partial)  # left by a killed run that had our pid
        try:
            os.close(os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644))
        except OSError as err:
            raise UsageError(f"cannot create {partial}: {err.strerror}",
                             hint="check the directory exists and is writable") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)
        raise
    return OutputClaim(out, partial, lock, fd, existed=st is not None, in_place=in_place)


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

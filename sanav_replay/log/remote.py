"""Logs in object storage: ranged reads of an fsspec URL (``s3://``, ``file://``, ...) or of an
open binary file, laid into a sparse in-memory image of the file the MCAP reader parses.

The reader parses an mmap-like buffer. For a remote log that buffer is an anonymous mmap of the
object's size: the kernel gives pages only to what was written, so nothing is downloaded up
front. Before the reader looks at bytes ``[start, end)`` it calls :meth:`RangedSource.need`,
which fetches the missing ``BLOCK_SIZE_BYTES``-aligned blocks that cover them with one ranged
read per run of consecutive missing blocks. A complete log is opened by reading its header,
footer and summary (the first and last block or two) and the metadata records the summary
points at; a chunk is read when its messages are decoded. A log without a valid summary is
opened by walking its record headers.

fsspec and its backends (s3fs for ``s3://``) are optional extras, imported only for URLs.
Where an S3 endpoint other than AWS is used, fsspec takes it from the environment
(``FSSPEC_S3_ENDPOINT_URL`` or ``AWS_ENDPOINT_URL``), as every worker of a cluster must too.
"""

from __future__ import annotations

import mmap
import os
import re
from collections.abc import Callable
from typing import Any, BinaryIO

from sanav_replay.errors import BadInputError, TruncatedLogError

BLOCK_SIZE_BYTES = 2 * 1024 * 1024
"""Granularity of ranged reads and of the in-memory cache (bytes): modest, so opening a log
or replaying a time window reads little more than it needs."""

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")


def is_url(path: object) -> bool:
    """True for ``proto://...`` strings (``s3://b/k.mcap``, ``file:///x.mcap``), not for paths."""
    return isinstance(path, str) and _URL.match(path) is not None


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) < 200 else text[:197] + "..."


def url_filesystem(url: str) -> tuple[Any, str]:
    """(fsspec filesystem, path inside it) for a URL; BadInputError if its backend is missing."""
    try:
        import fsspec
    except ImportError:
        raise BadInputError(f"cannot read {url}: URLs need fsspec",
                            hint="pip install 'sanav-replay[s3]' (or fsspec with the backend you use)") from None
    try:
        return fsspec.core.url_to_fs(url)  # type: ignore[no-any-return]
    except (ImportError, ValueError) as err:
        proto = url.split("://", 1)[0]
        raise BadInputError(f"cannot read {url}: no filesystem for {proto}:// ({_one_line(err)})",
                            hint="pip install 'sanav-replay[s3]' for s3://, or the fsspec backend for "
                                 f"{proto}://") from None


def storage_error(url: str, err: BaseException) -> BadInputError:
    """One-line BadInputError for a failure of the storage (missing key, denied, unreachable),
    its hint in the terms of the URL's scheme (a path for ``file://``, bucket and key for ``s3://``)."""
    scheme = url.split("://", 1)[0].lower() if is_url(url) else "file"
    local = scheme in ("file", "local")
    bucket = scheme in ("s3", "s3a", "gs", "gcs", "az", "abfs")
    if isinstance(err, FileNotFoundError):
        what = "no such file" if local else "no such object"
        hint = ("check the path (file:// URLs are absolute: file:///home/me/run.mcap)" if local
                else "check the bucket and key" if bucket else "check the URL")
        return BadInputError(f"cannot open {url}: {what}", hint=hint)
    if isinstance(err, PermissionError):
        hint = ("check the file's permissions" if local
                else "check the credentials (AWS_* environment or ~/.aws)" if scheme in ("s3", "s3a")
                else f"check the credentials for {scheme}://")
        return BadInputError(f"cannot open {url}: access denied ({_one_line(err)})", hint=hint)
    hint = ("check the file system (a network mount?)" if local
            else "check the endpoint (FSSPEC_S3_ENDPOINT_URL / AWS_ENDPOINT_URL) and the network"
            if scheme in ("s3", "s3a") else "check the URL and the network")
    return BadInputError(f"cannot read {url}: {type(err).__name__}: {_one_line(err)}", hint=hint)


class RangedSource:
    """A sparse image of a remote file in ``mm`` (None if the file is empty), filled on demand.

    Args:
        name: the URL or file name, for messages.
        size: the file's size in bytes.
        read_range: ``read_range(start, end) -> bytes`` of ``[start, end)``.
        block_size: fetch granularity in bytes.
    """

    def __init__(self, name: str, size: int, read_range: Callable[[int, int], bytes], *,
                 block_size: int = BLOCK_SIZE_BYTES) -> None:
        self.name = name
        self.size = size
        self.block_size = block_size
        self._read_range = read_range
        self._have: set[int] = set()
        self.bytes_fetched = 0
        self.requests = 0
        self.mm: mmap.mmap | None = mmap.mmap(-1, size) if size > 0 else None

    def need(self, start: int, end: int) -> None:
        """Make bytes ``[start, end)`` (clipped to the file) present in :attr:`mm`."""
        start, end = max(start, 0), min(end, self.size)
        if end <= start or self.mm is None:
            return
        b = self.block_size
        first, last = start // b, (end - 1) // b
        k = first
        while k <= last:
            if k in self._have:
                k += 1
                continue
            run_end = k
            while run_end + 1 <= last and run_end + 1 not in self._have:
                run_end += 1
            lo, hi = k * b, min((run_end + 1) * b, self.size)
            try:
                data = self._read_range(lo, hi)
            except BadInputError:
                raise
            except Exception as err:  # noqa: BLE001 - any storage failure is one line
                raise storage_error(self.name, err) from None
            self.requests += 1
            if len(data) != hi - lo:
                raise TruncatedLogError(f"{self.name}: reading bytes {lo}..{hi} returned {len(data)} bytes "
                                        "(the object changed or was cut while being read)",
                                        hint="read it again once it is complete")
            self.mm[lo:hi] = data
            self.bytes_fetched += hi - lo
            self._have.update(range(k, run_end + 1))
            k = run_end + 1

    def close(self) -> None:
        """Nothing to release but the buffer (the reader closes :attr:`mm`)."""


def open_ranged(source: str | BinaryIO, *, block_size: int | None = None) -> RangedSource:
    """A RangedSource for an fsspec URL or an open, seekable binary file object
    (``block_size`` defaults to :data:`BLOCK_SIZE_BYTES`, read when called)."""
    block_size = block_size or BLOCK_SIZE_BYTES
    if isinstance(source, str):
        fs, fpath = url_filesystem(source)
        try:
            info = fs.info(fpath)
        except Exception as err:  # noqa: BLE001 - missing key, denied, unreachable: one line each
            raise storage_error(source, err) from None
        if info.get("type") == "directory":
            raise BadInputError(f"{source} is a directory, not a log", hint="give the URL of a .mcap object")
        size = int(info.get("size") or 0)

        def read_url(lo: int, hi: int) -> bytes:
            return bytes(fs.cat_file(fpath, start=lo, end=hi))

        return RangedSource(source, size, read_url, block_size=block_size)
    name = str(getattr(source, "path", None) or getattr(source, "name", None) or "<file object>")
    try:
        size = source.seek(0, os.SEEK_END)
    except (OSError, ValueError) as err:
        raise BadInputError(f"cannot read {name}: the file object is not seekable ({_one_line(err)})",
                            hint="give a path, a URL or a seekable binary file") from None

    def read_file(lo: int, hi: int) -> bytes:
        source.seek(lo)
        return bytes(source.read(hi - lo))

    return RangedSource(name, size, read_file, block_size=block_size)

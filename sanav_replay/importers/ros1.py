"""ROS 1 bags (format 2.0) read chunk by chunk, with or without their index.

``rosbag`` writes a bag as a header record, then chunks (each holding connection and message
records, compressed ``none`` / ``bz2`` / ``lz4``) each followed by its index records, and at the
end (on close) the connections and one chunk-info record per chunk, pointed at by the header's
``index_pos``. A killed recorder leaves ``index_pos`` 0 and a partial last chunk: like
``rosbag reindex``, this reader walks the chunks from the start, keeps every chunk that is whole
and decompresses, and says where the readable part ends. The index (when present) only supplies
the message counts the bag announced, to name what is missing.
"""

from __future__ import annotations

import bz2
import contextlib
import mmap
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG_DATA, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")


@dataclass(frozen=True)
class Connection:
    id: int
    topic: str
    msgtype: str
    """As the bag stores it: ``pkg/Type``."""
    msgdef: str
    md5sum: str


@dataclass
class Ros1Bag:
    """One opened bag: its connections, the counts its index announced and what is damaged."""

    path: Path
    size: int
    indexed: bool
    connections: dict[int, Connection] = field(default_factory=dict)
    announced: dict[int, int] | None = None
    """Messages per connection by the chunk-info records (None when the bag has no index)."""
    problems: list[str] = field(default_factory=list)
    bytes_readable: int = 0


class _Bad(Exception):
    pass


def _fields(buf: bytes | memoryview) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos, end = 0, len(buf)
    while pos < end:
        if pos + 4 > end:
            raise _Bad("a header field runs past its header")
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + n > end:
            raise _Bad("a header field runs past its header")
        name, sep, value = bytes(buf[pos:pos + n]).partition(b"=")
        if not sep:
            raise _Bad("a header field without '='")
        out[name.decode("latin-1")] = value
        pos += n
    return out


def _record(buf: bytes | memoryview | mmap.mmap, pos: int, limit: int) -> tuple[dict[str, bytes], int, int, int]:
    """(header fields, data start, data length, next record) of the record at ``pos``."""
    if pos + 4 > limit:
        raise _Bad("record header cut")
    (hlen,) = _U32.unpack_from(buf, pos)
    if pos + 8 + hlen > limit:
        raise _Bad("record header cut")
    header = _fields(memoryview(buf)[pos + 4:pos + 4 + hlen])
    (dlen,) = _U32.unpack_from(buf, pos + 4 + hlen)
    start = pos + 8 + hlen
    if start + dlen > limit:
        raise _Bad("record data cut")
    if "op" not in header or len(header["op"]) != 1:
        raise _Bad("a record without an op code")
    return header, start, dlen, start + dlen


def _int(header: dict[str, bytes], name: str, size: int = 4) -> int:
    value = header.get(name)
    if value is None or len(value) != size:
        raise _Bad(f"record field {name} is missing")
    return int.from_bytes(value, "little")


def _stamp(header: dict[str, bytes]) -> int:
    value = header.get("time")
    if value is None or len(value) != 8:
        raise _Bad("a message without its time")
    sec, nsec = _TIME.unpack(value)
    return sec * 1_000_000_000 + nsec


def _connection(header: dict[str, bytes], data: bytes | memoryview) -> Connection:
    conn = _int(header, "conn")
    info = _fields(data)
    text = {k: v.decode("utf-8", "replace") for k, v in info.items()}
    return Connection(conn, header.get("topic", b"").decode("utf-8", "replace") or text.get("topic", ""),
                      text.get("type", ""), text.get("message_definition", ""), text.get("md5sum", ""))


def is_ros1_bag(path: str | Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


class Ros1Reader:
    """Read one ROS 1 bag; :meth:`messages` yields (connection id, receive time ns, payload) in
    file order (chunks in the order they were written, each chunk's messages by time)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        size = os.fstat(self._file.fileno()).st_size
        self._mm: mmap.mmap | bytes = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
        self.bag = Ros1Bag(self.path, size, indexed=False)
        self._data_start = len(MAGIC)
        self._data_end = size
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        mm, bag = self._mm, self.bag
        if bytes(mm[:len(MAGIC)]) != MAGIC:
            raise _Bad("not a ROS 1 bag")
        try:
            header, _start, _n, nxt = _record(mm, len(MAGIC), bag.size)
            if header["op"][0] != OP_BAG_HEADER:
                raise _Bad("the first record is not the bag header")
            index_pos = _int(header, "index_pos", 8)
        except _Bad:
            bag.problems.append("the bag header is cut or damaged")
            self._data_start = bag.size
            return
        self._data_start = nxt
        if not len(MAGIC) < index_pos < bag.size:
            if index_pos:
                bag.problems.append(f"the bag is cut: its index at byte {index_pos} is past the end ({bag.size} bytes); "
                                    "the chunks were read without it")
            return
        # the index: connection records, then chunk-info records
        try:
            pos = index_pos
            announced: dict[int, int] = {}
            conns: dict[int, Connection] = {}
            while pos < bag.size:
                header, start, n, pos = _record(mm, pos, bag.size)
                op = header["op"][0]
                if op == OP_CONNECTION:
                    c = _connection(header, mm[start:start + n])
                    conns[c.id] = c
                elif op == OP_CHUNK_INFO:
                    data = mm[start:start + n]
                    for i in range(_int(header, "count")):
                        cid, count = struct.unpack_from("<II", data, 8 * i)
                        announced[cid] = announced.get(cid, 0) + count
            bag.indexed = True
            bag.announced = announced
            bag.connections.update(conns)
            self._data_end = index_pos
        except (_Bad, struct.error):
            bag.problems.append("the bag's index is damaged: the chunks were read without it")

    def messages(self, connections: set[int] | None = None) -> Iterator[tuple[int, int, memoryview | bytes]]:
        """Every readable message of ``connections`` (None: all); damaged chunks are skipped and
        named in ``bag.problems``; a cut at the end ends the walk (``bag.bytes_readable``)."""
        mm, bag = self._mm, self.bag
        pos, end = self._data_start, self._data_end
        bag.bytes_readable = pos
        while pos < end:
            try:
                header, start, n, nxt = _record(mm, pos, end)
            except (_Bad, struct.error):
                if not bag.indexed:
                    bag.problems.append(f"the bag ends inside a record at byte {pos} of {bag.size}: "
                                        "cut short (killed recording?)")
                else:
                    bag.problems.append(f"a damaged record at byte {pos}: the rest of the bag was not read")
                return
            op = header["op"][0]
            if op == OP_CHUNK:
                try:
                    records = self._chunk(header, memoryview(mm)[start:start + n])
                except _Bad as err:
                    bag.problems.append(f"the chunk at byte {pos} is damaged ({err}): its messages were skipped")
                    records = []
                stamped = []
                for cid, stamp, data in records:
                    if connections is None or cid in connections:
                        stamped.append((stamp, cid, data))
                stamped.sort(key=lambda r: r[0])
                for stamp, cid, data in stamped:
                    yield cid, stamp, data  # a view of the file (or the chunk): copied by whoever keeps it
                del records, stamped
                self._release(pos, nxt)
            elif op == OP_CONNECTION:
                c = _connection(header, mm[start:start + n])
                bag.connections.setdefault(c.id, c)
            elif op == OP_MSG_DATA:
                cid = _int(header, "conn")
                if cid in bag.connections and (connections is None or cid in connections):
                    yield cid, _stamp(header), mm[start:start + n]
            pos = nxt
            bag.bytes_readable = pos

    def _release(self, start: int, end: int) -> None:
        """Drop the file pages of a read chunk from memory: a walk over a large bag keeps one
        chunk resident, not the whole file (the mapping's pages count in the process's RSS)."""
        if not isinstance(self._mm, mmap.mmap):
            return
        lo = start - start % mmap.PAGESIZE
        hi = end - end % mmap.PAGESIZE
        if hi > lo:
            with contextlib.suppress(OSError, ValueError):
                self._mm.madvise(mmap.MADV_DONTNEED, lo, hi - lo)

    def scan_connections(self) -> None:
        """Learn the connections of an unindexed bag (their records live inside the chunks)."""
        if self.bag.indexed:
            return
        for _ in self.messages(connections=set()):
            pass

    def _chunk(self, header: dict[str, bytes], data: bytes | memoryview) -> list[tuple[int, int, memoryview]]:
        compression = header.get("compression", b"none").decode("latin-1")
        size = _int(header, "size")
        try:
            if compression == "none":
                raw: bytes | memoryview = data
            elif compression == "bz2":
                raw = bz2.decompress(data)
            elif compression == "lz4":
                raw = lz4.frame.decompress(data)
            else:
                raise _Bad(f"unknown compression {compression}")
        except (OSError, ValueError, RuntimeError) as err:
            raise _Bad(f"{compression} data does not decompress: {err}") from None
        if len(raw) != size:
            raise _Bad(f"{len(raw)} bytes decompressed where the chunk says {size}")
        mv = memoryview(raw)
        out = []
        pos = 0
        try:
            while pos < len(mv):
                rec, start, n, pos = _record(mv, pos, len(mv))
                op = rec["op"][0]
                if op == OP_CONNECTION:
                    c = _connection(rec, mv[start:start + n])
                    self.bag.connections.setdefault(c.id, c)
                elif op == OP_MSG_DATA:
                    out.append((_int(rec, "conn"), _stamp(rec), mv[start:start + n]))
        except (_Bad, struct.error) as err:
            raise _Bad(f"its records are damaged: {err}") from None
        return out

    def close(self) -> None:
        if isinstance(self._mm, mmap.mmap):
            with contextlib.suppress(BufferError):  # views still alive: the GC closes it
                self._mm.close()
        self._file.close()


def open_ros1(path: str | Path) -> Ros1Reader:
    """A :class:`Ros1Reader`; ``ValueError`` when the file is not a ROS 1 bag."""
    try:
        return Ros1Reader(path)
    except _Bad as err:
        raise ValueError(str(err)) from None

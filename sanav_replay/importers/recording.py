"""Any recording a ROS or Foxglove user has, read as far as it goes.

:func:`open_recording` takes what people give ``ros2 bag info`` / ``rosbag info``: a rosbag2
directory (any name; it is a bag when it holds ``metadata.yaml``; MCAP or SQLite storage,
split, compressed per file or per message with zstd), a bare ``.mcap`` or ``.db3``, or one or
several ROS 1 ``.bag`` files. Every backend keeps what is readable of a killed or damaged file:

- MCAP: this project's :class:`~sanav_replay.log.reader.LogReader` (streams a file without
  summary, skips damaged chunks);
- SQLite: the ``messages`` table as far as SQLite answers (a cut file stops at the first page
  it cannot read);
- ROS 1: :mod:`sanav_replay.importers.ros1`, chunk by chunk, with or without the index.

Messages are decoded without rosbags' type parser where the file carries its schema: ROS 2 CDR
by :class:`~sanav_replay.log.codec.CdrCodec` from the schema text (also where rosbags cannot
parse it, e.g. the service-event topics rosbag2 Iron+ writes), ROS 1 by rosbags' typestore
from the bag's own message definitions, Foxglove protobuf / JSON schemas by
:mod:`sanav_replay.importers.foxglove`.
"""

from __future__ import annotations

import heapq
import os
import sqlite3
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sanav_replay.errors import (
    BadInputError,
    CorruptLogError,
    NotMcapError,
    SanavError,
    TruncatedLogError,
)
from sanav_replay.importers import ros1 as r1

Decoder = Callable[[bytes | memoryview], Any]
"""Payload bytes -> a message whose fields are attributes (``msg.header.stamp.sec``)."""


@dataclass(frozen=True)
class SourceTopic:
    """One topic of a recording."""

    name: str
    msgtype: str
    """``pkg/msg/Type`` (ROS 1 types too) or a Foxglove schema name (``foxglove.RawImage``)."""
    encoding: str
    """Message encoding: ``cdr``, ``ros1``, ``protobuf`` or ``json``."""
    schema_encoding: str = ""
    schema: bytes = b""
    """The schema the file carries (empty when it carries none)."""


@dataclass(frozen=True)
class SourceMessage:
    topic: str
    log_time_ns: int
    """Receive time (the bag's timestamp), ns since the epoch."""
    data: bytes | memoryview


class Fields(dict):  # type: ignore[type-arg]
    """A decoded message as a dict whose keys are also attributes (nested structs too)."""

    def __getattr__(self, name: str) -> Any:
        try:
            value = self[name]
        except KeyError:
            raise AttributeError(name) from None
        return value


def _fields(value: Any) -> Any:
    if isinstance(value, dict):
        return Fields({k: _fields(v) for k, v in value.items()})
    if isinstance(value, list):
        return [_fields(v) for v in value]
    return value


def ros2_type(name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type`` (other names as they are)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 and parts[0] and parts[1] else name


class Recording:
    """An opened recording: topics, readable messages in receive-time order, decoders."""

    kind: str = ""
    """``rosbag2``, ``ros1`` or ``mcap`` (an MCAP that is not a rosbag2 bag's file)."""
    storage: str = ""
    """``mcap``, ``sqlite3`` or ``ros1``."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = paths
        self.topics: dict[str, SourceTopic] = {}
        self.announced: dict[str, int] | None = None
        """Messages per topic the recording's own index or metadata announced (None: unknown)."""
        self.problems: list[str] = []
        self.complete = True
        """Every file was closed properly (footer / index written)."""
        self.library = ""
        self.message_compression = ""
        self._cleanup: list[Callable[[], None]] = []

    @property
    def file_size(self) -> int:
        """Bytes of the given files (a directory: of the files in it)."""
        return sum(f.stat().st_size for p in self.paths for f in ([p] if p.is_file() else p.iterdir()) if f.is_file())

    @property
    def bytes_readable(self) -> int:
        return self.file_size

    def messages(self, topics: set[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[SourceMessage]:
        """Readable messages of ``topics`` (None: all) with ``start_ns <= log time < end_ns``,
        in receive-time order across the files; damage met on the way goes to ``problems``."""
        iters = [self._file_messages(i, topics, start_ns, end_ns) for i in range(self._files())]
        if len(iters) == 1:
            return iters[0]
        return heapq.merge(*iters, key=lambda m: m.log_time_ns)

    def _files(self) -> int:
        return len(self.paths)

    def _file_messages(self, index: int, topics: set[str] | None, start_ns: int | None,
                       end_ns: int | None) -> Iterator[SourceMessage]:
        raise NotImplementedError

    def decoder(self, topic: str) -> Decoder:
        """The decoder of ``topic``'s payloads (CorruptLogError when its schema is unusable)."""
        from sanav_replay.importers import decoding

        decode = decoding.decoder_for(self.topics[topic], self.storage)
        if self.message_compression == "zstd":
            import zstandard

            inner = decode
            dctx = zstandard.ZstdDecompressor()

            def decode(data: bytes | memoryview) -> Any:
                return inner(dctx.decompress(bytes(data), max_output_size=1 << 31))
        return decode

    def close(self) -> None:
        for fn in reversed(self._cleanup):
            fn()
        self._cleanup.clear()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- MCAP -------------------------------------------------------------------------------------
class McapRecording(Recording):
    storage = "mcap"

    def __init__(self, paths: list[Path], files: list[Path], *, kind: str) -> None:
        from sanav_replay.log.reader import LogReader

        super().__init__(paths)
        self.kind = kind
        self.readers: list[LogReader] = []
        for f in files:
            try:
                reader = LogReader(f)
            except SanavError as err:
                if len(files) == 1:
                    raise
                self.problems.append(f"{f.name}: {err.what}")  # one split file lost; the others count
                self.complete = False
                continue
            self.readers.append(reader)
            self._cleanup.append(reader.close)
            status = reader.status
            self.complete &= status.complete
            self.problems += [f"{f.name}: {p}" if len(files) > 1 else p for p in status.problems]
            self.library = self.library or reader.library
            for cid, topic in reader.channel_topics().items():
                if topic in self.topics:
                    continue
                schema = reader.schema_of(topic)
                name, s_enc, s_data, m_enc = schema if schema else ("", "", b"", "")
                del cid
                self.topics[topic] = SourceTopic(topic, name, m_enc, s_enc, s_data)

    def _files(self) -> int:
        return len(self.readers)

    @property
    def bytes_readable(self) -> int:
        return sum(r.status.bytes_readable for r in self.readers)

    def _file_messages(self, index: int, topics: set[str] | None, start_ns: int | None,
                       end_ns: int | None) -> Iterator[SourceMessage]:
        reader = self.readers[index]
        before = len(reader.status.problems)
        for raw in reader.raw_messages(topics, start_ns, end_ns):
            yield SourceMessage(raw.topic, raw.log_time_ns, raw.data)
        for p in reader.status.problems[before:]:
            if p not in self.problems:
                self.problems.append(p)


# --- SQLite -----------------------------------------------------------------------------------
class SqliteRecording(Recording):
    kind = "rosbag2"
    storage = "sqlite3"

    def __init__(self, paths: list[Path], files: list[Path]) -> None:
        super().__init__(paths)
        self.files = files
        self.library = "rosbag2 (sqlite3)"
        self._conns: list[sqlite3.Connection] = []
        self._topic_ids: list[dict[int, str]] = []
        self._ordered: list[bool] = []
        for f in files:
            source = self._cut_sqlite(f)
            try:
                conn = sqlite3.connect(f"file:{source}?mode=ro&immutable=1", uri=True)
                rows = conn.execute("SELECT id, name, type, serialization_format FROM topics").fetchall()
            except sqlite3.DatabaseError as err:
                if len(files) == 1:
                    raise CorruptLogError(f"{f} is not a readable rosbag2 SQLite file ({err})",
                                          hint="nothing is readable; check the file") from None
                self.problems.append(f"{f.name}: unreadable ({err})")
                self.complete = False
                continue
            self._cleanup.append(conn.close)
            defs = _sqlite_definitions(conn)
            ids = {}
            for tid, name, typ, fmt in rows:
                ids[int(tid)] = name
                if name not in self.topics:
                    text = defs.get(typ, "")
                    self.topics[name] = SourceTopic(name, typ, fmt, "ros2msg" if text else "", text.encode())
            self._conns.append(conn)
            self._topic_ids.append(ids)
            try:  # does the time index answer? (a cut file: often not)
                conn.execute("SELECT COUNT(*), MAX(timestamp) FROM messages").fetchone()
                self._ordered.append(True)
            except sqlite3.DatabaseError as err:
                self._ordered.append(False)
                self.complete = False
                self.problems.append(f"{f.name} is damaged or cut: the messages table does not answer in full "
                                     f"({err}); read as far as it answers")

    def _files(self) -> int:
        return len(self._conns)

    def _cut_sqlite(self, f: Path) -> Path:
        """``f``, or for a file shorter than its header's page count (cut: killed while writing,
        or copied short) a temp copy whose header page count is cleared: SQLite then takes the
        file's own size and answers for the pages that are there, instead of refusing it all."""
        with open(f, "rb") as fh:
            head = fh.read(100)
        size = f.stat().st_size
        if len(head) < 100:
            return f
        page = int.from_bytes(head[16:18], "big")
        page = 65536 if page == 1 else page
        pages = int.from_bytes(head[28:32], "big")
        if not page or pages * page <= size:
            return f
        self.complete = False
        self.problems.append(f"{f.name} is cut: {size} of the {pages * page} bytes its header says "
                             "(killed recording?); read as far as SQLite answers")
        fd, name = tempfile.mkstemp(prefix="sanav-db3-", suffix=".db3")
        out = Path(name)
        self._cleanup.append(lambda: out.unlink(missing_ok=True))
        with os.fdopen(fd, "wb") as dst, open(f, "rb") as src:
            dst.write(head[:28] + b"\0\0\0\0" + head[32:])
            src.seek(100)
            while block := src.read(1 << 24):
                dst.write(block)
        return out

    def _file_messages(self, index: int, topics: set[str] | None, start_ns: int | None,
                       end_ns: int | None) -> Iterator[SourceMessage]:
        conn, ids = self._conns[index], self._topic_ids[index]
        where, args = [], []
        if topics is not None:
            wanted = [tid for tid, name in ids.items() if name in topics]
            if not wanted:
                return
            where.append(f"topic_id IN ({','.join('?' * len(wanted))})")
            args += wanted
        if start_ns is not None:
            where.append("timestamp >= ?")
            args.append(start_ns)
        if end_ns is not None:
            where.append("timestamp < ?")
            args.append(end_ns)
        sql = "SELECT topic_id, timestamp, data FROM messages" + (f" WHERE {' AND '.join(where)}" if where else "")
        if self._ordered[index]:
            sql += " ORDER BY timestamp, id"
        try:
            for tid, stamp, data in conn.execute(sql, args):
                name = ids.get(int(tid))
                if name is not None:
                    yield SourceMessage(name, int(stamp), data)
        except sqlite3.DatabaseError as err:
            self.complete = False
            problem = (f"{self.files[index].name} is damaged or cut: SQLite stopped answering ({err}); "
                       "the rest of the file is lost")
            if problem not in self.problems:
                self.problems.append(problem)


def _sqlite_definitions(conn: sqlite3.Connection) -> dict[str, str]:
    """Message definitions rosbag2 (Iron+) stores in the file, by type (ros2msg only)."""
    try:
        rows = conn.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions").fetchall()
    except sqlite3.DatabaseError:
        return {}
    return {typ: text for typ, enc, text in rows if enc == "ros2msg" and text}


# --- ROS 1 ------------------------------------------------------------------------------------
class Ros1Recording(Recording):
    kind = "ros1"
    storage = "ros1"

    def __init__(self, paths: list[Path]) -> None:
        super().__init__(paths)
        self.library = "rosbag (ROS 1)"
        self.readers: list[r1.Ros1Reader] = []
        announced: dict[str, int] = {}
        any_unindexed = False
        for p in paths:
            try:
                reader = r1.open_ros1(p)
            except ValueError as err:
                raise NotMcapError(f"{p} is not a ROS 1 bag ({err})",
                                   hint="give rosbag's .bag files (format 2.0)") from None
            self.readers.append(reader)
            self._cleanup.append(reader.close)
            reader.scan_connections()
            bag = reader.bag
            self.complete &= bag.indexed
            if bag.indexed and bag.announced is not None:
                for cid, n in bag.announced.items():
                    c = bag.connections.get(cid)
                    if c is not None:
                        announced[c.topic] = announced.get(c.topic, 0) + n
            else:
                any_unindexed = True
            self.problems += [f"{p.name}: {x}" if len(paths) > 1 else x for x in bag.problems]
            bag.problems.clear()
            for c in bag.connections.values():
                if c.topic not in self.topics:
                    self.topics[c.topic] = SourceTopic(c.topic, ros2_type(c.msgtype), "ros1", "ros1msg",
                                                       c.msgdef.encode())
        self.announced = None if any_unindexed else announced

    @property
    def bytes_readable(self) -> int:
        return sum(r.bag.bytes_readable for r in self.readers)

    def _file_messages(self, index: int, topics: set[str] | None, start_ns: int | None,
                       end_ns: int | None) -> Iterator[SourceMessage]:
        reader = self.readers[index]
        conns = reader.bag.connections
        ids = None if topics is None else {cid for cid, c in conns.items() if c.topic in topics}
        reader.bag.problems.clear()
        for cid, stamp, data in reader.messages(ids):
            if (start_ns is not None and stamp < start_ns) or (end_ns is not None and stamp >= end_ns):
                continue
            c = conns.get(cid)
            if c is not None:
                yield SourceMessage(c.topic, stamp, data)
        prefix = f"{self.paths[index].name}: " if len(self.paths) > 1 else ""
        for x in reader.bag.problems:
            if prefix + x not in self.problems:
                self.problems.append(prefix + x)
        if not reader.bag.indexed:
            self.complete = False


# --- opening ----------------------------------------------------------------------------------
def _read_metadata(directory: Path) -> dict[str, Any]:
    import yaml

    try:
        doc = yaml.safe_load((directory / "metadata.yaml").read_text())
        info = doc["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("not a mapping")
        return info
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        raise BadInputError(f"{directory}/metadata.yaml is not rosbag2 metadata ({type(err).__name__}: {err})",
                            hint="give the .mcap or .db3 file inside the directory instead") from None


def _announced(info: dict[str, Any]) -> dict[str, int] | None:
    out: dict[str, int] = {}
    for entry in info.get("topics_with_message_count") or []:
        try:
            out[str(entry["topic_metadata"]["name"])] = int(entry["message_count"])
        except (KeyError, TypeError, ValueError):
            return None
    return out or None


def _decompressed(path: Path, holder: Recording) -> Path:
    """A zstd-compressed rosbag2 file (compression mode FILE), decompressed into a temp file."""
    import zstandard

    fd, name = tempfile.mkstemp(prefix="sanav-bag-", suffix=path.suffix.replace(".zstd", "") or ".bin")
    out = Path(name)
    holder._cleanup.append(lambda: out.unlink(missing_ok=True))
    with os.fdopen(fd, "wb") as dst, open(path, "rb") as src:
        try:
            zstandard.ZstdDecompressor().copy_stream(src, dst)
        except zstandard.ZstdError as err:
            holder.problems.append(f"{path.name}: the zstd file ends early or is damaged ({err}): "
                                   "read as far as it decompressed")
            holder.complete = False
    return out


def rosbag2_files(directory: Path, info: dict[str, Any]) -> list[Path]:
    names = info.get("relative_file_paths") or []
    files = [directory / str(n) for n in names]
    missing = [f.name for f in files if not f.is_file()]
    if missing or not files:
        found = sorted(p for p in directory.iterdir() if p.suffix in (".mcap", ".db3", ".zstd"))
        if not found:
            raise BadInputError(f"{directory} has metadata.yaml but none of its bag files "
                                f"({', '.join(missing) or 'none listed'})", hint="copy the whole bag directory")
        return found
    return files


def _storage_of(files: list[Path]) -> str:
    base = files[0].name.removesuffix(".zstd")
    if base.endswith(".db3"):
        return "sqlite3"
    return "mcap"


def open_recording(sources: list[str | Path] | tuple[str | Path, ...]) -> Recording:
    """Open one recording: a rosbag2 directory, a .mcap / .db3 file, or ROS 1 .bag file(s).

    Raises a one-line BadInputError subclass when a path is missing or is no recording.
    """
    paths = [Path(s) for s in sources]
    for p in paths:
        if not p.exists():
            raise BadInputError(f"{p} does not exist", hint="check the path")
    if len(paths) > 1 and not all(p.is_file() and r1.is_ros1_bag(p) for p in paths):
        raise BadInputError(f"{len(paths)} inputs given: only ROS 1 .bag files are read together",
                            hint="give one rosbag2 directory (its split files are read together) or one file")
    p = paths[0]
    if p.is_dir():
        if not (p / "metadata.yaml").is_file():
            inside = sorted(x.name for x in p.iterdir() if x.suffix in (".mcap", ".db3", ".bag"))
            raise BadInputError(f"{p} is a directory without metadata.yaml: not a rosbag2 bag",
                                hint=f"give a file inside it ({', '.join(inside[:4])})" if inside
                                else "give a rosbag2 directory, a .mcap / .db3 / .bag file or a video")
        info = _read_metadata(p)
        files = rosbag2_files(p, info)
        storage = str(info.get("storage_identifier") or _storage_of(files))
        mode = str(info.get("compression_mode") or "").upper()
        fmt = str(info.get("compression_format") or "").lower()
        holder = Recording(paths)
        try:
            if mode == "FILE" or any(f.suffix == ".zstd" for f in files):
                files = [_decompressed(f, holder) if f.suffix == ".zstd" else f for f in files]
            rec: Recording
            if storage == "sqlite3":
                rec = SqliteRecording(paths, files)
            else:
                rec = McapRecording(paths, files, kind="rosbag2")
        except BaseException:
            holder.close()
            raise
        rec._cleanup = holder._cleanup + rec._cleanup
        rec.problems = holder.problems + rec.problems
        rec.complete &= holder.complete
        rec.announced = _announced(info)
        if mode == "MESSAGE":
            rec.message_compression = fmt or "zstd"
        rec.library = rec.library or f"rosbag2 ({storage})"
        return rec
    if r1.is_ros1_bag(p):
        return Ros1Recording(paths)
    with open(p, "rb") as f:
        head = f.read(16)
    if head.startswith(b"SQLite format 3\x00"):
        return SqliteRecording(paths, [p])
    if head.startswith(b"\x89MCAP"):
        rec = McapRecording(paths, [p], kind="mcap")
        if rec.library.startswith("rosbag2") or any(t.encoding == "cdr" for t in rec.topics.values()):
            rec.kind = "rosbag2" if rec.library.startswith("rosbag2") else "mcap"
        return rec
    if not head:
        raise TruncatedLogError(f"{p} is empty (0 bytes)", hint="nothing was recorded")
    raise NotMcapError(f"{p} is not a ROS bag, an MCAP or an SQLite file (it starts with {head[:8]!r})",
                       hint="give a rosbag2 directory, a .mcap / .db3 / .bag file or a video")


def is_recording(path: str | Path) -> bool:
    """A rosbag2 directory, or a file that starts like an MCAP, SQLite or ROS 1 bag file."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError:
        return False
    return head.startswith((b"\x89MCAP", b"SQLite format 3\x00", r1.MAGIC))

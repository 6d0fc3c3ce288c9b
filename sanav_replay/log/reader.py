"""LogReader: read any MCAP file, and sanav logs as typed messages — also killed or damaged ones.

A complete file (valid footer and a summary with chunk indexes, statistics, channels, schemas
and metadata/attachment indexes) is indexed from its summary alone: opening reads the header,
the footer, the summary and the metadata records it points at, nothing else of the data
section; a chunk is read when its messages are (only chunks whose time range and channels
overlap the request). A file whose summary is missing or incomplete (a killed recording, a
writer that leaves indexes out) is read by streaming its data section: every complete,
intact chunk is kept, the partial chunk at the end is dropped and :attr:`LogReader.status`
says where the data ends. A chunk whose bytes are damaged (CRC mismatch, undecompressable)
is skipped and reported; the rest of the file is still read. Errors are one line:
:class:`NotMcapError`, :class:`TruncatedLogError` (nothing readable) or
:class:`CorruptLogError` (nothing intact), each with what to do.

Integrity: the summary's CRC is checked at open (the indexed open also checks that every chunk
index points at a chunk record matching it, on a local file), a chunk's CRC when it is
decompressed, an attachment's when it is read, and DataEnd's data-section CRC whenever the
whole data section is read (streaming, ``verify``): messages no checked CRC covers are then
dropped, with their byte ranges, if it does not match. A summary that contradicts the data
section is not trusted: the file is streamed and ``status.problems`` says so. Every valid file
of the official MCAP conformance suite reads exactly (tests/log/test_conformance.py).

Record fields are parsed by the `mcap` package (``mcap.records``); the record walk, the chunk
and message loop and the indexing are this module's (2-9x faster than the package's readers,
and they keep what is readable of a damaged file: README, "Reading logs right").
"""

from __future__ import annotations

import contextlib
import heapq
import io
import mmap
import os
import struct
from collections.abc import Callable, Container, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, BinaryIO, TypeVar

import lz4.frame
import mcap.records as mr
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile

from sanav_replay.errors import (
    BadInputError,
    ConfigError,
    CorruptLogError,
    NotMcapError,
    SanavError,
    SchemaError,
    TruncatedLogError,
)
from sanav_replay.limits import limits, raise_hint
from sanav_replay.log import topics as t
from sanav_replay.log.checksum import crc32
from sanav_replay.log.codec import TopicCodec
from sanav_replay.log.remote import RangedSource, is_url, open_ranged
from sanav_replay.log.writer import MAGIC, unflatten_config

if TYPE_CHECKING:
    from sanav_replay.config import PipelineConfig

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 7, 8, 9, 10
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 11, 12, 13, 14, 15

_REC = struct.Struct("<BQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")
_FOOTER_LEN = 9 + 20
_PREAD = getattr(os, "pread", None)
_Record = tuple[int, int, int, int, bytes | memoryview]
"""A message of a block: (channel id, log ns, publish ns, sequence, data)."""
RECOVER_HINT = "run `sanav recover {path} FIXED.mcap` to rewrite what is readable"


class _Damaged(Exception):
    """Internal: a record could not be parsed or verified."""


class _Untrusted(Exception):
    """Internal: the summary contradicts the data section."""


_DATA_ONLY_OPS = frozenset({OP_HEADER, OP_FOOTER, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_ATTACHMENT,
                            OP_METADATA, OP_DATA_END})
"""Opcodes that never belong in the summary section."""


def _spans(ranges: Iterable[tuple[int, int]]) -> list[tuple[int, int]]:
    """Byte ranges merged where they touch or overlap, in file order."""
    out: list[tuple[int, int]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


@dataclass(frozen=True)
class TopicInfo:
    """One channel of the log."""

    name: str
    msgtype: str
    """Schema name (``pkg/msg/Type`` for ROS 2); empty if the channel has no schema."""
    schema_encoding: str
    message_encoding: str
    count: int
    """Readable messages (all messages for a complete, intact file)."""
    known: bool
    """True if this is a sanav topic with its sanav type: messages decode to dataclasses."""


@dataclass(frozen=True)
class AttachmentInfo:
    name: str
    media_type: str
    log_time_ns: int
    create_time_ns: int
    size_bytes: int


@dataclass(frozen=True)
class LogMessage:
    """One message: ``msg`` is the topic's dataclass (or a ForeignMessage)."""

    topic: str
    log_time_ns: int
    msg: Any
    publish_time_ns: int = 0


@dataclass(frozen=True)
class ForeignMessage:
    """A message of a topic this project does not know: undecoded bytes."""

    msgtype: str
    message_encoding: str
    data: bytes


@dataclass(frozen=True)
class RawMessage:
    channel_id: int
    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass(frozen=True)
class LogStatus:
    """What of the file is readable."""

    complete: bool
    """The file ends with a valid footer and magic (it was closed properly; a summary section is
    optional)."""
    message_count: int
    """Readable messages."""
    first_log_time_ns: int | None
    last_log_time_ns: int | None
    bytes_readable: int
    """Offset where the readable data section ends (== data end for a complete file)."""
    file_size: int
    problems: tuple[str, ...]
    """Damage found (skipped chunks, bad records); empty for an intact file."""
    verified: bool
    """Every chunk was decompressed and its CRC checked."""

    @property
    def intact(self) -> bool:
        return self.complete and not self.problems


@dataclass
class _Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class _Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class _Chunk:
    offset: int
    end: int
    start_ns: int
    end_ns: int
    compression: str
    uncompressed_size: int
    crc: int | None
    """CRC of the uncompressed records (0: none); None until the chunk's header is read (a chunk
    known from its ChunkIndex only)."""
    data_start: int
    data_len: int
    counts: dict[int, int] | None = None
    """Messages per channel from the chunk's MessageIndex records (None if absent)."""
    bad: str | None = None
    """Why the chunk is unreadable (set once verified)."""


@dataclass
class _Loose:
    """A message record outside any chunk."""

    offset: int
    end: int
    start_ns: int
    end_ns: int
    channel_id: int = -1


@dataclass
class _Attachment:
    info: AttachmentInfo
    offset: int
    record_end: int
    data_start: int


@dataclass
class _Summary:
    schemas: list[_Schema] = field(default_factory=list)
    channels: list[_Channel] = field(default_factory=list)
    chunks: list[_Chunk | None] = field(default_factory=list)
    """One per ChunkIndex record, in summary order; None if the index is inconsistent."""
    metadata: list[tuple[int, int, str]] = field(default_factory=list)
    """(offset, length, name) per MetadataIndex record."""
    attachments: list[_Attachment | None] = field(default_factory=list)
    """One per AttachmentIndex record; None if the index is inconsistent."""
    counts: dict[int, int] | None = None
    """Statistics: messages per channel (None without a Statistics record)."""
    message_count: int = 0
    start_ns: int = 0
    end_ns: int = 0
    record_counts: tuple[int, int, int, int, int] = (0, 0, 0, 0, 0)
    """Statistics: schema, channel, attachment, metadata and chunk counts."""
    data_end: int = 0

    @property
    def chunk_offsets(self) -> list[int]:
        return [c.offset for c in self.chunks if c is not None]

    def indexes_everything(self) -> bool:
        """True if the summary alone describes the data section: statistics, every schema,
        channel, chunk (with per-channel message counts), metadata record and attachment is
        indexed, consistently, and every message is in an indexed chunk."""
        if self.counts is None:
            return False
        n_schemas, n_channels, n_attachments, n_metadata, n_chunks = self.record_counts
        if (len({s.id for s in self.schemas}) != n_schemas or len({c.id for c in self.channels}) != n_channels
                or len(self.attachments) != n_attachments or len(self.metadata) != n_metadata
                or len(self.chunks) != n_chunks):
            return False
        per_channel: dict[int, int] = {}
        for chunk in self.chunks:
            if chunk is None or chunk.counts is None or not 8 <= chunk.offset < chunk.end <= self.data_end:
                return False
            for cid, n in chunk.counts.items():
                per_channel[cid] = per_channel.get(cid, 0) + n
        # no message outside the indexed chunks (loose messages are in no index)
        if ({c: n for c, n in per_channel.items() if n} != {c: n for c, n in self.counts.items() if n}
                or sum(per_channel.values()) != self.message_count):
            return False
        channels = {c.id: c for c in self.channels}
        schema_ids = {s.id for s in self.schemas}
        if (any(c not in channels for c, n in per_channel.items() if n)
                or any(c.schema_id and c.schema_id not in schema_ids for c in channels.values())):
            return False
        return (all(8 <= off <= self.data_end - length for off, length, _ in self.metadata)
                and all(a is not None and 8 <= a.offset < a.record_end <= self.data_end
                        for a in self.attachments))


class LogReader:
    """Open an MCAP file for reading (context manager).

    Args:
        path: the .mcap file, an fsspec URL (``s3://bucket/run.mcap``, ``file://...``) or an
            open seekable binary file; the last two are read with ranged reads on demand
            (:mod:`sanav_replay.log.remote`), never downloaded first.
        verify: decompress and CRC-check every chunk at open (always done for a file
            without a valid summary); problems are reported in :attr:`status`.
    """

    def __init__(self, path: str | os.PathLike[str] | BinaryIO, *, verify: bool = False) -> None:
        self._ranged: RangedSource | None = None
        self.path: Path | str
        if is_url(path) or hasattr(path, "read"):
            self._ranged = open_ranged(path)  # type: ignore[arg-type]
            self.path = self._ranged.name
        else:
            self.path = Path(path)  # type: ignore[arg-type]
            try:
                self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()
            except OSError as err:
                raise BadInputError(f"cannot open {self.path}: {err.strerror}",
                                    hint="check the path") from None
        try:
            self._open(verify)
        except BaseException:
            self.close()
            raise

    # --- opening ----------------------------------------------------------------------------
    def _open(self, verify: bool) -> None:
        self.file_size = self._ranged.size if self._ranged else os.fstat(self._file.fileno()).st_size
        self._hint = RECOVER_HINT.format(path=self.path)
        if self.file_size == 0:
            raise TruncatedLogError(f"{self.path} is empty (0 bytes): nothing was recorded",
                                    hint="record again; the recorder died before writing anything")
        self._mm: Any = None
        self._viewed: tuple[int, int] | None = None
        self._mm = (self._ranged.mm if self._ranged else
                    mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ))
        self._need(0, 8)
        head = bytes(self._mm[:8])
        if head != MAGIC:
            if self.file_size < 8 and MAGIC.startswith(head):
                raise TruncatedLogError(f"{self.path} ends after {self.file_size} bytes, inside the MCAP magic",
                                        hint="nothing is readable; record again")
            raise NotMcapError(f"{self.path} is not an MCAP file (it starts with {head[:8]!r})",
                               hint="give a .mcap log written by `sanav record` or another MCAP writer")
        self._problems: list[str] = []
        self._reset_layout()
        self._codecs: dict[int, TopicCodec | None] = {}
        self._schema_errors: dict[int, SchemaError] = {}
        """Channels of sanav topics whose schema failed the check (their messages are refused)."""
        self._footer_at: int | None = None
        """Offset of a valid footer (followed by the closing magic), None if there is none."""
        self._data_end_at: int | None = None
        """Offset of the DataEnd record (where the data section ends), once known."""
        self._data_crc_checked = False
        summary = self._read_summary()
        self.complete = self._footer_at is not None
        indexed = False
        if summary is not None and summary.indexes_everything():
            reason = self._index(summary)
            if reason is None:
                indexed = True
            else:
                self._problems.append(f"the summary contradicts the data section ({reason}): "
                                      "it is not trusted and the data section was streamed")
                self._reset_layout()
                summary = None
        if not indexed:
            limit = self._footer_at if self._footer_at is not None else self.file_size
            self._bytes_readable = self._scan(8, limit, summary)
            reason = self._contradiction(summary) if summary is not None and not self._problems else None
            if reason is not None:
                self._problems.append(f"the summary contradicts the data section ({reason}): it is not "
                                      "trusted and the data section was streamed")
                summary = None
        if summary is not None:
            for s in summary.schemas:
                self._schemas.setdefault(s.id, s)
            for c in summary.channels:
                self._channels.setdefault(c.id, c)
        self._verified = False
        self._ranges: dict[int, tuple[int, int]] = {}
        self._counts: dict[int, int] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        crc_problem = None
        # the data-section CRC is checked where the whole data section is read (streaming, verify)
        # and before chunks that carry no CRC of their own are trusted; an indexed open reads only
        # CRC-checked chunks (the check would cost +18 % on read+decode, see README)
        if not indexed or verify or any(isinstance(b, _Chunk) and b.crc == 0 for b in self._blocks):
            crc_problem = self._check_data_crc()
        if (indexed and summary is not None and summary.counts is not None and not verify
                and not self._problems and crc_problem is None):
            self._counts = dict(summary.counts)
            if summary.message_count:
                self._first_ns, self._last_ns = summary.start_ns, summary.end_ns
        else:
            self._verify(crc_problem)
            if summary is not None and summary.counts is not None and not self._problems:
                said = {c: n for c, n in summary.counts.items() if n}
                if said != {c: n for c, n in self._counts.items() if n}:
                    self._problems.append(
                        f"the summary's statistics ({summary.message_count} messages) contradict the "
                        f"data section ({self.message_count} messages): they are not trusted; the "
                        "counts are the data section's")
        if not self.complete and self.message_count == 0 and not self._metadata and not self._attachments:
            if self._problems and any(isinstance(b, _Chunk) for b in self._blocks):
                raise CorruptLogError(f"{self.path}: every chunk is damaged ({self._problems[0]})",
                                      hint="nothing is readable; the file cannot be recovered")
            raise TruncatedLogError(
                f"{self.path} ends after {self.file_size} bytes with no complete chunk: "
                "nothing is readable (killed recording?)",
                hint="record again; nothing was flushed before the recorder died")

    def _contradiction(self, summary: _Summary) -> str | None:
        """How a summary disagrees with the streamed data section (None: it does not)."""
        if summary.data_end != self._data_end_at:
            return f"it starts at byte {summary.data_end}, the data section ends at byte {self._data_end_at}"
        chunks = {b.offset: b.end for b in self._blocks if isinstance(b, _Chunk)}
        for i, chunk in enumerate(summary.chunks):
            if chunk is None:
                return f"chunk index {i} does not describe a chunk record"
            if chunks.get(chunk.offset) != chunk.end:
                return f"chunk index for byte {chunk.offset}: there is no such chunk"
        return None

    def _reset_layout(self) -> None:
        """Forget what was learnt of the data section (before streaming it instead)."""
        self._schemas: dict[int, _Schema] = {}
        self._channels: dict[int, _Channel] = {}
        self._blocks: list[_Chunk | _Loose] = []
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._attachments: list[_Attachment] = []
        self.profile = ""
        self.library = ""

    def _need(self, start: int, end: int) -> None:
        """Make file bytes [start, end) readable in ``self._mm`` (ranged read; no-op for a local file)."""
        if self._ranged is not None:
            self._ranged.need(start, end)

    def _read_summary(self) -> _Summary | None:
        """The summary section if there is a valid footer pointing at one whose CRC matches and
        whose records are summary records; sets ``_footer_at`` for a valid footer."""
        mm, size = self._mm, self.file_size
        self._need(max(0, size - 8 - _FOOTER_LEN), size)
        if size < 8 + _FOOTER_LEN + 8 or bytes(mm[size - 8:]) != MAGIC:
            return None
        fpos = size - 8 - _FOOTER_LEN
        op, length = _REC.unpack_from(mm, fpos)
        if op != OP_FOOTER or length != 20:
            self._problems.append(f"footer at byte {fpos} is damaged")
            return None
        summary_start, offset_start, crc = struct.unpack_from("<QQI", mm, fpos + 9)
        if summary_start != 0 and not 8 <= summary_start <= fpos:
            self._problems.append(f"footer at byte {fpos} is damaged (its summary offset {summary_start} "
                                  "is outside the file); the data section was streamed")
            return None
        self._footer_at = fpos
        if summary_start == 0:
            return None  # no summary section: stream the file
        self._need(summary_start - 13, fpos)
        if crc:
            got = crc32(mm[summary_start:fpos + 9 + 16])
            if got != crc:
                self._problems.append(f"summary section (bytes {summary_start}..{fpos}) is damaged "
                                      "(CRC mismatch); the data section was streamed")
                return None
        out = _Summary()
        try:
            pos = summary_start
            while pos < fpos:
                op, length = _REC.unpack_from(mm, pos)
                body, end = pos + 9, pos + 9 + length
                if end > fpos:
                    raise _Damaged("summary record runs past the footer")
                if op in _DATA_ONLY_OPS:
                    raise _Untrusted(f"a data-section record (opcode {op}) at byte {pos}")
                if op == OP_SCHEMA:
                    out.schemas.append(_parse_schema(mm, body, end))
                elif op == OP_CHANNEL:
                    out.channels.append(_parse_channel(mm, body, end))
                elif op == OP_STATISTICS:
                    _parse_statistics(mm, body, end, out)
                elif op == OP_CHUNK_INDEX:
                    out.chunks.append(_parse_chunk_index(mm, body, end))
                elif op == OP_METADATA_INDEX:
                    out.metadata.append(_parse_metadata_index(mm, body, end))
                elif op == OP_ATTACHMENT_INDEX:
                    out.attachments.append(_parse_attachment_index(mm, body, end))
                pos = end
        except _Untrusted as err:
            self._problems.append(f"the summary section holds {err}: it is not trusted and the data "
                                  "section was streamed")
            return None
        except (_Damaged, struct.error, UnicodeDecodeError) as err:
            self._problems.append(f"summary section is damaged ({err}); data section was streamed")
            return None
        # the data section ends with a DataEnd record (13 bytes) right before the summary
        out.data_end = summary_start
        if summary_start >= 13 and mm[summary_start - 13] == OP_DATA_END:
            out.data_end = summary_start - 13
        return out

    def _index(self, summary: _Summary) -> str | None:
        """Take the data section's layout from a summary that indexes everything: read only the
        header, the metadata records and (local file) each chunk's header, which must match its
        index. Returns None, or how the summary contradicts the data section."""
        mm = self._mm
        self._need(summary.data_end, summary.data_end + 13)
        if summary.data_end + 13 > len(mm) or mm[summary.data_end] != OP_DATA_END:
            return f"no DataEnd record at byte {summary.data_end}, where the summary starts"
        self._data_end_at = summary.data_end
        self._blocks.extend(c for c in summary.chunks if c is not None)
        if self._ranged is None:  # cheap on a mapped file; a ranged one checks each when read
            for chunk in self._blocks:
                assert isinstance(chunk, _Chunk)
                reason = self._chunk_header_mismatch(chunk)
                if reason is not None:
                    return f"chunk index for byte {chunk.offset}: {reason}"
        self._attachments.extend(sorted((a for a in summary.attachments if a is not None),
                                        key=lambda a: a.offset))
        pos, op = 8, OP_HEADER
        try:
            self._need(pos, pos + 9)
            op, length = _REC.unpack_from(mm, pos)
            if op == OP_HEADER:
                if pos + 9 + length > summary.data_end:
                    raise _Damaged("record runs past the data section")
                self._need(pos + 9, pos + 9 + length)
                self.profile, self.library = _parse_header(mm, pos + 9, pos + 9 + length)
        except (_Damaged, struct.error, UnicodeDecodeError) as err:
            self._problems.append(f"record (opcode {op}) at byte {pos} is damaged: {err}")
        for pos, length, name in sorted(summary.metadata):
            op = OP_METADATA
            try:
                self._need(pos, pos + length)
                op, body_len = _REC.unpack_from(mm, pos)
                if op != OP_METADATA or 9 + body_len != length:
                    raise _Damaged("it does not match the summary's metadata index")
                record = _parse_metadata(mm, pos + 9, pos + length)
                if record[0] != name:
                    raise _Damaged(f"its name {record[0]!r} is not the indexed {name!r}")
                self._metadata.append(record)
            except (_Damaged, struct.error, UnicodeDecodeError) as err:
                self._problems.append(f"record (opcode {op}) at byte {pos} is damaged: {err}")
        self._bytes_readable = summary.data_end
        return None

    def _scan(self, pos: int, limit: int, summary: _Summary | None) -> int:
        """Walk the data section's records; returns where the readable data ends."""
        mm = self._mm
        last_chunk: _Chunk | None = None
        good_end = pos
        cap = limits().chunk_bytes
        while pos < limit:
            if pos + 9 > limit:
                break
            self._need(pos, pos + 9)
            op, length = _REC.unpack_from(mm, pos)
            end = pos + 9 + length
            if op == 0 or op > 0x7F or end > limit:
                nxt = self._resync(pos, limit, summary)
                if nxt is None:
                    if self.complete or op == 0 or op > 0x7F:
                        self._problems.append(f"bytes {pos}..{limit} are not readable MCAP records")
                    break
                self._problems.append(f"bytes {pos}..{nxt} are damaged and were skipped")
                pos = nxt
                continue
            body = pos + 9
            if op != OP_CHUNK and length > cap:  # a chunk's size is checked when it is decompressed
                self._problems.append(f"record (opcode {op}) at bytes {pos}..{end} is {length} bytes, more than "
                                      f"the {cap} bytes one record may hold, and was skipped ({raise_hint('chunk_mb')})")
                pos = good_end = end
                continue
            self._need(body, min(end, body + 512) if op == OP_CHUNK else end)  # a chunk: its header
            try:
                if op == OP_CHUNK:
                    last_chunk = _parse_chunk(mm, pos, body, end)
                    self._blocks.append(last_chunk)
                elif op == OP_MESSAGE_INDEX:
                    if last_chunk is not None:
                        (cid,) = _U16.unpack_from(mm, body)
                        (nbytes,) = _U32.unpack_from(mm, body + 2)
                        if last_chunk.counts is None:
                            last_chunk.counts = {}
                        last_chunk.counts[cid] = last_chunk.counts.get(cid, 0) + nbytes // 16
                elif op == OP_MESSAGE:
                    if length < _MSG.size:
                        raise _Damaged("message record shorter than its fields")
                    cid, _seq, log_ns, _pub = _MSG.unpack_from(mm, body)
                    self._blocks.append(_Loose(pos, end, log_ns, log_ns, cid))
                elif op == OP_SCHEMA:
                    s = _parse_schema(mm, body, end)
                    self._schemas.setdefault(s.id, s)
                elif op == OP_CHANNEL:
                    c = _parse_channel(mm, body, end)
                    self._channels.setdefault(c.id, c)
                elif op == OP_METADATA:
                    self._metadata.append(_parse_metadata(mm, body, end))
                elif op == OP_ATTACHMENT:
                    self._attachments.append(_parse_attachment(mm, pos, body, end))
                elif op == OP_HEADER:
                    self.profile, self.library = _parse_header(mm, body, end)
                elif op in (OP_DATA_END, OP_FOOTER):
                    if op == OP_DATA_END:
                        self._data_end_at = pos
                    good_end = pos
                    break
            except (_Damaged, struct.error, UnicodeDecodeError) as err:
                self._problems.append(f"record (opcode {op}) at bytes {pos}..{end} is damaged: {err}")
            pos = end
            good_end = end
        return good_end

    def _check_data_crc(self) -> str | None:
        """Check the data section against DataEnd's CRC (the only check of records outside
        chunks: header, schemas, channels, metadata, messages). Messages no CRC vouches for (outside
        chunks, or in chunks without a CRC) are dropped, with their byte ranges, when the data
        section is damaged or could not be walked to its DataEnd. Returns the problem (for the
        caller to report after what the chunks' own CRCs find), None if there is none."""
        if self._data_crc_checked:
            return None
        self._data_crc_checked = True
        end = self._data_end_at
        why = None
        if end is not None:
            self._need(end, end + 13)
            (want,) = _U32.unpack_from(self._mm, end + 9)
            if want:
                self._need(0, end)
                with memoryview(self._mm) as view:
                    got = crc32(view[:end])
                if got != want:
                    why = (f"the data section (bytes 0..{end}) does not match the CRC in its DataEnd "
                           f"record (damaged)")
        elif self.complete:
            why = (f"the data section could not be walked to its DataEnd record: bytes "
                   f"{self._bytes_readable}..{self._footer_at} are damaged")
        if why is None:
            return None
        dropped = [b for b in self._blocks if isinstance(b, _Loose) or (b.crc == 0 and not b.bad)]
        if not dropped:
            return f"{why}; records outside chunks (schemas, channels, metadata) are unverified"
        keep = set(map(id, dropped))
        self._blocks = [b for b in self._blocks if id(b) not in keep]
        spans = _spans((b.offset, b.end) for b in dropped)
        shown = ", ".join(f"{a}..{b}" for a, b in spans[:5]) + (" ..." if len(spans) > 5 else "")
        lost: dict[int, int] = {}
        for b in dropped:
            for cid, n in ({b.channel_id: 1} if isinstance(b, _Loose) else b.counts or {}).items():
                lost[cid] = lost.get(cid, 0) + n
        return (f"{why}: {len(dropped)} records of messages no other CRC covers (bytes {shown}) "
                f"cannot be verified and were dropped{self._lost_text(lost)}")

    def _resync(self, pos: int, limit: int, summary: _Summary | None) -> int | None:
        """The offset of the next plausible chunk after a damaged record, if any."""
        if summary is not None:
            later = [o for o in summary.chunk_offsets if o > pos]
            return min(later) if later else None
        self._need(pos, limit)
        best: int | None = None
        for comp in (b"lz4", b"zstd", b""):
            if not comp:
                continue
            needle = _U32.pack(len(comp)) + comp
            hit = self._mm.find(needle, pos + 1, limit)
            while hit != -1:
                start = hit - 37  # opcode+len (9), start, end, size (24), crc (4)
                if start > pos and _plausible_chunk(self._mm, start, limit):
                    best = start if best is None else min(best, start)
                    break
                hit = self._mm.find(needle, hit + 1, limit)
        return best

    def _verify(self, crc_problem: str | None = None) -> None:
        """Decompress every chunk: exact counts, time range, bad chunks, channels in chunks; check
        the data section's (``crc_problem``: already checked) and every attachment's CRC."""
        crc_problem = self._check_data_crc() or crc_problem
        counts: dict[int, int] = {}
        ranges: dict[int, tuple[int, int]] = {}
        first: int | None = None
        last: int | None = None
        good_end = 8
        for block in self._blocks:
            try:
                msgs = list(self._block_messages(block, None, record_defs=True))
            except _Damaged:
                continue
            good_end = max(good_end, block.end)
            for cid, log_ns, *_ in msgs:
                counts[cid] = counts.get(cid, 0) + 1
                lo, hi = ranges.get(cid, (log_ns, log_ns))
                ranges[cid] = (min(lo, log_ns), max(hi, log_ns))
                first = log_ns if first is None else min(first, log_ns)
                last = log_ns if last is None else max(last, log_ns)
        self._counts, self._first_ns, self._last_ns = counts, first, last
        self._ranges = ranges
        if crc_problem is not None:
            self._problems.append(crc_problem)
        for att in self._attachments:
            try:
                self._attachment_data(att)
            except CorruptLogError as err:
                self._problems.append(f"attachment at bytes {att.offset}..{att.record_end}: {err.what}")
        if not self.complete:
            # a killed file: data ends after the last intact block (or the last metadata)
            tail = [a.record_end for a in self._attachments]
            self._bytes_readable = max([good_end, *tail]) if self._blocks else self._bytes_readable
        self._verified = True

    # --- block decoding ---------------------------------------------------------------------
    def _chunk_records(self, chunk: _Chunk) -> bytes | memoryview:
        """The chunk's records, decompressed and CRC-checked. An uncompressed chunk is a view of
        the mapped file (its messages are copied out once, when decoded)."""
        if chunk.bad:
            raise _Damaged(chunk.bad)
        if chunk.crc is None:
            self._read_chunk_header(chunk)
        records: bytes | memoryview
        cap = limits().chunk_bytes
        if chunk.uncompressed_size > cap or chunk.data_len > cap:
            self._mark_bad(chunk, f"it claims {chunk.uncompressed_size} bytes uncompressed, more than the "
                                  f"{cap} bytes one chunk may hold ({raise_hint('chunk_mb')})")
            raise _Damaged(chunk.bad)
        try:
            if chunk.compression == "":
                self._need(chunk.data_start, chunk.data_start + chunk.data_len)
                self._release_view(chunk.data_start, chunk.data_start + chunk.data_len)
                records = memoryview(self._mm)[chunk.data_start:chunk.data_start + chunk.data_len]
            elif chunk.compression == "lz4":
                raw = self._read_bytes(chunk.data_start, chunk.data_len)
                # never more than the chunk claims (+1 to see a lie): lz4's own decompress would
                # allocate what the frame header says, or grow without end
                records = lz4.frame.LZ4FrameDecompressor().decompress(raw, max_length=chunk.uncompressed_size + 1)
            elif chunk.compression == "zstd":
                raw = self._read_bytes(chunk.data_start, chunk.data_len)
                records = _unzstd(raw, chunk.uncompressed_size)
            else:
                raise _Damaged(f"unsupported compression {chunk.compression!r}")
        except _Damaged as err:
            self._mark_bad(chunk, str(err))
            raise
        except Exception as err:  # noqa: BLE001 - any decompressor failure means damage
            self._mark_bad(chunk, f"cannot decompress ({type(err).__name__})")
            raise _Damaged(chunk.bad) from None
        if len(records) != chunk.uncompressed_size:
            self._mark_bad(chunk, "wrong uncompressed size")
            raise _Damaged(chunk.bad)
        if chunk.crc and crc32(records) != chunk.crc:
            self._mark_bad(chunk, "CRC mismatch")
            raise _Damaged(chunk.bad)
        return records

    def _release_view(self, start: int, end: int) -> None:
        """Drop the mapped pages of the previous uncompressed chunk from this process (a local
        file only): reading a long log through the map would otherwise keep every page it
        touched resident, so memory would grow with the log. The data stays valid (a later
        access faults it in again from the page cache)."""
        prev, self._viewed = self._viewed, (start, end)
        if prev is None or self._ranged is not None or not hasattr(self._mm, "madvise"):
            return
        lo = prev[0] - prev[0] % mmap.PAGESIZE
        hi = min(prev[1], start - start % mmap.PAGESIZE) if prev[0] < start else prev[1]
        if hi > lo:
            with contextlib.suppress(OSError, ValueError):
                self._mm.madvise(mmap.MADV_DONTNEED, lo, hi - lo)

    def _read_bytes(self, start: int, n: int) -> bytes:
        """A copy of file bytes ``[start, start + n)`` (fewer at the end of the file): one
        ``pread`` for a local file, else a slice of the (ranged) mapping."""
        if self._ranged is None and _PREAD is not None:
            data = _PREAD(self._file.fileno(), n, start)
            if len(data) == n:
                return data
        self._need(start, start + n)
        return bytes(self._mm[start:start + n])

    def _read_chunk_header(self, chunk: _Chunk) -> None:
        """Fetch a chunk known from its ChunkIndex (one ranged read of the whole record), check
        its header against the index and take its CRC from it."""
        reason = self._chunk_header_mismatch(chunk)
        if reason is not None:
            self._mark_bad(chunk, reason)
            raise _Damaged(chunk.bad)

    def _chunk_header_mismatch(self, chunk: _Chunk) -> str | None:
        """Why the chunk record at ``chunk.offset`` is not the one its index describes (None: it
        is, and its CRC is taken from it)."""
        self._need(chunk.offset, min(chunk.end, chunk.offset + 512))
        # a local file's header is read with one small pread, not through the map: touching the
        # map faults in (and keeps resident) a window of pages around every chunk's header
        base = chunk.offset if self._ranged is None and _PREAD is not None else 0
        buf = self._read_bytes(chunk.offset, min(chunk.end - chunk.offset, 512)) if base else self._mm
        try:
            op, length = _REC.unpack_from(buf, chunk.offset - base)
            if op != OP_CHUNK or chunk.offset + 9 + length != chunk.end:
                return "not the chunk record its index points at"
            got = _parse_chunk(buf, chunk.offset, chunk.offset + 9 - base, chunk.end - base)
            got.data_start += base
        except (struct.error, UnicodeDecodeError, _Damaged) as err:
            return f"header unreadable: {err}"
        # the layout must match; the log times are the index's (the summary is CRC-checked, the
        # chunk header is not, and the records themselves are checked by the chunk's CRC)
        if ((got.compression, got.uncompressed_size, got.data_start, got.data_len)
                != (chunk.compression, chunk.uncompressed_size, chunk.data_start, chunk.data_len)):
            return "header does not match its chunk index"
        chunk.crc = got.crc
        return None

    def _mark_bad(self, chunk: _Chunk, reason: str) -> None:
        chunk.bad = reason
        self._problems.append(
            f"chunk at byte {chunk.offset} (log time {chunk.start_ns}..{chunk.end_ns} ns) "
            f"is damaged ({reason}) and was skipped{self._lost_text(chunk.counts or {})}")

    def _lost_text(self, counts: dict[int, int]) -> str:
        """``'; lost 3 on /camera/image/compressed, ...'`` (empty without counts)."""
        per_topic = ", ".join(
            f"{n} on {self._channels[c].topic if c in self._channels else f'channel {c}'}"
            for c, n in counts.items() if n)
        return f"; lost {per_topic}" if per_topic else ""

    def _block_messages(self, block: _Chunk | _Loose, channel_ids: Container[int] | None,
                        record_defs: bool = False) -> list[_Record]:
        """(channel id, log ns, publish ns, sequence, data) of one block's messages on
        ``channel_ids`` (None: all), in file order; ``data`` is a view of the chunk's records.
        Raises _Damaged (and marks the chunk bad) if the block cannot be read."""
        if isinstance(block, _Loose):
            self._need(block.offset, block.end)
            body = block.offset + 9
            cid, seq, log_ns, pub = _MSG.unpack_from(self._mm, body)
            if channel_ids is None or cid in channel_ids:
                return [(cid, log_ns, pub, seq, bytes(self._mm[body + 22:block.end]))]
            return []
        records = self._chunk_records(block)
        view = memoryview(records)  # no copy: payloads are slices of it
        parsed: list[_Record] = []
        append = parsed.append
        rec_at, msg_at = _REC.unpack_from, _MSG.unpack_from
        pos, n = 0, len(records)
        try:
            while pos + 9 <= n:
                op, length = rec_at(records, pos)
                end = pos + 9 + length
                if end > n:
                    raise _Damaged("record runs past the end of the chunk")
                if op == OP_MESSAGE:
                    cid, seq, log_ns, pub = msg_at(records, pos + 9)
                    if channel_ids is None or cid in channel_ids:
                        append((cid, log_ns, pub, seq, view[pos + 31:end]))
                elif record_defs and op == OP_SCHEMA:
                    s = _parse_schema(records, pos + 9, end)
                    self._schemas.setdefault(s.id, s)
                elif record_defs and op == OP_CHANNEL:
                    c = _parse_channel(records, pos + 9, end)
                    self._channels.setdefault(c.id, c)
                pos = end
        except (struct.error, UnicodeDecodeError) as err:
            self._mark_bad(block, f"unparsable records ({err})")
            raise _Damaged(block.bad) from None
        except _Damaged as err:
            self._mark_bad(block, str(err))
            raise
        return parsed

    # --- public: facts ----------------------------------------------------------------------
    @property
    def status(self) -> LogStatus:
        return LogStatus(
            complete=self.complete, message_count=self.message_count,
            first_log_time_ns=self._first_ns, last_log_time_ns=self._last_ns,
            bytes_readable=self._bytes_readable, file_size=self.file_size,
            problems=tuple(self._problems), verified=self._verified)

    def verify(self) -> LogStatus:
        """Decompress and CRC-check every chunk now; returns the updated status."""
        if not self._verified:
            self._verify()
        return self.status

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def counts(self) -> dict[str, int]:
        """Readable messages per topic (topics with several channels are summed)."""
        out: dict[str, int] = {}
        for cid, ch in sorted(self._channels.items()):
            out[ch.topic] = out.get(ch.topic, 0) + self._counts.get(cid, 0)
        return out

    def topics(self) -> tuple[TopicInfo, ...]:
        infos: dict[str, TopicInfo] = {}
        for cid, ch in sorted(self._channels.items()):
            schema = self._schemas.get(ch.schema_id)
            name = schema.name if schema else ""
            enc = schema.encoding if schema else ""
            prev = infos.get(ch.topic)
            count = self._counts.get(cid, 0) + (prev.count if prev else 0)
            infos[ch.topic] = TopicInfo(ch.topic, name, enc, ch.message_encoding, count,
                                        self._codec(cid) is not None)
        return tuple(infos.values())

    def topic_time_ranges_ns(self) -> dict[str, tuple[int, int]]:
        """(first, last) log time per topic; computed by :meth:`verify` (called if needed)."""
        if not self._verified:
            self._verify()
        out: dict[str, tuple[int, int]] = {}
        for cid, (lo, hi) in self._ranges.items():
            topic = self._channels[cid].topic if cid in self._channels else f"channel {cid}"
            a, b = out.get(topic, (lo, hi))
            out[topic] = (min(a, lo), max(b, hi))
        return out

    def time_range_ns(self) -> tuple[int, int] | None:
        """(first, last) log time of the readable messages, None if there are none."""
        if self._first_ns is None or self._last_ns is None:
            return None
        return (self._first_ns, self._last_ns)

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a repeated name: the last one wins)."""
        return {name: dict(values) for name, values in self._metadata}

    def metadata_records(self) -> list[tuple[str, dict[str, str]]]:
        return [(name, dict(values)) for name, values in self._metadata]

    def attachments(self) -> tuple[AttachmentInfo, ...]:
        return tuple(a.info for a in self._attachments)

    def attachment(self, name: str) -> bytes | None:
        """The bytes of the (last) attachment called ``name``; CorruptLogError if damaged."""
        for att in reversed(self._attachments):
            if att.info.name == name:
                return self._attachment_data(att)
        return None

    def _attachment_data(self, att: _Attachment) -> bytes:
        cap = limits().chunk_bytes
        if att.record_end - att.offset > cap:
            raise CorruptLogError(f"attachment {att.info.name} in {self.path} is {att.info.size_bytes} bytes, "
                                  f"more than the {cap} bytes one record may hold", hint=raise_hint("chunk_mb"))
        self._need(att.offset, att.record_end)
        try:
            op, _ = _REC.unpack_from(self._mm, att.offset)
            if op != OP_ATTACHMENT:
                raise _Damaged("not an attachment record")
            got = _parse_attachment(self._mm, att.offset, att.offset + 9, att.record_end)
        except (_Damaged, struct.error, UnicodeDecodeError) as err:
            raise CorruptLogError(f"attachment {att.info.name} in {self.path} is damaged ({err})",
                                  hint="re-attach it from its source") from None
        if (got.info, got.data_start) != (att.info, att.data_start):
            raise CorruptLogError(f"attachment {att.info.name} in {self.path} is damaged "
                                  "(its record does not match the summary's index)",
                                  hint="re-attach it from its source")
        data = bytes(self._mm[att.data_start:att.data_start + att.info.size_bytes])
        (crc,) = _U32.unpack_from(self._mm, att.record_end - 4)
        if crc and crc32(self._mm[att.offset + 9:att.record_end - 4]) != crc:
            raise CorruptLogError(f"attachment {att.info.name} in {self.path} is damaged (CRC mismatch)",
                                  hint="re-attach it from its source")
        return data

    def run_info(self) -> dict[str, str]:
        """The ``sanav.run`` metadata (empty if the log has none)."""
        return self.metadata().get(t.METADATA_RUN, {})

    def config(self) -> PipelineConfig:
        """The PipelineConfig recorded in ``sanav.config``."""
        flat = self.metadata().get(t.METADATA_CONFIG)
        if flat is None:
            raise BadInputError(f"{self.path} has no {t.METADATA_CONFIG} metadata",
                                hint="it was not written by sanav; give parameters with --set")
        try:
            return unflatten_config(flat)
        except ConfigError as err:
            raise BadInputError(f"{t.METADATA_CONFIG} in {self.path}: {err.what}",
                                hint="the log was written by another version of sanav-replay") from None

    def calibration_bytes(self) -> bytes | None:
        """The ``calibration.json`` attachment (Calibration.to_json() bytes), None if absent."""
        return self.attachment(t.ATTACHMENT_CALIBRATION)

    def schema_of(self, topic: str) -> tuple[str, str, bytes, str] | None:
        """(schema name, schema encoding, schema data, message encoding) of a topic."""
        for ch in self._channels.values():
            if ch.topic == topic:
                s = self._schemas.get(ch.schema_id)
                return (s.name, s.encoding, s.data, ch.message_encoding) if s else ("", "", b"", ch.message_encoding)
        return None

    def channel_topics(self) -> dict[int, str]:
        """Topic of every known channel, by channel id."""
        return {cid: ch.topic for cid, ch in sorted(self._channels.items())}

    def channel_metadata(self, topic: str) -> dict[str, str]:
        for ch in self._channels.values():
            if ch.topic == topic:
                return dict(ch.metadata)
        return {}

    # --- public: messages -------------------------------------------------------------------
    def raw_messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                     end_ns: int | None = None) -> Iterator[RawMessage]:
        """Undecoded messages in log-time order; ``start_ns <= log_time < end_ns``.

        Damaged chunks met on the way are skipped and added to ``status.problems``.
        """
        channels = self._channels
        for cid, log_ns, pub, seq, data in self._ordered(topics, start_ns, end_ns):
            yield RawMessage(cid, channels[cid].topic, log_ns, pub, seq, bytes(data))

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[LogMessage]:
        """Typed messages in log-time order (sanav topics as dataclasses, others ForeignMessage)."""
        # per channel: (topic, specialised decoder or None, codec or None)
        decoders: dict[int, tuple[str, Callable[[bytes | memoryview], Any] | None, TopicCodec | None]] = {}
        for cid, log_ns, pub, _seq, data in self._ordered(topics, start_ns, end_ns):
            entry = decoders.get(cid)
            if entry is None:
                codec = self._codec(cid)
                if cid in self._schema_errors:  # a sanav topic whose schema failed the check
                    raise self._schema_errors[cid]
                entry = (self._channels[cid].topic, codec.fast_decode if codec else None, codec)
                decoders[cid] = entry
            topic, fast, codec = entry
            msg = fast(data) if fast is not None else None
            if msg is None:
                if codec is None:
                    ch = self._channels[cid]
                    schema = self._schemas.get(ch.schema_id)
                    msg = ForeignMessage(schema.name if schema else "", ch.message_encoding, bytes(data))
                else:
                    msg = codec.decode(data, where=f" on {topic} at log time {log_ns}")
            yield LogMessage(topic, log_ns, msg, pub)

    def _ordered(self, topics: Iterable[str] | None, start_ns: int | None,
                 end_ns: int | None) -> Iterator[_Record]:
        """The messages of known channels in log-time order (ties: block offset, then file order),
        ``start_ns <= log_time < end_ns``; damaged blocks are skipped (and reported).

        Blocks are visited by (start time, offset); a block's messages wait in a heap until no
        later block can start before them. The common case skips the heap: a block whose
        messages are in time order and all earlier than the next block's start, met with an
        empty heap, is yielded as it is (the heap would give the same order).
        """
        wanted = None if topics is None else set(topics)
        ids = None if wanted is None else {c for c, ch in self._channels.items() if ch.topic in wanted}
        blocks = [b for b in self._blocks
                  if (start_ns is None or b.end_ns >= start_ns) and (end_ns is None or b.start_ns < end_ns)
                  and not (isinstance(b, _Chunk) and ids is not None and b.counts is not None
                           and not any(b.counts.get(c) for c in ids))]
        blocks.sort(key=lambda b: (b.start_ns, b.offset))
        # channel ids to keep: the wanted ones, else every channel known when the block is read
        keep: Container[int] = self._channels if ids is None else ids
        heap: list[tuple[int, int, int, _Record]] = []
        serial = 0
        for i, block in enumerate(blocks):
            while heap and heap[0][0] < block.start_ns:
                yield heapq.heappop(heap)[3]
            try:
                records = self._block_messages(block, keep)
            except _Damaged:
                continue
            if start_ns is not None or end_ns is not None:
                lo = -1 if start_ns is None else start_ns
                records = [r for r in records if lo <= r[1] and (end_ns is None or r[1] < end_ns)]
            if not records:
                continue
            if not heap:
                times = [r[1] for r in records]
                if (times[-1] < blocks[i + 1].start_ns if i + 1 < len(blocks) else True) and times == sorted(times):
                    yield from records
                    continue
            for r in records:
                serial += 1
                heapq.heappush(heap, (r[1], block.offset, serial, r))
        while heap:
            yield heapq.heappop(heap)[3]

    def _codec(self, cid: int) -> TopicCodec | None:
        if cid in self._codecs:
            return self._codecs[cid]
        codec = None
        ch = self._channels.get(cid)
        spec = t.TOPIC_BY_NAME.get(ch.topic) if ch else None
        schema = self._schemas.get(ch.schema_id) if ch else None
        if (ch and spec and schema and schema.name == spec.msgtype
                and schema.encoding == t.SCHEMA_ENCODING and ch.message_encoding == t.MESSAGE_ENCODING):
            try:
                codec = TopicCodec(spec.dataclass, schema.name, schema.data.decode())
            except UnicodeDecodeError as err:
                self._schema_errors[cid] = SchemaError(
                    f"the schema of {ch.topic} ({schema.name}) is not UTF-8 text "
                    f"(byte {err.start})", hint="the log is damaged or hostile; its messages cannot be decoded")
            except SchemaError as err:
                self._schema_errors[cid] = SchemaError(f"{ch.topic}: {err.what}", hint=err.hint)
            except ValueError as err:
                self._schema_errors[cid] = SchemaError(f"the schema of {ch.topic} is unusable: {err}",
                                                       hint="the log is damaged or hostile")
        elif ch and spec:
            got = f"{schema.name} ({schema.encoding})" if schema else "no schema"
            self._schema_errors[cid] = SchemaError(
                f"{ch.topic} holds {got} messages in {ch.message_encoding or 'no'} encoding, "
                f"not {spec.msgtype} in {t.MESSAGE_ENCODING}",
                hint="sanav reads its own topics only with their own types; rename the topic in the writer")
        self._codecs[cid] = codec
        return codec

    # --- closing ----------------------------------------------------------------------------
    def close(self) -> None:
        mm = getattr(self, "_mm", None)
        if mm is not None:
            with contextlib.suppress(BufferError):  # views still alive: the GC closes it
                mm.close()
            self._mm = None
        if self._ranged is None:
            self._file.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


# --- record parsers ---------------------------------------------------------------------------
# The fields of every record but Chunk and Message are parsed by the `mcap` package's record
# classes (mcap.records.*.read) over a strict stream: a field that runs past its record is
# damage, bytes after the known fields are padding (valid: later format versions add fields).
class _StrictStream(ReadDataStream):
    """mcap's ReadDataStream over one record body; a short read raises _Damaged (the library's
    own stream returns what is left without complaint)."""

    def read(self, length: int) -> bytes:
        try:
            data = super().read(length)
        except EndOfFile:
            raise _Damaged("a field runs past the end of its record") from None
        if len(data) != length:
            raise _Damaged("a field runs past the end of its record")
        return data


_LibRecord = TypeVar("_LibRecord")


def _lib_read(kind: Callable[[ReadDataStream], _LibRecord], buf: Any, pos: int, end: int) -> tuple[_LibRecord, int]:
    """(record, bytes its known fields take) of the record body ``buf[pos:end]``."""
    stream = _StrictStream(io.BytesIO(bytes(buf[pos:end])))
    return kind(stream), stream.count


def _parse_header(buf: Any, pos: int, end: int) -> tuple[str, str]:
    header, _ = _lib_read(mr.Header.read, buf, pos, end)
    return header.profile, header.library


def _parse_schema(buf: Any, pos: int, end: int) -> _Schema:
    s, _ = _lib_read(mr.Schema.read, buf, pos, end)
    return _Schema(s.id, s.name, s.encoding, bytes(s.data))


def _parse_channel(buf: Any, pos: int, end: int) -> _Channel:
    c, _ = _lib_read(mr.Channel.read, buf, pos, end)
    return _Channel(c.id, c.schema_id, c.topic, c.message_encoding, dict(c.metadata))


def _parse_metadata(buf: Any, pos: int, end: int) -> tuple[str, dict[str, str]]:
    md, _ = _lib_read(mr.Metadata.read, buf, pos, end)
    return md.name, dict(md.metadata)


def _parse_attachment(buf: Any, offset: int, pos: int, end: int) -> _Attachment:
    a, used = _lib_read(mr.Attachment.read, buf, pos, end)
    crc_end = pos + used  # the CRC is the last known field
    data_start = crc_end - 4 - len(a.data)
    return _Attachment(AttachmentInfo(a.name, a.media_type, a.log_time, a.create_time, len(a.data)),
                       offset, crc_end, data_start)


def _parse_statistics(buf: Any, pos: int, end: int, out: _Summary) -> None:
    st, _ = _lib_read(mr.Statistics.read, buf, pos, end)
    out.message_count = st.message_count
    out.record_counts = (st.schema_count, st.channel_count, st.attachment_count, st.metadata_count,
                         st.chunk_count)
    out.start_ns, out.end_ns = st.message_start_time, st.message_end_time
    out.counts = dict(st.channel_message_counts)


def _parse_metadata_index(buf: Any, pos: int, end: int) -> tuple[int, int, str]:
    mi, _ = _lib_read(mr.MetadataIndex.read, buf, pos, end)
    return mi.offset, mi.length, mi.name


def _parse_chunk(buf: Any, offset: int, pos: int, end: int) -> _Chunk:
    """Own parser (not mcap.records.Chunk.read, which copies the compressed records): the
    header fields, and where the records are in the file."""
    start_ns, end_ns, size, crc = _CHUNK.unpack_from(buf, pos)
    (n,) = _U32.unpack_from(buf, pos + 28)
    p = pos + 32 + n
    if p + 8 > end:
        raise _Damaged("chunk header runs past its record")
    comp = bytes(buf[pos + 32:p]).decode("utf-8")
    (n,) = _U64.unpack_from(buf, p)
    if p + 8 + n > end:
        raise _Damaged("chunk records run past the chunk record")
    return _Chunk(offset, end, start_ns, end_ns, comp, size, crc, p + 8, n)


def _parse_chunk_index(buf: Any, pos: int, end: int) -> _Chunk | None:
    """A chunk known from its ChunkIndex record alone (its CRC is read with the chunk); None if
    the index is inconsistent. Its per-channel counts come from the lengths of its MessageIndex
    records, which follow the chunk back to back: each is opcode+length (9), channel id (2),
    array length (4) and 16 bytes per message (counts stay unknown if they are padded)."""
    ci, _ = _lib_read(mr.ChunkIndex.read, buf, pos, end)
    offset, chunk_end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
    data_start = offset + 9 + _CHUNK.size + 4 + len(ci.compression.encode()) + 8
    if data_start + ci.compressed_size > chunk_end:
        return None
    chunk = _Chunk(offset, chunk_end, ci.message_start_time, ci.message_end_time, ci.compression,
                   ci.uncompressed_size, None, data_start, ci.compressed_size)
    starts = sorted(ci.message_index_offsets.items(), key=lambda kv: kv[1])
    bounds = [o for _, o in starts[1:]] + ([chunk_end + ci.message_index_length] if starts else [])
    counts: dict[int, int] = {}
    for (cid, start), stop in zip(starts, bounds, strict=True):
        n_bytes = stop - start - 15
        if start < chunk_end or n_bytes < 0 or n_bytes % 16:
            return chunk  # counts stay unknown: the summary does not index everything
        counts[cid] = n_bytes // 16
    chunk.counts = counts
    return chunk


def _parse_attachment_index(buf: Any, pos: int, end: int) -> _Attachment | None:
    """An attachment known from its AttachmentIndex record (read when its bytes are asked for);
    None if the index is inconsistent."""
    ai, _ = _lib_read(mr.AttachmentIndex.read, buf, pos, end)
    # record: opcode+length (9), log and create time (16), name, media type, data length (8), data, crc (4)
    data_start = ai.offset + 9 + 16 + 4 + len(ai.name.encode()) + 4 + len(ai.media_type.encode()) + 8
    if data_start + ai.data_size + 4 > ai.offset + ai.length:
        return None
    info = AttachmentInfo(ai.name, ai.media_type, ai.log_time, ai.create_time, ai.data_size)
    return _Attachment(info, ai.offset, data_start + ai.data_size + 4, data_start)


def _unzstd(raw: bytes, size: int) -> bytes:
    """A zstd chunk's records, at most ``size + 1`` bytes (one more shows that the chunk lies
    about its size). One-shot when the frame header states exactly ``size``; else streamed, as
    the one-shot call allocates whatever the frame header claims."""
    if zstandard.frame_content_size(raw) == size:
        return zstandard.ZstdDecompressor().decompress(raw)  # type: ignore[no-any-return]
    reader = zstandard.ZstdDecompressor().stream_reader(raw, read_across_frames=True)
    parts: list[bytes] = []
    got = 0
    while got <= size:
        part = reader.read(size + 1 - got)
        if not part:
            break
        parts.append(part)
        got += len(part)
    return b"".join(parts)


def _plausible_chunk(buf: Any, start: int, limit: int) -> bool:
    try:
        op, length = _REC.unpack_from(buf, start)
        if op != OP_CHUNK or start + 9 + length > limit:
            return False
        _parse_chunk(buf, start, start + 9, start + 9 + length)
        return True
    except (_Damaged, struct.error, UnicodeDecodeError):
        return False


def open_log(path: str | os.PathLike[str], *, verify: bool = False) -> LogReader:
    """Open a log; every failure is a one-line SanavError."""
    try:
        return LogReader(path, verify=verify)
    except SanavError:
        raise
    except (OSError, ValueError) as err:
        raise BadInputError(f"cannot read {path}: {err}", hint="check the file") from None

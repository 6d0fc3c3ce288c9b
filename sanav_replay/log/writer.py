"""LogWriter: a crash-safe, chunked, compressed MCAP writer for sanav logs.

File layout (standard MCAP, profile ``ros2``)::

    magic | Header | Schema/Channel records (each before its first message, outside chunks)
          | Metadata | Attachment | Chunk + MessageIndex ... | DataEnd | Summary | Footer | magic

Crash safety: the magic and header are written (and flushed to the OS; ``fsync=True``
also to disk) when the writer opens; schemas, channels, metadata and attachments go to the
file the moment they are added; the open chunk is written out when it is
``flush_interval_s`` old — by the next ``write`` or, if the producer is idle, by a
background timer — so a process killed with SIGKILL loses at most the last
``flush_interval_s`` of messages (plus the time to compress one chunk). A killed file has
no summary; :class:`~sanav_replay.log.reader.LogReader` reads it and ``sanav recover``
completes it.

Determinism: with ``flush_clock="log_time"`` chunk boundaries depend only on the messages'
log times (no background timer), so the same inputs give the same bytes (batch simulation
on a simulated clock). ``"monotonic"`` (default) suits live recordings.

Compression: lz4 by default. Measured on 640x480 JPEG frames (~56 KB each) in 1 MiB chunks:
lz4 2.3 GB/s at ratio 0.997, zstd level 1 0.94 GB/s at 0.976, zstd 3 0.50 GB/s at 0.976;
raw file writes ran ~2 GB/s, so zstd alone would double the cost of writing for ~2 % of
space (see ``benchmarks/bench_log.py``).
"""

from __future__ import annotations

import contextlib
import os
import struct
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from sanav_replay import __version__
from sanav_replay.errors import MissingTopicError, RecorderError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.checksum import crc32
from sanav_replay.log.codec import TopicCodec
from sanav_replay.log.schemas import schema_text

if TYPE_CHECKING:
    from sanav_replay.config import PipelineConfig

MAGIC = b"\x89MCAP0\r\n"
Compression = Literal["lz4", "zstd", "none"]
FlushClock = Literal["monotonic", "log_time"]

_MSG_HEADER = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_CHUNK_HEADER = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MSG_FIXED = 2 + 4 + 8 + 8
_RETRY_COMPRESSION_EVERY = 8
"""After an incompressible chunk, the next chunks are stored uncompressed without trying."""


def flatten_config(config: PipelineConfig) -> dict[str, str]:
    """Every parameter as ``section.name`` -> string (str() of bools/ints/floats/strings)."""
    flat: dict[str, str] = {}
    for section, values in config.to_dict().items():
        for name, value in values.items():
            flat[f"{section}.{name}"] = repr(value) if isinstance(value, float) else str(value)
    return flat


def unflatten_config(flat: Mapping[str, str]) -> PipelineConfig:
    """Inverse of :func:`flatten_config`; a parameter the log predates takes the value it ran with
    (``config.ABSENT_FROM_OLDER_LOGS``). Values are coerced by PipelineConfig.from_dict; imported
    here: reading a log's summary, as `sanav info` does, never needs it, ~12 ms of import)."""
    from sanav_replay.config import ABSENT_FROM_OLDER_LOGS, PipelineConfig

    nested: dict[str, dict[str, str]] = {}
    for key, value in {**ABSENT_FROM_OLDER_LOGS, **flat}.items():
        section, _, name = key.partition(".")
        nested.setdefault(section, {})[name] = value
    return PipelineConfig.from_dict(nested)


class LogWriter:
    """Write one sanav MCAP log. Use as a context manager; ``close()`` writes the summary.

    Args:
        path: output file (overwritten: commands claim it first with
            :func:`sanav_replay.log.output.claim_output`, which refuses an existing file
            without ``--force`` and locks it for the run).
        compression: chunk compression, "lz4" (default), "zstd" or "none".
        chunk_size_bytes: a chunk is written out when its uncompressed records exceed this.
        flush_interval_s: the open chunk is written out when its first message is this old;
            None = only by size (and at close).
        flush_clock: "monotonic" (time.monotonic, plus a background timer for idle periods)
            or "log_time" (message log times; deterministic, no timer).
        fsync: also fsync the file at open, at every timed flush and at close.
        min_compression_gain: a chunk that compresses by less than this fraction is stored
            uncompressed (MCAP allows it per chunk) and the next 8 chunks are not tried: JPEG
            frames do not compress, and skipping saves the decompression on every read.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: Compression = "lz4",
        chunk_size_bytes: int = 1 << 20,
        flush_interval_s: float | None = 1.0,
        flush_clock: FlushClock = "monotonic",
        fsync: bool = False,
        zstd_level: int = 1,
        min_compression_gain: float = 0.03,
    ) -> None:
        if compression not in ("lz4", "zstd", "none"):
            raise RecorderError(f"unknown compression {compression!r}", hint="use lz4, zstd or none")
        self.path = Path(path)
        self._compression = "" if compression == "none" else compression
        self._zstd = zstandard.ZstdCompressor(level=zstd_level) if compression == "zstd" else None
        self._chunk_size = int(chunk_size_bytes)
        self._min_gain = float(min_compression_gain)
        self._skip_compression = 0
        self._interval_s = flush_interval_s
        self._flush_clock = flush_clock
        self._fsync = fsync
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as err:
            raise RecorderError(f"cannot create log {self.path}: {err.strerror}",
                                hint="check the directory exists and is writable") from None
        self._pos = 0
        self._data_crc = 0
        """CRC-32 of every byte written so far (the data section's, written into DataEnd)."""
        self._closed = False
        self._lock = threading.Lock()
        self._schemas: dict[tuple[str, str, bytes], Schema] = {}
        self._channels: dict[str, Channel] = {}
        self._codecs: dict[str, TopicCodec] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._sequence: dict[int, int] = {}
        self._message_count = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        self._reset_chunk()
        self._write_record(MAGIC)
        self._write_record(_build(Header(profile=t.PROFILE, library=f"sanav-replay/{__version__}")))
        if fsync:
            os.fsync(self._fd)
        self._timer: threading.Thread | None = None
        self._stop = threading.Event()
        if flush_interval_s is not None and flush_clock == "monotonic":
            self._timer = threading.Thread(target=self._timer_loop, name="LogWriter-flush", daemon=True)
            self._timer.start()

    # --- context manager --------------------------------------------------------------------
    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- generic writing --------------------------------------------------------------------
    def write(self, topic: str, msg: Any, log_time_ns: int) -> None:
        """Write a message dataclass on one of the sanav topics (``log_time_ns``: receive time)."""
        stamp_ns = int(getattr(msg, "stamp_ns", log_time_ns))
        codec = self._codecs.get(topic)
        if codec is None:
            spec = t.topic_spec(topic)
            if type(msg) is not spec.dataclass:
                raise MissingTopicError(
                    f"{topic} carries {spec.dataclass.__name__}, not {type(msg).__name__}")
            codec = TopicCodec(spec.dataclass, spec.msgtype, schema_text(spec.msgtype))
            self._codecs[topic] = codec
            self.register_channel(topic, spec.msgtype, t.SCHEMA_ENCODING,
                                  schema_text(spec.msgtype).encode(), t.MESSAGE_ENCODING)
        elif type(msg) is not codec.cls:
            raise MissingTopicError(f"{topic} carries {codec.cls.__name__}, not {type(msg).__name__}")
        self.write_encoded(topic, codec.encode_parts(msg), log_time_ns, publish_time_ns=stamp_ns)

    def register_channel(self, topic: str, schema_name: str, schema_encoding: str,
                         schema_data: bytes, message_encoding: str,
                         metadata: Mapping[str, str] | None = None) -> int:
        """Declare a channel (and its schema) now; returns the channel id. Idempotent per topic."""
        with self._lock:
            self._check_open()
            if topic in self._channels:
                return self._channels[topic].id
            key = (schema_name, schema_encoding, bytes(schema_data))
            schema = self._schemas.get(key)
            if schema is None:
                schema = Schema(id=len(self._schemas) + 1, name=schema_name,
                                encoding=schema_encoding, data=bytes(schema_data))
                self._schemas[key] = schema
                self._write_record(_build(schema))
            channel = Channel(id=len(self._channels) + 1, topic=topic,
                              message_encoding=message_encoding, schema_id=schema.id,
                              metadata=dict(metadata or {}))
            self._channels[topic] = channel
            self._write_record(_build(channel))
            return channel.id

    def write_encoded(self, topic: str, data: bytes | list[bytes], log_time_ns: int, *,
                      publish_time_ns: int | None = None, sequence: int | None = None) -> None:
        """Write already-encoded bytes (or a list of byte strings) on a registered channel."""
        parts = data if isinstance(data, list) else [data]
        size = sum(len(p) for p in parts)
        channel = self._channels.get(topic)
        if channel is None:
            raise MissingTopicError(f"channel {topic} is not registered",
                                    hint="call register_channel first")
        log_time_ns = int(log_time_ns)
        publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        with self._lock:
            self._check_open()
            cid = channel.id
            seq = self._sequence.get(cid, 0) if sequence is None else sequence
            self._sequence[cid] = seq + 1
            if self._chunk_msgs == 0:
                self._chunk_opened_s = time.monotonic()
                self._chunk_start_ns = log_time_ns
                self._chunk_end_ns = log_time_ns
            else:
                self._chunk_start_ns = min(self._chunk_start_ns, log_time_ns)
                self._chunk_end_ns = max(self._chunk_end_ns, log_time_ns)
            self._chunk_index.setdefault(cid, []).append((log_time_ns, self._chunk_len))
            self._chunk_parts.append(_MSG_HEADER.pack(Opcode.MESSAGE, _MSG_FIXED + size, cid,
                                                      seq, log_time_ns, publish))
            self._chunk_parts.extend(parts)
            self._chunk_len += 9 + _MSG_FIXED + size
            self._chunk_msgs += 1
            self._counts[cid] = self._counts.get(cid, 0) + 1
            self._message_count += 1
            self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
            self._end_ns = max(self._end_ns, log_time_ns)
            if self._chunk_len >= self._chunk_size or self._timed_out(log_time_ns):
                self._finalize_chunk()

    # --- typed writers, one per stream -------------------------------------------------------
    def write_frame(self, frame: m.CompressedFrame, log_time_ns: int) -> None:
        self.write(t.CAMERA_IMAGE, frame, log_time_ns)

    def write_camera_info(self, info: m.CameraInfoMsg, log_time_ns: int) -> None:
        self.write(t.CAMERA_INFO, info, log_time_ns)

    def write_obstacles(self, obstacles: m.ObstacleArrayMsg, log_time_ns: int) -> None:
        self.write(t.OBSTACLES, obstacles, log_time_ns)

    def write_obstacles_truth(self, obstacles: m.ObstacleArrayMsg, log_time_ns: int) -> None:
        self.write(t.OBSTACLES_TRUTH, obstacles, log_time_ns)

    def write_grid(self, grid: m.GridMsg, log_time_ns: int) -> None:
        self.write(t.MAP_GRID, grid, log_time_ns)

    def write_blocked_gaps(self, grid: m.GridMsg, log_time_ns: int) -> None:
        self.write(t.MAP_BLOCKED_GAPS, grid, log_time_ns)

    def write_plan(self, kind: Literal["astar", "shape_aware", "smoothed"], path: m.PathMsg,
                   log_time_ns: int) -> None:
        if kind not in t.PLAN_TOPICS:
            raise MissingTopicError(f"unknown plan kind {kind!r}", hint=f"use one of {', '.join(t.PLAN_TOPICS)}")
        self.write(t.PLAN_TOPICS[kind], path, log_time_ns)

    def write_cmd_vel(self, twist: m.TwistMsg, log_time_ns: int) -> None:
        self.write(t.CMD_VEL, twist, log_time_ns)

    def write_wheels(self, wheels: m.WheelStateMsg, log_time_ns: int) -> None:
        self.write(t.WHEELS_COMMAND, wheels, log_time_ns)

    def write_dynamixel(self, cmd: m.DynamixelMsg, log_time_ns: int) -> None:
        self.write(t.WHEELS_DYNAMIXEL, cmd, log_time_ns)

    def write_detection(self, detection: m.RobotDetectionMsg, log_time_ns: int) -> None:
        self.write(t.TRACKING_DETECTION, detection, log_time_ns)

    def write_klt(self, track: m.KltTrackMsg, log_time_ns: int) -> None:
        self.write(t.TRACKING_KLT, track, log_time_ns)

    def write_kf(self, pose: m.PoseCovMsg, log_time_ns: int) -> None:
        self.write(t.TRACKING_KF, pose, log_time_ns)

    def write_pose_estimate(self, pose: m.PoseCovMsg, log_time_ns: int) -> None:
        self.write(t.TRACKING_POSE_ESTIMATE, pose, log_time_ns)

    def write_ground_truth(self, pose: m.PoseMsg, log_time_ns: int) -> None:
        self.write(t.GROUND_TRUTH_POSE, pose, log_time_ns)

    def write_event(self, event: m.EventMsg, log_time_ns: int) -> None:
        self.write(t.EVENTS, event, log_time_ns)

    # --- metadata and attachments -----------------------------------------------------------
    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (written to the file now). Values must be strings."""
        bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise RecorderError(f"metadata {name!r}: values of {', '.join(map(str, bad))} are not strings",
                                hint="convert values with str()")
        with self._lock:
            self._check_open()
            record = _build(Metadata(name=name, metadata=dict(data)))
            self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(record), name=name))
            self._write_record(record)

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int,
                       create_time_ns: int | None = None) -> None:
        """An attachment record (written now); ``create_time_ns`` defaults to ``log_time_ns``."""
        create = int(log_time_ns if create_time_ns is None else create_time_ns)
        with self._lock:
            self._check_open()
            att = Attachment(create_time=create, log_time=int(log_time_ns), name=name,
                             media_type=media_type, data=bytes(data))
            record = _build(att)
            self._attachment_indexes.append(AttachmentIndex(
                offset=self._pos, length=len(record), log_time=att.log_time, create_time=create,
                data_size=len(att.data), name=name, media_type=media_type))
            self._write_record(record)

    def write_run_info(self, *, scenario: str, trial: int, seed: int, start_time_ns: int,
                       clock: str, source: str, software_version: str = __version__,
                       **extra: str) -> None:
        """The ``sanav.run`` metadata: scenario, trial, seed, version, start time, clock, source."""
        if clock not in t.CLOCKS:
            raise RecorderError(f"clock {clock!r} is not one of {', '.join(t.CLOCKS)}")
        info = {
            "scenario": str(scenario), "trial": str(int(trial)), "seed": str(int(seed)),
            "software_version": str(software_version), "start_time_ns": str(int(start_time_ns)),
            "clock": clock, "source": str(source),
        }
        info.update({k: str(v) for k, v in extra.items()})
        self.add_metadata(t.METADATA_RUN, info)

    def write_config(self, config: PipelineConfig) -> None:
        """The ``sanav.config`` metadata: every parameter, dotted name -> string."""
        self.add_metadata(t.METADATA_CONFIG, flatten_config(config))

    def write_calibration(self, calibration_json: str | bytes, log_time_ns: int) -> None:
        """The calibration (Calibration.to_json()) as attachment ``calibration.json``."""
        data = calibration_json.encode() if isinstance(calibration_json, str) else calibration_json
        self.add_attachment(t.ATTACHMENT_CALIBRATION, t.MEDIA_TYPE_JSON, data, log_time_ns)

    # --- flushing and closing ---------------------------------------------------------------
    def flush(self) -> None:
        """Write out the open chunk now (and fsync if asked)."""
        with self._lock:
            self._check_open()
            self._finalize_chunk()

    @property
    def message_count(self) -> int:
        return self._message_count

    @property
    def bytes_written(self) -> int:
        """Bytes on disk so far (the open chunk not included)."""
        return self._pos

    def abandon(self) -> None:
        """Close the file without a summary (after an I/O error): what is on disk stays
        readable by the reader's fallback and by ``sanav recover``."""
        if self._closed:
            return
        self._stop_timer()
        with self._lock:
            self._closed = True
            with contextlib.suppress(OSError):
                os.close(self._fd)

    def _stop_timer(self) -> None:
        self._stop.set()
        if self._timer is not None:
            self._timer.join()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent."""
        if self._closed:
            return
        self._stop_timer()
        with self._lock:
            try:
                self._finalize_chunk()
                self._write_summary()
                if self._fsync:
                    os.fsync(self._fd)
            finally:
                self._closed = True
                os.close(self._fd)

    # --- internals --------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RecorderError(f"log {self.path} is already closed")

    def _timed_out(self, log_time_ns: int) -> bool:
        if self._interval_s is None:
            return False
        if self._flush_clock == "log_time":
            return log_time_ns - self._chunk_start_ns >= self._interval_s * 1e9
        return time.monotonic() - self._chunk_opened_s >= self._interval_s

    def _timer_loop(self) -> None:
        assert self._interval_s is not None
        period = max(0.005, min(self._interval_s / 10.0, 0.1))
        while not self._stop.wait(period):
            with self._lock:
                if (not self._closed and self._chunk_msgs
                        and time.monotonic() - self._chunk_opened_s >= self._interval_s):
                    with contextlib.suppress(RecorderError):
                        self._finalize_chunk()

    def _reset_chunk(self) -> None:
        self._chunk_parts: list[bytes] = []
        self._chunk_index: dict[int, list[tuple[int, int]]] = {}
        self._chunk_len = 0
        self._chunk_msgs = 0
        self._chunk_start_ns = 0
        self._chunk_end_ns = 0
        self._chunk_opened_s = 0.0

    def _finalize_chunk(self) -> None:
        """Compress the open chunk and write it with its message indexes (one writev)."""
        if not self._chunk_msgs:
            return
        records = b"".join(self._chunk_parts)
        crc = crc32(records)
        payload, compression = records, ""
        if self._compression and self._skip_compression == 0:
            if self._compression == "lz4":
                payload = lz4.frame.compress(records)
            else:
                assert self._zstd is not None
                payload = self._zstd.compress(records)
            compression = self._compression
            if len(payload) > (1.0 - self._min_gain) * len(records):
                # not worth it (JPEG frames): store this chunk uncompressed, retry later
                payload, compression = records, ""
                self._skip_compression = _RETRY_COMPRESSION_EVERY
        elif self._skip_compression:
            self._skip_compression -= 1
        comp = compression.encode()
        tail = _U32.pack(len(comp)) + comp + _U64.pack(len(payload))
        body_len = 8 + 8 + 8 + 4 + len(tail) + len(payload)
        head = _CHUNK_HEADER.pack(Opcode.CHUNK, body_len, self._chunk_start_ns, self._chunk_end_ns,
                                  len(records), crc) + tail
        chunk_offset = self._pos
        chunk_length = 9 + body_len
        index_offsets: dict[int, int] = {}
        index_parts: list[bytes] = []
        offset = chunk_offset + chunk_length
        for cid, entries in self._chunk_index.items():
            flat = struct.pack(f"<{2 * len(entries)}Q", *(v for e in entries for v in e))
            rec = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(flat), cid, len(flat)) + flat
            index_offsets[cid] = offset
            offset += len(rec)
            index_parts.append(rec)
        self._write_parts([head, payload, *index_parts])
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start_ns, message_end_time=self._chunk_end_ns,
            chunk_start_offset=chunk_offset, chunk_length=chunk_length,
            message_index_offsets=index_offsets, message_index_length=offset - chunk_offset - chunk_length,
            compression=compression, compressed_size=len(payload),
            uncompressed_size=len(records)))
        self._reset_chunk()
        if self._fsync:
            os.fsync(self._fd)

    def _write_record(self, data: bytes) -> None:
        self._write_parts([data])

    def _write_parts(self, parts: list[bytes]) -> None:
        total = sum(len(p) for p in parts)
        try:
            written = os.writev(self._fd, parts)
            while written < total:  # short write (rare): finish with plain writes
                rest = b"".join(parts)[written:]
                written += os.write(self._fd, rest)
        except OSError as err:
            # A partial record (disk full mid-chunk) must not stay on disk: a later successful
            # write (the flush timer retries) would land after it while the indexes point at
            # self._pos. Cut the file back so it stays a clean prefix of records.
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self._pos)
                os.lseek(self._fd, self._pos, os.SEEK_SET)
            raise RecorderError(f"cannot write log {self.path}: {err.strerror}",
                                hint="free disk space or record to another disk") from None
        self._pos += total
        crc = self._data_crc
        for part in parts:
            crc = crc32(part, crc)
        self._data_crc = crc

    def _write_summary(self) -> None:
        self._write_record(_build(DataEnd(data_section_crc=self._data_crc)))
        summary_start = self._pos
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[Any]) -> None:
            if not records:
                return
            start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=builder.count - start))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_ns or 0, message_end_time=self._end_ns,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = crc32(summary)
        crc = crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        footer = _build(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                               summary_crc=crc))
        self._write_parts([summary, footer, MAGIC])


def _build(record: Any) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()  # type: ignore[no-any-return]

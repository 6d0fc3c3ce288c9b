"""The hostile-input corpus, generated: logs and bags that recurse, nest, amplify, lie, bomb.

Every file is built from a real sanav log (the first frames of a sample log, rewritten with the
``mcap`` package's own writer) with one thing made hostile, so each command gets past the
parts it checks first and reaches the hostile part.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import zstandard
from mcap.writer import CompressionType, Writer

from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.schemas import schema_text
from sanav_replay.log.writer import MAGIC

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_logs" / "case1_trial1.mcap"
CDR = b"\x00\x01\x00\x00"


@dataclass(frozen=True)
class Base:
    """What a hostile log keeps of the sample log."""

    metadata: list[tuple[str, dict[str, str]]]
    attachments: list[tuple[str, str, int, bytes]]
    schemas: dict[str, tuple[str, str, bytes, str]]
    """topic -> (schema name, schema encoding, schema text, message encoding)"""
    messages: list[tuple[str, int, int, bytes]]
    """(topic, log ns, publish ns, data) in log-time order"""


def base(frames: int = 8) -> Base:
    """The sample log's metadata, attachments, schemas and the messages up to its ``frames``-th frame."""
    with LogReader(SAMPLE) as r:
        meta = r.metadata_records()
        atts = [(a.name, a.media_type, a.log_time_ns, r.attachment(a.name) or b"") for a in r.attachments()]
        schemas = {}
        for topic in r.channel_topics().values():
            info = r.schema_of(topic)
            assert info is not None
            schemas[topic] = info
        msgs = []
        seen = 0
        for raw in r.raw_messages():
            if raw.topic == t.CAMERA_IMAGE:
                seen += 1
                if seen > frames:
                    break
            msgs.append((raw.topic, raw.log_time_ns, raw.publish_time_ns, raw.data))
    return Base(meta, atts, schemas, msgs)


def write_log(path: Path, b: Base, *, schemas: dict[str, tuple[str, bytes]] | None = None,
              payload: dict[str, Callable[[int, bytes], bytes]] | None = None,
              profile: str = t.PROFILE, library: str = "sanav-replay/hostile",
              compression: CompressionType = CompressionType.ZSTD) -> Path:
    """``b`` rewritten with the topics' schemas replaced (name, text) and payloads mapped
    (``fn(i, data)``, i = index of the message on its topic)."""
    schemas = schemas or {}
    payload = payload or {}
    with open(path, "wb") as f:
        w = Writer(f, compression=compression)
        w.start(profile=profile, library=library)
        channels: dict[str, int] = {}
        for topic, (name, enc, data, msg_enc) in b.schemas.items():
            name, data = schemas.get(topic, (name, data))
            sid = w.register_schema(name, enc, data)
            channels[topic] = w.register_channel(topic, msg_enc, sid)
        for name, media, log_ns, data in b.attachments:
            w.add_attachment(log_ns, log_ns, name, media, data)
        for name, md in b.metadata:
            w.add_metadata(name, md)
        index: dict[str, int] = {}
        for topic, log_ns, pub_ns, data in b.messages:
            i = index.get(topic, 0)
            index[topic] = i + 1
            fn = payload.get(topic)
            w.add_message(channels[topic], log_ns, fn(i, data) if fn else data, pub_ns)
        w.finish()
    return path


# ---------------------------------------------------------------------------------- schemas
OBSTACLE_TYPE = "sanav_msgs/msg/ObstacleArray"
HEADER_DEFS = ("\n================================================================================\n"
               "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n")


def sep(name: str, body: str) -> str:
    return f"\n{'=' * 80}\nMSG: {name}\n{body}"


def recursive_root() -> str:
    """The root type inside itself."""
    return "std_msgs/Header header\nsanav_msgs/ObstacleArray inner\n" + HEADER_DEFS


def recursive_sequence() -> str:
    """A type that contains itself through a sequence (Obstacle -> Obstacle[])."""
    return ("std_msgs/Header header\nsanav_msgs/Obstacle[] obstacles\n" + HEADER_DEFS
            + sep("sanav_msgs/Obstacle", "uint32 id\nsanav_msgs/Obstacle[] children\n"))


def recursive_indirect() -> str:
    """A -> B -> C -> A."""
    return ("std_msgs/Header header\nsanav_msgs/A a\n" + HEADER_DEFS + sep("sanav_msgs/A", "sanav_msgs/B b")
            + sep("sanav_msgs/B", "sanav_msgs/C[] c") + sep("sanav_msgs/C", "sanav_msgs/A a"))


def deep(n: int = 3000) -> str:
    """A chain of ``n`` types."""
    text = "std_msgs/Header header\nsanav_msgs/T0 t\n" + HEADER_DEFS
    text += "".join(sep(f"sanav_msgs/T{i}", f"sanav_msgs/T{i + 1} t") for i in range(n))
    return text + sep(f"sanav_msgs/T{n}", "uint8 x")


def amplifying(levels: int = 3, size: int = 1000) -> str:
    """``A[1000]`` of ``B[1000]`` of ``C[1000]`` of ``uint8[0]``: 10^9 decodes of nothing."""
    names = [f"sanav_msgs/L{i}" for i in range(levels)]
    text = f"std_msgs/Header header\n{names[0]}[{size}] a\n" + HEADER_DEFS
    for i, name in enumerate(names):
        body = f"{names[i + 1]}[{size}] x" if i + 1 < levels else "uint8[0] z"
        text += sep(name, body)
    return text


def quadratic() -> str:
    """A sequence of sequences of a zero-size struct: n * m decodes from 4 bytes per n."""
    return ("std_msgs/Header header\nsanav_msgs/S[] outer\n" + HEADER_DEFS + sep("sanav_msgs/S", "sanav_msgs/Z[] inner")
            + sep("sanav_msgs/Z", "uint8[0] nothing"))


def quadratic_payload(outer: int = 20000, inner: int = 60_000) -> bytes:
    head = CDR + struct.pack("<iI", 1, 0) + struct.pack("<I", 1) + b"\x00\x00\x00\x00"
    return head + struct.pack("<I", outer) + struct.pack("<I", inner) * outer


def empty_header_payload() -> bytes:
    """A Header (stamp 1 s, empty frame id) and zeros after it."""
    return CDR + struct.pack("<iI", 1, 0) + struct.pack("<I", 1) + b"\x00" * 64


def float_time(value: float) -> tuple[str, Callable[[int, bytes], bytes]]:
    """CompressedImage whose ``builtin_interfaces/Time`` is redefined with ``float64 sec``; the
    payload's stamps are ``value`` (inf, nan)."""
    text = schema_text("sensor_msgs/msg/CompressedImage").replace(
        "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec", "MSG: builtin_interfaces/Time\nfloat64 sec\nuint32 nanosec")
    assert "float64 sec" in text

    def payload(_i: int, data: bytes) -> bytes:
        # int32 sec, uint32 nanosec at 4, 8 become float64 sec at 4 (8-aligned after the
        # encapsulation header), uint32 nanosec at 12; frame_id and the rest follow as before
        return CDR + struct.pack("<dI", value, 0) + data[12:]

    return text, payload


# ---------------------------------------------------------------------------------- images
def huge_progressive_jpeg(width: int = 32000, height: int = 32000) -> bytes:
    """A small progressive JPEG (64x48) whose SOF2 header claims ``width`` x ``height``."""
    img = np.full((48, 64), 90, np.uint8)
    ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert ok
    data = bytearray(enc.tobytes())
    i = data.index(b"\xff\xc2")
    data[i + 5:i + 9] = struct.pack(">HH", height, width)
    return bytes(data)


def corrupt_jpeg(data: bytes) -> bytes:
    """A frame with 0xFF bytes stamped over its entropy-coded data (libjpeg warns "Corrupt JPEG
    data: premature end of data segment" and decodes what it can)."""
    out = bytearray(data)
    for i in range(len(out) // 2, len(out) // 2 + 20, 3):
        out[i] = 0xFF
    return bytes(out)


def huge_png(width: int = 100_000, height: int = 100_000) -> bytes:
    ok, enc = cv2.imencode(".png", np.zeros((4, 4), np.uint8))
    assert ok
    data = bytearray(enc.tobytes())
    data[16:24] = struct.pack(">II", width, height)
    return bytes(data)


def frame_payload(jpeg: bytes) -> Callable[[int, bytes], bytes]:
    """A CompressedImage payload keeping the message's header and format, with ``jpeg`` as data."""
    def fn(_i: int, data: bytes) -> bytes:
        (n_id,) = struct.unpack_from("<I", data, 12)
        pos = 16 + n_id
        pos += -pos % 4
        (n_fmt,) = struct.unpack_from("<I", data, pos)
        pos += 4 + n_fmt
        pos += -pos % 4
        return data[:pos] + struct.pack("<I", len(jpeg)) + jpeg
    return fn


# ---------------------------------------------------------------------------------- MCAP by hand
def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _string(s: str) -> bytes:
    raw = s.encode()
    return struct.pack("<I", len(raw)) + raw


def _metadata(name: str, md: dict[str, str]) -> bytes:
    pairs = b"".join(_string(k) + _string(v) for k, v in md.items())
    return _record(12, _string(name) + struct.pack("<I", len(pairs)) + pairs)


def _attachment(name: str, media: str, log_ns: int, data: bytes) -> bytes:
    return _record(9, struct.pack("<QQ", log_ns, log_ns) + _string(name) + _string(media)
                   + struct.pack("<Q", len(data)) + data + struct.pack("<I", 0))


def zstd_bomb(path: Path, b: Base | None = None, inflated: int = 1 << 30, claimed: int | None = None) -> Path:
    """An MCAP (header, ``b``'s metadata and attachments, one zstd chunk, DataEnd, footer; no
    summary) whose chunk inflates to ``inflated`` bytes of zeros (1 GiB: ~33 KB on disk) and
    claims ``claimed`` (default: the same)."""
    cctx = zstandard.ZstdCompressor(level=3)
    out = io.BytesIO()
    with cctx.stream_writer(out, closefd=False) as w:
        block = bytes(1 << 20)
        for _ in range(inflated // len(block)):
            w.write(block)
    compressed = out.getvalue()
    claimed = inflated if claimed is None else claimed
    chunk = (struct.pack("<QQQI", 0, 1, claimed, 0) + _string("zstd")
             + struct.pack("<Q", len(compressed)) + compressed)
    data = MAGIC + _record(1, _string(t.PROFILE) + _string("hostile"))
    if b is not None:
        data += b"".join(_metadata(name, md) for name, md in b.metadata)
        data += b"".join(_attachment(name, media, log_ns, att) for name, media, log_ns, att in b.attachments)
    data += _record(6, chunk) + _record(15, struct.pack("<I", 0))
    data += _record(2, struct.pack("<QQI", 0, 0, 0)) + MAGIC
    path.write_bytes(data)
    return path


def lying_lengths(path: Path, b: Base) -> Path:
    """A valid log whose record lengths lie: the first chunk's length says 2^63, a message in
    another chunk says it runs to the end of time."""
    good = write_log(path.with_suffix(".good.mcap"), b)
    data = bytearray(good.read_bytes())
    good.unlink()
    first = data.index(b"\x06", 8 + 9 + 20)  # a chunk record after the header
    struct.pack_into("<Q", data, first + 1, 1 << 63)
    path.write_bytes(bytes(data))
    return path


def lying_sequence(_i: int, data: bytes) -> bytes:
    """An ObstacleArray whose obstacles sequence claims 2^32 - 1 elements."""
    (n_id,) = struct.unpack_from("<I", data, 12)
    pos = 16 + n_id
    pos += -pos % 4
    return data[:pos] + struct.pack("<I", 0xFFFFFFFF) + data[pos + 4:]

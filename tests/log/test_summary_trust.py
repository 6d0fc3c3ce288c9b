"""A summary that contradicts the data section (with a valid CRC: a writer's bug, not bit rot)
is not trusted: the data section is streamed, every message is still read, and a problem
says so."""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

import pytest

from sanav_replay.log.checksum import crc32
from sanav_replay.log.reader import LogReader
from tests.log.conftest import write_sample_log

_FOOTER = 9 + 20 + 8  # footer record + closing magic


def _summary_records(data: bytes) -> tuple[int, list[tuple[int, int, int]]]:
    """(summary start, [(opcode, record start, record end)]) of a log's summary section."""
    fpos = len(data) - _FOOTER
    (start,) = struct.unpack_from("<Q", data, fpos + 9)
    records, pos = [], start
    while pos < fpos:
        op, length = struct.unpack_from("<BQ", data, pos)
        records.append((op, pos, pos + 9 + length))
        pos += 9 + length
    return start, records


def _reseal(data: bytearray, summary_start: int | None = None) -> bytes:
    """Rewrite the footer's summary start (if given) and its CRC so the summary passes its check."""
    fpos = len(data) - _FOOTER
    if summary_start is not None:
        struct.pack_into("<Q", data, fpos + 9, summary_start)
    (start,) = struct.unpack_from("<Q", data, fpos + 9)
    struct.pack_into("<I", data, fpos + 9 + 16, crc32(bytes(data[start:fpos + 9 + 16])))
    return bytes(data)


def _swap_two_chunk_indexes(data: bytearray) -> bytes:
    _, records = _summary_records(bytes(data))
    a, b = [pos for op, pos, _ in records if op == 0x08][:2]
    # chunk_start_offset (u64) after start and end time: point each index at the other's chunk
    off_a, off_b = (struct.unpack_from("<Q", data, p + 9 + 16)[0] for p in (a, b))
    struct.pack_into("<Q", data, a + 9 + 16, off_b)
    struct.pack_into("<Q", data, b + 9 + 16, off_a)
    return _reseal(data)


def _wrong_statistics(data: bytearray) -> bytes:
    _, records = _summary_records(bytes(data))
    (stats,) = [pos for op, pos, _ in records if op == 0x0B]
    body = stats + 9
    (count,) = struct.unpack_from("<Q", data, body)
    struct.pack_into("<Q", data, body, count + 5)
    first_channel_count = body + 8 + 2 + 16 + 16 + 4 + 2
    (n,) = struct.unpack_from("<Q", data, first_channel_count)
    struct.pack_into("<Q", data, first_channel_count, n + 5)
    return _reseal(data)


def _summary_pointing_into_the_data(data: bytearray) -> bytes:
    (header_len,) = struct.unpack_from("<Q", data, 8 + 1)
    return _reseal(data, summary_start=8 + 9 + header_len)  # the first record after the header


@pytest.mark.parametrize(("damage", "said"), [
    (_swap_two_chunk_indexes, "the summary contradicts the data section (chunk index for byte"),
    (_wrong_statistics, "the summary's statistics"),
    (_summary_pointing_into_the_data, "the summary section holds a data-section record"),
], ids=["chunk-index-to-the-wrong-place", "wrong-counts", "points-into-the-data"])
@pytest.mark.parametrize("verify", [False, True], ids=["default", "verified"])
def test_a_contradicting_summary_is_not_trusted(tmp_path: Path, damage: Callable[[bytearray], bytes],
                                                said: str, verify: bool) -> None:
    good = write_sample_log(tmp_path / "good.mcap", n_frames=40, chunk_size_bytes=20_000)
    with LogReader(good) as reader:
        want = [(r.topic, r.log_time_ns, r.data) for r in reader.raw_messages()]
        metadata = reader.metadata_records()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(damage(bytearray(good.read_bytes())))
    with LogReader(bad, verify=verify) as reader:
        got = [(r.topic, r.log_time_ns, r.data) for r in reader.raw_messages()]
        problems = reader.status.problems
        assert reader.metadata_records() == metadata
        assert reader.message_count == len(want)
    assert got == want
    assert len(problems) == 1 and problems[0].startswith(said), problems
    assert "not trusted" in problems[0]

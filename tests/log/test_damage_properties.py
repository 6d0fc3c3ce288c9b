"""Truncated or bit-flipped logs (conformance files and sample logs), in both open modes:
either exactly intact messages come back, and whenever any is missing the loss is named in
``status.problems`` (or the file is reported incomplete), or a SanavError; never a changed
message passed as intact, never another exception.

The oracle is independent of the reader under test: the original file's messages as the
`mcap` package parses them, each with the byte offset where its top-level record (its chunk,
or the message record itself) ends.
"""

from __future__ import annotations

import io
import re
import struct
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import ReadDataStream
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from sanav_replay.errors import SanavError
from sanav_replay.log.reader import LogReader
from tests.log.conformance_files import FILES as CONFORMANCE_FILES
from tests.log.conftest import REPO, write_sample_log

_Msg = tuple[int, int, int, int, bytes]
"""(channel id, log time, publish time, sequence, data)."""
SAMPLE_LOG = REPO / "sample_logs" / "case1_trial1.mcap"
_cache: dict[Path, tuple[bytes, list[tuple[int, _Msg]]]] = {}


def oracle(path: Path) -> tuple[bytes, list[tuple[int, _Msg]]]:
    """The file's bytes and (end offset of the enclosing top-level record, message) per message."""
    if path not in _cache:
        data = path.read_bytes()
        out: list[tuple[int, _Msg]] = []
        pos = 8
        while pos + 9 <= len(data):
            op, length = struct.unpack_from("<BQ", data, pos)
            end = pos + 9 + length
            body = ReadDataStream(io.BytesIO(data[pos + 9:end]))
            if op == 0x06:
                for rec in breakup_chunk(Chunk.read(body), validate_crc=True):
                    if isinstance(rec, Message):
                        out.append((end, _msg(rec)))
            elif op == 0x05:
                out.append((end, _msg(Message.read(body, length))))
            elif op == 0x0F:
                break
            pos = end
        _cache[path] = (data, out)
    return _cache[path]


def _msg(rec: Message) -> _Msg:
    return (rec.channel_id, rec.log_time, rec.publish_time, rec.sequence, bytes(rec.data))


def check_damaged(original: Path, damaged: bytes, tmp_path: Path, *, cut: int | None = None) -> None:
    """The property, for one damaged copy of ``original`` (``cut``: it is a truncation there)."""
    _, messages = oracle(original)
    everything = Counter(m for _, m in messages)
    path = tmp_path / "damaged.mcap"
    path.write_bytes(damaged)
    for verify in (False, True):
        try:
            with LogReader(path, verify=verify) as reader:
                got = [(r.channel_id, r.log_time_ns, r.publish_time_ns, r.sequence, r.data)
                       for r in reader.raw_messages()]
                status = reader.status
        except SanavError:
            if cut is not None:  # a truncated file may only be refused if nothing in it was whole
                assert not [m for end, m in messages if end <= cut], f"cut at {cut}: readable messages refused"
            continue
        returned = Counter(got)
        assert not returned - everything, f"changed or invented messages returned: {list(returned - everything)[:3]}"
        for problem in status.problems:
            assert re.search(r"\bbytes? \d+", problem), f"problem names no byte range: {problem}"
        if cut is not None:
            whole = Counter(m for end, m in messages if end <= cut)
            assert not whole - returned, f"cut at {cut}: intact messages before the cut were lost"
            assert not status.complete and status.bytes_readable <= cut
        elif returned != everything:
            assert status.problems, "messages were lost and no problem says so"


def _flip(data: bytes, pos: int, mask: int) -> bytes:
    buf = bytearray(data)
    buf[pos] ^= mask
    return bytes(buf)


needs_conformance = pytest.mark.skipif(not CONFORMANCE_FILES, reason="MCAP conformance inputs not found "
                                       "(they live in the workspace's shared/ folder, not in the repo)")


def _damage_a_conformance_file(tmp_path: Path, data: st.DataObject) -> None:
    path = data.draw(st.sampled_from(CONFORMANCE_FILES))
    raw, _ = oracle(path)
    pos = data.draw(st.integers(0, len(raw) - 1))
    if data.draw(st.booleans(), label="truncate"):
        check_damaged(path, raw[:pos], tmp_path, cut=pos)
    else:
        check_damaged(path, _flip(raw, pos, data.draw(st.integers(1, 255))), tmp_path)


@needs_conformance
@settings(max_examples=240, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_conformance_files_flipped_or_truncated(tmp_path: Path, data: st.DataObject) -> None:
    _damage_a_conformance_file(tmp_path, data)


@pytest.fixture(scope="module")
def fresh_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A log written by this version (its DataEnd carries the data-section CRC), small chunks."""
    return write_sample_log(tmp_path_factory.mktemp("fresh") / "fresh.mcap", n_frames=40,
                            chunk_size_bytes=30_000)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(shipped=st.booleans(), pos=st.floats(0.0, 1.0, exclude_max=True), mask=st.integers(1, 255),
       truncate=st.booleans())
def test_a_sample_log_flipped_or_truncated(tmp_path: Path, fresh_log: Path, shipped: bool, pos: float,
                                           mask: int, truncate: bool) -> None:
    log = SAMPLE_LOG if shipped else fresh_log
    raw, _ = oracle(log)
    at = int(pos * len(raw))
    if truncate:
        check_damaged(log, raw[:at], tmp_path, cut=at)
    else:
        check_damaged(log, _flip(raw, at, mask), tmp_path)


@pytest.mark.slow
@needs_conformance
@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_conformance_files_damaged_deep(tmp_path: Path, data: st.DataObject) -> None:
    _damage_a_conformance_file(tmp_path, data)

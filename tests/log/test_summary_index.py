"""Opening a complete log from its summary: bytes fetched at open through a counting file
object, chunks read only when their messages are asked for, the same messages as streaming."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import pytest
from mcap.writer import Writer

from sanav_replay.log import remote
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader, RawMessage
from tests.log.conftest import REPO, write_sample_log

SAMPLE = REPO / "sample_logs" / "case1_trial1.mcap"
BLOCK_BYTES = 16 * 1024
"""Ranged-read granularity for these tests: the ~2 MB sample is one default (2 MiB) block."""


class CountingFile(io.RawIOBase):
    """A seekable binary file over bytes that counts what is read through it."""

    def __init__(self, data: bytes) -> None:
        self._data = memoryview(data)
        self._pos = 0
        self.bytes_read = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: len(self._data)}[whence]
        self._pos = base + offset
        return self._pos

    def readinto(self, buffer: bytearray | memoryview) -> int:  # type: ignore[override]
        chunk = self._data[self._pos:self._pos + len(buffer)]
        buffer[:len(chunk)] = chunk
        self._pos += len(chunk)
        self.bytes_read += len(chunk)
        return len(chunk)


def _key(raw: RawMessage) -> tuple[str, int, int, int, bytes]:
    return (raw.topic, raw.log_time_ns, raw.publish_time_ns, raw.sequence, raw.data)


@pytest.fixture
def small_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(remote, "BLOCK_SIZE_BYTES", BLOCK_BYTES)


@pytest.mark.usefixtures("small_blocks")
def test_open_reads_the_summary_not_the_data_section() -> None:
    data = SAMPLE.read_bytes()
    f = CountingFile(data)
    with LogReader(f) as ranged, LogReader(SAMPLE) as local:
        assert ranged.topics() == local.topics() and ranged.counts() == local.counts()
        assert ranged.metadata() == local.metadata() and ranged.config() == local.config()
        assert ranged.calibration_bytes() == local.calibration_bytes() is not None
        assert ranged.status == local.status and ranged.status.intact
        assert ranged.status.bytes_readable == local.status.bytes_readable < len(data)
        opened = f.bytes_read
        assert opened < 0.10 * len(data), f"open fetched {opened / len(data):.0%} of the file"
        # /plan/smoothed is in the first chunk only: reading it fetches that chunk, not the frames
        plans = list(ranged.messages([t.PLAN_SMOOTHED]))
        assert [(p.log_time_ns, p.msg) for p in plans] == [
            (p.log_time_ns, p.msg) for p in local.messages([t.PLAN_SMOOTHED])]
        assert len(plans) == 1
        assert f.bytes_read - opened < 0.15 * len(data)
        assert [_key(r) for r in ranged.raw_messages()] == [_key(r) for r in local.raw_messages()]
        assert f.bytes_read <= len(data) and ranged.status == local.status


def test_summary_index_equals_streaming_the_data_section(tmp_path: Path) -> None:
    """The file cut right after its data section has no summary: it is streamed, and must read
    back exactly like the complete file indexed from its summary."""
    with LogReader(SAMPLE) as full:
        end = full.status.bytes_readable
        want = [_key(r) for r in full.raw_messages()]
        topics, metadata, span = full.topics(), full.metadata_records(), full.time_range_ns()
        ranges = full.topic_time_ranges_ns()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(SAMPLE.read_bytes()[:end])
    with LogReader(cut) as streamed:
        assert not streamed.status.complete and not streamed.status.problems
        assert streamed.status.bytes_readable <= end  # a killed file: ends after its last chunk
        assert [_key(r) for r in streamed.raw_messages()] == want
        assert streamed.topics() == topics and streamed.metadata_records() == metadata
        assert streamed.time_range_ns() == span and streamed.topic_time_ranges_ns() == ranges


def _without_data_crc(data: bytearray) -> bytearray:
    """The log as writers that leave DataEnd's CRC 0 make it (sanav before 0.4, many others)."""
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
    data_end = summary_start - 13
    assert data[data_end] == 0x0F
    data[data_end + 9:data_end + 13] = bytes(4)
    return data


def test_a_damaged_chunk_is_found_on_verify_also_by_the_data_section_crc(tmp_path: Path) -> None:
    path = write_sample_log(tmp_path / "ok.mcap", n_frames=60, chunk_size_bytes=20_000)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x40  # inside a chunk's compressed records
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with LogReader(bad, verify=True) as r:
        assert not r.status.intact and r.status.verified
        chunk_problem, crc_problem = r.status.problems
        assert "damaged" in chunk_problem and "skipped" in chunk_problem and "lost" in chunk_problem
        assert "does not match the CRC in its DataEnd" in crc_problem
        assert 0 < r.counts()[t.CAMERA_IMAGE] == len(list(r.messages([t.CAMERA_IMAGE]))) < 61


@pytest.mark.parametrize("data_crc", [True, False], ids=["data-crc", "no-data-crc"])
def test_a_damaged_chunk_is_found_when_read_and_skipped(tmp_path: Path, data_crc: bool) -> None:
    path = write_sample_log(tmp_path / "ok.mcap", n_frames=60, chunk_size_bytes=20_000)
    data = bytearray(path.read_bytes())
    data = data if data_crc else _without_data_crc(data)
    data[len(data) // 2] ^= 0x40  # inside a chunk's compressed records
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with LogReader(bad) as r:
        assert r.status.intact and r.counts()[t.CAMERA_IMAGE] == 61  # the summary's word, unread
        frames = len(list(r.messages([t.CAMERA_IMAGE])))
        (problem,) = r.status.problems
        assert 0 < frames < 61 and "damaged" in problem and "skipped" in problem and "lost" in problem
        assert r.verify().message_count < 2 * 61 + 16


def test_a_summary_without_chunk_indexes_is_streamed(tmp_path: Path) -> None:
    path = tmp_path / "loose.mcap"
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start(profile="", library="test")
        cid = w.register_channel("/pose", "json", w.register_schema("Pose", "jsonschema", b"{}"))
        for i in range(10):
            w.add_message(cid, log_time=i, publish_time=i, data=json.dumps({"i": i}).encode())
        w.add_metadata("m", {"a": "b"})
        w.finish()
    with LogReader(path) as r:
        assert r.status.intact and r.counts() == {"/pose": 10} and r.metadata() == {"m": {"a": "b"}}
        assert [lm.log_time_ns for lm in r.messages()] == list(range(10))

"""Every damage path of the reader on fixtures made here, from real MCAP files written by our
writer and by the `mcap` package's writer: a flipped summary byte, a damaged attachment, a
chunk's wrong ``uncompressed_size`` with no CRC to catch it, tiny files, the exact readable
end of a killed recording, and a damaged data section under a valid footer.

These never need ``../shared`` (the conformance suite there stays the wider net, in
test_conformance.py and test_damage_properties.py). Where an expectation is a byte offset it
is found by walking the file's records here, independently of the reader.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import BinaryIO

import pytest
from mcap.writer import CompressionType, Writer

from sanav_replay.errors import CorruptLogError, NotMcapError, TruncatedLogError
from sanav_replay.log import messages as m
from sanav_replay.log import remote
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import MAGIC, LogWriter
from tests.log.conftest import jpeg_frame, write_sample_log

OP_CHUNK, OP_ATTACHMENT, OP_DATA_END, OP_CHANNEL, OP_CHUNK_INDEX, OP_MESSAGE = 0x06, 0x09, 0x0F, 0x04, 0x08, 0x05
_FOOTER = 9 + 20 + 8  # footer record + closing magic
PAYLOAD = b"attachment payload 0123456789"


def _records(data: bytes, start: int = 8, end: int | None = None) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of every whole top-level record from ``start``."""
    out, pos, end = [], start, len(data) if end is None else end
    while pos + 9 <= end:
        op, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > end:
            break
        out.append((op, pos, pos + 9 + length))
        pos += 9 + length
    return out


def _summary_start(data: bytes) -> int:
    return int(struct.unpack_from("<Q", data, len(data) - _FOOTER + 9)[0])


def _flip(data: bytes, pos: int, mask: int = 0x20) -> bytes:
    buf = bytearray(data)
    buf[pos] ^= mask
    return bytes(buf)


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _messages(path: Path, *, verify: bool = False) -> tuple[list[tuple[int, int, bytes]], tuple[str, ...]]:
    with LogReader(path, verify=verify) as r:
        msgs = [(r_.channel_id, r_.log_time_ns, bytes(r_.data)) for r_ in r.raw_messages()]
        return msgs, r.status.problems


def mcap_package_log(path: Path, *, compression: CompressionType = CompressionType.ZSTD, chunk_size: int = 400,
                     use_chunking: bool = True, enable_crcs: bool = True, enable_data_crcs: bool = True,
                     n: int = 30) -> Path:
    """A log written by the `mcap` package's own Writer: one JSON channel, an attachment, metadata."""
    with path.open("wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=compression, use_chunking=use_chunking,
                   enable_crcs=enable_crcs, enable_data_crcs=enable_data_crcs)
        w.start(profile="", library="mcap-package-test")
        schema = w.register_schema("Count", "jsonschema", b'{"type": "object"}')
        channel = w.register_channel("/count", "json", schema)
        w.add_metadata("run", {"who": "test"})
        w.add_attachment(create_time=5, log_time=5, name="notes.txt", media_type="text/plain", data=PAYLOAD)
        for i in range(n):
            w.add_message(channel, log_time=1000 + i, publish_time=1000 + i, sequence=i,
                          data=json.dumps({"i": i, "pad": "x" * 20}).encode())
        w.finish()
    return path


# ------------------------------------------------------------------------------ the summary


def _flip_a_summary_topic(data: bytes) -> tuple[bytes, int]:
    """Flip the case of the last letter of the first summary Channel's topic (still parses)."""
    start = _summary_start(data)
    ch = next(s for op, s, _ in _records(data, start, len(data) - _FOOTER) if op == OP_CHANNEL)
    # channel: id u16, schema id u16, topic (u32 length + bytes)
    (n,) = struct.unpack_from("<I", data, ch + 9 + 4)
    return _flip(data, ch + 9 + 8 + n - 1), start


@pytest.mark.parametrize("writer", ["ours", "mcap"])
def test_a_flipped_summary_byte_is_caught_by_the_summary_crc(tmp_path: Path, writer: str) -> None:
    good = (write_sample_log(tmp_path / "ok.mcap", n_frames=5) if writer == "ours"
            else mcap_package_log(tmp_path / "ok.mcap"))
    data = good.read_bytes()
    bad, start = _flip_a_summary_topic(data)
    path = _write(tmp_path / "bad.mcap", bad)
    fpos = len(data) - _FOOTER
    with LogReader(good) as r:
        topics = {x.name for x in r.topics()}
    with LogReader(path) as r:
        assert r.status.problems[0] == (f"summary section (bytes {start}..{fpos}) is damaged (CRC mismatch); "
                                        "the data section was streamed")
        assert {x.name for x in r.topics()} == topics  # the data section's, not the damaged summary's
    assert _messages(path)[0] == _messages(good)[0]


# ------------------------------------------------------------------------------ attachments


def _attachment_data_at(data: bytes, payload: bytes) -> tuple[int, int, int]:
    """(record start, record end, payload offset) of the attachment holding ``payload``."""
    at = data.index(payload)
    op, s, e = next((op, s, e) for op, s, e in _records(data) if s < at < e)
    assert op == OP_ATTACHMENT
    return s, e, at


@pytest.mark.parametrize("writer", ["ours", "mcap"])
def test_a_damaged_attachment_fails_its_crc(tmp_path: Path, writer: str) -> None:
    if writer == "ours":
        good = tmp_path / "ok.mcap"
        with LogWriter(good) as w:
            w.add_attachment("notes.txt", "text/plain", PAYLOAD, 5)
            w.write_frame(m.CompressedFrame(1, jpeg_frame(0)), 1)
    else:
        good = mcap_package_log(tmp_path / "ok.mcap")
    data = good.read_bytes()
    s, e, at = _attachment_data_at(data, PAYLOAD)
    path = _write(tmp_path / "bad.mcap", _flip(data, at + 3))
    with LogReader(good) as r:
        assert r.attachment("notes.txt") == PAYLOAD and not r.verify().problems
    with LogReader(path) as r, pytest.raises(CorruptLogError,
                                             match=r"attachment notes\.txt in .* is damaged \(CRC mismatch\)"):
        r.attachment("notes.txt")
    with LogReader(path, verify=True) as r:
        wanted = f"attachment at bytes {s}..{e}: attachment notes.txt in {path} is damaged (CRC mismatch)"
        assert wanted in r.status.problems
    # CRC 0 means "none": the reader cannot know and returns the bytes as they are
    no_crc = bytearray(_flip(data, at + 3))
    struct.pack_into("<I", no_crc, e - 4, 0)
    with LogReader(_write(tmp_path / "nocrc.mcap", bytes(no_crc))) as r:
        assert r.attachment("notes.txt") == _flip(PAYLOAD, 3)


# ------------------------------------------------------------------------------ chunks


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD])
def test_a_wrong_uncompressed_size_with_crc_0_is_damage(tmp_path: Path, compression: CompressionType) -> None:
    good = mcap_package_log(tmp_path / "ok.mcap", compression=compression, enable_crcs=False,
                            enable_data_crcs=False)
    data = bytearray(good.read_bytes())
    chunks = [(s, e) for op, s, e in _records(bytes(data)) if op == OP_CHUNK]
    assert len(chunks) >= 3
    s, e = chunks[1]
    (crc,) = struct.unpack_from("<I", data, s + 9 + 24)
    assert crc == 0  # nothing else vouches for these records
    (size,) = struct.unpack_from("<Q", data, s + 9 + 16)
    struct.pack_into("<Q", data, s + 9 + 16, size + 1)
    index = [(ps, pe) for op, ps, pe in _records(bytes(data), _summary_start(bytes(data)), len(data) - _FOOTER)
             if op == OP_CHUNK_INDEX][1]
    struct.pack_into("<Q", data, index[1] - 8, size + 1)  # the index agrees: only the records can tell
    path = _write(tmp_path / "bad.mcap", bytes(data))
    everything, _ = _messages(good)
    for verify in (False, True):
        got, problems = _messages(path, verify=verify)
        assert got and set(got) < set(everything)
        assert any("wrong uncompressed size" in p and f"{s}" in p for p in problems), problems


def test_a_flipped_chunk_byte_is_caught_by_its_crc(tmp_path: Path) -> None:
    good = mcap_package_log(tmp_path / "ok.mcap", compression=CompressionType.NONE, enable_data_crcs=False)
    data = good.read_bytes()
    s, e = [(s, e) for op, s, e in _records(data) if op == OP_CHUNK][1]
    path = _write(tmp_path / "bad.mcap", _flip(data, e - 5, 0x01))  # inside the last message's data
    everything, _ = _messages(good)
    got, problems = _messages(path)
    assert set(got) < set(everything)
    assert any("CRC mismatch" in p for p in problems), problems


# ------------------------------------------------------------------------------ tiny files


@pytest.mark.parametrize("size", range(1, 8))
def test_a_file_inside_the_magic_is_truncated_not_foreign(tmp_path: Path, size: int) -> None:
    path = _write(tmp_path / "tiny.mcap", MAGIC[:size])
    with pytest.raises(TruncatedLogError, match=f"ends after {size} bytes, inside the MCAP magic"):
        LogReader(path)


@pytest.mark.parametrize("content", [b"\x89MCAQ0\r", b"PK\x03\x04ab", b"\x88MCAP0\r\n", b"\x89MCAP0\r\r"])
def test_a_tiny_file_that_is_not_the_magic_is_not_mcap(tmp_path: Path, content: bytes) -> None:
    with pytest.raises(NotMcapError, match="is not an MCAP file"):
        LogReader(_write(tmp_path / "tiny.mcap", content))


def test_a_file_cut_before_its_first_record_after_the_header_has_nothing_readable(tmp_path: Path) -> None:
    data = write_sample_log(tmp_path / "ok.mcap", n_frames=5).read_bytes()
    (_, _, header_end), (_, _, second_end) = _records(data)[:2]
    for size in (8, 9, 30, header_end, second_end - 1):
        path = _write(tmp_path / "cut.mcap", data[:size])
        with pytest.raises(TruncatedLogError, match=f"ends after {size} bytes with no complete chunk"):
            LogReader(path)
    with pytest.raises(TruncatedLogError, match="is empty"):
        LogReader(_write(tmp_path / "empty.mcap", b""))


# ------------------------------------------------------------------------------ killed files


def _killed_recording(path: Path) -> bytes:
    """What a SIGKILL leaves after two flushed chunks: no DataEnd, summary or footer."""
    with LogWriter(path, flush_interval_s=None) as w:
        w.write_run_info(scenario="case1", trial=1, seed=7, start_time_ns=1, clock=t.CLOCK_SIMULATED,
                         source="simulator")
        w.write_calibration(b'{"rms_px": 0.1}', 1)
        for i in range(6):
            w.write_frame(m.CompressedFrame(i + 1, jpeg_frame(i)), i + 1)
            if i in (2, 5):
                w.flush()
        return path.read_bytes()


def test_bytes_readable_of_a_killed_file_is_the_end_of_its_last_whole_chunk(tmp_path: Path) -> None:
    killed = _killed_recording(tmp_path / "live.mcap")
    chunks = [(s, e) for op, s, e in _records(killed) if op == OP_CHUNK]
    assert len(chunks) == 2 and chunks[-1][1] < len(killed)  # message indexes follow the last chunk
    (s1, e1), (s2, e2) = chunks
    for cut, readable, frames in ((len(killed), e2, 6), (e2, e2, 6), (e2 - 1, e1, 3), (s2 + 30, e1, 3),
                                  (e1, e1, 3)):
        path = _write(tmp_path / f"k{cut}.mcap", killed[:cut])
        with LogReader(path) as r:
            st = r.status
            assert (st.complete, st.bytes_readable, st.file_size) == (False, readable, cut), cut
            assert r.counts().get(t.CAMERA_IMAGE) == frames
            assert r.attachment(t.ATTACHMENT_CALIBRATION) == b'{"rms_px": 0.1}'


# ------------------------------------------------------------------------------ the data section


def test_a_damaged_data_section_under_a_valid_footer(tmp_path: Path) -> None:
    # our writer: a byte of a record outside chunks (the run info metadata) flipped
    good = write_sample_log(tmp_path / "ok.mcap", n_frames=5)
    data = good.read_bytes()
    data_end = next(s for op, s, _ in _records(data) if op == OP_DATA_END)
    at = data.index(b"simulator")
    path = _write(tmp_path / "bad.mcap", _flip(data, at))
    with LogReader(path) as r:
        assert not r.status.problems  # an indexed open does not read the data section's CRC ...
    with LogReader(path, verify=True) as r:  # ... verify does
        assert r.status.problems == (
            f"the data section (bytes 0..{data_end}) does not match the CRC in its DataEnd record (damaged); "
            "records outside chunks (schemas, channels, metadata) are unverified",)
        assert r.message_count == LogReader(good).message_count


def test_loose_messages_under_a_damaged_data_crc_are_dropped(tmp_path: Path) -> None:
    good = mcap_package_log(tmp_path / "ok.mcap", use_chunking=False, n=4)
    data = good.read_bytes()
    loose = [(s, e) for op, s, e in _records(data) if op == OP_MESSAGE]
    assert len(loose) == 4
    data_end = next(s for op, s, _ in _records(data) if op == OP_DATA_END)
    path = _write(tmp_path / "bad.mcap", _flip(data, loose[2][1] - 3))
    assert len(_messages(good)[0]) == 4
    spans = f"{loose[0][0]}..{loose[-1][1]}"
    for verify in (False, True):
        got, problems = _messages(path, verify=verify)
        assert got == []
        assert problems == (f"the data section (bytes 0..{data_end}) does not match the CRC in its DataEnd "
                            f"record (damaged): 4 records of messages no other CRC covers (bytes {spans}) "
                            "cannot be verified and were dropped; lost 4 on /count",), problems


def test_a_data_section_that_cannot_be_walked_to_its_data_end(tmp_path: Path) -> None:
    good = mcap_package_log(tmp_path / "ok.mcap", use_chunking=False, n=4)
    data = bytearray(good.read_bytes())
    loose = [(s, e) for op, s, e in _records(bytes(data)) if op == OP_MESSAGE]
    data[loose[1][0]] = 0x00  # no such opcode: the walk stops there
    path = _write(tmp_path / "bad.mcap", bytes(data))
    fpos = len(data) - _FOOTER
    got, problems = _messages(path)
    assert got == []
    assert problems[0] == f"bytes {loose[1][0]}..{fpos} are not readable MCAP records"
    assert problems[1].startswith(f"the data section could not be walked to its DataEnd record: bytes "
                                  f"{loose[1][0]}..{fpos} are damaged: 1 records of messages no other CRC")
    with LogReader(path) as r:
        assert r.status.complete and r.status.bytes_readable == loose[1][0]


# ------------------------------------------------------------------------------ ranged reads


def _damaged_set(tmp_path: Path) -> list[Path]:
    """One file per damage path above (and two intact ones)."""
    ours = write_sample_log(tmp_path / "ours.mcap", n_frames=5)
    pkg = mcap_package_log(tmp_path / "pkg.mcap")
    out = [ours, pkg]
    for good in (ours, pkg):
        bad, _ = _flip_a_summary_topic(good.read_bytes())
        out.append(_write(tmp_path / f"summary-{good.name}", bad))
    data = pkg.read_bytes()
    _, _, at = _attachment_data_at(data, PAYLOAD)
    out.append(_write(tmp_path / "attachment.mcap", _flip(data, at + 3)))
    nocrc = mcap_package_log(tmp_path / "nocrc.mcap", compression=CompressionType.LZ4, enable_crcs=False,
                             enable_data_crcs=False)
    raw = bytearray(nocrc.read_bytes())
    s, _ = [(s, e) for op, s, e in _records(bytes(raw)) if op == OP_CHUNK][1]
    struct.pack_into("<Q", raw, s + 9 + 16, struct.unpack_from("<Q", raw, s + 9 + 16)[0] + 1)
    out.append(_write(tmp_path / "size.mcap", bytes(raw)))
    killed = _killed_recording(tmp_path / "live.mcap")
    out.append(_write(tmp_path / "killed.mcap", killed[:len(killed) - 40]))
    loose = mcap_package_log(tmp_path / "loose.mcap", use_chunking=False, n=4)
    raw2 = loose.read_bytes()
    last = [(s, e) for op, s, e in _records(raw2) if op == OP_MESSAGE][2]
    out.append(_write(tmp_path / "loose-bad.mcap", _flip(raw2, last[1] - 3)))
    data_end = _flip(ours.read_bytes(), ours.read_bytes().index(b"simulator"))
    out.append(_write(tmp_path / "data-section.mcap", data_end))
    # uncompressed chunks larger than the 512 bytes the walk reads of a chunk's header
    plain = mcap_package_log(tmp_path / "plain.mcap", compression=CompressionType.NONE, enable_data_crcs=False,
                             chunk_size=4000, n=200)
    out.append(plain)
    chunk = [(s, e) for op, s, e in _records(plain.read_bytes()) if op == OP_CHUNK][1]
    out.append(_write(tmp_path / "chunk-crc.mcap", _flip(plain.read_bytes(), chunk[1] - 5, 0x01)))
    return out


def _reading(source: Path | BinaryIO, verify: bool) -> tuple[object, ...]:
    with LogReader(source, verify=verify) as r:
        msgs = [(x.channel_id, x.log_time_ns, bytes(x.data)) for x in r.raw_messages()]
        atts = {a.name: r.attachment(a.name) if "attachment" not in str(source) else None for a in r.attachments()}
        st = r.status
        return (msgs, atts, st.complete, st.message_count, st.bytes_readable, st.problems, r.metadata())


def test_every_fixture_reads_the_same_through_tiny_ranged_reads(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    # a file object is read in blocks on demand (as s3:// is): every byte the reader looks at
    # must have been asked for; 16-byte blocks leave any byte it did not ask for as zeros
    # (without verify a ranged open checks a chunk's header when it reads it, a local one at open:
    # the same messages come back, the status may differ until then)
    monkeypatch.setattr(remote, "BLOCK_SIZE_BYTES", 16)
    for path in _damaged_set(tmp_path):
        for verify in (False, True):
            local = _reading(path, verify)
            with path.open("rb") as f:
                ranged = _reading(f, verify)
            if verify:  # the problems' wording may differ (which check found a chunk first), not their presence
                assert ranged[:5] + ranged[6:] == local[:5] + local[6:], path.name
                assert bool(ranged[5]) == bool(local[5]), path.name
            else:
                assert (ranged[0], ranged[1], ranged[-1]) == (local[0], local[1], local[-1]), path.name


# ------------------------------------------------------------------------------ the footer


def _with_footer(data: bytes, *, op: int | None = None, length: int | None = None,
                 summary_start: int | None = None, crc: int | None = None) -> bytes:
    buf = bytearray(data)
    fpos = len(buf) - _FOOTER
    if op is not None:
        buf[fpos] = op
    if length is not None:
        struct.pack_into("<Q", buf, fpos + 1, length)
    if summary_start is not None:
        struct.pack_into("<Q", buf, fpos + 9, summary_start)
    if crc is not None:
        struct.pack_into("<I", buf, fpos + 9 + 16, crc)
    return bytes(buf)


@pytest.mark.parametrize("damage", [{"op": 0x01}, {"length": 21}, {"length": 19}])
def test_a_damaged_footer_is_named_and_the_file_streamed(tmp_path: Path, damage: dict[str, int]) -> None:
    good = write_sample_log(tmp_path / "ok.mcap", n_frames=5)
    data = good.read_bytes()
    fpos = len(data) - _FOOTER
    path = _write(tmp_path / "bad.mcap", _with_footer(data, **damage))
    with LogReader(path) as r:
        assert r.status.problems[0] == f"footer at byte {fpos} is damaged"
        assert not r.status.complete
    assert _messages(path)[0] == _messages(good)[0]


@pytest.mark.parametrize("where", ["past the footer", "inside the magic", "just past the footer"])
def test_a_footer_pointing_outside_the_file_is_named(tmp_path: Path, where: str) -> None:
    data = write_sample_log(tmp_path / "ok.mcap", n_frames=5).read_bytes()
    fpos = len(data) - _FOOTER
    start = {"past the footer": len(data) + 100, "inside the magic": 7, "just past the footer": fpos + 1}[where]
    path = _write(tmp_path / "bad.mcap", _with_footer(data, summary_start=start, crc=0))
    with LogReader(path) as r:
        assert r.status.problems[0] == (f"footer at byte {fpos} is damaged (its summary offset {start} is outside "
                                        "the file); the data section was streamed")
        assert not r.status.complete  # a footer that points outside the file is no footer


@pytest.mark.parametrize("start", ["the first record", "the footer"])
def test_a_footer_pointing_at_the_edges_of_the_file_is_not_outside_it(tmp_path: Path, start: str) -> None:
    # 8 (right after the magic) and the footer itself (an empty summary) are inside the file
    good = write_sample_log(tmp_path / "ok.mcap", n_frames=5)
    data = good.read_bytes()
    fpos = len(data) - _FOOTER
    at = 8 if start == "the first record" else fpos
    path = _write(tmp_path / "bad.mcap", _with_footer(data, summary_start=at, crc=0))
    with LogReader(path) as r, LogReader(good) as g:
        assert not any("outside the file" in p for p in r.status.problems)
        assert r.status.complete and r.message_count == g.message_count


def test_a_footer_without_a_summary_streams_the_file_silently(tmp_path: Path) -> None:
    good = write_sample_log(tmp_path / "ok.mcap", n_frames=5)
    data = good.read_bytes()
    path = _write(tmp_path / "nosummary.mcap", _with_footer(data, summary_start=0, crc=0))
    with LogReader(path) as r:
        assert r.status.problems == () and r.status.complete
    assert _messages(path)[0] == _messages(good)[0]


def test_the_smallest_file_with_a_footer(tmp_path: Path) -> None:
    # magic + footer (no summary) + magic: 45 bytes, complete and empty; one byte less has no footer
    footer = struct.pack("<BQQQI", 0x02, 20, 0, 0, 0)
    path = _write(tmp_path / "min.mcap", MAGIC + footer + MAGIC)
    assert path.stat().st_size == 45
    with LogReader(path) as r:
        assert r.status.complete and r.message_count == 0
        assert r.status.problems == ("the data section could not be walked to its DataEnd record: bytes 8..8 are "
                                     "damaged; records outside chunks (schemas, channels, metadata) are unverified",)
    with pytest.raises(TruncatedLogError, match="ends after 44 bytes with no complete chunk"):
        LogReader(_write(tmp_path / "short.mcap", MAGIC + footer[1:] + MAGIC))


# ------------------------------------------------------------------------------ chunks without a CRC


def test_chunks_without_a_crc_under_a_damaged_data_crc_are_dropped(tmp_path: Path) -> None:
    # chunk CRCs off, the data-section CRC on: a flipped byte in a chunk is only caught by DataEnd,
    # which cannot say which chunk: every chunk no CRC covers goes, and the loss is counted
    good = mcap_package_log(tmp_path / "ok.mcap", compression=CompressionType.NONE, enable_crcs=False,
                            enable_data_crcs=True)
    data = good.read_bytes()
    chunks = [(s, e) for op, s, e in _records(data) if op == OP_CHUNK]
    data_end = next(s for op, s, _ in _records(data) if op == OP_DATA_END)
    path = _write(tmp_path / "bad.mcap", _flip(data, chunks[1][1] - 5, 0x01))
    for verify in (False, True):
        got, problems = _messages(path, verify=verify)
        assert got == [], verify
        spans = [(s, e) for s, e in chunks]
        shown = ", ".join(f"{s}..{e}" for s, e in spans[:5]) + (" ..." if len(spans) > 5 else "")
        assert problems == (f"the data section (bytes 0..{data_end}) does not match the CRC in its DataEnd record "
                            f"(damaged): {len(chunks)} records of messages no other CRC covers (bytes {shown}) "
                            "cannot be verified and were dropped; lost 30 on /count",), problems


def test_the_dropped_byte_ranges_are_listed_up_to_five(tmp_path: Path) -> None:
    # loose messages with metadata between them: separate spans; five are named, then "..."
    for groups in (5, 6):
        path = tmp_path / f"g{groups}.mcap"
        with path.open("wb") as f:
            w = Writer(f, use_chunking=False, enable_data_crcs=True)
            w.start(profile="", library="test")
            channel = w.register_channel("/count", "json", w.register_schema("C", "jsonschema", b"{}"))
            for i in range(groups):
                w.add_message(channel, log_time=i, publish_time=i, sequence=i, data=b'{"i": %d}' % i)
                w.add_metadata(f"m{i}", {"k": "v"})
            w.finish()
        data = path.read_bytes()
        loose = [(s, e) for op, s, e in _records(data) if op == OP_MESSAGE]
        bad = _write(tmp_path / f"bad{groups}.mcap", _flip(data, loose[0][1] - 2))
        (problem,) = _messages(bad)[1]
        named = ", ".join(f"{s}..{e}" for s, e in loose[:5]) + (" ..." if groups > 5 else "")
        assert f"{groups} records of messages no other CRC covers (bytes {named}) cannot" in problem


def _rewrite_chunk_compression(data: bytes, new: bytes) -> bytes:
    """The first chunk's compression name replaced by one of the same length (index and CRCs untouched)."""
    s = next(s for op, s, _ in _records(data) if op == OP_CHUNK)
    (n,) = struct.unpack_from("<I", data, s + 9 + 28)
    assert n == len(new)
    return data[:s + 9 + 32] + new + data[s + 9 + 32 + n:]


def test_an_unsupported_or_undecompressable_chunk_is_named(tmp_path: Path) -> None:
    good = mcap_package_log(tmp_path / "ok.mcap", compression=CompressionType.LZ4, enable_data_crcs=False)
    data = good.read_bytes()
    bz = _write(tmp_path / "bz.mcap", _rewrite_chunk_compression(data, b"bz2"))
    got, problems = _messages(bz, verify=True)
    assert any("unsupported compression 'bz2'" in p for p in problems), problems
    s, e = [(s, e) for op, s, e in _records(data) if op == OP_CHUNK][0]
    broken = bytearray(data)
    broken[s + 9 + 32 + 3 + 8 + 4:s + 9 + 32 + 3 + 8 + 12] = b"\xff" * 8  # the lz4 frame's header
    got, problems = _messages(_write(tmp_path / "lz.mcap", bytes(broken)), verify=True)
    assert any("cannot decompress" in p for p in problems), problems


def test_a_summary_record_running_past_the_footer_is_named(tmp_path: Path) -> None:
    good = write_sample_log(tmp_path / "ok.mcap", n_frames=5)
    data = bytearray(good.read_bytes())
    start = _summary_start(bytes(data))
    struct.pack_into("<Q", data, start + 1, 10 ** 6)  # the first summary record's length
    path = _write(tmp_path / "bad.mcap", _with_footer(bytes(data), crc=0))
    with LogReader(path) as r:
        assert r.status.problems[0] == ("summary section is damaged (summary record runs past the footer); "
                                        "data section was streamed")
    assert _messages(path)[0] == _messages(good)[0]

"""Killed recordings read as far as they go: copies of bags written by rosbags' own writers
(rosbag2 MCAP and SQLite, ROS 1) and of an MP4 written by ffmpeg, cut at byte offsets chosen by
hypothesis. Every frame before the cut is imported, nothing after it invented, the loss named;
``--strict`` refuses the same file."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sanav_replay.errors import BadInputError, CorruptLogError
from sanav_replay.importers import ImportOptions, import_recording
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader

W, H = 320, 240
FRAMES = 48


@pytest.fixture(scope="module")
def bags(small_bag: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("intact")
    return {storage: small_bag(d / f"b_{storage}", storage, frames=FRAMES, width=W, height=H)
            for storage in ("mcap", "sqlite3", "ros1")}


def _data_file(bag: Any) -> Path:
    p = bag.paths[0]
    return p if p.is_file() else next(f for f in p.iterdir() if f.suffix in (".mcap", ".db3"))


def _complete_until(storage: str, data_file: Path, cut: int) -> int | None:
    """The last receive time (ns) of a chunk that lies wholly before ``cut`` (None: no chunk does),
    from the intact file's own index (the mcap package / rosbags' ROS 1 reader)."""
    ends: list[tuple[int, int]] = []  # (chunk record end, last message time)
    if storage == "mcap":
        from mcap.reader import make_reader

        with open(data_file, "rb") as f:
            for c in make_reader(f).get_summary().chunk_indexes:  # type: ignore[union-attr]
                ends.append((c.chunk_start_offset + c.chunk_length, c.message_end_time))
    else:
        from rosbags.rosbag1 import Reader

        raw = data_file.read_bytes()
        with Reader(data_file) as reader:
            for info in reader.chunk_infos:
                (hlen,) = struct.unpack_from("<I", raw, info.pos)
                (dlen,) = struct.unpack_from("<I", raw, info.pos + 4 + hlen)
                ends.append((info.pos + 8 + hlen + dlen, info.end_time))
    done = [end_ns for end, end_ns in ends if end <= cut]
    return max(done) if done else None


def _import(src: Path, calib: Path, out: Path, *, strict: bool = False) -> Any:
    return import_recording([src], out, ImportOptions(str(calib), "case1", lossless=True, strict=strict), force=True)


def _stamps(log: Path) -> list[int]:
    with LogReader(log) as reader:
        assert reader.status.intact
        return [m.msg.stamp_ns for m in reader.messages(topics=[t.CAMERA_IMAGE])]


def _cut_copy(bag: Any, storage: str, cut: int, tmp: Path) -> tuple[Path, Path]:
    """A copy of the bag whose data file ends at byte ``cut`` (rosbag2: the directory copied)."""
    import shutil

    src = _data_file(bag)
    if storage == "ros1":
        dst = tmp / "killed.bag"
        dst.write_bytes(src.read_bytes()[:cut])
        return dst, dst
    d = tmp / "killed"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(bag.paths[0], d)
    (d / src.name).write_bytes(src.read_bytes()[:cut])
    return d, d / src.name


@pytest.mark.parametrize("storage", ["mcap", "ros1"])
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(0.02, 0.995))
def test_killed_chunked_bag_imports_every_whole_chunk(storage: str, fraction: float, bags: dict[str, Any], calib_320: Path,
                                                      tmp_path: Path) -> None:
    bag = bags[storage]
    full = _data_file(bag)
    cut = int(full.stat().st_size * fraction)
    src, data_file = _cut_copy(bag, storage, cut, tmp_path)
    last_ns = _complete_until(storage, full, cut)
    frame_recv = bag.times_ns["/camera/image_raw"]
    expected = [s for s, r in zip(bag.frame_stamps_ns, frame_recv, strict=True) if last_ns is not None and r <= last_ns]
    out = tmp_path / "o.mcap"
    if not expected:
        with pytest.raises(BadInputError):
            _import(src, calib_320, out)
        return
    result = _import(src, calib_320, out)
    assert _stamps(out) == expected  # every frame of a whole chunk before the cut; nothing invented
    assert result.lost, "the loss is named"
    assert result.lost.count("\n") == 0
    assert f"{FRAMES - len(expected)} on /camera/image_raw" in result.lost or storage == "ros1" or "announced" in result.lost
    with LogReader(out) as reader:
        assert reader.run_info()["import_lost"] == result.lost
    with pytest.raises(CorruptLogError, match="lost messages"):
        _import(src, calib_320, tmp_path / "strict.mcap", strict=True)
    assert not (tmp_path / "strict.mcap").exists()
    del data_file


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(0.05, 0.995))
def test_killed_sqlite_bag_imports_what_sqlite_answers(fraction: float, bags: dict[str, Any], calib_320: Path,
                                                       tmp_path: Path) -> None:
    bag = bags["sqlite3"]
    full = _data_file(bag)
    src, _ = _cut_copy(bag, "sqlite3", int(full.stat().st_size * fraction), tmp_path)
    out = tmp_path / "o.mcap"
    try:
        result = _import(src, calib_320, out)
    except BadInputError as err:  # nothing readable: one line that says so
        assert "\n" not in str(err)
        return
    got = _stamps(out)
    assert got == bag.frame_stamps_ns[: len(got)]  # a prefix of what was written, in order
    if len(got) < FRAMES:
        assert result.lost and "\n" not in result.lost
    with LogReader(out) as reader:
        assert reader.run_info().get("import_lost", "") == result.lost


def test_intact_bags_lose_nothing(bags: dict[str, Any], calib_320: Path, tmp_path: Path) -> None:
    for storage, bag in bags.items():
        result = _import(bag.paths[0], calib_320, tmp_path / f"{storage}.mcap")
        assert result.lost == "" and result.frames == FRAMES, storage
        assert _stamps(tmp_path / f"{storage}.mcap") == bag.frame_stamps_ns


def test_killed_mcap_info_names_the_damage(bags: dict[str, Any], tmp_path: Path) -> None:
    from sanav_replay.importers.summary import summarize_recording

    bag = bags["mcap"]
    full = _data_file(bag)
    src, _ = _cut_copy(bag, "mcap", full.stat().st_size * 2 // 3, tmp_path)
    s = summarize_recording([src])
    assert not s.complete and not s.intact
    assert any("announced are missing" in p for p in s.problems)
    assert 0 < s.message_count < sum(bag.counts.values())


def test_cut_video_imports_what_decodes_and_names_the_shortfall(native_run: Any, tmp_path: Path) -> None:
    import subprocess

    import cv2

    ffmpeg = pytest.importorskip("imageio_ffmpeg").get_ffmpeg_exe()
    raw = b"".join(cv2.cvtColor(g, cv2.COLOR_GRAY2BGR).tobytes() for g in native_run.gray * 2)
    video = tmp_path / "run.mp4"
    subprocess.run([ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "bgr24", "-s", "640x480",
                    "-r", "10", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-g", "1", "-movflags", "+faststart",
                    str(video)], input=raw, check=True, timeout=300)
    n = 2 * len(native_run.gray)
    whole = import_recording([video], tmp_path / "whole.mcap", ImportOptions(str(native_run.calib), "case1"))
    assert whole.frames == n and whole.lost == ""
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    result = import_recording([cut], tmp_path / "cut.mcap", ImportOptions(str(native_run.calib), "case1"))
    assert 0 < result.frames < n
    assert result.lost == (f"the video is cut short or damaged: {result.frames} of the {n} frames its container "
                           f"announced decode ({n - result.frames} missing)")
    got, want = _stamps(tmp_path / "cut.mcap"), _stamps(tmp_path / "whole.mcap")[: result.frames]
    assert [s - got[0] for s in got] == [s - want[0] for s in want]  # the first frames, none invented
    with pytest.raises(CorruptLogError, match=f"{result.frames} of the {n} frames"):
        import_recording([cut], tmp_path / "strict.mcap", ImportOptions(str(native_run.calib), "case1", strict=True))
    assert not (tmp_path / "strict.mcap").exists()

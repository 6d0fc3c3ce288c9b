"""`sanav info` on every recording people have: rosbag2 directories (MCAP / SQLite, any name,
split, compressed), bare .mcap / .db3, ROS 1 bags (one or several) and videos, all written by
the other tools' own writers; counts checked against what was written and against rosbags'
AnyReader."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

from sanav_replay.json_output import schema

ENV_PATH = str(Path(__file__).resolve().parents[2])


def info_json(*paths: Path | str) -> tuple[int, dict[str, Any], str]:
    import os

    proc = subprocess.run([sys.executable, "-m", "sanav_replay.cli", "info", *map(str, paths), "--json"],
                          capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ENV_PATH}, timeout=300)
    data = json.loads(proc.stdout)
    jsonschema.validate(data, schema("info" if "path" in data else "error"))
    return proc.returncode, data, proc.stderr


def anyreader_counts(paths: list[Path]) -> dict[str, int]:
    """Messages per topic by rosbags' readers (rosbag2's Reader for a directory: AnyReader takes
    a directory whose name ends in .bag for a ROS 1 file)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    out: dict[str, int] = {}
    with (Reader(paths[0]) if paths[0].is_dir() else AnyReader(paths)) as reader:
        for conn, _t, _raw in reader.messages():
            out[conn.topic] = out.get(conn.topic, 0) + 1
    return out


def _check(data: dict[str, Any], bag: Any, fmt: str) -> None:
    topics = {tp["name"]: tp for tp in data["topics"]}
    assert {n: tp["count"] for n, tp in topics.items()} == bag.counts
    assert {n: tp["msgtype"] for n, tp in topics.items()} == bag.types
    for name, times in bag.times_ns.items():
        assert (topics[name]["first_log_time_ns"], topics[name]["last_log_time_ns"]) == (min(times), max(times))
        if len(times) > 1:
            assert topics[name]["rate_hz"] == pytest.approx((len(times) - 1) / ((max(times) - min(times)) / 1e9))
    assert data["start_ns"] == min(min(t) for t in bag.times_ns.values())
    assert data["end_ns"] == max(max(t) for t in bag.times_ns.values())
    assert data["message_count"] == sum(bag.counts.values())
    assert data["format"] == fmt and data["intact"] and data["complete"] and not data["problems"]
    (frames,) = data["frames"]
    assert frames["frames"] == len(bag.frame_stamps_ns)
    assert frames["time_basis"] == "header"
    assert frames["nominal_fps"] == pytest.approx(10.0, rel=1e-6)
    assert frames["dropped_frames_est"] == 0 and frames["duplicate_stamps"] == frames["out_of_order_stamps"] == 0


@pytest.mark.parametrize(("storage", "compression", "name"), [
    ("mcap", "", "run.bag"),  # Jazzy-style directory name ending in .bag
    ("sqlite3", "", "run"),
    ("mcap", "file", "run_zstd"),
    ("sqlite3", "message", "run_msg_zstd"),
    ("mcap", "message", "run_mcap_msg"),
])
def test_rosbag2_directories(tmp_path: Path, small_bag: Any, storage: str, compression: str, name: str) -> None:
    bag = small_bag(tmp_path / name, storage, compression=compression)
    code, data, err = info_json(bag.paths[0])
    assert code == 0, err
    _check(data, bag, f"rosbag2 ({storage})")
    assert anyreader_counts(bag.paths) == bag.counts  # the reference agrees
    assert data["file_size"] == sum(f.stat().st_size for f in bag.paths[0].iterdir())


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bare_bag_files(tmp_path: Path, small_bag: Any, storage: str) -> None:
    bag = small_bag(tmp_path / "d", storage)
    (inner,) = [f for f in bag.paths[0].iterdir() if f.suffix in (".mcap", ".db3")]
    alone = tmp_path / f"alone{inner.suffix}"
    shutil.copy(inner, alone)
    code, data, err = info_json(alone)
    assert code == 0, err
    _check(data, bag, "mcap" if storage == "mcap" else "rosbag2 (sqlite3)")


@pytest.mark.parametrize(("split", "compression"), [(1, ""), (1, "bz2"), (2, "lz4"), (3, "")])
def test_ros1_bags(tmp_path: Path, small_bag: Any, split: int, compression: str) -> None:
    bag = small_bag(tmp_path / "r1", "ros1", split=split, compression=compression)
    code, data, err = info_json(*bag.paths)
    assert code == 0, err
    _check(data, bag, "ros1")
    assert data["profile"] == "ros1"
    assert anyreader_counts(bag.paths) == bag.counts


def test_image_encoding_is_named(tmp_path: Path, small_bag: Any) -> None:
    bag = small_bag(tmp_path / "enc", "mcap", encoding="8UC3")
    code, data, _ = info_json(bag.paths[0])
    assert code == 0
    (frames,) = data["frames"]
    assert frames["encoding"] == "8UC3 32x24" and "read as bgr8" in frames["encoding_note"]


def test_a_directory_without_metadata_and_a_missing_path(tmp_path: Path, small_bag: Any) -> None:
    bag = small_bag(tmp_path / "m", "mcap")
    (bag.paths[0] / "metadata.yaml").unlink()
    code, data, _ = info_json(bag.paths[0])
    assert code == 3 and "a directory without metadata.yaml: not a rosbag2 bag" in data["error"]
    assert ".mcap" in data["hint"]
    code, data, _ = info_json(tmp_path / "nope")
    assert code == 3 and "does not exist" in data["error"]


def _ffmpeg() -> str:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    return str(imageio_ffmpeg.get_ffmpeg_exe())


def _write_video(path: Path, frames: int = 50, fps: int = 25, size: tuple[int, int] = (64, 48)) -> Path:
    """An H.264 MP4 by ffmpeg itself (moov first, so a cut file still announces its frame count)."""
    w, h = size
    raw = b"".join(np.ascontiguousarray(np.repeat(_frame(k, w, h)[..., None], 3, axis=2)).tobytes() for k in range(frames))
    subprocess.run([_ffmpeg(), "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "bgr24", "-s", f"{w}x{h}",
                    "-r", str(fps), "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-g", "1",
                    "-movflags", "+faststart", str(path)], input=raw, check=True, timeout=120)
    return path


def _frame(k: int, w: int, h: int) -> np.ndarray:
    img = np.full((h, w), 30, np.uint8)
    img[10:20, (k * 3) % (w - 10):(k * 3) % (w - 10) + 10] = 230
    return img


def test_video_info_and_a_cut_video(tmp_path: Path) -> None:
    video = _write_video(tmp_path / "clip.mp4")
    code, data, err = info_json(video)
    assert code == 0, err
    (frames,) = data["frames"]
    assert data["format"] == "video" and frames["frames"] == 50 and frames["announced_frames"] == 50
    assert frames["nominal_fps"] == pytest.approx(25.0)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    code, data, err = info_json(cut)
    assert code == 3
    (frames,) = data["frames"]
    assert 0 < frames["frames"] < 50
    assert f"{frames['frames']} of the 50 frames its container announced decode" in data["error"]
    assert "Traceback" not in err and err.count("\n") == 0  # --json: everything on stdout

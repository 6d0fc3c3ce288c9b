"""Sizes before allocation: huge image headers, decompression bombs, lying lengths, corrupt
JPEG data -- every reading command under 1 GiB of address space and a timeout."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from sanav_replay.errors import ImageSizeError
from sanav_replay.log import topics as t
from sanav_replay.vision import c_warnings
from sanav_replay.vision.image_header import check_image_size, size_from_header
from sanav_replay.vision.jpeg import CompressedGray, gray_from_jpeg
from tests.hostile import corpus
from tests.hostile.conftest import sanav
from tests.hostile.test_hostile_bags import _image_payload, ros2_bag

GOLDEN = corpus.REPO / "sample_logs" / "case1_trial1.golden.json"
READERS = ("info", "replay", "check", "stats", "recover")


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory, base: corpus.Base) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hostile_sizes")
    out = {
        "huge_jpeg": corpus.write_log(d / "huge_jpeg.mcap", base,
                                      payload={t.CAMERA_IMAGE: corpus.frame_payload(corpus.huge_progressive_jpeg())}),
        "huge_png": corpus.write_log(d / "huge_png.mcap", base,
                                     payload={t.CAMERA_IMAGE: corpus.frame_payload(corpus.huge_png())}),
        "zstd_bomb": corpus.zstd_bomb(d / "zstd_bomb.mcap", base),
        "zstd_bomb_lying": corpus.zstd_bomb(d / "zstd_bomb_lying.mcap", base, claimed=1 << 20),
        "lying_lengths": corpus.lying_lengths(d / "lying_lengths.mcap", base),
    }
    for path in out.values():
        shutil.copy(GOLDEN, path.with_name(path.stem + ".golden.json"))
    return out


def _run(command: str, log: Path, tmp: Path) -> tuple[object, Path | None]:
    if command == "stats":
        return sanav("stats", log, "--out", tmp / "report"), tmp / "report"
    if command == "recover":
        return sanav("recover", log, tmp / "fixed.mcap"), tmp / "fixed.mcap"
    return sanav(command, log), None


@pytest.mark.parametrize("command", ["info", "replay", "check", "recover"])
def test_huge_jpeg_header_is_refused_before_decoding(command: str, files: dict[str, Path], tmp_path: Path) -> None:
    run, out = _run(command, files["huge_jpeg"], tmp_path)
    if command in ("info", "recover"):  # they never decode a frame (nor does stats)
        assert run.code == 0 and "Traceback" not in run.stderr, run.stderr[-2000:]  # type: ignore[attr-defined]
        return
    run.assert_refused(match="claims 32000x32000 px, wider or taller than 16384 px")  # type: ignore[attr-defined]
    assert out is None or not out.exists() or not any(out.iterdir())


def test_huge_png_header_is_refused(files: dict[str, Path]) -> None:
    sanav("replay", files["huge_png"]).assert_refused(match="claims 100000x100000 px")


@pytest.mark.parametrize("bomb", ["zstd_bomb", "zstd_bomb_lying"])
@pytest.mark.parametrize("command", READERS)
def test_zstd_bomb_stays_under_its_budget(bomb: str, command: str, files: dict[str, Path], tmp_path: Path) -> None:
    """A 33 KB chunk that inflates to 1 GiB: refused (it claims too much) or cut at what it
    claims (it lies); either way nothing is readable: exit 3, one line, nothing written."""
    assert files[bomb].stat().st_size < 100_000
    run, out = _run(command, files[bomb], tmp_path)
    if command == "recover":  # the metadata and calibration are readable: they are what it rewrites
        assert run.code == 0 and "was skipped" in run.stdout, run.stderr[-2000:]  # type: ignore[attr-defined]
        return
    run.assert_refused(match="damaged" if command != "stats" else "")  # type: ignore[attr-defined]
    assert out is None or not out.exists()


def test_zstd_bomb_says_how_to_raise_the_limit(files: dict[str, Path]) -> None:
    run = sanav("info", files["zstd_bomb"])
    run.assert_refused(match="damaged")
    assert "claims 1073741824 bytes uncompressed" in run.stdout and "SANAV_MAX_CHUNK_MB (now 256)" in run.stdout


@pytest.mark.parametrize("command", ["info", "replay", "recover"])
def test_lying_lengths(command: str, files: dict[str, Path], tmp_path: Path) -> None:
    run, _ = _run(command, files["lying_lengths"], tmp_path)
    assert "Traceback" not in run.stderr, run.stderr[-2000:]  # type: ignore[attr-defined]
    if run.code != 0:  # type: ignore[attr-defined]
        run.assert_refused()  # type: ignore[attr-defined]


def test_import_refuses_a_huge_frame_and_writes_nothing(tmp_path: Path, calib: Path) -> None:
    from sanav_replay.log.schemas import schema_text

    bag = ros2_bag(tmp_path / "bag.mcap", schema_text("sensor_msgs/msg/CompressedImage").encode(),
                   [_image_payload(corpus.huge_progressive_jpeg())] * 3)
    out = tmp_path / "out" / "run.mcap"
    out.parent.mkdir()
    sanav("import", bag, "--calib", calib, "--scenario", "case1", "--out", out).assert_refused(match="32000x32000")
    assert list(out.parent.iterdir()) == []


def test_corrupt_frames_replay_with_one_summary_line(base: corpus.Base, tmp_path: Path) -> None:
    log = corpus.write_log(tmp_path / "cut.mcap", base, payload={
        t.CAMERA_IMAGE: lambda i, data: corpus.frame_payload(corpus.corrupt_jpeg(_jpeg_of(data)))(i, data)
        if i % 2 else data})
    run = sanav("replay", log)
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert run.code in (0, 1), run.stderr[-2000:]
    assert lines == ["sanav replay: 4 frames had corrupt JPEG data; what decoded was used"], lines


def _jpeg_of(payload: bytes) -> bytes:
    return payload[payload.index(b"\xff\xd8"):]


# ---------------------------------------------------------------------------------- in process
def test_header_sizes_match_what_opencv_decodes() -> None:
    for shape, params, ext in (((48, 64), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1], ".jpg"), ((75, 101, 3), [], ".jpg"),
                               ((33, 17), [], ".png"), ((5, 7, 3), [cv2.IMWRITE_JPEG_RST_INTERVAL, 1], ".jpg")):
        ok, enc = cv2.imencode(ext, np.full(shape, 77, np.uint8), params)
        assert ok
        assert size_from_header(enc.tobytes()) == (shape[1], shape[0])
    assert size_from_header(b"not an image") is None
    assert size_from_header(b"\xff\xd8\xff\xda\x00\x02") is None


def test_the_limit_is_checked_where_frames_are_decoded(monkeypatch: pytest.MonkeyPatch) -> None:
    data = corpus.huge_progressive_jpeg(15000, 5000)  # 75 Mpx: within the side limit, beyond the pixel limit
    for decode in (gray_from_jpeg, CompressedGray, check_image_size):
        with pytest.raises(ImageSizeError, match=r"claims 15000x5000 px, more than 67108864 px: .*SANAV_MAX_IMAGE_PX"):
            decode(data)


def test_libjpeg_warnings_are_counted_not_printed(capfd: pytest.CaptureFixture[str]) -> None:
    ok, enc = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (120, 160), np.uint8))
    assert ok
    c_warnings.reset()
    gray_from_jpeg(corpus.corrupt_jpeg(enc.tobytes()))
    gray_from_jpeg(enc.tobytes())
    _, err = capfd.readouterr()
    assert err == ""
    assert c_warnings.summary() == "1 frame had corrupt JPEG data; what decoded was used"
    c_warnings.reset()

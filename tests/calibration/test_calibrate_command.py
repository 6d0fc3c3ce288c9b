"""``sanav calibrate`` at its command line on OpenCV's sample photographs: one stderr line per
problem naming the file, usage mistakes in one line (exit 2), bad floor points refused (exit 3),
per-view errors in the table and --json, and the preview drawn."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest

from sanav_replay.calibration import Calibration, detect_board
from sanav_replay.calibration_preview import PANEL_WIDTH_PX, TILES_PER_ROW
from sanav_replay.cli import main
from sanav_replay.json_output import schema
from tests.calibration.boards import OPENCV_VIEWS, barrel_copy

FLOOR = [([100, 100], [0.0, 2.0]), ([540, 100], [2.2, 2.0]), ([540, 400], [2.2, 0.5]),
         ([100, 400], [0.0, 0.5]), ([320, 250], [1.1, 1.25])]


@pytest.fixture()
def views(tmp_path: Path) -> list[Path]:
    out = []
    for p in OPENCV_VIEWS:
        out.append(tmp_path / p.name)
        shutil.copy(p, out[-1])
    return out


def _floor(tmp_path: Path, pairs: list[tuple[list[float], list[float]]] = FLOOR) -> Path:
    path = tmp_path / "floor.json"
    path.write_text(json.dumps({"points": [{"pixel": p, "floor_m": f} for p, f in pairs]}))
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["calibrate", *argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def test_inputs_that_are_not_images_are_named_with_their_cause(tmp_path: Path, views: list[Path],
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    floor = _floor(tmp_path)
    argv = [*map(str, views[:6]), str(tmp_path / "missing.png"), str(tmp_path), str(tmp_path / "zz*.png"),
            str(floor), "--out", str(tmp_path / "c.json"), "--floor-points", str(floor)]
    code, out, err = _run(argv, capsys)
    assert code == 0
    lines = err.splitlines()
    assert f"skipped {tmp_path / 'missing.png'}: no such file" in lines
    assert f"skipped {tmp_path}: is a directory (give the images in it, e.g. DIR/*.png)" in lines
    assert f"skipped {tmp_path / 'zz*.png'}: the pattern matched no files" in lines
    assert f"skipped {floor}: not an image OpenCV can read (PNG, JPEG, BMP, TIFF)" in lines
    assert "skipped" not in out
    assert "calibrated from 6 of 6 images (9x6 board)" in out  # counts images read, not arguments
    # a quoted glob is expanded by sanav itself
    code, out, _ = _run([str(tmp_path / "left0*.jpg"), "--out", str(tmp_path / "c2.json"),
                         "--floor-points", str(floor)], capsys)
    assert code == 0 and "calibrated from 9 of 9 images" in out


def test_the_odd_sized_image_is_named(tmp_path: Path, views: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    odd = tmp_path / "aaa_small.png"
    cv2.imwrite(str(odd), cv2.resize(cv2.imread(str(views[0])), (320, 240)))
    code, _out, err = _run([str(odd), *map(str, views[:5]), "--out", str(tmp_path / "c.json"),
                            "--floor-points", str(_floor(tmp_path))], capsys)
    assert code == 0
    assert f"skipped {odd}: 320x240 px, most images are 640x480" in err.splitlines()


@pytest.mark.parametrize(("extra", "message"), [
    (["--square", "0"], "--square 0 is not a positive number"),
    (["--floor-square", "-0.03"], "--floor-square -0.03 is not a positive number"),
    (["--floor-origin", "0,0"], "--floor-origin is for --floor-board, not --floor-points"),
    (["--max-floor-residual-mm", "0"], "--max-floor-residual-mm 0 is not a positive number"),
    (["--board", "9by6"], "--board '9by6' is not COLSxROWS"),
    (["--preview", "p.gif"], "must end in .png or .jpg"),
])
def test_usage_mistakes_are_one_line(tmp_path: Path, views: list[Path], extra: list[str], message: str,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run([*map(str, views[:3]), "--out", str(tmp_path / "c.json"),
                           "--floor-points", str(_floor(tmp_path)), *extra], capsys)
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err and err.startswith("sanav calibrate: error: ")
    assert not (tmp_path / "c.json").exists()


def test_floor_board_options_are_checked(tmp_path: Path, views: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    base = [*map(str, views[:3]), "--out", str(tmp_path / "c.json"), "--floor-board", str(views[0])]
    code, _, err = _run([*base, "--floor-square", "0", "--floor-origin", "0,0"], capsys)
    assert code == 2 and len(err.splitlines()) == 1 and "--floor-square 0 is not a positive number" in err
    code, _, err = _run(base, capsys)
    assert code == 2 and len(err.splitlines()) == 1 and "--floor-board needs --floor-origin" in err


def test_collinear_and_outlier_floor_points_exit_3_naming_the_point(tmp_path: Path, views: list[Path],
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    line = [([100 + 100 * k, 100 + 60 * k], [0.5 * k, 0.3 * k]) for k in range(5)]
    argv = [*map(str, views), "--out", str(tmp_path / "c.json"), "--floor-points"]
    code, _, err = _run([*argv, str(_floor(tmp_path, line))], capsys)
    assert code == 3 and "5 of the 5 floor points lie on one line" in err
    outlier = [*FLOOR[:4], ([320, 250], [1.6, 0.7]), ([320, 150], [1.1, 1.75])]
    code, _, err = _run([*argv, str(_floor(tmp_path, outlier))], capsys)
    assert code == 3 and len(err.splitlines()) == 1
    assert "floor point 5 of" in err and "over the 20 mm limit" in err
    assert not (tmp_path / "c.json").exists()
    outside = [*FLOOR[:4], ([660, 250], [1.1, 1.25])]
    code, _, err = _run([*argv, str(_floor(tmp_path, outside))], capsys)
    assert code == 3 and "(pixel 660.0, 250.0) is outside the 640x480 image" in err


def test_json_has_per_view_errors_and_a_bad_view_is_left_out(tmp_path: Path, views: list[Path],
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "zz_barrel.png"
    cv2.imwrite(str(bad), barrel_copy(cv2.imread(str(views[0]))))
    code, out, err = _run([*map(str, views), str(bad), "--out", str(tmp_path / "c.json"),
                           "--floor-points", str(_floor(tmp_path)), "--json"], capsys)
    assert code == 0
    data = json.loads(out)
    jsonschema.validate(data, schema("calibrate"))
    assert len(data["views"]) == 11 and data["views_used"] == 10
    left_out = [v for v in data["views"] if not v["used"]]
    assert [v["file"] for v in left_out] == [str(bad)] and left_out[0]["rms_px"] > 2
    assert f"left out {bad}: reprojection RMS" in err and "--keep-all-views keeps it" in err
    assert data["rms_px"] < 0.25 and data["floor"]["max_residual_mm"] < 20
    code, out, _ = _run([*map(str, views), str(bad), "--out", str(tmp_path / "c.json"), "--force",
                         "--floor-points", str(_floor(tmp_path)), "--keep-all-views"], capsys)
    assert code == 0 and "zz_barrel.png  used" in out


def test_the_preview_draws_the_corners_where_they_were_found(tmp_path: Path, views: list[Path],
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    preview = tmp_path / "check.png"
    code, out, err = _run([*map(str, views), "--board", "auto", "--out", str(tmp_path / "c.json"),
                           "--floor-board", str(views[0]), "--floor-origin", "0.5,0.5,0", "--floor-square", "0.03",
                           "--preview", str(preview)], capsys)
    assert code == 0, err
    assert "board: 9x6 inner corners (found by --board auto)" in err
    assert f"and {preview}" in out
    img = cv2.imread(str(preview))
    assert img is not None and img.shape[1] == PANEL_WIDTH_PX
    calib = Calibration.from_json((tmp_path / "c.json").read_text())
    source = cv2.imread(str(views[1]))  # the second tile: grey photo, coloured corner marks
    corners = detect_board(source, (9, 6))
    assert corners is not None
    tile_w = PANEL_WIDTH_PX // TILES_PER_ROW
    scale = tile_w / source.shape[1]
    panel_h = round(source.shape[0] * PANEL_WIDTH_PX / source.shape[1])
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    for u, v in corners.corners_px[::9]:
        x, y = round(tile_w + u * scale), round(panel_h + v * scale)
        patch = hsv[y - 2:y + 3, x - 2:x + 3, 1]
        assert patch.max() > 120, (u, v)  # saturated: a drawn corner, the photo itself is grey
    # the floor grid is drawn in the panel where the calibration puts floor lines (green)
    top = hsv[:panel_h]
    assert np.count_nonzero((top[..., 1] > 150) & (abs(top[..., 0].astype(int) - 60) < 10)) > 2000
    assert calib.image_size_px == (640, 480)


def test_plan_calib_without_image_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["plan", "--scenario", "case1", "--calib", str(tmp_path / "c.json")])
    err = capsys.readouterr().err
    assert code == 2 and "--calib is only used with --image" in err and len(err.splitlines()) <= 2

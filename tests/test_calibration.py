"""Calibration: intrinsics from rendered checkerboards, the floor homography, JSON, the CLI."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay.calibration import (
    Calibration,
    board_floor_points,
    calibrate_intrinsics,
    floor_homography,
)
from sanav_replay.commands import calibrate as calibrate_cmd
from sanav_replay.errors import CalibrationError, ImageSizeError, SanavError, UsageError
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.world import load_scenario

BOARD = (9, 6)
SQUARE_M = 0.025


@pytest.fixture(scope="module")
def camera() -> OverheadCamera:
    return OverheadCamera(load_scenario("case1"), seed=2)


@pytest.fixture(scope="module")
def board_images(camera: OverheadCamera) -> list[np.ndarray]:
    return [camera.render_checkerboard(BOARD, SQUARE_M, i) for i in range(10)]


def _floor_grid() -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(0.0, 3.6, 13), np.linspace(0.0, 2.4, 9))
    return np.column_stack([xs.ravel(), ys.ravel()])


def _reference_points() -> np.ndarray:
    """Marks a user would tape on the floor: map corners, mid-edges and a few inside."""
    return np.array([[0.1, 0.1], [3.5, 0.1], [3.5, 2.3], [0.1, 2.3], [1.8, 0.1], [1.8, 2.3],
                     [0.1, 1.2], [3.5, 1.2], [1.2, 0.8], [2.4, 1.6]])


def test_checkerboards_recover_the_simulated_camera(camera: OverheadCamera, board_images: list[np.ndarray]) -> None:
    intr = calibrate_intrinsics(board_images, BOARD, SQUARE_M)
    assert intr.rejected == ()
    assert intr.rms_px < 0.5
    true_k = camera.true_calibration().camera_matrix
    assert intr.camera_matrix[0, 0] == pytest.approx(true_k[0, 0], rel=0.01)
    assert intr.camera_matrix[1, 1] == pytest.approx(true_k[1, 1], rel=0.01)
    assert intr.camera_matrix[:2, 2] == pytest.approx(true_k[:2, 2], abs=3.0)
    # the homography from floor marks, through the estimated intrinsics, maps back within 1 cm
    marks = _reference_points()
    H = floor_homography(camera.project(marks), marks, intr.camera_matrix, intr.dist_coeffs)
    calib = Calibration(intr.camera_matrix, intr.dist_coeffs, H, intr.image_size_px, intr.rms_px)
    grid = _floor_grid()
    err = np.linalg.norm(calib.floor_from_pixel(camera.project(grid)) - grid, axis=1)
    assert err.max() < 0.01
    back = np.linalg.norm(calib.pixel_from_floor(grid) - camera.project(grid), axis=1)
    assert back.max() < 1.5


def test_too_few_boards_is_an_error(board_images: list[np.ndarray]) -> None:
    blank = np.full_like(board_images[0], 90)
    with pytest.raises(CalibrationError, match="found in 2 of 4 images, need 3"):
        calibrate_intrinsics([board_images[0], blank, board_images[1], blank], BOARD, SQUARE_M)


def test_mixed_image_sizes_name_the_odd_file(board_images: list[np.ndarray]) -> None:
    with pytest.raises(ImageSizeError, match=r"as many calibration images are 640x480 px \(a.png, ...\) as 320x240 px \(b.png"):
        calibrate_intrinsics([board_images[0], board_images[1][:240, :320]], BOARD, SQUARE_M, names=["a.png", "b.png"])
    # the majority size wins, whichever image comes first
    small = board_images[1][:240, :320]
    intr = calibrate_intrinsics([small, *board_images[:4]], BOARD, SQUARE_M, names=["odd.png", *"bcde"])
    assert intr.odd_size == (0,) and intr.image_size_px == (640, 480) and len(intr.used) == 4


_TRUE_CALIBRATION = OverheadCamera(load_scenario("case1"), seed=0).true_calibration()


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 639.0), st.floats(0.0, 479.0))
def test_pixel_floor_round_trip(u: float, v: float) -> None:
    calib = _TRUE_CALIBRATION
    xy = calib.floor_from_pixel((u, v))
    assert xy.shape == (1, 2)
    assert calib.pixel_from_floor(xy)[0] == pytest.approx((u, v), abs=1e-6)


def test_json_round_trip_and_validation(camera: OverheadCamera) -> None:
    calib = camera.true_calibration()
    again = Calibration.from_json(calib.to_json())
    assert again == calib
    assert Calibration.from_dict(calib.to_dict()) == calib
    with pytest.raises(CalibrationError, match="not valid JSON"):
        Calibration.from_json("{")
    bad = calib.to_dict() | {"camera_matrix": [[1, 0], [0, 1]]}
    with pytest.raises(CalibrationError, match="camera_matrix must be 3x3"):
        Calibration.from_dict(bad)
    with pytest.raises(CalibrationError, match="invalid"):
        Calibration.from_dict({"camera_matrix": calib.camera_matrix.tolist()})


def test_image_size_check(camera: OverheadCamera) -> None:
    calib = camera.true_calibration()
    calib.check_image(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ImageSizeError, match="image is 320x240 px but the calibration is for 640x480"):
        calib.check_image(np.zeros((240, 320), np.uint8))


def test_homography_needs_four_pairs(camera: OverheadCamera) -> None:
    calib = camera.true_calibration()
    with pytest.raises(CalibrationError, match="needs >= 4 point pairs, got 3"):
        floor_homography(np.zeros((3, 2)), np.zeros((3, 2)), calib.camera_matrix, calib.dist_coeffs)


def test_board_on_the_floor_gives_the_homography(camera: OverheadCamera) -> None:
    calib = camera.true_calibration()
    floor = board_floor_points(BOARD, 0.15, (0.5, 1.9), 0.0)
    # seen from above with +y up in the image, the first row runs along +x, rows go down the image (-y)
    assert floor[1] == pytest.approx((0.65, 1.9)) and floor[BOARD[0]] == pytest.approx((0.5, 1.75))
    H = floor_homography(camera.project(floor), floor, calib.camera_matrix, calib.dist_coeffs)
    grid = _floor_grid()
    mapped = Calibration(calib.camera_matrix, calib.dist_coeffs, H, calib.image_size_px).floor_from_pixel(camera.project(grid))
    assert np.abs(mapped - grid).max() < 1e-5


def _run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    calibrate_cmd.add_arguments(parser)
    return calibrate_cmd.run(parser.parse_args(argv))


def test_cli_writes_a_calibration(tmp_path: Path, camera: OverheadCamera, board_images: list[np.ndarray],
                                  capsys: pytest.CaptureFixture[str]) -> None:
    paths = []
    for i, img in enumerate(board_images[:6]):
        paths.append(tmp_path / f"board{i}.png")
        cv2.imwrite(str(paths[-1]), img)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640, 3), 90, np.uint8))
    marks = _reference_points()
    points = tmp_path / "floor.json"
    points.write_text(json.dumps({"points": [{"pixel": p.tolist(), "floor_m": f.tolist()}
                                             for p, f in zip(camera.project(marks), marks, strict=True)]}))
    out = tmp_path / "calib.json"
    argv = [*map(str, paths), str(blank), "--board", "9x6", "--square", "0.025", "--out", str(out),
            "--floor-points", str(points)]
    assert _run_cli(argv) == 0
    stdout, stderr = capsys.readouterr()
    assert f"skipped {blank}: 9x6 board not found" in stderr and "skipped" not in stdout
    assert "calibrated from 6 of 7 images" in stdout
    calib = Calibration.from_json(out.read_text())
    grid = _floor_grid()
    assert np.abs(calib.floor_from_pixel(camera.project(grid)) - grid).max() < 0.01

    with pytest.raises(CalibrationError, match="found in 2 of 3 images") as info:
        _run_cli([*map(str, paths[:2]), str(blank), "--out", str(out), "--floor-points", str(points), "--force"])
    assert info.value.exit_code == 3
    with pytest.raises(UsageError, match="exactly one of --floor-points"):
        _run_cli([*map(str, paths), "--out", str(out), "--force"])
    with pytest.raises(UsageError, match="is not COLSxROWS"):
        _run_cli([*map(str, paths), "--board", "9by6", "--out", str(out), "--floor-points", str(points), "--force"])
    points.write_text("[1, 2]")
    with pytest.raises(SanavError, match="floor points .* are invalid"):
        _run_cli([*map(str, paths), "--out", str(out), "--floor-points", str(points), "--force"])


def test_one_point_fast_paths_equal_the_array_code_bit_for_bit() -> None:
    from sanav_replay.calibration import distort_normalized

    rng = np.random.default_rng(2)
    K = np.array([[584.0, 0.3, 319.5], [0.0, 583.0, 239.5], [0.0, 0.0, 1.0]])
    D = np.array([-0.12, 0.03, 0.001, -0.002, 0.004])
    cal = Calibration(K, D, np.diag([0.006, -0.006, 1.0]), (640, 480))
    uv = rng.uniform(-50, 700, (300, 2))
    batch = cal.distort(uv)  # the array code (N > 1)
    for i in range(len(uv)):
        assert cal.distort(uv[i]).tobytes() == batch[i:i + 1].tobytes()
    # and the array code is the documented model
    yn = (uv[:, 1] - K[1, 2]) / K[1, 1]
    xn = (uv[:, 0] - K[0, 2] - K[0, 1] * yn) / K[0, 0]
    d = distort_normalized(np.stack([xn, yn], axis=1), D)
    assert np.array_equal(batch, np.stack([K[0, 0] * d[:, 0] + K[0, 1] * d[:, 1] + K[0, 2], K[1, 1] * d[:, 1] + K[1, 2]], 1))


def test_a_pixels_floor_position_does_not_depend_on_the_points_converted_with_it() -> None:
    """The tracker converts a pixel once (floor_and_scale_at, three points) and reuses that
    position where it had converted it alone or in a pair: every row of floor_from_pixel must be
    the same bits whatever the number of rows (undistortion is per point; the homography product
    is checked here row by row for 1-4 rows)."""
    rng = np.random.default_rng(4)
    H = np.array([[0.0061, 0.0002, -1.9], [-0.0001, -0.0062, 1.5], [1e-6, -2e-6, 1.0]])
    for D in (np.zeros(5), np.array([-0.12, 0.03, 0.001, -0.002, 0.004])):
        cal = Calibration(np.array([[584.0, 0.3, 319.5], [0.0, 583.0, 239.5], [0.0, 0.0, 1.0]]), D, H, (640, 480))
        for _ in range(2000):
            pts = rng.uniform(-20, 660, (4, 2))
            rows = cal.floor_from_pixel(pts)
            for n in (1, 2, 3):
                for start in range(4 - n + 1):
                    assert cal.floor_from_pixel(pts[start:start + n]).tobytes() == rows[start:start + n].tobytes()
            xy, mpp = cal.floor_and_scale_at(pts[0])
            assert xy.tobytes() == rows[0].tobytes() and mpp == cal.metres_per_pixel_at(pts[0])
        many = rng.uniform(-20, 660, (50, 2))  # the array path (more than a few points) agrees too
        assert cal.floor_from_pixel(many).tobytes() == np.vstack([cal.floor_from_pixel(p) for p in many]).tobytes()
        assert cal.pixel_from_floor(cal.floor_from_pixel(many)).shape == (50, 2)


def test_read_calibration_errors_are_one_line(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from sanav_replay.calibration import read_calibration
    from sanav_replay.errors import CalibrationError

    with pytest.raises(CalibrationError, match="does not exist.*sanav calibrate"):
        read_calibration(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        read_calibration(bad)

"""The parameter tree: dotted overrides, validation, round trip through a log's metadata."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sanav_replay.config import (
    PipelineConfig,
    describe_overrides,
    override_values,
    parameter_info,
    parameter_names,
    suggest_names,
)
from sanav_replay.errors import ConfigError
from sanav_replay.log.writer import flatten_config, unflatten_config


def test_override_sets_leaf_and_keeps_the_rest() -> None:
    cfg = PipelineConfig().with_overrides(["detection.threshold=180", "planner.margin_m=0.08"])
    assert cfg.detection.threshold == 180
    assert cfg.planner.margin_m == 0.08
    assert cfg.robot == PipelineConfig().robot


def test_unknown_name_suggests_the_closest_names() -> None:
    with pytest.raises(ConfigError, match=r"unknown parameter 'detection\.thresh'.*did you mean detection\.threshold\?$"):
        PipelineConfig().with_overrides(["detection.thresh=1"])
    with pytest.raises(ConfigError) as info:
        PipelineConfig().with_overrides(["detection.treshold=180"])
    assert str(info.value) == "unknown parameter 'detection.treshold': did you mean detection.threshold?"
    assert len(str(info.value)) < 120  # not the list of all names


@pytest.mark.parametrize("typo, expected", [
    ("margin_m", ["planner.margin_m"]),  # the leaf without its section
    ("planner.cell_size", ["planner.cell_size_m"]),
    ("redetect_interval", ["tracker.redetect_interval_s"]),
    ("cascade", ["tracker.cascade"]),
    ("tracker.kalman_modle", ["tracker.kalman_model"]),
])
def test_suggestions(typo: str, expected: list[str]) -> None:
    assert suggest_names(typo)[: len(expected)] == expected


def test_nothing_close_points_to_sanav_params() -> None:
    with pytest.raises(ConfigError, match=r"unknown parameter 'zzz\.qqq': `sanav params` lists every parameter"):
        PipelineConfig().with_overrides(["zzz.qqq=1"])


@pytest.mark.parametrize("assignment, pattern", [
    ("planner.margin_m=-1", r"planner\.margin_m=-1 is out of range: it must be >= 0 m: allowed: >= 0 \(default 0\.05\)"),
    ("planner.cell_size_m=0", r"must be > 0 m"),
    ("detection.threshold=256", r"must be <= 255"),
    ("tracker.vj_scale_factor=1.0", r"must be > 1"),
    ("camera.jpeg_quality=101", r"must be <= 100"),
])
def test_values_out_of_range_are_usage_errors(assignment: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern) as info:
        PipelineConfig().with_overrides([assignment])
    assert info.value.exit_code == 2


def test_every_parameter_has_meaning_unit_or_range_and_a_default_in_range() -> None:
    """config.py is the one owner: each field is param(default, unit=..., bounds) plus a docstring."""
    infos = parameter_info()
    assert [p.name for p in infos] == parameter_names()
    for p in infos:
        assert p.meaning, f"{p.name}: add a docstring under the field"
        if p.type in ("int", "float"):
            assert p.bounds, f"{p.name}: give its allowed range in param(..., ge/gt/le/lt=...)"
            PipelineConfig().with_overrides([f"{p.name}={p.default}"])  # the default is allowed
        if p.name.endswith(("_m", "_px", "_deg", "_rad", "_s")):
            assert p.unit, f"{p.name}: give its unit in param(..., unit=...)"
    assert {p.name: p.range_text for p in infos if p.name in (
        "detection.threshold", "planner.margin_m", "tracker.kalman_model", "planner.shape_aware",
        "detection.success_tolerance")} == {
        "detection.threshold": "0..255", "planner.margin_m": ">= 0", "tracker.kalman_model": "cv|unicycle",
        "planner.shape_aware": "true|false", "detection.success_tolerance": "> 0, <= 1"}


@given(value=st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_range_check_agrees_with_the_bounds(value: float) -> None:
    info = next(p for p in parameter_info() if p.name == "detection.success_tolerance")
    inside = 0 < value <= 1
    if inside:
        assert PipelineConfig().with_overrides([f"detection.success_tolerance={value!r}"]).detection.success_tolerance == value
    else:
        with pytest.raises(ConfigError, match="out of range"):
            PipelineConfig().with_overrides([f"detection.success_tolerance={value!r}"])
    assert info.bounds == {"gt": 0, "le": 1}


def test_describe_and_type_overrides() -> None:
    assignments = ["detection.threshold=180", "planner.shape_aware=no"]
    assert describe_overrides(assignments) == "detection.threshold=180 (default 200), planner.shape_aware=no (default True)"
    assert override_values(assignments) == {"detection.threshold": 180, "planner.shape_aware": False}


@pytest.mark.parametrize("assignment, pattern", [
    ("detection.threshold=abc", r"detection\.threshold='abc' is not a valid int"),
    ("detection.threshold=1.5", r"not a valid int"),
    ("planner.margin_m=nan", r"not a valid float"),
    ("planner.shape_aware=maybe", r"not a valid bool"),
    ("tracker.kalman_model=ukf", r"choose one of cv, unicycle"),
    ("tracker.kalman_klt_input=position", r"choose one of velocity, displacement"),
    ("detection.threshold", r"is not NAME=VALUE"),
])
def test_wrong_values_are_usage_errors(assignment: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern) as info:
        PipelineConfig().with_overrides([assignment])
    assert info.value.exit_code == 2


def test_every_name_is_addressable() -> None:
    names = parameter_names()
    assert "robot.axle_length_m" in names and "tracker.klt_crop_px" in names
    assert len(names) == len(set(names))


@given(threshold=st.integers(0, 255), margin=st.floats(0.0, 0.5, allow_nan=False), shape=st.booleans())
def test_metadata_round_trip(threshold: int, margin: float, shape: bool) -> None:
    cfg = PipelineConfig().with_overrides(
        [f"detection.threshold={threshold}", f"planner.margin_m={margin!r}", f"planner.shape_aware={shape}"])
    assert unflatten_config(flatten_config(cfg)) == cfg
    assert PipelineConfig.from_json(cfg.to_json()) == cfg


@pytest.mark.parametrize("fps, every, lost, interval_s, lost_s", [
    ("30.0", "30", "1", 1.0, 0.0),
    ("10.0", "10", "1", 1.0, 0.0),
    ("15.0", "45", "4", 3.0, 0.2),
])
def test_logs_with_per_frame_tracker_settings_still_read(fps: str, every: str, lost: str,
                                                         interval_s: float, lost_s: float) -> None:
    """Logs written before the tracker settings were in seconds store frame counts in sanav.config."""
    flat = flatten_config(PipelineConfig())
    for new in ("tracker.redetect_interval_s", "tracker.vj_full_frame_after_lost_s"):
        del flat[new]
    flat |= {"camera.fps_nominal": fps, "tracker.redetect_every_frames": every,
             "tracker.vj_full_frame_after_lost_frames": lost}
    cfg = unflatten_config(flat)
    assert cfg.tracker.redetect_interval_s == pytest.approx(interval_s)
    assert cfg.tracker.vj_full_frame_after_lost_s == pytest.approx(lost_s)
    assert cfg.camera.fps_nominal == float(fps)
    with pytest.raises(ConfigError, match="redetect_every_frames='x' is not a valid int"):
        unflatten_config(flat | {"tracker.redetect_every_frames": "x"})
    with pytest.raises(ConfigError, match="must be positive"):
        unflatten_config(flat | {"camera.fps_nominal": "0"})

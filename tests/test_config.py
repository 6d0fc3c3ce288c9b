"""The parameter tree: dotted overrides, validation, round trip through a log's metadata."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sanav_replay.config import PipelineConfig, parameter_names
from sanav_replay.errors import ConfigError
from sanav_replay.log.writer import flatten_config, unflatten_config


def test_override_sets_leaf_and_keeps_the_rest() -> None:
    cfg = PipelineConfig().with_overrides(["detection.threshold=180", "planner.margin_m=0.08"])
    assert cfg.detection.threshold == 180
    assert cfg.planner.margin_m == 0.08
    assert cfg.robot == PipelineConfig().robot


def test_unknown_name_lists_valid_names() -> None:
    with pytest.raises(ConfigError, match=r"unknown parameter 'detection\.thresh'.*detection\.threshold"):
        PipelineConfig().with_overrides(["detection.thresh=1"])


@pytest.mark.parametrize("assignment, pattern", [
    ("detection.threshold=abc", r"detection\.threshold='abc' is not a valid int"),
    ("detection.threshold=1.5", r"not a valid int"),
    ("planner.margin_m=nan", r"not a valid float"),
    ("planner.shape_aware=maybe", r"not a valid bool"),
    ("tracker.kalman_model=ukf", r"choose one of cv, unicycle"),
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

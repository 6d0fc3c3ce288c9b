"""The one parameter tree of the pipeline: frozen dataclasses, addressed by dotted names.

Every default here is the single owner of that fact (the chapter's values, SPEC's fixes).
The tree is written into each log's ``sanav.config`` metadata and read back by replay;
``--set planner.margin_m=0.08`` overrides a leaf through :func:`with_overrides`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Literal, TypeVar

from sanav_replay.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class RobotParams:
    """The differential-drive robot (chapter 5.2; SPEC facts)."""

    length_m: float = 0.30
    """Body length L along the heading."""
    breadth_m: float = 0.30
    """Body breadth B across the heading."""
    axle_length_m: float = 0.175
    """Wheel separation (the L of the kinematic equations)."""
    wheel_diameter_m: float = 0.102
    """Driven wheel diameter (0.102 m is the value behind the chapter's velocity figures)."""
    speed_units: int = 300
    """Dynamixel EX-106 wheel-mode speed value used for driving (of 0..1023 per direction)."""
    rpm_per_unit: float = 0.111
    """Dynamixel EX-106 wheel-mode speed resolution, rpm per speed unit."""
    max_speed_units: int = 1023
    """Motor limit per direction in Dynamixel speed units."""

    @property
    def footprint_m(self) -> float:
        """M = max(L, B), the size that decides whether a gap is passable."""
        return max(self.length_m, self.breadth_m)

    @property
    def circumradius_m(self) -> float:
        """Radius of the circle swept when turning in place: sqrt(L^2 + B^2) / 2."""
        return math.hypot(self.length_m, self.breadth_m) / 2.0

    @property
    def wheel_radius_m(self) -> float:
        return self.wheel_diameter_m / 2.0


@dataclass(frozen=True)
class CameraParams:
    """How frames are stored (the camera's geometry lives in the calibration)."""

    width_px: int = 640
    height_px: int = 480
    fps_nominal: float = 30.0
    jpeg_quality: int = 80
    """JPEG quality used when frames are encoded at capture (0-100)."""


@dataclass(frozen=True)
class DetectionParams:
    """Obstacle detection (chapter 5.5): gray, global binary threshold, erosion, clustering."""

    threshold: int = 200
    """Global binary threshold on the gray image (0-255); pixels above it are obstacle."""
    erode_kernel_px: int = 3
    """Side of the square (rectangular) erosion kernel in pixels."""
    cluster_distance_px: float = 25.0
    """White pixels closer than this (Euclidean, px) belong to one obstacle."""
    min_area_px: int = 30
    """Clusters with fewer white pixels than this are noise, not obstacles."""
    restore_eroded: bool = True
    """Dilate the eroded mask back with the same kernel (a morphological opening) before clustering
    and measuring, so the erosion removes specks but does not shrink obstacles by a pixel per side."""
    success_tolerance: float = 0.10
    """A detection is correct when position and size errors are within this fraction."""
    redetect_every_frames: int = 0
    """Re-run obstacle detection every N frames (0 = once at start, as in the chapter)."""


@dataclass(frozen=True)
class PlannerParams:
    """Grid and A* / shape-aware planning (steps 1 and 3)."""

    cell_size_m: float = 0.12
    """Grid resolution; the chapter uses 0.12 m and 0.15 m."""
    margin_m: float = 0.05
    """Safety margin: a gap d is passable iff d > M + margin; clearance margin/2 each side."""
    turn_cost_per_45deg: float = 0.05
    """Extra cost (in cell lengths) per 45 degrees of heading change in the shape-aware search."""
    shape_aware: bool = True
    """Re-plan with the robot's shape when the plain plan is infeasible for the body."""
    gap_report_max_m: float = 1.0
    """Gaps (obstacle-obstacle or obstacle-wall) up to this width, metres, are listed in plans."""


@dataclass(frozen=True)
class SmoothingParams:
    """Corner smoothing (step 4)."""

    sample_spacing_m: float = 0.02
    """Maximum distance between consecutive samples of the smoothed path."""
    corner_cut_m: float = 0.12
    """How far before and after a corner the spline starts and ends (at most half a segment)."""


@dataclass(frozen=True)
class ControllerParams:
    """Path following (step 5)."""

    lookahead_m: float = 0.20
    """Pure-pursuit look-ahead distance along the smoothed path."""
    goal_tolerance_m: float = 0.05
    """The goal is reached when the robot centre is this close to it."""
    heading_gain: float = 2.0
    """Proportional gain on heading error when turning in place (1/s)."""
    turn_in_place_deg: float = 60.0
    """Heading errors larger than this are removed by turning in place first."""
    turn_align_deg: float = 3.0
    """A turn in place (at a sharp path corner or above turn_in_place_deg) ends within this heading error."""


@dataclass(frozen=True)
class TrackerParams:
    """Viola-Jones detection, KLT tracking and Kalman filtering (steps 6 and 7)."""

    cascade: str = ""
    """Path of the cascade XML; empty = the cascade shipped with the package."""
    vj_scale_factor: float = 1.1
    vj_min_neighbors: int = 3
    vj_search_crop_px: int = 160
    """Side of the square crop around the predicted position searched by Viola-Jones."""
    vj_size_tolerance: float = 0.2
    """Window sides within +-this fraction of the expected one (from the calibration) are scanned."""
    vj_full_frame_after_lost_s: float = 0.0
    """Search the whole frame instead of the predicted crop once the robot has been lost for
    longer than this, s (0: from the second frame without a measurement on, at any frame rate)."""
    klt_max_corners: int = 40
    klt_quality_level: float = 0.01
    klt_min_distance_px: int = 3
    klt_window_px: int = 15
    klt_pyramid_levels: int = 2
    klt_crop_px: int = 128
    """Side of the square crop around the robot on which optical flow runs."""
    klt_fb_max_error_px: float = 1.0
    """Forward-backward round-trip error above which a KLT point is dropped."""
    klt_min_points: int = 6
    """Re-detect with Viola-Jones when fewer KLT points survive."""
    redetect_interval_s: float = 0.5
    """Re-detect with Viola-Jones this long after the last detection even when KLT is healthy, s
    (chosen with the process and displacement noise below on the selection seeds of
    ``benchmarks/tracker_fps.py``: they hold at 10, 15 and 30 fps)."""
    kalman_model: Literal["cv", "unicycle"] = "cv"
    """'cv' = constant velocity (KalmanFilter); 'unicycle' = prediction from wheel commands (EKF)."""
    kalman_process_noise: float = 0.01
    """Process noise spectral density of the 'cv' filter, m^2/s^3 (white acceleration noise; the
    per-step covariance follows from each frame's dt, so the setting does not depend on the fps)."""
    kalman_measurement_noise_m: float = 0.01
    """Standard deviation of the KLT position measurement, metres."""
    kalman_detection_noise_m: float = 0.006
    """Standard deviation of a re-detected (Viola-Jones window centre) position, metres."""
    kalman_klt_displacement_noise_px: float = 0.1
    """Std of one median KLT displacement measurement between two frames, px (an error of the
    feature positions, not a rate); the 'cv' filter takes displacement / dt as a velocity with
    std this * (m per px) / dt."""
    kalman_gate_sigma: float = 5.0
    """Measurements farther than this many sigmas (Mahalanobis) from the prediction are rejected."""
    kalman_initial_position_sigma_m: float = 0.05
    """Initial position standard deviation (m) when a track starts."""
    kalman_initial_speed_sigma_m_s: float = 0.3
    """Initial velocity standard deviation (m/s) of the 'cv' filter."""
    kalman_initial_heading_sigma_rad: float = 0.1
    """Initial heading std (rad) when an initial pose is given (pi without one)."""
    unicycle_wheel_noise: float = 0.06
    """Relative std of each wheel's travel against its command (slip, speed error) in the EKF."""
    unicycle_position_noise_m_s: float = 0.02
    """Additive position random walk of the EKF, m per sqrt(s)."""
    unicycle_heading_noise_rad_s: float = 0.05
    """Additive heading random walk of the EKF, rad per sqrt(s)."""
    rts_smoothing: bool = False
    """Offline only: run a Rauch-Tung-Striebel smoother over the whole track."""


@dataclass(frozen=True)
class SafetyParams:
    """How a live run with real wheels stops (not part of the pipeline tree: no replay needs it)."""

    command_timeout_s: float = 0.25
    """Host watchdog: wheels to speed 0 when no new command was sent for this long (a frame stall)."""
    bus_watchdog_ms: int = 200
    """Protocol 2.0 Bus Watchdog(98) armed at this period (multiple of 20 ms, 20..2540; 0 = off):
    the servos stop by themselves when the host is silent this long (even after SIGKILL)."""
    track_lost_s: float = 2.0
    """End the run (stopped_by=track_lost) when the tracker has been lost this long after a first fix."""
    camera_stall_s: float = 2.0
    """A network or USB camera that delivers no frame for this long is lost (stopped_by=camera_lost)."""
    camera_reconnects: int = 0
    """Reopen a lost camera this many times before ending the run."""
    torque_off_at_end: bool = True
    """Switch torque off after the final speed-0 command."""
    health_period_s: float = 0.2
    """The watchdog thread reads one servo register this often; a servo that stops answering ends the run."""
    reply_margin_ms: float = 250.0
    """Added to dynamixel-sdk's status-packet timeout (2 x 16 ms latency timer + 2 ms + bytes): the SDK
    times its wait on the wall clock while polling, so a host thread that waits for the CPU or the GIL
    would otherwise report a servo that did answer as missing."""

    def with_overrides(self, assignments: Iterable[str]) -> SafetyParams:
        """Apply ``name=value`` assignments (``--safety camera_stall_s=0.5``)."""
        params = self
        known = [f.name for f in fields(SafetyParams)]
        for assignment in assignments:
            name, sep, raw = (part.strip() for part in assignment.partition("="))
            if not sep or name not in known:
                raise ConfigError(f"unknown safety setting {assignment!r}", hint=f"valid names: {', '.join(known)}")
            params = replace(params, **{name: _coerce(raw, _resolved_type(SafetyParams, name), name)})
        return params


@dataclass(frozen=True)
class PipelineConfig:
    """Every parameter of the pipeline, as one tree."""

    robot: RobotParams = field(default_factory=RobotParams)
    camera: CameraParams = field(default_factory=CameraParams)
    detection: DetectionParams = field(default_factory=DetectionParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    smoothing: SmoothingParams = field(default_factory=SmoothingParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    tracker: TrackerParams = field(default_factory=TrackerParams)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PipelineConfig:
        """Build from a (possibly partial) nested dict; unknown keys are an error.

        Tracker settings that older logs stored per frame are converted (``LEGACY_TRACKER``).
        """
        return _from_dict(cls, _upgrade_legacy(data), prefix="")

    @classmethod
    def from_json(cls, text: str) -> PipelineConfig:
        return cls.from_dict(json.loads(text))

    def with_overrides(self, assignments: Iterable[str]) -> PipelineConfig:
        """Apply ``section.name=value`` assignments; raise ConfigError listing valid names."""
        cfg = self
        for assignment in assignments:
            name, sep, raw = assignment.partition("=")
            if not sep:
                raise ConfigError(
                    f"override {assignment!r} is not NAME=VALUE",
                    hint="write e.g. --set detection.threshold=180",
                )
            cfg = _set_dotted(cfg, name.strip(), raw.strip())
        return cfg


LEGACY_TRACKER: Mapping[str, str] = {
    "redetect_every_frames": "redetect_interval_s",
    "vj_full_frame_after_lost_frames": "vj_full_frame_after_lost_s",
}
"""Per-frame tracker settings of logs written before they were in seconds -> today's names."""


def _upgrade_legacy(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """Convert per-frame tracker settings with the log's own frame rate (camera.fps_nominal):
    every N frames -> N / fps s; full frame after N lost frames -> (N - 1) / fps s."""
    tracker = data.get("tracker") if isinstance(data, Mapping) else None
    if not isinstance(tracker, Mapping) or not any(k in tracker for k in LEGACY_TRACKER):
        return data
    camera = data.get("camera")
    fps = _coerce(camera.get("fps_nominal", CameraParams.fps_nominal) if isinstance(camera, Mapping)
                  else CameraParams.fps_nominal, float, "camera.fps_nominal")
    if fps <= 0:
        raise ConfigError(f"camera.fps_nominal={fps} must be positive to convert per-frame tracker settings")
    new = {k: v for k, v in tracker.items() if k not in LEGACY_TRACKER}
    if "redetect_every_frames" in tracker:
        frames = _coerce(tracker["redetect_every_frames"], int, "tracker.redetect_every_frames")
        new.setdefault("redetect_interval_s", frames / fps)
    if "vj_full_frame_after_lost_frames" in tracker:
        frames = _coerce(tracker["vj_full_frame_after_lost_frames"], int, "tracker.vj_full_frame_after_lost_frames")
        new.setdefault("vj_full_frame_after_lost_s", max(0, frames - 1) / fps)
    return {**data, "tracker": new}


def parameter_names() -> list[str]:
    """Every dotted parameter name, e.g. ``detection.threshold``."""
    names = []
    for section in fields(PipelineConfig):
        sub = _resolved_type(PipelineConfig, section.name)
        for leaf in fields(sub):
            names.append(f"{section.name}.{leaf.name}")
    return names


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _resolved_type(cls: type, name: str) -> Any:
    return _type_hints(cls)[name]


def _coerce(value: Any, target: Any, name: str) -> Any:
    origin = typing.get_origin(target)
    if origin is Literal:
        allowed = typing.get_args(target)
        if value not in allowed:
            raise ConfigError(
                f"{name}={value!r} is not allowed", hint=f"choose one of {', '.join(map(str, allowed))}"
            )
        return value
    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(target)
        if value is None and type(None) in args:
            return None
        target = next(a for a in args if a is not type(None))
    try:
        if target is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "1", "yes", "on"):
                return True
            if isinstance(value, str) and value.lower() in ("false", "0", "no", "off"):
                return False
            raise ValueError(value)
        if target is int:
            if isinstance(value, bool):
                raise ValueError(value)
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        if target is float:
            if isinstance(value, bool):
                raise ValueError(value)
            result = float(value)
            if not math.isfinite(result):
                raise ValueError(value)
            return result
        if target is str:
            return str(value)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{name}={value!r} is not a valid {getattr(target, '__name__', target)}",
            hint="give a value of that type",
        ) from None
    return value


def _from_dict(cls: type[T], data: Mapping[str, Any], prefix: str) -> T:
    if not isinstance(data, Mapping):
        raise ConfigError(f"parameter section {prefix or '<root>'} is not a mapping")
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(
                f"unknown parameter {prefix}{key}",
                hint=f"valid names: {', '.join(parameter_names())}",
            )
        target = _resolved_type(cls, key)
        if is_dataclass(target):
            kwargs[key] = _from_dict(target, value, prefix=f"{prefix}{key}.")  # type: ignore[arg-type]
        else:
            kwargs[key] = _coerce(value, target, f"{prefix}{key}")
    return cls(**kwargs)


def _set_dotted(cfg: PipelineConfig, name: str, raw: str) -> PipelineConfig:
    section, dot, leaf = name.partition(".")
    if not dot or name not in parameter_names():
        raise ConfigError(
            f"unknown parameter {name!r}", hint=f"valid names: {', '.join(parameter_names())}"
        )
    sub = getattr(cfg, section)
    target = _resolved_type(type(sub), leaf)
    value = _coerce(raw, target, name)
    return replace(cfg, **{section: replace(sub, **{leaf: value})})

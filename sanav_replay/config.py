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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Literal, TypeVar

from sanav_replay.errors import ConfigError

T = TypeVar("T")


def param(default: Any, *, unit: str = "", ge: float | None = None, gt: float | None = None,
          le: float | None = None, lt: float | None = None) -> Any:
    """A parameter field: its default, unit and allowed range (bounds inclusive for ge/le,
    exclusive for gt/lt). The attribute docstring under the field is its one-line meaning;
    ``sanav params`` lists all four and ``--set`` enforces the range."""
    bounds = {k: v for k, v in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)) if v is not None}
    return field(default=default, metadata={"unit": unit, "bounds": bounds})


@dataclass(frozen=True)
class RobotParams:
    """The differential-drive robot (chapter 5.2; SPEC facts)."""

    length_m: float = param(0.30, unit="m", gt=0)
    """Body length L along the heading."""
    breadth_m: float = param(0.30, unit="m", gt=0)
    """Body breadth B across the heading."""
    axle_length_m: float = param(0.175, unit="m", gt=0)
    """Wheel separation (the L of the kinematic equations)."""
    wheel_diameter_m: float = param(0.102, unit="m", gt=0)
    """Driven wheel diameter (0.102 m is the value behind the chapter's velocity figures)."""
    speed_units: int = param(300, unit="speed unit", ge=0, le=1023)
    """Dynamixel EX-106 wheel-mode speed value used for driving (of 0..1023 per direction)."""
    rpm_per_unit: float = param(0.111, unit="rpm", gt=0)
    """Dynamixel EX-106 wheel-mode speed resolution, rpm per speed unit."""
    max_speed_units: int = param(1023, unit="speed unit", ge=1, le=1023)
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

    width_px: int = param(640, unit="px", ge=1)
    """Frame width as stored in the log."""
    height_px: int = param(480, unit="px", ge=1)
    """Frame height as stored in the log."""
    fps_nominal: float = param(30.0, unit="frames/s", gt=0)
    """Nominal camera frame rate."""
    jpeg_quality: int = param(80, ge=0, le=100)
    """JPEG quality used when frames are encoded at capture (0-100)."""


@dataclass(frozen=True)
class DetectionParams:
    """Obstacle detection (chapter 5.5): gray, global binary threshold, erosion, clustering."""

    threshold: int = param(200, unit="grey level", ge=0, le=255)
    """Global binary threshold on the gray image (0-255); pixels above it are obstacle."""
    erode_kernel_px: int = param(3, unit="px", ge=1)
    """Side of the square (rectangular) erosion kernel in pixels."""
    cluster_distance_px: float = param(25.0, unit="px", gt=0)
    """White pixels closer than this (Euclidean, px) belong to one obstacle."""
    min_area_px: int = param(30, unit="px", ge=0)
    """Clusters with fewer white pixels than this are noise, not obstacles."""
    restore_eroded: bool = param(True)
    """Dilate the eroded mask back with the same kernel (a morphological opening) before clustering
    and measuring, so the erosion removes specks but does not shrink obstacles by a pixel per side."""
    success_tolerance: float = param(0.10, unit="fraction", gt=0, le=1)
    """A detection is correct when position and size errors are within this fraction."""
    redetect_every_frames: int = param(0, unit="frames", ge=0)
    """Re-run obstacle detection every N frames (0 = once at start, as in the chapter)."""


@dataclass(frozen=True)
class PlannerParams:
    """Grid and A* / shape-aware planning (steps 1 and 3)."""

    cell_size_m: float = param(0.12, unit="m", gt=0)
    """Grid resolution; the chapter uses 0.12 m and 0.15 m."""
    margin_m: float = param(0.05, unit="m", ge=0)
    """Safety margin: a gap d is passable iff d > M + margin; clearance margin/2 each side."""
    turn_cost_per_45deg: float = param(0.05, unit="cells", ge=0)
    """Extra cost (in cell lengths) per 45 degrees of heading change in the shape-aware search."""
    shape_aware: bool = param(True)
    """Re-plan with the robot's shape when the plain plan is infeasible for the body."""
    gap_report_max_m: float = param(1.0, unit="m", ge=0)
    """Gaps (obstacle-obstacle or obstacle-wall) up to this width, metres, are listed in plans."""
    tolerance_m: float = param(0.03, unit="m", ge=0, le=0.5)
    """Execution tolerance the plan keeps beyond margin/2 wherever the passage allows (tracking + following error)."""
    clearance_weight: float = param(1.5, unit="m/m", ge=0)
    """Cost of passing close: metres of path length per metre of clearance short of margin/2 + tolerance_m."""


@dataclass(frozen=True)
class SmoothingParams:
    """Corner smoothing (step 4)."""

    sample_spacing_m: float = param(0.02, unit="m", gt=0)
    """Maximum distance between consecutive samples of the smoothed path."""
    corner_cut_m: float = param(0.12, unit="m", ge=0)
    """How far before and after a corner the spline starts and ends (at most half a segment)."""


@dataclass(frozen=True)
class ControllerParams:
    """Path following (step 5)."""

    lookahead_m: float = param(0.20, unit="m", gt=0)
    """Pure-pursuit look-ahead distance along the smoothed path."""
    goal_tolerance_m: float = param(0.05, unit="m", gt=0)
    """The goal is reached when the robot centre is this close to it."""
    heading_gain: float = param(2.0, unit="1/s", gt=0)
    """Proportional gain on heading error when turning in place (1/s)."""
    turn_in_place_deg: float = param(60.0, unit="deg", ge=0, le=180)
    """Heading errors larger than this are removed by turning in place first."""
    turn_align_deg: float = param(3.0, unit="deg", gt=0, le=180)
    """A turn in place (at a sharp path corner or above turn_in_place_deg) ends within this heading error."""
    clearance_horizon_s: float = param(0.2, unit="s", ge=0)
    """Stop the robot (end state stopped, event clearance_stop) when its body, driven by the command
    for this long from the estimated pose, would come closer than planner.margin_m / 2 to a sensed
    obstacle or the map boundary than it is now; 0 = never."""
    corner_slowdown_m: float = param(0.05, unit="m", ge=0)
    """Speed at a corner: drive speed / (1 + this x the largest |curvature| within lookahead_m ahead)."""


@dataclass(frozen=True)
class TrackerParams:
    """Viola-Jones detection, KLT tracking and Kalman filtering (steps 6 and 7)."""

    cascade: str = param("")
    """Path of the cascade XML; empty = the cascade shipped with the package."""
    vj_scale_factor: float = param(1.1, gt=1)
    """Viola-Jones image pyramid step between scanned window sizes (OpenCV scaleFactor)."""
    vj_min_neighbors: int = param(3, ge=0)
    """Overlapping raw detections needed to accept a robot window (OpenCV minNeighbors)."""
    vj_search_crop_px: int = param(160, unit="px", ge=24)
    """Side of the square crop around the predicted position searched by Viola-Jones."""
    vj_size_tolerance: float = param(0.2, unit="fraction", ge=0, lt=1)
    """Window sides within +-this fraction of the expected one (from the calibration) are scanned."""
    vj_full_frame_after_lost_s: float = param(0.0, unit="s", ge=0)
    """Search the whole frame instead of the predicted crop once the robot has been lost for
    longer than this, s (0: from the second frame without a measurement on, at any frame rate)."""
    klt_max_corners: int = param(40, ge=1)
    """Most Shi-Tomasi corners selected on the robot for KLT tracking."""
    klt_quality_level: float = param(0.01, gt=0, lt=1)
    """Shi-Tomasi corner quality, relative to the best corner in the crop."""
    klt_min_distance_px: int = param(3, unit="px", ge=0)
    """Least distance between two selected corners."""
    klt_window_px: int = param(15, unit="px", ge=3)
    """Side of the Lucas-Kanade search window at each pyramid level."""
    klt_pyramid_levels: int = param(2, ge=0)
    """Pyramid levels above the full image used by Lucas-Kanade (0 = full image only)."""
    klt_crop_px: int = param(128, unit="px", ge=8)
    """Side of the square crop around the robot on which optical flow runs."""
    klt_fb_max_error_px: float = param(1.0, unit="px", gt=0)
    """Forward-backward round-trip error above which a KLT point is dropped."""
    klt_min_points: int = param(6, ge=1)
    """Re-detect with Viola-Jones when fewer KLT points survive."""
    redetect_interval_s: float = param(0.5, unit="s", ge=0)
    """Re-detect with Viola-Jones this long after the last detection even when KLT is healthy, s
    (chosen with kalman_klt_input and the process and displacement noise below on the selection seeds of
    ``benchmarks/tracker_fps.py``: they hold at 10, 15 and 30 fps)."""
    kalman_model: Literal["cv", "unicycle"] = param("cv")
    """'cv' = constant velocity (KalmanFilter); 'unicycle' = prediction from wheel commands (EKF)."""
    kalman_process_noise: float = param(0.01, unit="m^2/s^3", gt=0)
    """Process noise spectral density of the 'cv' filter, m^2/s^3 (white acceleration noise; the
    per-step covariance follows from each frame's dt, so the setting does not depend on the fps)."""
    kalman_measurement_noise_m: float = param(0.01, unit="m", gt=0)
    """Standard deviation of the KLT position measurement, metres."""
    kalman_detection_noise_m: float = param(0.006, unit="m", gt=0)
    """Standard deviation of a re-detected (Viola-Jones window centre) position, metres."""
    kalman_klt_input: Literal["velocity", "displacement"] = param("displacement")
    """How the 'cv' filter takes one frame's KLT displacement d: 'velocity' = a measurement of the
    velocity d / dt after a constant-velocity prediction (lags by a frame when the robot stops or
    turns in place); 'displacement' = the prediction itself, x_k = x_(k-1) + d, v_k = d / dt (no
    constant-velocity assumption while KLT tracks; frames without KLT predict at constant velocity)."""
    kalman_klt_displacement_noise_px: float = param(0.1, unit="px", gt=0)
    """Std of one median KLT displacement measurement between two frames, px (an error of the
    feature positions, not a rate); the 'cv' filter takes displacement / dt as a velocity with
    std this * (m per px) / dt."""
    kalman_gate_sigma: float = param(5.0, unit="sigma", gt=0)
    """Measurements farther than this many sigmas (Mahalanobis) from the prediction are rejected."""
    kalman_initial_position_sigma_m: float = param(0.05, unit="m", gt=0)
    """Initial position standard deviation (m) when a track starts."""
    kalman_initial_speed_sigma_m_s: float = param(0.3, unit="m/s", gt=0)
    """Initial velocity standard deviation (m/s) of the 'cv' filter."""
    kalman_initial_heading_sigma_rad: float = param(0.1, unit="rad", gt=0)
    """Initial heading std (rad) when an initial pose is given (pi without one)."""
    unicycle_wheel_noise: float = param(0.06, unit="fraction", ge=0)
    """Relative std of each wheel's travel against its command (slip, speed error) in the EKF."""
    unicycle_position_noise_m_s: float = param(0.02, unit="m/sqrt(s)", ge=0)
    """Additive position random walk of the EKF, m per sqrt(s)."""
    unicycle_heading_noise_rad_s: float = param(0.05, unit="rad/sqrt(s)", ge=0)
    """Additive heading random walk of the EKF, rad per sqrt(s)."""
    rts_smoothing: bool = param(False)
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

ABSENT_FROM_OLDER_LOGS: Mapping[str, str] = {"controller.clearance_horizon_s": "0"}
"""Parameters added after logs were recorded -> the value those runs ran with (dotted name ->
text as in ``sanav.config``): a log whose config lacks the name is replayed as it ran live."""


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


@dataclass(frozen=True)
class ParamInfo:
    """What ``sanav params`` shows about one parameter."""

    name: str
    """Dotted name, e.g. ``detection.threshold``."""
    type: str
    """``int``, ``float``, ``bool``, ``str`` or ``choice``."""
    default: Any
    unit: str
    """Physical unit ('' when dimensionless or not a quantity)."""
    bounds: dict[str, float]
    """Allowed range: any of ge/gt/le/lt; empty = any value of the type."""
    choices: tuple[str, ...]
    """The allowed values of a choice parameter."""
    meaning: str
    """One line: what the parameter does."""

    @property
    def range_text(self) -> str:
        """The allowed range as text: ``0..255``, ``> 0``, ``cv|unicycle``, ``-`` (any)."""
        if self.choices:
            return "|".join(self.choices)
        b = self.bounds
        if set(b) == {"ge", "le"}:
            return f"{b['ge']:g}..{b['le']:g}"
        if b:
            return ", ".join(f"{_BOUND_TEST[k][1]} {v:g}" for k, v in sorted(b.items(), key=lambda kv: "gl".index(kv[0][0])))
        return "true|false" if self.type == "bool" else "-"

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "type": self.type, "default": self.default, "unit": self.unit,
                "range": self.range_text, "bounds": dict(self.bounds), "choices": list(self.choices),
                "meaning": self.meaning}


@functools.cache
def _attribute_docs(cls: type) -> dict[str, str]:
    """Field name -> first line of the docstring written under it in the class body."""
    import ast
    import inspect
    import textwrap

    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs: dict[str, str] = {}
    for node, after in zip(body, body[1:], strict=False):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _type_name(target: Any) -> str:
    if typing.get_origin(target) is Literal:
        return "choice"
    return getattr(target, "__name__", str(target))


@functools.cache
def parameter_info() -> tuple[ParamInfo, ...]:
    """Every parameter with its default, unit, range and meaning, in tree order."""
    out = []
    for section in fields(PipelineConfig):
        sub = _resolved_type(PipelineConfig, section.name)
        docs = _attribute_docs(sub)
        for leaf in fields(sub):
            target = _resolved_type(sub, leaf.name)
            choices = tuple(map(str, typing.get_args(target))) if typing.get_origin(target) is Literal else ()
            out.append(ParamInfo(
                name=f"{section.name}.{leaf.name}", type=_type_name(target), default=leaf.default,
                unit=str(leaf.metadata.get("unit", "")), bounds=dict(leaf.metadata.get("bounds", {})),
                choices=choices, meaning=docs.get(leaf.name, ""),
            ))
    return tuple(out)


def suggest_names(name: str, *, limit: int = 3) -> list[str]:
    """The parameter names closest to a misspelt one (difflib), best first; leaf names count too."""
    import difflib

    names = parameter_names()
    section, _, leaf = name.rpartition(".")
    same_leaf = [n for n in names if n.rpartition(".")[2] == leaf]  # right name, wrong or no section
    in_section = {n.rpartition(".")[2]: n for n in names if n.partition(".")[0] == section}
    if in_section:  # a known section: the closest leaves in it
        close = [in_section[m] for m in difflib.get_close_matches(leaf, list(in_section), n=limit, cutoff=0.6)]
    else:
        close = difflib.get_close_matches(name, names, n=limit, cutoff=0.8)
        if not close:
            leaves: dict[str, list[str]] = {}
            for n in names:
                leaves.setdefault(n.rpartition(".")[2], []).append(n)
            close = [n for m in difflib.get_close_matches(leaf, list(leaves), n=limit, cutoff=0.7)
                     for n in leaves[m]]
    return list(dict.fromkeys(same_leaf + close))[:limit]


SECTION_LIST_MAX = 8
"""A wrong leaf in a section with at most this many parameters lists them all."""


def _unknown_name(name: str) -> ConfigError:
    close = suggest_names(name)
    section = name.partition(".")[0]
    in_section = [n for n in parameter_names() if n.partition(".")[0] == section]
    if close:
        hint = f"did you mean {' or '.join(close)}?"
    elif in_section and len(in_section) <= SECTION_LIST_MAX:
        hint = f"{section} has {', '.join(in_section)}"
    elif in_section:
        hint = f"`sanav params {section}` lists its {len(in_section)} parameters"
    else:
        hint = "`sanav params` lists every parameter with its default, unit and range"
    return ConfigError(f"unknown parameter {name!r}", hint=hint)


_BOUND_TEST = {"ge": (lambda v, b: v >= b, ">="), "gt": (lambda v, b: v > b, ">"),
               "le": (lambda v, b: v <= b, "<="), "lt": (lambda v, b: v < b, "<")}


@functools.cache
def _bounds(name: str) -> tuple[dict[str, float], str, Any]:
    """(bounds, unit, default) of a parameter from its field metadata (no docstrings parsed)."""
    section, _, leaf = name.partition(".")
    f = next(f for f in fields(_resolved_type(PipelineConfig, section)) if f.name == leaf)
    return dict(f.metadata.get("bounds", {})), str(f.metadata.get("unit", "")), f.default


def _check_range(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    bounds, unit_name, default = _bounds(name)
    info = ParamInfo(name, "", default, unit_name, bounds, (), "")
    for key, bound in info.bounds.items():
        test, sign = _BOUND_TEST[key]
        if not test(value, bound):
            unit = f" {info.unit}" if info.unit and not info.unit.startswith(("fraction", "Dyn")) else ""
            raise ConfigError(f"{info.name}={value:g} is out of range: it must be {sign} {bound:g}{unit}",
                              hint=f"allowed: {info.range_text} (default {info.default})")


def parameter_value(cfg: PipelineConfig, name: str) -> Any:
    """The value of the dotted parameter ``name`` (``detection.threshold``) in ``cfg``."""
    group, _, field_name = name.partition(".")
    return getattr(getattr(cfg, group), field_name)


def override_values(assignments: Iterable[str]) -> dict[str, Any]:
    """``{"detection.threshold": 180}``: the typed values of valid ``--set`` assignments."""
    cfg = PipelineConfig().with_overrides(assignments)
    names = [a.partition("=")[0].strip() for a in assignments]
    return {n: parameter_value(cfg, n) for n in names}


def _shown(value: Any) -> str:
    return repr(value) if value == "" else str(value)


def describe_overrides(assignments: Iterable[str], base_values: Sequence[Mapping[str, Any]] | None = None) -> str:
    """``detection.threshold=180 (default 200), ...`` for the applied ``--set`` assignments.

    ``base_values``: what each replayed log ran with (its parameter values by name); the
    banner then names the log's own value, ``(log 190)``, or every distinct value of several
    logs, ``(logs 190, 200)``. An empty string shows as ``''``."""
    info = {p.name: p for p in parameter_info()}
    parts = []
    for assignment in assignments:
        name, _, raw = assignment.partition("=")
        name = name.strip()
        p = info.get(name)
        was = ""
        if base_values:
            seen = list(dict.fromkeys(_shown(v[name]) for v in base_values if name in v))
            if seen:
                was = f" (log{'s' if len(seen) > 1 else ''} {', '.join(seen)})"
        elif p is not None:
            was = f" (default {_shown(p.default)})"
        parts.append(f"{name}={raw.strip() or repr('')}{was}")
    return ", ".join(parts)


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
            raise _unknown_name(f"{prefix}{key}")
        target = _resolved_type(cls, key)
        if is_dataclass(target):
            kwargs[key] = _from_dict(target, value, prefix=f"{prefix}{key}.")  # type: ignore[arg-type]
        else:
            kwargs[key] = _coerce(value, target, f"{prefix}{key}")
    return cls(**kwargs)


def _set_dotted(cfg: PipelineConfig, name: str, raw: str) -> PipelineConfig:
    section, dot, leaf = name.partition(".")
    if not dot or name not in parameter_names():
        raise _unknown_name(name)
    sub = getattr(cfg, section)
    target = _resolved_type(type(sub), leaf)
    value = _coerce(raw, target, name)
    _check_range(name, value)
    return replace(cfg, **{section: replace(sub, **{leaf: value})})

"""The Python side of every log topic: frozen dataclasses with numpy arrays.

Each topic of :mod:`sanav_replay.log.topics` maps to one class here. Every message has
``stamp_ns``: the capture time of the data in ns since the Unix epoch (or since the
simulated clock's epoch), written as ``header.stamp``. Units are in the field names.
Arrays are converted to a fixed dtype and shape and made read-only at construction;
``==`` compares arrays element-wise exactly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sanav_replay.errors import BadInputError
from sanav_replay.world import Obstacle, Pose2D

FRAME_CAMERA = "camera"
"""Raw image pixels: x right, y down."""
FRAME_FLOOR = "floor"
"""Map frame: origin at the map's lower-left corner, x along U, y along V, angles CCW."""
FRAME_ROBOT = "base_link"
"""Robot body: x forward, y left."""

KLT_STATUS_OK = "ok"
KLT_STATUS_LOST = "lost"
KLT_STATUS_REDETECTED = "redetected"
KLT_STATUSES = (KLT_STATUS_OK, KLT_STATUS_LOST, KLT_STATUS_REDETECTED)
"""Index in this tuple == the uint8 ``status`` value (sanav_msgs/KltTrack STATUS_* consts)."""

# rcl_interfaces/msg/Log levels
LOG_DEBUG, LOG_INFO, LOG_WARN, LOG_ERROR, LOG_FATAL = 10, 20, 30, 40, 50

MAX_STAMP_NS = (2**31) * 1_000_000_000 - 1
"""Largest ``stamp_ns`` a message may carry (builtin_interfaces/Time sec is int32)."""


def _array(owner: object, name: str, value: Any, dtype: Any, shape: tuple[int | None, ...]) -> None:
    """Coerce ``owner.name`` to a read-only array of ``dtype`` with ``shape`` (None = any)."""
    try:
        arr = np.array(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise BadInputError(
            f"{type(owner).__name__}.{name} is not convertible to {np.dtype(dtype).name}: {err}"
        ) from None
    if arr.size == 0 and len(shape) > 1:
        arr = arr.reshape((0,) + tuple(s or 0 for s in shape[1:]))
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise BadInputError(
            f"{type(owner).__name__}.{name} must have shape {want}, got {arr.shape}"
        )
    arr.setflags(write=False)
    object.__setattr__(owner, name, arr)


def _check_stamp(owner: object) -> None:
    stamp = owner.stamp_ns  # type: ignore[attr-defined]
    if not isinstance(stamp, int | np.integer) or not 0 <= int(stamp) <= MAX_STAMP_NS:
        raise BadInputError(
            f"{type(owner).__name__}.stamp_ns must be an int in [0, 2^31 s) ns, got {stamp!r}"
        )
    object.__setattr__(owner, "stamp_ns", int(stamp))


class _ArrayEq:
    """Field-wise ``==`` that compares numpy arrays exactly (dtype-independent values)."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class CompressedFrame(_ArrayEq):
    """One camera frame as captured (``/camera/image/compressed``)."""

    stamp_ns: int
    data: bytes
    """Encoded image bytes (JPEG for ``format == "jpeg"``)."""
    format: str = "jpeg"
    frame_id: str = FRAME_CAMERA

    def __post_init__(self) -> None:
        _check_stamp(self)
        if not isinstance(self.data, bytes):
            object.__setattr__(self, "data", bytes(self.data))


@dataclass(frozen=True, eq=False)
class CameraInfoMsg(_ArrayEq):
    """Camera intrinsics (``/camera/camera_info``), OpenCV conventions, raw pixels."""

    stamp_ns: int
    width_px: int
    height_px: int
    camera_matrix: np.ndarray
    """(3, 3) K in pixels."""
    dist_coeffs: np.ndarray
    """(N,) OpenCV k1, k2, p1, p2, k3 (plumb_bob: N = 5)."""
    rectification: np.ndarray = field(default_factory=lambda: np.eye(3))
    """(3, 3) R (identity for a monocular camera)."""
    projection: np.ndarray | None = None
    """(3, 4) P in pixels; None = [K | 0]."""
    distortion_model: str = "plumb_bob"
    frame_id: str = FRAME_CAMERA

    def __post_init__(self) -> None:
        _check_stamp(self)
        _array(self, "camera_matrix", self.camera_matrix, np.float64, (3, 3))
        _array(self, "dist_coeffs", self.dist_coeffs, np.float64, (None,))
        _array(self, "rectification", self.rectification, np.float64, (3, 3))
        if self.projection is None:
            object.__setattr__(self, "projection", np.hstack([self.camera_matrix, np.zeros((3, 1))]))
        _array(self, "projection", self.projection, np.float64, (3, 4))

    @classmethod
    def from_calibration(cls, stamp_ns: int, calibration: Any) -> CameraInfoMsg:
        """From a :class:`sanav_replay.calibration.Calibration` (K, D, image_size_px)."""
        width, height = calibration.image_size_px
        return cls(stamp_ns, int(width), int(height), calibration.camera_matrix, calibration.dist_coeffs)


@dataclass(frozen=True, eq=False)
class ObstacleArrayMsg(_ArrayEq):
    """Obstacles as N rows (``/world/obstacles``, ``/world/obstacles_truth``), floor frame."""

    stamp_ns: int
    ids: np.ndarray
    """(N,) obstacle ids (uint32 range)."""
    center_xy_m: np.ndarray
    """(N, 2) rectangle centres, floor metres."""
    size_xy_m: np.ndarray
    """(N, 2) side lengths along the obstacle's own axes, metres."""
    angle_rad: np.ndarray
    """(N,) rotation CCW from +x."""
    bbox_px: np.ndarray | None = None
    """(N, 4) axis-aligned x, y, w, h in raw pixels; zeros = not from an image (truth)."""
    area_px: np.ndarray | None = None
    """(N,) white-pixel count of the detection; 0 = not from an image."""
    frame_id: str = FRAME_FLOOR

    def __post_init__(self) -> None:
        _check_stamp(self)
        _array(self, "ids", self.ids, np.int64, (None,))
        n = len(self.ids)
        _array(self, "center_xy_m", self.center_xy_m, np.float64, (n, 2))
        _array(self, "size_xy_m", self.size_xy_m, np.float64, (n, 2))
        _array(self, "angle_rad", self.angle_rad, np.float64, (n,))
        bbox = np.zeros((n, 4)) if self.bbox_px is None else self.bbox_px
        area = np.zeros(n) if self.area_px is None else self.area_px
        _array(self, "bbox_px", bbox, np.int64, (n, 4))
        _array(self, "area_px", area, np.int64, (n,))

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def from_obstacles(
        cls,
        stamp_ns: int,
        obstacles: Any,
        bbox_px: Any = None,
        area_px: Any = None,
    ) -> ObstacleArrayMsg:
        """From a sequence of :class:`~sanav_replay.world.Obstacle` (plus optional px data)."""
        obs = list(obstacles)
        return cls(
            stamp_ns,
            ids=np.array([o.id for o in obs], dtype=np.int64),
            center_xy_m=np.array([o.center_xy_m for o in obs], dtype=float).reshape(-1, 2),
            size_xy_m=np.array([o.size_xy_m for o in obs], dtype=float).reshape(-1, 2),
            angle_rad=np.array([o.angle_rad for o in obs], dtype=float),
            bbox_px=bbox_px,
            area_px=area_px,
        )

    def to_obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(
            Obstacle(int(i), (float(c[0]), float(c[1])), (float(s[0]), float(s[1])), float(a))
            for i, c, s, a in zip(self.ids, self.center_xy_m, self.size_xy_m, self.angle_rad, strict=True)
        )


@dataclass(frozen=True, eq=False)
class GridMsg(_ArrayEq):
    """An occupancy grid (``/map/grid``, ``/map/blocked_gaps``), floor frame.

    ``occupancy[row, col]``: 0 free, 100 occupied, -1 unknown; row 0 at y = 0 (the ROS
    OccupancyGrid row-major layout starting at the origin cell), col along x.
    """

    stamp_ns: int
    occupancy: np.ndarray
    """(rows, cols) int8."""
    cell_size_m: float
    """Cell side; stored as float32 (nav_msgs/MapMetaData.resolution)."""
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    """Floor position of the lower-left corner of cell (0, 0)."""
    frame_id: str = FRAME_FLOOR

    def __post_init__(self) -> None:
        _check_stamp(self)
        _array(self, "occupancy", self.occupancy, np.int8, (None, None))
        object.__setattr__(self, "cell_size_m", float(self.cell_size_m))
        object.__setattr__(self, "origin_xy_m", (float(self.origin_xy_m[0]), float(self.origin_xy_m[1])))

    @classmethod
    def from_bool(cls, stamp_ns: int, occupied: Any, cell_size_m: float) -> GridMsg:
        """From a boolean (rows, cols) array (True = occupied -> 100)."""
        return cls(stamp_ns, np.where(np.asarray(occupied, dtype=bool), 100, 0), cell_size_m)

    @property
    def occupied(self) -> np.ndarray:
        """(rows, cols) bool: cells with occupancy > 50."""
        return np.asarray(self.occupancy > 50)


@dataclass(frozen=True, eq=False)
class PathMsg(_ArrayEq):
    """A planned path (``/plan/*``), floor frame; orientation of each pose from heading."""

    stamp_ns: int
    xy_m: np.ndarray
    """(N, 2) floor metres."""
    heading_rad: np.ndarray
    """(N,) heading CCW from +x, in (-pi, pi] after a round trip through the log."""
    frame_id: str = FRAME_FLOOR

    def __post_init__(self) -> None:
        _check_stamp(self)
        _array(self, "xy_m", self.xy_m, np.float64, (None, 2))
        _array(self, "heading_rad", self.heading_rad, np.float64, (len(self.xy_m),))

    def __len__(self) -> int:
        return len(self.xy_m)


@dataclass(frozen=True, eq=False)
class TwistMsg(_ArrayEq):
    """Commanded body velocity (``/cmd_vel``): linear.x and angular.z, base_link."""

    stamp_ns: int
    v_m_s: float
    omega_rad_s: float
    frame_id: str = FRAME_ROBOT

    def __post_init__(self) -> None:
        _check_stamp(self)


@dataclass(frozen=True, eq=False)
class WheelStateMsg(_ArrayEq):
    """Commanded wheel rates (``/wheels/command``), JointState left_wheel, right_wheel."""

    stamp_ns: int
    left_rad_s: float
    right_rad_s: float
    frame_id: str = FRAME_ROBOT

    def __post_init__(self) -> None:
        _check_stamp(self)


@dataclass(frozen=True, eq=False)
class DynamixelMsg(_ArrayEq):
    """Dynamixel wheel-mode speed values (``/wheels/dynamixel``), 0..2047 each."""

    stamp_ns: int
    left_units: int
    right_units: int
    saturated: bool = False
    frame_id: str = FRAME_ROBOT

    def __post_init__(self) -> None:
        _check_stamp(self)
        for name in ("left_units", "right_units"):
            value = getattr(self, name)
            if not 0 <= int(value) <= 2047:
                raise BadInputError(f"DynamixelMsg.{name} must be in 0..2047, got {value}")
            object.__setattr__(self, name, int(value))
        object.__setattr__(self, "saturated", bool(self.saturated))


@dataclass(frozen=True, eq=False)
class RobotDetectionMsg(_ArrayEq):
    """Viola-Jones detection of the robot (``/tracking/detection``), raw image pixels."""

    stamp_ns: int
    found: bool
    bbox_px: tuple[int, int, int, int] = (0, 0, 0, 0)
    """x, y, w, h (zeros when not found)."""
    score: float = 0.0
    frame_id: str = FRAME_CAMERA

    def __post_init__(self) -> None:
        _check_stamp(self)
        if len(self.bbox_px) != 4:
            raise BadInputError(f"RobotDetectionMsg.bbox_px must be (x, y, w, h), got {self.bbox_px!r}")
        object.__setattr__(self, "bbox_px", tuple(int(v) for v in self.bbox_px))
        object.__setattr__(self, "found", bool(self.found))


@dataclass(frozen=True, eq=False)
class KltTrackMsg(_ArrayEq):
    """The KLT track of the robot (``/tracking/klt``)."""

    stamp_ns: int
    status: str
    """One of KLT_STATUSES: ok, lost, redetected."""
    position_px: np.ndarray
    """(2,) tracked robot centre, raw image pixels."""
    position_floor_m: np.ndarray
    """(2,) the same point on the floor, metres."""
    valid: bool
    points_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    """(N, 2) float32 tracked feature points, raw image pixels."""
    frame_id: str = FRAME_CAMERA

    def __post_init__(self) -> None:
        _check_stamp(self)
        if self.status not in KLT_STATUSES:
            raise BadInputError(
                f"KltTrackMsg.status must be one of {', '.join(KLT_STATUSES)}, got {self.status!r}"
            )
        _array(self, "position_px", self.position_px, np.float64, (2,))
        _array(self, "position_floor_m", self.position_floor_m, np.float64, (2,))
        _array(self, "points_px", self.points_px, np.float32, (None, 2))
        object.__setattr__(self, "valid", bool(self.valid))


@dataclass(frozen=True, eq=False)
class PoseCovMsg(_ArrayEq):
    """A planar pose with covariance (``/tracking/kf``, ``/tracking/pose_estimate``), floor.

    ``covariance_xyt`` is the (3, 3) covariance of (x_m, y_m, theta_rad); in the ROS 6x6
    (x, y, z, roll, pitch, yaw) matrix it occupies rows/cols 0, 1, 5, the rest is zero.
    """

    stamp_ns: int
    x_m: float
    y_m: float
    theta_rad: float
    covariance_xyt: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    frame_id: str = FRAME_FLOOR

    def __post_init__(self) -> None:
        _check_stamp(self)
        _array(self, "covariance_xyt", self.covariance_xyt, np.float64, (3, 3))

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x_m, self.y_m, self.theta_rad)


@dataclass(frozen=True, eq=False)
class PoseMsg(_ArrayEq):
    """A planar pose (``/ground_truth/pose``), floor frame."""

    stamp_ns: int
    x_m: float
    y_m: float
    theta_rad: float
    frame_id: str = FRAME_FLOOR

    def __post_init__(self) -> None:
        _check_stamp(self)

    @classmethod
    def from_pose(cls, stamp_ns: int, pose: Pose2D) -> PoseMsg:
        return cls(stamp_ns, pose.x_m, pose.y_m, pose.theta_rad)

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x_m, self.y_m, self.theta_rad)


@dataclass(frozen=True, eq=False)
class EventMsg(_ArrayEq):
    """Something happened (``/events``): ``kind`` is the Log ``name``, ``text`` its ``msg``."""

    stamp_ns: int
    kind: str
    text: str = ""
    level: int = LOG_INFO

    def __post_init__(self) -> None:
        _check_stamp(self)


def wrap_angle_rad(theta_rad: float) -> float:
    """Wrap to (-pi, pi] (the range headings come back from a quaternion)."""
    wrapped = math.remainder(theta_rad, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


LOG_MESSAGE_TYPES: tuple[type, ...] = (
    CompressedFrame, CameraInfoMsg, ObstacleArrayMsg, GridMsg, PathMsg, TwistMsg,
    WheelStateMsg, DynamixelMsg, RobotDetectionMsg, KltTrackMsg, PoseCovMsg, PoseMsg, EventMsg,
)

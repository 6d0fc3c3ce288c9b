"""ROS 2 message definitions (``ros2msg``) of every type the log uses.

Standard types are copied field for field from ROS 2 (Humble/Jazzy; comments dropped,
every type reference fully qualified). Project types live in package ``sanav_msgs``.
:func:`schema_text` concatenates a type with the definitions of every type it uses —
``builtin_interfaces/Time`` included — separated as rosbag2 writes them::

    <definition of the type>
    ================================================================================
    MSG: std_msgs/Header
    <definition>
    ...
"""

from __future__ import annotations

import re
from functools import cache

SEPARATOR = "=" * 80

DEFINITIONS: dict[str, str] = {
    # --- standard ROS 2 types -------------------------------------------------------------
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/msg/CompressedImage": (
        "std_msgs/Header header\nstring format\nuint8[] data\n"
    ),
    "sensor_msgs/msg/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    ),
    "sensor_msgs/msg/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
    ),
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n"
    ),
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/Pose": (
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    ),
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    "geometry_msgs/msg/PoseWithCovariance": (
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n"
    ),
    "geometry_msgs/msg/PoseWithCovarianceStamped": (
        "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "geometry_msgs/msg/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/msg/TwistStamped": "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
    "nav_msgs/msg/MapMetaData": (
        "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\n"
        "uint32 height\ngeometry_msgs/Pose origin\n"
    ),
    "nav_msgs/msg/OccupancyGrid": (
        "std_msgs/Header header\nnav_msgs/MapMetaData info\nint8[] data\n"
    ),
    "nav_msgs/msg/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    "rcl_interfaces/msg/Log": (
        "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
        "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\n"
        "string function\nuint32 line\n"
    ),
    # --- project types (no standard type fits) ---------------------------------------------
    "sanav_msgs/msg/Obstacle": (
        "# One rectangular obstacle: floor frame metres/radians; bbox/area in raw image px\n"
        "# (bbox_w_px == 0: no image detection behind it, e.g. ground truth).\n"
        "uint32 id\nfloat64 center_x_m\nfloat64 center_y_m\nfloat64 size_x_m\n"
        "float64 size_y_m\nfloat64 angle_rad\nint32 bbox_x_px\nint32 bbox_y_px\n"
        "int32 bbox_w_px\nint32 bbox_h_px\nuint32 area_px\n"
    ),
    "sanav_msgs/msg/ObstacleArray": (
        "std_msgs/Header header\nsanav_msgs/Obstacle[] obstacles\n"
    ),
    "sanav_msgs/msg/DynamixelCommand": (
        "# Dynamixel EX-106 wheel-mode speed values, 0..2047 (0-1023 one direction,\n"
        "# 1024-2047 the other); saturated: the command hit the motor limit.\n"
        "std_msgs/Header header\nuint16 left_speed_units\nuint16 right_speed_units\n"
        "bool saturated\n"
    ),
    "sanav_msgs/msg/RobotDetection": (
        "# Viola-Jones detection of the robot in raw image pixels.\n"
        "std_msgs/Header header\nbool found\nint32 bbox_x_px\nint32 bbox_y_px\n"
        "int32 bbox_w_px\nint32 bbox_h_px\nfloat64 score\n"
    ),
    "sanav_msgs/msg/KltTrack": (
        "# KLT track of the robot. points_px: x0, y0, x1, y1, ... raw image pixels.\n"
        "uint8 STATUS_OK=0\nuint8 STATUS_LOST=1\nuint8 STATUS_REDETECTED=2\n"
        "std_msgs/Header header\nuint8 status\nfloat64 position_x_px\nfloat64 position_y_px\n"
        "float64 position_x_m\nfloat64 position_y_m\nbool valid\nfloat32[] points_px\n"
    ),
}

_PRIMITIVES = frozenset(
    ["bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"]
)
_FIELD_RE = re.compile(r"^\s*([A-Za-z0-9_/]+)(\[[^\]]*\])?\s+([A-Za-z0-9_]+)(.*)$")


def _full_name(ref: str) -> str:
    """``std_msgs/Header`` -> ``std_msgs/msg/Header``."""
    pkg, _, name = ref.rpartition("/")
    return f"{pkg.split('/')[0]}/msg/{name}"


def dependencies(msgtype: str) -> list[str]:
    """Every type ``msgtype`` uses, depth first in order of first use, each once."""
    seen: list[str] = []

    def visit(name: str) -> None:
        for line in DEFINITIONS[name].splitlines():
            line = line.split("#", 1)[0]
            match = _FIELD_RE.match(line)
            if not match or "=" in match.group(4):
                continue  # blank, comment or constant
            ref = match.group(1)
            if ref in _PRIMITIVES:
                continue
            dep = _full_name(ref)
            if dep not in seen:
                seen.append(dep)
                visit(dep)

    visit(msgtype)
    return seen


@cache
def schema_text(msgtype: str) -> str:
    """The concatenated ros2msg schema of ``msgtype`` (``pkg/msg/Type``) as rosbag2 writes it."""
    parts = [DEFINITIONS[msgtype].rstrip("\n")]
    for dep in dependencies(msgtype):
        pkg, _, name = dep.split("/")
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{name}\n{DEFINITIONS[dep].rstrip(chr(10))}")
    return "\n".join(parts) + "\n"

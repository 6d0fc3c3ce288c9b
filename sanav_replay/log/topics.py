"""The log format in one place: every topic, its ROS 2 type, units, frame and cadence.

A sanav log is one MCAP file per run (profile ``ros2``): messages are ROS 2 CDR with
their ``ros2msg`` schemas embedded (see :mod:`sanav_replay.log.schemas`), so ROS 2 tools,
Foxglove, Rerun and any MCAP reader open it without this project.

Times: every message's MCAP ``log_time`` is the receive time in ns since the Unix epoch
(wall clock for live runs, a simulated clock for batch runs — metadata ``sanav.run.clock``
says which); ``header.stamp`` (and ``publish_time``) is the capture time of the data.

Frames: ``camera`` = raw image pixels (x right, y down); ``floor`` = map frame, origin at
the map's lower-left corner, x along the length U, y along the breadth V, z up, angles CCW
from +x; ``base_link`` = the robot body (x forward).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from sanav_replay.log import messages as m

# Frame ids, KLT statuses and log levels are defined next to the dataclasses that default
# to them (messages.py cannot import this module); this module is their public face.
from sanav_replay.log.messages import FRAME_CAMERA as FRAME_CAMERA
from sanav_replay.log.messages import FRAME_FLOOR as FRAME_FLOOR
from sanav_replay.log.messages import FRAME_ROBOT as FRAME_ROBOT
from sanav_replay.log.messages import KLT_STATUS_LOST as KLT_STATUS_LOST
from sanav_replay.log.messages import KLT_STATUS_OK as KLT_STATUS_OK
from sanav_replay.log.messages import KLT_STATUS_REDETECTED as KLT_STATUS_REDETECTED
from sanav_replay.log.messages import KLT_STATUSES as KLT_STATUSES
from sanav_replay.log.messages import LOG_DEBUG as LOG_DEBUG
from sanav_replay.log.messages import LOG_ERROR as LOG_ERROR
from sanav_replay.log.messages import LOG_FATAL as LOG_FATAL
from sanav_replay.log.messages import LOG_INFO as LOG_INFO
from sanav_replay.log.messages import LOG_WARN as LOG_WARN

Cadence = Literal["once", "per_frame", "on_change"]

# --- well-known strings -------------------------------------------------------------------
PROFILE = "ros2"
"""MCAP header profile."""
MESSAGE_ENCODING = "cdr"
"""MCAP channel message encoding (ROS 2 CDR, little endian)."""
SCHEMA_ENCODING = "ros2msg"
"""MCAP schema encoding (concatenated ROS 2 .msg text, rosbag2 style)."""

METADATA_RUN = "sanav.run"
"""Run facts: scenario, trial, seed, software_version, start_time_ns, clock, source."""
METADATA_CONFIG = "sanav.config"
"""Every PipelineConfig parameter as dotted name -> string value."""
METADATA_TASK = "sanav.task"
"""The task (map, obstacles given, start, goal) as :meth:`sanav_replay.pipeline.Task.to_metadata` writes it."""
METADATA_RECORDER = "sanav.recorder"
"""How a live run went: frames, drops per topic, why it stopped, camera rate, command latency."""
METADATA_WHEELS = "sanav.wheels"
"""Real wheels of a live run: driver, port, protocol, baud, ids, signs, rpm_per_unit, units_recorded."""
ATTACHMENT_CALIBRATION = "calibration.json"
MEDIA_TYPE_JSON = "application/json"

CLOCK_WALL = "wall"
CLOCK_SIMULATED = "simulated"
CLOCKS = (CLOCK_WALL, CLOCK_SIMULATED)

WHEEL_JOINT_NAMES = ("left_wheel", "right_wheel")

EVENT_REPLAN = "replan"
EVENT_NO_PATH = "no_path"
EVENT_TRACK_LOST = "track_lost"
EVENT_DROPS = "drops"
EVENT_GOAL_REACHED = "goal_reached"
EVENT_WHEELS_WATCHDOG = "wheels_watchdog"
"""The host watchdog stopped the wheels between two frames (no command within its timeout)."""
EVENT_CLEARANCE_STOP = "clearance_stop"
"""The pipeline stopped the robot: its predicted body would come closer than margin / 2."""
EVENT_KINDS = (EVENT_REPLAN, EVENT_NO_PATH, EVENT_TRACK_LOST, EVENT_DROPS, EVENT_GOAL_REACHED,
               EVENT_WHEELS_WATCHDOG, EVENT_CLEARANCE_STOP)
"""Known event kinds (the ``name`` field of rcl_interfaces/msg/Log); others are allowed."""

# --- topic names -----------------------------------------------------------------------------
CAMERA_IMAGE = "/camera/image/compressed"
CAMERA_INFO = "/camera/camera_info"
OBSTACLES = "/world/obstacles"
OBSTACLES_TRUTH = "/world/obstacles_truth"
MAP_GRID = "/map/grid"
MAP_BLOCKED_GAPS = "/map/blocked_gaps"
PLAN_ASTAR = "/plan/astar"
PLAN_SHAPE_AWARE = "/plan/shape_aware"
PLAN_SMOOTHED = "/plan/smoothed"
CMD_VEL = "/cmd_vel"
WHEELS_COMMAND = "/wheels/command"
WHEELS_DYNAMIXEL = "/wheels/dynamixel"
TRACKING_DETECTION = "/tracking/detection"
TRACKING_KLT = "/tracking/klt"
TRACKING_KF = "/tracking/kf"
TRACKING_POSE_ESTIMATE = "/tracking/pose_estimate"
GROUND_TRUTH_POSE = "/ground_truth/pose"
EVENTS = "/events"
REFERENCE_ODOM = "/reference/odom"


@dataclass(frozen=True)
class TopicSpec:
    """One stream of the log."""

    name: str
    msgtype: str
    """ROS 2 type, ``pkg/msg/Type`` (the MCAP schema name)."""
    dataclass: type
    """The frozen dataclass of :mod:`sanav_replay.log.messages` that carries it in Python."""
    units: str
    frame_id: str
    cadence: Cadence
    description: str


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(CAMERA_IMAGE, "sensor_msgs/msg/CompressedImage", m.CompressedFrame,
              "JPEG bytes", FRAME_CAMERA, "per_frame", "overhead camera frame as captured"),
    TopicSpec(CAMERA_INFO, "sensor_msgs/msg/CameraInfo", m.CameraInfoMsg,
              "K, P in px; D OpenCV plumb_bob", FRAME_CAMERA, "once",
              "intrinsics of the calibration (full calibration: attachment calibration.json)"),
    TopicSpec(OBSTACLES, "sanav_msgs/msg/ObstacleArray", m.ObstacleArrayMsg,
              "centre/size m, angle rad, bbox/area px", FRAME_FLOOR, "on_change",
              "obstacles detected in the frame"),
    TopicSpec(OBSTACLES_TRUTH, "sanav_msgs/msg/ObstacleArray", m.ObstacleArrayMsg,
              "centre/size m, angle rad", FRAME_FLOOR, "once",
              "simulator ground truth obstacles (no bbox: zeros)"),
    TopicSpec(MAP_GRID, "nav_msgs/msg/OccupancyGrid", m.GridMsg,
              "cell m; 0 free, 100 occupied, -1 unknown", FRAME_FLOOR, "on_change",
              "occupancy grid the planner used (row 0 at y = 0)"),
    TopicSpec(MAP_BLOCKED_GAPS, "nav_msgs/msg/OccupancyGrid", m.GridMsg,
              "cell m; 100 = closed gap", FRAME_FLOOR, "on_change",
              "cells closed because the robot cannot pass the gap"),
    TopicSpec(PLAN_ASTAR, "nav_msgs/msg/Path", m.PathMsg, "m, heading rad", FRAME_FLOOR,
              "on_change", "plain 8-connected A* path (cell centroids)"),
    TopicSpec(PLAN_SHAPE_AWARE, "nav_msgs/msg/Path", m.PathMsg, "m, heading rad", FRAME_FLOOR,
              "on_change", "shape-aware path (cell centroids)"),
    TopicSpec(PLAN_SMOOTHED, "nav_msgs/msg/Path", m.PathMsg, "m, heading rad", FRAME_FLOOR,
              "on_change", "smoothed path the controller follows"),
    TopicSpec(CMD_VEL, "geometry_msgs/msg/TwistStamped", m.TwistMsg, "m/s, rad/s", FRAME_ROBOT,
              "per_frame", "commanded body velocity (linear.x, angular.z)"),
    TopicSpec(WHEELS_COMMAND, "sensor_msgs/msg/JointState", m.WheelStateMsg, "rad/s",
              FRAME_ROBOT, "per_frame", "commanded wheel rates (left_wheel, right_wheel)"),
    TopicSpec(WHEELS_DYNAMIXEL, "sanav_msgs/msg/DynamixelCommand", m.DynamixelMsg,
              "Dynamixel speed units 0..2047", FRAME_ROBOT, "per_frame",
              "speed values sent to the motors: 0..1023, +1024 clockwise (with real wheels as put on "
              "the wire; Protocol 2.0 Goal Velocity in this sign-magnitude form; unit in sanav.wheels)"),
    TopicSpec(TRACKING_DETECTION, "sanav_msgs/msg/RobotDetection", m.RobotDetectionMsg,
              "bbox px", FRAME_CAMERA, "per_frame", "Viola-Jones detection of the robot"),
    TopicSpec(TRACKING_KLT, "sanav_msgs/msg/KltTrack", m.KltTrackMsg, "px, floor m",
              FRAME_CAMERA, "per_frame", "KLT track: status, position, feature points"),
    TopicSpec(TRACKING_KF, "geometry_msgs/msg/PoseWithCovarianceStamped", m.PoseCovMsg,
              "m, rad; covariance m^2/rad^2", FRAME_FLOOR, "per_frame",
              "Kalman-filtered robot pose"),
    TopicSpec(TRACKING_POSE_ESTIMATE, "geometry_msgs/msg/PoseWithCovarianceStamped",
              m.PoseCovMsg, "m, rad", FRAME_FLOOR, "per_frame",
              "the controller's x, y, theta estimate"),
    TopicSpec(GROUND_TRUTH_POSE, "geometry_msgs/msg/PoseStamped", m.PoseMsg, "m, rad",
              FRAME_FLOOR, "per_frame", "simulator ground-truth robot pose"),
    TopicSpec(EVENTS, "rcl_interfaces/msg/Log", m.EventMsg, "-", "", "on_change",
              "events; kind in `name` (replan, no_path, track_lost, drops, ...)"),
    TopicSpec(REFERENCE_ODOM, "geometry_msgs/msg/PoseStamped", m.PoseMsg, "m, rad", "odom", "per_frame",
              "odometry of an imported bag (nav_msgs/Odometry pose), kept as a reference track"),
)

TOPIC_BY_NAME: dict[str, TopicSpec] = {t.name: t for t in TOPICS}

PLAN_TOPICS: dict[str, str] = {
    "astar": PLAN_ASTAR,
    "shape_aware": PLAN_SHAPE_AWARE,
    "smoothed": PLAN_SMOOTHED,
}


def topic_spec(name: str) -> TopicSpec:
    """The spec of a sanav topic; KeyError-free: raises MissingTopicError naming the known ones."""
    from sanav_replay.errors import MissingTopicError

    try:
        return TOPIC_BY_NAME[name]
    except KeyError:
        raise MissingTopicError(
            f"{name!r} is not a sanav log topic",
            hint=f"known topics: {', '.join(TOPIC_BY_NAME)}",
        ) from None

"""The one pipeline: live recording and offline replay both drive :meth:`Pipeline.step`.

Per frame (SPEC, the chapter's seven steps):

1-3. on the first frame (and every ``detection.redetect_every_frames``): sense obstacles
     (threshold / erode / cluster, floor metres through the calibration), then plan:
     plain A* on cells, re-planned shape-aware when the plain plan is infeasible for the body;
4.   smooth the chosen plan;
5.   follow it: wheel commands from the controller's pose estimate; the robot is stopped for
     good (state ``stopped``, event ``clearance_stop``) when the command, driven for
     ``controller.clearance_horizon_s``, would bring its body closer than margin / 2 to a
     sensed obstacle or the boundary (and closer than it is);
6-7. detect (Viola-Jones), track (KLT) and filter (Kalman) the robot.

A stage is a pure function of its inputs and the pipeline's explicit state (obstacles, plan,
follower, tracker, last command). There is no clock, randomness or global inside: the
frame's capture stamp comes in from the source, so replaying a log with the same
parameters reproduces what ran live.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sanav_replay.calibration import Calibration
from sanav_replay.clearance import predicted_clearance_m
from sanav_replay.config import PipelineConfig
from sanav_replay.control import PathFollower, WheelCommand
from sanav_replay.errors import ImageSizeError, NoPathError
from sanav_replay.planning.shape_aware import ClosedGaps, PlanResult, closed_gaps_view, plan_paths
from sanav_replay.planning.smoothing import SmoothedPath, smooth_path
from sanav_replay.tracking.detector import RobotDetector
from sanav_replay.tracking.tracker import RobotTracker, TrackStep
from sanav_replay.vision.jpeg import GrayImage, whole
from sanav_replay.vision.obstacles import ObstacleDetection, detect_obstacles
from sanav_replay.world import Obstacle, Pose2D, ids_from_truth


@dataclass(frozen=True)
class Task:
    """What the robot is asked to do, written into every log (``sanav.task`` metadata)."""

    map_size_m: tuple[float, float]
    """(U, V) of the task space in the floor frame."""
    goal_xy_m: tuple[float, float]
    start_heading_rad: float = 0.0
    """The heading the robot is placed at (the top marker is rotation-symmetric)."""

    def to_metadata(self) -> dict[str, str]:
        return {
            "map_u_m": repr(self.map_size_m[0]),
            "map_v_m": repr(self.map_size_m[1]),
            "goal_x_m": repr(self.goal_xy_m[0]),
            "goal_y_m": repr(self.goal_xy_m[1]),
            "start_heading_rad": repr(self.start_heading_rad),
        }

    @classmethod
    def from_metadata(cls, data: dict[str, str]) -> Task:
        return cls(
            map_size_m=(float(data["map_u_m"]), float(data["map_v_m"])),
            goal_xy_m=(float(data["goal_x_m"]), float(data["goal_y_m"])),
            start_heading_rad=float(data.get("start_heading_rad", "0.0")),
        )


@dataclass(frozen=True)
class Event:
    """Something that explains the streams: a re-plan, no path, a lost track."""

    kind: str
    text: str
    level: str = "info"


@dataclass(frozen=True)
class PlanOutcome:
    """The planning of one sensing: both plans and why, or why there is none."""

    plan: PlanResult | None
    smoothed: SmoothedPath | None
    no_path_reason: str = ""
    closed_gaps: ClosedGaps | None = None
    """Without a plan: the grid and the closed gaps that show why (viewers draw them)."""


@dataclass(frozen=True)
class StepResult:
    """Everything one frame produced; every sink (MCAP, Rerun, comparator) consumes this."""

    frame_index: int
    stamp_ns: int
    obstacles: ObstacleDetection | None
    """Set on frames where obstacles were sensed."""
    planning: PlanOutcome | None
    """Set on frames where a plan was made (or found impossible)."""
    track: TrackStep
    command: WheelCommand | None
    """None before a plan exists, after the goal, or with no path (the robot stands)."""
    events: tuple[Event, ...] = field(default_factory=tuple)

    @property
    def floor_obstacles(self) -> tuple[Obstacle, ...]:
        if self.obstacles is None:
            return ()
        return tuple(o.floor for o in self.obstacles.obstacles if o.floor is not None)


class Pipeline:
    """The stateful per-frame pipeline. Build one per run; call :meth:`step` per frame."""

    def __init__(
        self,
        config: PipelineConfig,
        calibration: Calibration,
        task: Task,
        *,
        detector: RobotDetector | None = None,
        truth_obstacles: tuple[Obstacle, ...] | None = None,
        keep_filter_history: bool = True,
    ) -> None:
        """``keep_filter_history=False``: the tracker keeps no per-frame filter states (for RTS
        smoothing); replay sets it so that memory does not grow with the run's length."""
        self.config = config
        self.calibration = calibration
        self.task = task
        self.tracker = RobotTracker(
            config.tracker,
            calibration,
            config.robot,
            detector if detector is not None else RobotDetector.from_params(config.tracker),
            initial_pose=None,
            initial_heading_rad=task.start_heading_rad,
            keep_history=keep_filter_history,
        )
        self._frame_index = 0
        self._obstacles: tuple[Obstacle, ...] | None = None
        self._truth_obstacles = truth_obstacles  # detections take these ids (plan reasons name them)
        self._follower: PathFollower | None = None
        self._plan_state = "waiting"  # waiting -> following -> done | no_path | stopped (clearance)
        self._last_rates: tuple[float, float] | None = None
        self._was_lost = False

    @property
    def finished(self) -> bool:
        """True once the goal is reached, planning found no path or the clearance stop ended the run."""
        return self._plan_state in ("done", "no_path", "stopped")

    @property
    def state(self) -> str:
        return self._plan_state

    def step(self, gray: GrayImage, stamp_ns: int) -> StepResult:
        """Run the pipeline on one frame (8-bit gray, the calibration's image size): an array, or a
        :class:`~sanav_replay.vision.jpeg.CompressedGray` whose stages decode only what they read."""
        width, height = self.calibration.image_size_px
        if gray.ndim != 2 or gray.shape != (height, width):
            raise ImageSizeError(
                f"frame {self._frame_index} is {gray.shape[1] if gray.ndim >= 2 else '?'}x"
                f"{gray.shape[0]} px{'' if gray.ndim == 2 else ' with channels'}, calibration expects "
                f"{width}x{height} gray",
                hint="record with the calibrated camera or recalibrate",
            )
        index = self._frame_index
        self._frame_index += 1
        events: list[Event] = []

        obstacles_result: ObstacleDetection | None = None
        every = self.config.detection.redetect_every_frames
        if self._obstacles is None or (every > 0 and index % every == 0):
            obstacles_result = detect_obstacles(whole(gray), self.config.detection, self.calibration)
            self._obstacles = ids_from_truth(tuple(o.floor for o in obstacles_result.obstacles if o.floor is not None),
                                             self._truth_obstacles)

        track = self.tracker.step(gray, stamp_ns, self._last_rates)
        if track.status == "lost" and not self._was_lost:
            events.append(Event("track_lost", f"robot lost at frame {index}", "warn"))
        if track.status == "redetected" and self._was_lost:
            events.append(Event("track_recovered", f"robot re-detected at frame {index}"))
        self._was_lost = track.status == "lost"

        planning: PlanOutcome | None = None
        if self._plan_state == "waiting" and track.status != "lost" or obstacles_result is not None and self._plan_state == "following":
            planning = self._plan(track.pose_estimate, events)

        command: WheelCommand | None = None
        if self._plan_state == "following" and self._follower is not None:
            command = self._follower.command(track.pose_estimate)
            if command.done:
                self._plan_state = "done"
                events.append(Event("goal_reached", f"goal reached at frame {index}"))
                command = None
            elif self._too_close(track.pose_estimate, command, index, events):
                self._plan_state = "stopped"
                command = None
        self._last_rates = (command.left_rad_s, command.right_rad_s) if command is not None else (0.0, 0.0)
        return StepResult(index, stamp_ns, obstacles_result, planning, track, command, tuple(events))

    def _too_close(self, pose: Pose2D, command: WheelCommand, index: int, events: list[Event]) -> bool:
        """Would the body, driving ``command`` for ``controller.clearance_horizon_s`` from the
        estimated pose, come closer than margin / 2 to a sensed obstacle or the boundary (and
        closer than it is now)? Adds the clearance_stop event when it would."""
        horizon = self.config.controller.clearance_horizon_s
        if horizon <= 0 or self._obstacles is None:
            return False
        robot, required = self.config.robot, self.config.planner.margin_m / 2.0
        now, ahead = predicted_clearance_m((pose.x_m, pose.y_m, pose.theta_rad), command.v_m_s, command.omega_rad_s,
                                           horizon, self._obstacles, self.task.map_size_m,
                                           length_m=robot.length_m, breadth_m=robot.breadth_m, at_least_m=required)
        if ahead >= required or ahead >= now:
            return False
        events.append(Event("clearance_stop", f"stopped at frame {index}: in {horizon:g} s the body would be "
                                              f"{ahead:.3f} m from an obstacle or the boundary (now {now:.3f} m), "
                                              f"less than margin/2 = {required:.3f} m", "warn"))
        return True

    def _plan(self, pose: Pose2D, events: list[Event]) -> PlanOutcome:
        assert self._obstacles is not None
        start = Pose2D(pose.x_m, pose.y_m, self.task.start_heading_rad if self._plan_state == "waiting" else pose.theta_rad)
        try:
            plan = plan_paths(
                self._obstacles, self.task.map_size_m, start, self.task.goal_xy_m,
                self.config.robot, self.config.planner,
            )
        except NoPathError as err:
            self._plan_state = "no_path"
            self._follower = None
            events.append(Event("no_path", str(err), "error"))
            why = closed_gaps_view(self._obstacles, self.task.map_size_m, self.config.robot, self.config.planner)
            return PlanOutcome(None, None, str(err), why)
        nodes = plan.shape_aware_xy_m
        smoothed = smooth_path(
            nodes, self._obstacles, self.task.map_size_m,
            self.config.robot, self.config.planner, self.config.smoothing,
            goal_xy_m=self.task.goal_xy_m,
        )
        self._follower = PathFollower(smoothed, self.config.robot, self.config.controller)
        self._plan_state = "following"
        room = f"; {plan.clearance_text()}" if plan.clearance_text() else ""
        if plan.replanned:
            events.append(Event("replan", plan.reason + room))
        else:
            events.append(Event("plan", (plan.reason or "plain A* path is feasible for the robot") + room))
        return PlanOutcome(plan, smoothed)


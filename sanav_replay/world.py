"""The world in floor metres: obstacles, poses and scenarios (data files users can add).

Frame ``floor``: origin at the map's lower-left corner, x along the map length U,
y along the breadth V, z up; angles in radians counter-clockwise from +x.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from sanav_replay.errors import ScenarioError, UsageError


@dataclass(frozen=True)
class Pose2D:
    """A planar pose in the floor frame: metres and radians."""

    x_m: float
    y_m: float
    theta_rad: float = 0.0

    @property
    def xy_m(self) -> tuple[float, float]:
        return (self.x_m, self.y_m)


@dataclass(frozen=True)
class Obstacle:
    """A rectangular obstacle in floor metres (centre, side lengths, rotation)."""

    id: int
    center_xy_m: tuple[float, float]
    size_xy_m: tuple[float, float]
    """Side lengths along the obstacle's own x and y axes before rotation."""
    angle_rad: float = 0.0

    def corners_m(self) -> np.ndarray:
        """The four corners, shape (4, 2), counter-clockwise."""
        cx, cy = self.center_xy_m
        hx, hy = self.size_xy_m[0] / 2.0, self.size_xy_m[1] / 2.0
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.array([cx, cy])

    def bounds_m(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds (xmin, ymin, xmax, ymax)."""
        pts = self.corners_m()
        return (float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max()))


@dataclass(frozen=True)
class SimCamera:
    """The simulated overhead camera: a pinhole looking straight down, with distortion."""

    height_m: float = 3.65
    focal_px: float = 584.0
    image_size_px: tuple[int, int] = (640, 480)
    center_xy_m: tuple[float, float] = (1.8, 1.2)
    """Floor point under the optical centre."""
    yaw_deg: float = 0.0
    """Rotation of the camera about the vertical axis."""
    distortion: tuple[float, float, float, float, float] = (-0.12, 0.03, 0.0, 0.0, 0.0)
    """OpenCV (k1, k2, p1, p2, k3)."""
    fps: float = 30.0
    frame_interval_jitter: float = 0.15
    """Relative standard deviation of the frame interval (the camera's rate is not constant)."""


@dataclass(frozen=True)
class Lighting:
    floor_gray: int = 70
    obstacle_gray: int = 235
    gain_drift: float = 0.08
    """Peak relative illumination gain change over the run."""
    shadow: bool = True
    """A soft moving shadow crossing the floor."""


@dataclass(frozen=True)
class Noise:
    pixel_sigma: float = 3.0
    """Sensor noise, gray levels (standard deviation)."""
    wheel_speed_sigma: float = 0.03
    """Relative standard deviation of each wheel's actual speed against its command."""
    slip: float = 0.02
    """Mean relative loss of wheel travel to slip."""


@dataclass(frozen=True)
class Scenario:
    """A test case: map, obstacles, start, goal, camera, lighting, noise."""

    name: str
    map_size_m: tuple[float, float]
    """(U, V): map length along x and breadth along y."""
    obstacles: tuple[Obstacle, ...]
    start: Pose2D
    goal_xy_m: tuple[float, float]
    description: str = ""
    camera: SimCamera = field(default_factory=SimCamera)
    lighting: Lighting = field(default_factory=Lighting)
    noise: Noise = field(default_factory=Noise)
    duration_s: float = 40.0
    """Longest simulated run; a run also ends when the goal is reached."""
    expect: str = "path"
    """What the scenario is built to show: 'path' or 'no_path'."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "map_size_m": list(self.map_size_m),
            "obstacles": [
                {"id": o.id, "center_m": list(o.center_xy_m), "size_m": list(o.size_xy_m),
                 "angle_deg": math.degrees(o.angle_rad)}
                for o in self.obstacles
            ],
            "start": {"xy_m": [self.start.x_m, self.start.y_m], "theta_deg": math.degrees(self.start.theta_rad)},
            "goal_xy_m": list(self.goal_xy_m),
            "camera": {
                "height_m": self.camera.height_m, "focal_px": self.camera.focal_px,
                "image_size_px": list(self.camera.image_size_px), "center_m": list(self.camera.center_xy_m),
                "yaw_deg": self.camera.yaw_deg, "distortion": list(self.camera.distortion),
                "fps": self.camera.fps, "frame_interval_jitter": self.camera.frame_interval_jitter,
            },
            "lighting": vars(self.lighting).copy(),
            "noise": vars(self.noise).copy(),
            "duration_s": self.duration_s,
            "expect": self.expect,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "<dict>") -> Scenario:
        try:
            cam = data.get("camera", {})
            camera = SimCamera(
                height_m=float(cam.get("height_m", 3.65)),
                focal_px=float(cam.get("focal_px", 584.0)),
                image_size_px=tuple(int(v) for v in cam.get("image_size_px", (640, 480))),  # type: ignore[arg-type]
                center_xy_m=tuple(float(v) for v in cam.get("center_m", (1.8, 1.2))),  # type: ignore[arg-type]
                yaw_deg=float(cam.get("yaw_deg", 0.0)),
                distortion=tuple(float(v) for v in cam.get("distortion", (-0.12, 0.03, 0.0, 0.0, 0.0))),  # type: ignore[arg-type]
                fps=float(cam.get("fps", 30.0)),
                frame_interval_jitter=float(cam.get("frame_interval_jitter", 0.15)),
            )
            obstacles = tuple(
                Obstacle(
                    id=int(o["id"]),
                    center_xy_m=(float(o["center_m"][0]), float(o["center_m"][1])),
                    size_xy_m=(float(o["size_m"][0]), float(o["size_m"][1])),
                    angle_rad=math.radians(float(o.get("angle_deg", 0.0))),
                )
                for o in data.get("obstacles", [])
            )
            start = data["start"]
            scenario = cls(
                name=str(data["name"]),
                description=str(data.get("description", "")),
                map_size_m=(float(data["map_size_m"][0]), float(data["map_size_m"][1])),
                obstacles=obstacles,
                start=Pose2D(float(start["xy_m"][0]), float(start["xy_m"][1]),
                             math.radians(float(start.get("theta_deg", 0.0)))),
                goal_xy_m=(float(data["goal_xy_m"][0]), float(data["goal_xy_m"][1])),
                camera=camera,
                lighting=Lighting(**data.get("lighting", {})),
                noise=Noise(**data.get("noise", {})),
                duration_s=float(data.get("duration_s", 40.0)),
                expect=str(data.get("expect", "path")),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ScenarioError(
                f"scenario {source} is invalid ({type(exc).__name__}: {exc})",
                hint="compare it with a shipped scenario (sanav_replay/scenarios/case1.json)",
            ) from None
        scenario.validate(source)
        return scenario

    def validate(self, source: str = "") -> None:
        u, v = self.map_size_m
        if u <= 0 or v <= 0:
            raise ScenarioError(f"scenario {source or self.name}: map size must be positive")
        for label, (x, y) in (("start", self.start.xy_m), ("goal", self.goal_xy_m)):
            if not (0.0 <= x <= u and 0.0 <= y <= v):
                raise ScenarioError(
                    f"scenario {source or self.name}: {label} ({x:.2f}, {y:.2f}) m is outside the {u} x {v} m map"
                )


def builtin_scenario_names() -> list[str]:
    folder = resources.files("sanav_replay") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``case1``) or a scenario JSON file by path."""
    path = Path(name_or_path)
    if path.suffix == ".json" or path.exists():
        if not path.is_file():
            raise ScenarioError(f"scenario file {path} does not exist", hint="check the path")
        text = path.read_text()
        source = str(path)
    else:
        names = builtin_scenario_names()
        if str(name_or_path) not in names:  # a mistyped name is a usage error, not bad input
            raise UsageError(
                f"unknown scenario {name_or_path!r}", hint=f"choose one of {', '.join(names)} or give a .json path"
            )
        text = (resources.files("sanav_replay") / "scenarios" / f"{name_or_path}.json").read_text()
        source = str(name_or_path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"scenario {source} is not valid JSON ({exc})") from None
    return Scenario.from_dict(data, source=source)


def ids_from_truth(detected: tuple[Obstacle, ...] | list[Obstacle],
                   truth: tuple[Obstacle, ...] | list[Obstacle] | None) -> tuple[Obstacle, ...]:
    """Detected obstacles renumbered with the ids of the true obstacles they are (floor metres).

    When a scenario or log holds the truth, gap reports and no-path reasons then name the
    scenario's ids. A detection matches the true obstacle whose rectangle contains its
    centre, or else whose centre is nearest within half the true obstacle's diagonal;
    pairs are assigned nearest first, each true obstacle at most once. Detections without
    a match get fresh ids above the largest true id, in their detected order. Without
    truth the detections are returned unchanged.
    """
    detected = tuple(detected)
    if not truth:
        return detected
    candidates: list[tuple[float, int, int]] = []
    for i, d in enumerate(detected):
        cx, cy = d.center_xy_m
        for j, o in enumerate(truth):
            c, s = math.cos(o.angle_rad), math.sin(o.angle_rad)
            dx, dy = cx - o.center_xy_m[0], cy - o.center_xy_m[1]
            lx, ly = dx * c + dy * s, -dx * s + dy * c
            inside = abs(lx) <= o.size_xy_m[0] / 2 and abs(ly) <= o.size_xy_m[1] / 2
            dist = math.hypot(dx, dy)
            if inside or dist <= 0.5 * math.hypot(*o.size_xy_m):
                candidates.append((dist, i, j))
    new_ids: dict[int, int] = {}
    used: set[int] = set()
    for _, i, j in sorted(candidates):
        if i not in new_ids and j not in used:
            new_ids[i] = truth[j].id
            used.add(j)
    fresh = max(o.id for o in truth) + 1
    out = []
    for i, d in enumerate(detected):
        if i not in new_ids:
            new_ids[i] = fresh
            fresh += 1
        out.append(Obstacle(new_ids[i], d.center_xy_m, d.size_xy_m, d.angle_rad))
    return tuple(out)

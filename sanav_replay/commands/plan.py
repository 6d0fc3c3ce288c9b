"""``sanav plan``: plain A*, the shape-aware re-plan and the smoothed path for a scenario."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sanav_replay.commands.argtypes import positive_float
from sanav_replay.errors import BadInputError, NoPathError, UsageError

if TYPE_CHECKING:  # numpy and the planner (numba) are imported when the command runs (fast --help)
    import numpy as np

    from sanav_replay.config import PipelineConfig
    from sanav_replay.planning.shape_aware import PlanResult
    from sanav_replay.planning.smoothing import SmoothedPath
    from sanav_replay.world import Obstacle

HELP = "plan a scenario: plain A*, shape-aware re-plan, smoothing (exit 1 when there is no path)"

EXAMPLES = """\
sanav plan --scenario case1 --cell 0.15
sanav plan --scenario case1 --image frame.png --calib calib.json --json
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, help="shipped scenario name (case1, ...) or a .json path")
    parser.add_argument("--image", type=Path, help="overhead frame to detect the obstacles in (needs --calib)")
    parser.add_argument("--calib", type=Path, help="calibration JSON (sanav calibrate) for --image")
    parser.add_argument("--cell", type=positive_float, help="grid cell size in metres (planner.cell_size_m)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter, e.g. --set planner.margin_m=0.08 (repeatable)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _detected_obstacles(image_path: Path, calib_path: Path | None, config: PipelineConfig) -> tuple[Obstacle, ...]:
    import cv2

    from sanav_replay.calibration import read_calibration
    from sanav_replay.vision.obstacles import detect_obstacles

    if calib_path is None:
        raise BadInputError("--image needs --calib", hint="give the calibration JSON written by sanav calibrate")
    calibration = read_calibration(calib_path)
    image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
    if image is None:
        raise BadInputError(f"cannot read image {image_path}", hint="give a PNG or JPEG frame")
    detection = detect_obstacles(image, config.detection, calibration)
    return tuple(o.floor for o in detection.obstacles if o.floor is not None)


def _path_summary(nodes: np.ndarray | None, start_heading_rad: float) -> dict[str, Any] | None:
    import numpy as np

    from sanav_replay.planning.grid import format_heading_change, node_heading_changes_deg

    if nodes is None:
        return None
    changes = node_heading_changes_deg(nodes, start_heading_rad)
    return {
        "nodes_xy_m": np.round(nodes, 4).tolist(),
        "heading_change_deg": np.round(changes, 3).tolist(),
        "heading_change": [format_heading_change(c) for c in changes],
    }


def result_dict(plan: PlanResult, smoothed: SmoothedPath, scenario: str, cell: float) -> dict[str, Any]:
    """The plan as JSON-ready data."""
    import numpy as np

    return {
        "scenario": scenario,
        "cell_size_m": cell,
        "replanned": plan.replanned,
        "reason": plan.reason,
        "gaps": [{"obstacle_a": g.obstacle_a, "obstacle_b": g.obstacle_b, "boundary": g.boundary,
                  "width_m": round(g.width_m, 4), "passable": g.passable} for g in plan.gaps],
        "astar": None if plan.astar_xy_m is None else {
            "length_m": round(plan.astar_length_m, 4), "rotations": plan.astar_rotations,
            "rotation_deg": round(plan.astar_rotation_deg, 3), "expansions": plan.astar_expansions,
            **(_path_summary(plan.astar_xy_m, plan.start.theta_rad) or {})},
        "shape_aware": {
            "length_m": round(plan.shape_aware_length_m, 4), "rotations": plan.shape_aware_rotations,
            "rotation_deg": round(plan.shape_aware_rotation_deg, 3), "expansions": plan.shape_aware_expansions,
            "clearance_m": round(plan.clearance_m, 4), "room_m": round(plan.room_m, 4),
            "tolerance_m": plan.tolerance_m,
            **(_path_summary(plan.shape_aware_xy_m, plan.start.theta_rad) or {})},
        "smoothed": {"samples": len(smoothed.xy_m), "length_m": round(smoothed.length_m, 4),
                     "sharp_corners": smoothed.fallback_corners,
                     "max_abs_curvature_1_m": round(float(np.max(np.abs(
                         np.where(np.isfinite(smoothed.curvature_1_m), smoothed.curvature_1_m, 0.0)))), 3)},
    }


def _print_text(data: dict[str, Any]) -> None:
    from sanav_replay.planning.shape_aware import clearance_summary
    from sanav_replay.text_table import fit_text

    lines: list[str] = []
    lines.append(f"scenario {data['scenario']}, cells {data['cell_size_m']:g} m")
    for g in data["gaps"]:
        other = f"the {g['boundary']} wall" if g["obstacle_b"] == 0 else f"obstacle {g['obstacle_b']}"
        state = "passable" if g["passable"] else "CLOSED"
        lines.append(f"  gap {g['width_m']:.2f} m between obstacle {g['obstacle_a']} and {other}: {state}")
    for key, title in (("astar", "plain A*"), ("shape_aware", "shape-aware" if data["replanned"] else "plan")):
        p = data[key]
        if p is None:
            lines.append(f"{title}: no path")
            continue
        lines.append(f"{title}: {p['length_m']:.3f} m, {len(p['nodes_xy_m'])} nodes, "
                     f"{p['rotations']} rotations, {p['rotation_deg']:.0f} deg total")
    lines.append(f"{'re-planned' if data['replanned'] else 'not re-planned'}: {data['reason']}")
    sa = data["shape_aware"]
    lines.append(clearance_summary(sa["clearance_m"], 2.0 * (sa["clearance_m"] - sa["room_m"]), sa["tolerance_m"]))
    s = data["smoothed"]
    lines.append(f"smoothed: {s['length_m']:.3f} m, {s['samples']} samples, {s['sharp_corners']} sharp corners")
    plan = data["shape_aware"]
    lines.append("node  x_m    y_m    heading change")
    for i, ((x, y), change) in enumerate(zip(plan["nodes_xy_m"], plan["heading_change"], strict=True)):
        lines.append(f"{i + 1:4d}  {x:5.2f}  {y:5.2f}  {change}")
    print(fit_text("\n".join(lines)))


def run(args: argparse.Namespace) -> int:
    from sanav_replay.config import PipelineConfig, describe_overrides, override_values
    from sanav_replay.json_output import error_object, print_json
    from sanav_replay.planning.shape_aware import plan_paths
    from sanav_replay.planning.smoothing import smooth_path
    from sanav_replay.world import ids_from_truth, load_scenario

    if args.calib is not None and args.image is None:
        raise UsageError("--calib is only used with --image", hint="add --image FRAME to detect the obstacles in it")
    scenario = load_scenario(args.scenario)
    config = PipelineConfig().with_overrides(args.set)
    if args.cell is not None:
        config = replace(config, planner=replace(config.planner, cell_size_m=float(args.cell)))
    obstacles = (scenario.obstacles if args.image is None
                 else ids_from_truth(_detected_obstacles(args.image, args.calib, config), scenario.obstacles))
    try:
        plan = plan_paths(obstacles, scenario.map_size_m, scenario.start, scenario.goal_xy_m,
                          config.robot, config.planner)
    except NoPathError as err:
        if not args.json:
            raise
        print_json({"scenario": scenario.name, "cell_size_m": config.planner.cell_size_m,
                    "overrides": override_values(args.set), "path_found": False, **error_object(err)})
        return err.exit_code
    smoothed = smooth_path(plan.shape_aware_xy_m, obstacles, scenario.map_size_m, config.robot,
                           config.planner, config.smoothing, goal_xy_m=scenario.goal_xy_m)
    data = result_dict(plan, smoothed, scenario.name, config.planner.cell_size_m)
    if args.json:
        print_json({**data, "overrides": override_values(args.set), "path_found": True})
    else:
        if args.set:
            print(f"with --set {describe_overrides(args.set)}")
        _print_text(data)
    return 0

"""Synthetic analysis tables: 2 scenarios x 3 trials plus a 1-trial scenario, unequal node counts.

Error numbers follow closed forms so tests can state expected statistics by hand; node 0, the
start, has error 0 as in a real run (the plan begins at the robot) and is never scored, so the
statistics below are over nodes 1 and up:

- case1 (3 trials, 10 nodes each):  KLT = 30 + node + (trial - 1),  KF = 6 + node % 3 + 2 (trial - 1)
  -> per node: KLT mean 31 + node, std 1; KF mean 8 + node % 3, std 2; every d = KLT - KF > 0.
- case2 (3 trials; trials 1, 2 have 10 nodes, trial 3 has 9 -- its plan skips a node):
  KLT = 35 + node / 2 + 2 (trial - 1),  KF = 9 + (trial - 1)  -> node 9 has n = 2: KLT [39.5, 41.5].
- widegap (1 trial, 8 nodes): KLT = 33 + node, KF = 7.

Positions are consistent with the errors: track = node + error_m (cos a, sin a), error_m =
error_pct / 100 * sqrt(U V). Obstacles come from the shipped scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest

from analysis.figures import FigureFile, MapGeometry, render_figures
from analysis.stats import AnalysisStats, compute_stats
from analysis.tables import AnalysisTables, headings_table
from sanav_replay.world import load_scenario

MAP_U_M, MAP_V_M = 3.6, 2.4
SQRT_UV_M = math.sqrt(MAP_U_M * MAP_V_M)

ASTAR = {
    "case1": [(0.375, 1.125), (0.525, 1.275), (0.975, 1.275), (1.575, 1.275), (2.025, 1.275),
              (2.625, 1.275), (3.075, 1.275), (3.225, 1.125)],
    "case2": [(0.375, 0.525), (0.675, 0.675), (0.975, 0.825), (1.575, 0.825), (2.225, 0.825),
              (2.825, 0.675), (3.225, 0.625)],
    "widegap": [(0.375, 1.2), (3.225, 1.2)],
}
SHAPE_AWARE = {
    "case1": [(0.375, 1.125), (0.675, 1.425), (0.975, 1.725), (1.275, 2.025), (1.575, 2.175),
              (2.025, 2.175), (2.325, 2.025), (2.625, 1.725), (2.925, 1.425), (3.225, 1.125)],
    "case2": [(0.375, 0.525), (0.675, 0.825), (0.975, 1.125), (1.275, 1.425), (1.575, 1.675),
              (2.225, 1.675), (2.525, 1.375), (2.825, 1.075), (3.125, 0.775), (3.225, 0.625)],
    "widegap": [(0.375 + i * (3.225 - 0.375) / 7, 1.2) for i in range(8)],
}
TRIALS = {"case1": (1, 2, 3), "case2": (1, 2, 3), "widegap": (1,)}


def error_pct(scenario: str, tracker: str, trial: int, node: int) -> float:
    """The closed-form synthetic errors of the module docstring, percent (0 at the start node)."""
    if node == 0:
        return 0.0
    if scenario == "case1":
        return 30.0 + node + (trial - 1) if tracker == "klt" else 6.0 + node % 3 + 2.0 * (trial - 1)
    if scenario == "case2":
        return 35.0 + node / 2 + 2.0 * (trial - 1) if tracker == "klt" else 9.0 + (trial - 1)
    return 33.0 + node if tracker == "klt" else 7.0


def plan_nodes(scenario: str, trial: int) -> np.ndarray:
    nodes = np.array(SHAPE_AWARE[scenario])
    if scenario == "case2" and trial == 3:
        nodes = np.delete(nodes, 8, axis=0)  # 9 nodes: a different plan
    return nodes


def densify(nodes: np.ndarray, step_m: float) -> np.ndarray:
    """Points every ~step_m along the polyline, with a moving-average corner rounding."""
    seg = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.linspace(0.0, s[-1], max(2, int(s[-1] / step_m) + 1))
    xy = np.column_stack([np.interp(q, s, nodes[:, 0]), np.interp(q, s, nodes[:, 1])])
    k = 9
    pad = np.concatenate([np.repeat(xy[:1], k // 2, 0), xy, np.repeat(xy[-1:], k // 2, 0)])
    kernel = np.ones(k) / k
    return np.column_stack([np.convolve(pad[:, i], kernel, mode="valid") for i in range(2)])


def heading_changes_deg(nodes: np.ndarray) -> np.ndarray:
    """Signed heading change at each node (0 at both ends), deg, CCW positive."""
    d = np.diff(nodes, axis=0)
    ang = np.arctan2(d[:, 1], d[:, 0])
    turn = np.angle(np.exp(1j * np.diff(ang)))
    return np.degrees(np.concatenate([[0.0], turn, [0.0]]))


def build_tables() -> AnalysisTables:
    ne_rows, frame_rows, path_rows, run_rows, headings = [], [], [], [], []
    for si, (scenario, trials) in enumerate(TRIALS.items()):
        headings.append(headings_table(scenario, heading_changes_deg(plan_nodes(scenario, 1))))
        for trial in trials:
            rng = np.random.default_rng(1000 * si + trial)
            run_id = f"{scenario}-t{trial}"
            nodes = plan_nodes(scenario, trial)
            for tracker in ("klt", "kf"):
                for node, (x, y) in enumerate(nodes):
                    e = error_pct(scenario, tracker, trial, node)
                    em = e / 100.0 * SQRT_UV_M
                    a = rng.uniform(0, 2 * math.pi)
                    ne_rows.append({
                        "run_id": run_id, "scenario": scenario, "trial": trial, "tracker": tracker,
                        "node": node, "node_x_m": x, "node_y_m": y,
                        "track_x_m": x + em * math.cos(a), "track_y_m": y + em * math.sin(a),
                        "error_pct": e, "error_m": em,
                    })
            smoothed = densify(nodes, 0.02)
            normal = np.gradient(smoothed, axis=0)[:, ::-1] * np.array([-1.0, 1.0])
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
            wobble = 0.015 * (trial - 1) * np.sin(np.linspace(0, 3 * math.pi, len(smoothed)) + trial)
            truth = smoothed + normal * wobble[:, None]
            executed = truth + rng.normal(0.0, 0.004, truth.shape)
            for kind, xy in (("astar", np.array(ASTAR[scenario])), ("shape_aware", nodes),
                             ("smoothed", smoothed), ("executed_kf", executed), ("truth", truth)):
                for seq, (x, y) in enumerate(xy):
                    path_rows.append({"run_id": run_id, "scenario": scenario, "trial": trial,
                                      "kind": kind, "seq": seq, "x_m": x, "y_m": y})
            # frames: uneven capture intervals, the robot moving along the truth path at 0.166 m/s
            n_frames = 600 + 40 * (trial - 1)
            dt = 1.0 / 30.0 * (1.0 + 0.15 * rng.standard_normal(n_frames))
            t_s = np.concatenate([[0.0], np.cumsum(np.clip(dt, 0.01, None))[:-1]])
            seg = np.linalg.norm(np.diff(truth, axis=0), axis=1)
            s = np.concatenate([[0.0], np.cumsum(seg)])
            along = np.minimum(0.166 * t_s, s[-1])
            pos = np.column_stack([np.interp(along, s, truth[:, 0]), np.interp(along, s, truth[:, 1])])
            kf = pos + rng.normal(0, 0.001, pos.shape)
            klt = pos + rng.normal(0, 0.05, pos.shape)
            step = np.concatenate([[np.nan], np.linalg.norm(np.diff(kf, axis=0), axis=1)])
            vel_s = step / np.concatenate([[np.nan], np.diff(t_s)])
            status = np.where(rng.uniform(size=n_frames) < 0.05, "lost", "ok")
            for f in range(n_frames):
                frame_rows.append({
                    "run_id": run_id, "scenario": scenario, "trial": trial, "frame": f, "t_s": t_s[f],
                    "klt_x_m": klt[f, 0], "klt_y_m": klt[f, 1], "kf_x_m": kf[f, 0], "kf_y_m": kf[f, 1],
                    "truth_x_m": pos[f, 0], "truth_y_m": pos[f, 1],
                    "velocity_m_per_frame": step[f], "velocity_m_s": vel_s[f], "status": str(status[f]),
                })
            run_rows.append({
                "run_id": run_id, "scenario": scenario, "trial": trial, "seed": 1000 * si + trial,
                "map_u_m": MAP_U_M, "map_v_m": MAP_V_M,
                "plan_identical_to_first": not (scenario == "case2" and trial == 3),
                "reached_goal": True, "n_frames": n_frames, "duration_s": float(t_s[-1]),
            })
    return AnalysisTables(
        node_errors=pd.DataFrame(ne_rows), frames=pd.DataFrame(frame_rows), paths=pd.DataFrame(path_rows),
        headings=pd.concat(headings, ignore_index=True), runs=pd.DataFrame(run_rows),
    )


@dataclass(frozen=True)
class Synthetic:
    tables: AnalysisTables
    maps: dict[str, MapGeometry]


@pytest.fixture(scope="session")
def synthetic() -> Synthetic:
    maps = {
        name: MapGeometry(map_size_m=(MAP_U_M, MAP_V_M),
                          obstacle_corners_m=tuple(o.corners_m() for o in load_scenario(name).obstacles))
        for name in TRIALS
    }
    return Synthetic(build_tables(), maps)


@dataclass(frozen=True)
class Rendered:
    synthetic: Synthetic
    stats: AnalysisStats
    figures: tuple[FigureFile, ...]


@pytest.fixture(scope="session")
def rendered(synthetic: Synthetic, tmp_path_factory: pytest.TempPathFactory) -> Rendered:
    """Statistics and every figure of the synthetic tables, rendered once per session."""
    stats = compute_stats(synthetic.tables)
    out = tmp_path_factory.mktemp("figures")
    return Rendered(synthetic, stats, render_figures(synthetic.tables, out, maps=synthetic.maps, stats=stats))

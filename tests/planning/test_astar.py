"""Plain A*: MovingAI optimal lengths (no corner cutting), the corner rule, errors, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sanav_replay.errors import NoPathError
from sanav_replay.planning.astar import astar

MOVINGAI = Path(__file__).resolve().parents[3] / "shared" / "benchmarks" / "movingai"
MAZE_SAMPLE_EVERY = 80
"""Default suite: all 130 arena queries + every 80th maze query (101); all 8,140 are @slow."""


def _load_map(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    height, width = int(lines[1].split()[1]), int(lines[2].split()[1])
    return np.array([[ch not in ".G" for ch in row[:width]] for row in lines[4:4 + height]])


def _queries(name: str) -> list[tuple[int, int, int, int, float]]:
    rows = (MOVINGAI / f"{name}.map.scen").read_text().splitlines()[1:]
    out = []
    for line in rows:
        if line.strip():
            f = line.split("\t")
            out.append((int(f[4]), int(f[5]), int(f[6]), int(f[7]), float(f[8])))
    return out


def _check(name: str, every: int) -> int:
    if not MOVINGAI.exists():
        pytest.skip("MovingAI data not found next to the repository")
    occ = _load_map(MOVINGAI / f"{name}.map")
    checked = 0
    for sx, sy, gx, gy, optimal in _queries(name)[::every]:
        # .scen coordinates are (column, row) from the top-left; our grid takes (row, col)
        result = astar(occ, (sy, sx), (gy, gx))
        assert abs(result.cost_cells - optimal) < 1e-6, (name, sx, sy, gx, gy)
        steps = np.abs(np.diff(result.path_rc, axis=0))
        assert np.all(steps.max(axis=1) == 1)
        assert math.isclose(float(np.sum(np.where(steps.sum(axis=1) == 2, math.sqrt(2), 1.0))),
                            result.cost_cells, abs_tol=1e-9)
        checked += 1
    return checked


def test_movingai_arena_all_and_maze_sample() -> None:
    assert _check("arena", 1) == 130
    assert _check("maze512-32-9", MAZE_SAMPLE_EVERY) == 101


@pytest.mark.slow
def test_movingai_all_8140_queries() -> None:
    assert _check("arena", 1) + _check("maze512-32-9", 1) == 8140


def test_no_corner_cutting() -> None:
    occ = np.zeros((2, 2), dtype=bool)
    occ[0, 1] = True
    # diagonal (0,0) -> (1,1) would cut the corner of the blocked (0,1): go round instead
    result = astar(occ, (0, 0), (1, 1))
    assert result.cost_cells == pytest.approx(2.0)
    assert astar(occ, (0, 0), (1, 1), allow_corner_cutting=True).cost_cells == pytest.approx(math.sqrt(2))


def test_errors_name_the_reason() -> None:
    occ = np.zeros((5, 5), dtype=bool)
    occ[:, 2] = True
    with pytest.raises(NoPathError, match="no grid path"):
        astar(occ, (0, 0), (0, 4))
    with pytest.raises(NoPathError, match="start cell .* is occupied"):
        astar(occ, (0, 2), (0, 4))
    with pytest.raises(NoPathError, match="goal cell .* outside"):
        astar(occ, (0, 0), (9, 9))


def test_deterministic_ties() -> None:
    occ = np.zeros((30, 30), dtype=bool)
    a = astar(occ, (0, 0), (20, 29))
    b = astar(occ, (0, 0), (20, 29))
    assert np.array_equal(a.path_rc, b.path_rc)
    assert a.cost_cells == pytest.approx(9 + 20 * math.sqrt(2))

"""The planner kernels compiled ahead of time (numba.pycc) give numba's JIT results bit for bit,
a process using them never imports numba, and a build that does not match the code is never
loaded."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay.errors import UsageError
from sanav_replay.planning import grid, kernels

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_logs" / "case2_trial1.mcap"
AOT = kernels._load_aot() if kernels.mode() != "jit" else None
needs_build = pytest.mark.skipif(AOT is None, reason="no ahead-of-time build of the kernels (run `make kernels`)")


def _pair(name: str) -> tuple[object, object]:
    """(ahead-of-time function, JIT dispatcher) of one exported kernel."""
    return getattr(AOT, name), kernels.jit_all()[name]


@st.composite
def _polygons(draw: st.DrawFn, max_polys: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Packed convex polygons (K, V, 2) and vertex counts, inside a 2 x 1.5 m map."""
    k = draw(st.integers(1, max_polys))
    out = np.zeros((k, 8, 2))
    counts = np.zeros(k, dtype=np.int64)
    for i in range(k):
        cx, cy = draw(st.floats(0.1, 1.9)), draw(st.floats(0.1, 1.4))
        n = draw(st.integers(3, 8))
        angles = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=n, max_size=n, unique=True))))
        r = draw(st.floats(0.02, 0.3))
        out[i, :n] = np.column_stack([cx + r * np.cos(angles), cy + r * np.sin(angles)])
        out[i, n:] = out[i, n - 1]
        counts[i] = n
    return out, counts


@needs_build
@settings(max_examples=40, deadline=None)
@given(polys=_polygons(), cell=st.sampled_from([0.01, 0.02, 0.035]), clearance=st.floats(0.0, 0.2),
       shape_r=st.floats(0.03, 0.2))
def test_grid_kernels_bit_identical(polys: tuple[np.ndarray, np.ndarray], cell: float, clearance: float,
                                    shape_r: float) -> None:
    packed, counts = polys
    rows, cols = int(1.5 / cell), int(2.0 / cell)
    aot, jit = _pair("grid___rasterize_within")
    a, b = np.zeros((rows, cols), dtype=bool), np.zeros((rows, cols), dtype=bool)
    aot(packed, counts, cell, clearance, a)  # type: ignore[operator]
    jit(packed, counts, cell, clearance, b)  # type: ignore[operator]
    assert np.array_equal(a, b)
    aot, jit = _pair("grid___rasterize_overlap")
    aot(packed, counts, cell, a)  # type: ignore[operator]
    jit(packed, counts, cell, b)  # type: ignore[operator]
    assert np.array_equal(a, b)
    t = np.linspace(0, 2 * np.pi, 7)[:-1]
    shape = np.ascontiguousarray(np.column_stack([shape_r * np.cos(t), shape_r * np.sin(t)]))
    aot, jit = _pair("grid___minkowski_batch")
    (pa, na), (pj, nj) = aot(packed, counts, shape), jit(packed, counts, shape)  # type: ignore[operator]
    assert np.array_equal(na, nj) and pa.tobytes() == pj.tobytes()
    shapes = np.ascontiguousarray(packed[:, :6] + 0.05)
    aot, jit = _pair("grid___min_distances")
    assert aot(shapes, packed, counts).tobytes() == jit(shapes, packed, counts).tobytes()  # type: ignore[operator]


@needs_build
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), density=st.floats(0.0, 0.35), corner_cut=st.booleans())
def test_astar_kernel_bit_identical(seed: int, density: float, corner_cut: bool) -> None:
    rng = np.random.default_rng(seed)
    free = rng.random((42, 57)) >= density
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    free[5, 5] = free[36, 50] = True
    aot, jit = _pair("astar___astar_kernel")
    (pa, ca, ea), (pj, cj, ej) = (f(free, 5, 5, 36, 50, corner_cut) for f in (aot, jit))  # type: ignore[operator]
    assert pa.tobytes() == pj.tobytes() and ca.hex() == cj.hex() and ea == ej


def _replay_digest(mode: str) -> tuple[str, str]:
    """(canonical SHA-256 of every StepResult of a replay, whether numba was loaded), fresh process."""
    code = (
        "import sys\n"
        "from sanav_replay.replay import replay_log\n"
        "from tests.digest import StepDigest\n"
        "digest = StepDigest()\n"
        f"replay_log({str(SAMPLE)!r}, on_step=digest)\n"
        "print(digest.sha.hexdigest(), 'numba' in sys.modules)\n"
    )
    env = {**os.environ, kernels.MODE_ENV: mode}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600,
                         check=True, cwd=ROOT)
    digest, numba_loaded = out.stdout.split()
    return digest, numba_loaded


@needs_build
def test_replay_with_aot_kernels_is_bit_identical_and_never_loads_numba() -> None:
    aot_digest, aot_numba = _replay_digest("aot")
    jit_digest, jit_numba = _replay_digest("jit")
    assert aot_digest == jit_digest
    assert (aot_numba, jit_numba) == ("False", "True")


def test_build_name_follows_the_kernel_sources(tmp_path: Path) -> None:
    here = Path(kernels.__file__).parent
    for module in ("kernels", *kernels.KERNEL_MODULES):
        shutil.copy(here / f"{module}.py", tmp_path / f"{module}.py")
    assert kernels.build_name(tmp_path) == kernels.build_name()
    with open(tmp_path / "anyangle.py", "a") as f:
        f.write("# edited\n")
    assert kernels.build_name(tmp_path) != kernels.build_name()


def test_aot_mode_without_a_build_says_how_to_build(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(kernels.MODE_ENV, "aot")
    monkeypatch.setattr(kernels, "build_dirs", lambda: (tmp_path / "a", tmp_path / "b"))
    monkeypatch.setattr(kernels, "_AOT", [])
    monkeypatch.setattr(kernels, "_IMPL", {})
    with pytest.raises(kernels.KernelBuildMissing, match=r"no ahead-of-time build .*python -m sanav_replay"):
        kernels.compiled(grid._convex_distance)


def test_unknown_mode_is_a_usage_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(kernels.MODE_ENV, "fast")
    with pytest.raises(UsageError, match=r"SANAV_KERNELS='fast' is not a kernel mode: use one of auto, jit, aot"):
        kernels.mode()


def test_a_damaged_build_falls_back_to_the_jit(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    (tmp_path / f"{kernels.build_name()}{kernels._ext_suffix()}").write_bytes(b"\x7fELF truncated")
    monkeypatch.setattr(kernels, "build_dirs", lambda: (tmp_path,))
    monkeypatch.setattr(kernels, "_AOT", [])
    monkeypatch.setattr(kernels, "_LOAD_ERRORS", [])
    assert kernels._load_aot() is None
    monkeypatch.setattr(kernels, "_AOT", [])
    monkeypatch.setattr(kernels, "_IMPL", {})
    monkeypatch.setenv(kernels.MODE_ENV, "aot")
    with pytest.raises(kernels.KernelBuildMissing, match=r"ImportError"):
        kernels.compiled(grid._convex_distance)


def test_building_without_a_c_compiler_says_so_in_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "CC": "/bin/false"}
    done = subprocess.run([sys.executable, "-m", "sanav_replay.planning.kernels", "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "numba compiles them at run time instead" in lines[0], lines
    assert not list(tmp_path.glob(f"*{kernels.BUILD_PREFIX}*"))


def test_a_cold_jit_is_told_apart(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(kernels, "build_dirs", lambda: (tmp_path / "none",))
    monkeypatch.setattr(kernels, "_AOT", [])
    monkeypatch.delenv(kernels.MODE_ENV, raising=False)
    cache = tmp_path / "cache"
    cache.mkdir()
    assert kernels.jit_is_cold(cache)
    (cache / "grid._seg_dist-302.py311.nbi").write_bytes(b"")
    assert not kernels.jit_is_cold(cache)
    monkeypatch.setenv(kernels.MODE_ENV, "aot")  # fails with its own message instead
    assert not kernels.jit_is_cold(tmp_path / "empty")

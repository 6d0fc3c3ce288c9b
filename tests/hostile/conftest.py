"""Running sanav on hostile input: a subprocess under a memory limit and a timeout."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.hostile import corpus

REPO = Path(__file__).resolve().parents[2]
MEMORY_LIMIT_BYTES = 1 << 30
"""RLIMIT_AS of every hostile run (1 GiB of address space)."""
TIMEOUT_S = 60.0


@dataclass(frozen=True)
class Run:
    code: int
    stdout: str
    stderr: str

    def assert_refused(self, *, match: str = "") -> str:
        """Exit 2 or 3, exactly one line on stderr, no traceback; returns that line."""
        lines = [ln for ln in self.stderr.splitlines() if ln.strip()]
        assert "Traceback" not in self.stderr, self.stderr[-3000:]
        assert self.code in (2, 3), (self.code, self.stderr[-2000:])
        assert len(lines) == 1, self.stderr[-2000:]
        assert match.lower() in lines[0].lower(), lines[0]
        return lines[0]


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))


def sanav(*argv: str | Path, cwd: Path | None = None, env: dict[str, str] | None = None,
          timeout_s: float = TIMEOUT_S, memory_limit: bool = True) -> Run:
    """``python -m sanav_replay.cli ARGV`` under RLIMIT_AS = 1 GiB (unless not
    ``memory_limit``: Rerun's recording stream alone maps more); a timeout fails the test."""
    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = str(REPO) + os.pathsep + full_env.get("PYTHONPATH", "")
    # one thread per pool: a 1 GiB address space does not hold a BLAS buffer per core
    full_env.update({"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"})
    full_env.update(env or {})
    done = subprocess.run([sys.executable, "-m", "sanav_replay.cli", *map(str, argv)], capture_output=True,
                          text=True, timeout=timeout_s, preexec_fn=_limit if memory_limit else None, env=full_env, cwd=cwd, check=False)
    return Run(done.returncode, done.stdout, done.stderr)


@pytest.fixture(scope="session")
def base() -> corpus.Base:
    return corpus.base()


@pytest.fixture(scope="session")
def calib(tmp_path_factory: pytest.TempPathFactory, base: corpus.Base) -> Path:
    path = tmp_path_factory.mktemp("calib") / "calib.json"
    path.write_bytes(next(data for name, _, _, data in base.attachments if name == "calibration.json"))
    return path

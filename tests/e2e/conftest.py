"""Shared fixtures: the shipped sample logs and short simulated runs made in the test."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_LOGS = ROOT / "sample_logs"


@pytest.fixture(scope="session")
def sample_logs() -> Path:
    logs = sorted(SAMPLE_LOGS.glob("*.mcap"))
    assert len(logs) == 7, f"sample_logs/ should hold 7 logs, found {len(logs)}"
    return SAMPLE_LOGS


@pytest.fixture(scope="session")
def case1_log(sample_logs: Path) -> Path:
    return sample_logs / "case1_trial1.mcap"

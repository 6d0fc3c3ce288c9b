"""Every test sees the same terminal: no ``$COLUMNS`` (pytest-xdist workers inherit COLUMNS=80),
so tables are laid out at full width unless a test sets the width itself."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _no_terminal_width(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("COLUMNS", raising=False)

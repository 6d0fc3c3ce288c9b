"""Every test sees the same terminal: no ``$COLUMNS`` (pytest-xdist workers inherit COLUMNS=80),
so tables are laid out at full width unless a test sets the width itself."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _no_terminal_width(monkeypatch: pytest.MonkeyPatch) -> None:
    # set, then delete: GNU readline (loaded by the test tooling) puts COLUMNS/LINES into the
    # C environment without os.environ knowing, and only a delete of a known key unsets it there
    for name in ("COLUMNS", "LINES"):
        monkeypatch.setenv(name, "0")
        monkeypatch.delenv(name)

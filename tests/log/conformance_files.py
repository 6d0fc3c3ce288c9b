"""Where the official MCAP conformance inputs are: ``../shared/conformance/mcap`` beside the
repository (the project's workspace layout: /work/shared next to a checkout in /work/...)."""

from __future__ import annotations

from pathlib import Path

_REPO = Path(__file__).resolve().parents[2]
_CANDIDATES = [parent / "shared" / "conformance" / "mcap" for parent in _REPO.parents]
CONFORMANCE = next((c for c in _CANDIDATES if c.is_dir()), _CANDIDATES[0])
"""The first ``shared/conformance/mcap`` found above the repository."""
FILES = sorted(CONFORMANCE.glob("*/*.mcap")) if CONFORMANCE.is_dir() else []

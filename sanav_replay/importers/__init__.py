"""Recordings made with other tools: ROS bags, Foxglove MCAP files and videos.

Importing them into sanav logs (:mod:`sanav_replay.importers.run`, re-exported here) loads the
pipeline's parameters and the log writer; reading and summarising them
(:mod:`~sanav_replay.importers.recording`, :mod:`~sanav_replay.importers.summary`, used by
``sanav info``) does not, so this package loads ``run`` only when one of its names is used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sanav_replay.importers.run import (
        FrameOptions,
        ImportLog,
        ImportOptions,
        ImportResult,
        StopFlag,
        import_recording,
        imported_log,
        source_kind,
    )

__all__ = ["FrameOptions", "ImportLog", "ImportOptions", "ImportResult", "StopFlag",
           "import_recording", "imported_log", "source_kind"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from sanav_replay.importers import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

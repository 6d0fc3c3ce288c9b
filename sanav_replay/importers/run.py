"""Import recordings made with other tools into sanav logs: ROS bags, Foxglove MCAP files and videos.

:func:`import_recording` writes a log that ``replay``, ``check`` and ``stats`` take like any
other (frames with their capture stamps, the task, the calibration, the commands, and where
the data came from in ``sanav.run``); :func:`imported_log` does the same into a temporary
directory for a replay on the fly.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from sanav_replay.calibration import read_calibration
from sanav_replay.errors import BadInputError
from sanav_replay.importers.bag import FrameOptions, Progress, import_bag
from sanav_replay.importers.output import ImportLog, ImportResult, StopFlag
from sanav_replay.importers.recording import is_recording
from sanav_replay.importers.video import import_video, is_video
from sanav_replay.pipeline import Task


@dataclass(frozen=True)
class ImportOptions:
    """Everything an import needs besides the source and the output."""

    calib: str
    """Calibration JSON file (sanav calibrate) of the camera that recorded the source."""
    scenario: str
    """Scenario name or JSON file: the map size and the goal (the task)."""
    image_topic: str | None = None
    cmd_topic: str | None = None
    start_s: float | None = None
    """Seconds from the start of the source."""
    end_s: float | None = None
    lossless: bool = False
    jpeg_quality: int = 90
    strict: bool = False
    """Refuse a source that lost anything (cut, damaged, dropped frames): exit 3, nothing written."""


def source_kind(sources: Sequence[str | Path]) -> str:
    """'bag' or 'video'; a missing path or a file that is neither is bad input (exit 3)."""
    missing = [str(s) for s in sources if not Path(s).exists()]
    if missing:
        raise BadInputError(f"{', '.join(missing)} does not exist", hint="check the path")
    if len(sources) == 1 and is_video(sources[0]) and not is_recording(sources[0]):
        return "video"
    if all(is_recording(s) for s in sources):
        return "bag"
    raise BadInputError(f"{', '.join(map(str, sources))} is not a ROS bag, an MCAP file or a video file",
                     hint="give a rosbag2 directory (with metadata.yaml), a .mcap / .db3 / .bag file (ROS 1: several "
                          ".bag files allowed) or a video (.mp4, .avi, .mkv, ...); sanav info tells what a file is")


def import_recording(
    sources: Sequence[str | Path],
    out: str | Path,
    options: ImportOptions,
    *,
    progress: Progress | None = None,
    stop: StopFlag | None = None,
    force: bool = False,
) -> ImportResult:
    """Import ``sources`` (one bag, several ROS 1 bags, or one video) into the log ``out``.

    ``out`` is claimed first (:func:`sanav_replay.log.output.claim_output`: an existing file is
    refused unless ``force``, a file another run writes always) and replaced atomically at the end.
    """
    from sanav_replay.log.output import claim_output
    from sanav_replay.world import load_scenario

    kind = source_kind(sources)
    calibration = read_calibration(options.calib)
    scenario = load_scenario(options.scenario)
    task = Task(scenario.map_size_m, scenario.goal_xy_m, scenario.start.theta_rad)
    frames = FrameOptions(options.lossless, options.jpeg_quality)
    label = ",".join(map(str, sources))
    extra = {"imported_calibration": str(options.calib), "frame_storage": "png" if options.lossless else "jpeg"}
    with claim_output(out, force=force, truncate=False), \
            ImportLog(out, calibration=calibration, task=task, scenario=scenario.name,
                      source=f"{kind}:{label}", run_extra=extra) as log:
        if kind == "video":
            return import_video(sources[0], log, start_s=options.start_s, end_s=options.end_s, frames=frames,
                                progress=progress, stop=stop, strict=options.strict)
        return import_bag(sources, log, image_topic=options.image_topic, cmd_topic=options.cmd_topic,
                          start_s=options.start_s, end_s=options.end_s, frames=frames, progress=progress, stop=stop,
                          strict=options.strict)


@contextmanager
def imported_log(sources: Sequence[str | Path], options: ImportOptions) -> Iterator[Path]:
    """Import into a temporary directory (removed afterwards) and yield the log's path."""
    with tempfile.TemporaryDirectory(prefix="sanav-import-") as tmp:
        out = Path(tmp) / "imported.mcap"
        import_recording(sources, out, options)
        yield out


__all__ = ["FrameOptions", "ImportLog", "ImportOptions", "ImportResult", "StopFlag",
           "import_recording", "imported_log", "source_kind"]

"""Set up and run recordings: one live run (`sanav record`) or a batch of simulated trials
(`sanav simulate`). Thin glue over :mod:`recorder.live`; the CLI commands call these."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from recorder.dynamixel import DynamixelSink, ServoFeedback, parse_wheels
from recorder.live import LiveSummary, Progress, RunInfo, record_run
from recorder.sources import SimulatorSource, WheelSink, open_source
from sanav_replay.calibration import read_calibration
from sanav_replay.config import PipelineConfig, SafetyParams
from sanav_replay.errors import UsageError
from sanav_replay.log import topics as t
from sanav_replay.pipeline import Task
from sanav_replay.world import Scenario, load_scenario

if TYPE_CHECKING:
    from sanav_replay.live_view import LiveViewers

TRIAL_SEED_STRIDE = 1000
"""Trial n of a scenario runs with seed ``base_seed + n * TRIAL_SEED_STRIDE``."""


def task_from_scenario(scenario: Scenario) -> Task:
    return Task(scenario.map_size_m, scenario.goal_xy_m, scenario.start.theta_rad)


def trial_seed(base_seed: int, trial: int) -> int:
    return base_seed + trial * TRIAL_SEED_STRIDE


@dataclass(frozen=True)
class SimulatedTrial:
    scenario: str
    trial: int
    seed: int
    summary: LiveSummary


def simulate_trial(
    scenario: Scenario,
    out_path: str | Path,
    *,
    trial: int,
    seed: int,
    config: PipelineConfig,
    fps: float | None = None,
    duration_s: float | None = None,
    realtime: bool = False,
    progress: Progress | None = None,
    viewer: LiveViewers | None = None,
) -> LiveSummary:
    """One closed-loop simulator run into one log. With ``realtime=False`` the clock is
    simulated, so the same scenario, seed and parameters give the same file bit for bit."""
    if fps is not None:
        config = replace(config, camera=replace(config.camera, fps_nominal=float(fps)))
    source = SimulatorSource(scenario, config.robot, seed=seed, realtime=realtime, duration_s=duration_s, fps=fps)
    run = RunInfo(scenario.name, trial, seed, source.name, source.clock)
    return record_run(
        source, out_path, config=config, calibration=source.camera.true_calibration(),
        task=task_from_scenario(scenario), run=run, progress=progress, viewer=viewer,
    )


def record_live(
    source_spec: str,
    out_path: str | Path,
    *,
    config: PipelineConfig,
    duration_s: float | None,
    calib_path: str | None,
    trial: int,
    seed: int,
    scenario_for_task: str | None,
    progress: Progress | None,
    wheels: str | None = None,
    safety: SafetyParams | None = None,
    viewer: LiveViewers | None = None,
) -> LiveSummary:
    """`sanav record`: any source at real time. A camera or video needs a calibration file and
    a task (map and goal, from ``--scenario``); the simulator brings both. ``wheels``
    (``dynamixel:PORT?...`` or a robot .json) drives real motors; with the simulator as source
    the simulated robot then moves with the speeds the servos report back."""
    safety = safety or SafetyParams()
    wheels_cfg = parse_wheels(wheels) if wheels is not None else None
    source = open_source(source_spec, robot=config.robot, seed=seed, realtime=True, duration_s=duration_s,
                         safety=safety)
    if isinstance(source, SimulatorSource):
        scenario = source.scenario
        calibration = read_calibration(calib_path) if calib_path else source.camera.true_calibration()
    else:
        if calib_path is None:
            source.close()
            raise UsageError(f"source {source_spec} needs --calib FILE", hint="make one with sanav calibrate")
        if scenario_for_task is None:
            source.close()
            raise UsageError(f"source {source_spec} needs --scenario NAME|FILE for the map and goal")
        scenario = load_scenario(scenario_for_task)
        calibration = read_calibration(calib_path)
    run = RunInfo(scenario.name, trial, seed, source.name, source.clock if source.clock in t.CLOCKS else t.CLOCK_WALL)
    if wheels_cfg is None:
        return record_run(source, out_path, config=config, calibration=calibration, task=task_from_scenario(scenario),
                          run=run, duration_s=duration_s, progress=progress, safety=safety, viewer=viewer)
    motors = DynamixelSink(wheels_cfg, safety=safety, max_speed_units=config.robot.max_speed_units)
    try:
        motors.open()
    except BaseException:
        source.close()
        raise
    sink: WheelSink = ServoFeedback(motors, source) if isinstance(source, SimulatorSource) else motors
    try:
        return record_run(source, out_path, config=config, calibration=calibration, task=task_from_scenario(scenario),
                          run=run, sink=sink, duration_s=duration_s, progress=progress, safety=safety,
                          viewer=viewer,
                          extra_metadata={t.METADATA_WHEELS: wheels_cfg.to_metadata()})
    finally:
        motors.close()

"""Set up and run recordings: one live run (`sanav record`) or a batch of simulated trials
(`sanav simulate`). Thin glue over :mod:`recorder.live`; the CLI commands call these."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from recorder.dynamixel import DynamixelSink, ServoFeedback, WheelsConfig, parse_wheels
from recorder.live import LiveSummary, Progress, RunInfo, record_run
from recorder.sources import FrameSource, SimulatorSource, WheelSink, open_source
from sanav_replay.calibration import Calibration, read_calibration
from sanav_replay.config import PipelineConfig, SafetyParams
from sanav_replay.errors import UsageError
from sanav_replay.log import topics as t
from sanav_replay.pipeline import Task
from sanav_replay.tracking.detector import RobotDetector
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
    detector: RobotDetector | None = None,
) -> LiveSummary:
    """One closed-loop simulator run into one log. With ``realtime=False`` the clock is
    simulated, so the same scenario, seed and parameters give the same file bit for bit.
    ``detector``: the cascade loaded once for all trials (default: ``config.tracker.cascade``)."""
    if fps is not None:
        config = replace(config, camera=replace(config.camera, fps_nominal=float(fps)))
    source = SimulatorSource(scenario, config.robot, seed=seed, realtime=realtime, duration_s=duration_s, fps=fps)
    run = RunInfo(scenario.name, trial, seed, source.name, source.clock)
    return record_run(
        source, out_path, config=config, calibration=source.camera.true_calibration(),
        task=task_from_scenario(scenario), run=run, progress=progress, viewer=viewer, detector=detector,
    )


@dataclass
class LiveSetup:
    """Everything a live run reads, opened and checked before its output is claimed (so a run
    that cannot start leaves no file): the source, calibration, scenario, the loaded cascade
    and, with real wheels, the opened motors. ``close()`` releases the source and the motors."""

    source: FrameSource
    calibration: Calibration
    scenario: Scenario
    detector: RobotDetector
    wheels: WheelsConfig | None = None
    motors: DynamixelSink | None = None

    def close(self) -> None:
        try:
            if self.motors is not None:
                self.motors.close()
        finally:
            self.source.close()

    def __enter__(self) -> LiveSetup:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def open_live(
    source_spec: str,
    *,
    config: PipelineConfig,
    duration_s: float | None,
    calib_path: str | None,
    seed: int,
    scenario_for_task: str | None,
    wheels: str | None = None,
    safety: SafetyParams | None = None,
) -> LiveSetup:
    """Read and check every input of `sanav record` (robot file, calibration, scenario, cascade),
    then open the source and the wheels; each failure is one :class:`SanavError` and nothing
    stays open. A camera or video needs a calibration file and a task (map and goal, from
    ``--scenario``); the simulator brings both."""
    safety = safety or SafetyParams()
    wheels_cfg = parse_wheels(wheels) if wheels is not None else None
    detector = RobotDetector.from_params(config.tracker)
    source = open_source(source_spec, robot=config.robot, seed=seed, realtime=True, duration_s=duration_s,
                         safety=safety)
    try:
        if isinstance(source, SimulatorSource):
            scenario = source.scenario
            calibration = read_calibration(calib_path) if calib_path else source.camera.true_calibration()
        else:
            if calib_path is None:
                raise UsageError(f"source {source_spec} needs --calib FILE", hint="make one with sanav calibrate")
            if scenario_for_task is None:
                raise UsageError(f"source {source_spec} needs --scenario NAME|FILE for the map and goal")
            scenario = load_scenario(scenario_for_task)
            calibration = read_calibration(calib_path)
    except BaseException:
        source.close()
        raise
    setup = LiveSetup(source, calibration, scenario, detector, wheels_cfg)
    if wheels_cfg is not None:
        motors = DynamixelSink(wheels_cfg, safety=safety, max_speed_units=config.robot.max_speed_units)
        try:
            motors.open()
        except BaseException:
            source.close()
            raise
        setup.motors = motors
    return setup


def run_live(
    setup: LiveSetup,
    out_path: str | Path,
    *,
    config: PipelineConfig,
    duration_s: float | None,
    trial: int,
    seed: int,
    progress: Progress | None,
    safety: SafetyParams | None = None,
    viewer: LiveViewers | None = None,
) -> LiveSummary:
    """The live run of an opened :class:`LiveSetup` into ``out_path``. With real wheels and the
    simulator as source the simulated robot moves with the speeds the servos report back."""
    safety = safety or SafetyParams()
    source = setup.source
    run = RunInfo(setup.scenario.name, trial, seed, source.name,
                  source.clock if source.clock in t.CLOCKS else t.CLOCK_WALL)
    task = task_from_scenario(setup.scenario)
    if setup.motors is None or setup.wheels is None:
        return record_run(source, out_path, config=config, calibration=setup.calibration, task=task,
                          run=run, duration_s=duration_s, progress=progress, safety=safety, viewer=viewer,
                          detector=setup.detector)
    sink: WheelSink = ServoFeedback(setup.motors, source) if isinstance(source, SimulatorSource) else setup.motors
    return record_run(source, out_path, config=config, calibration=setup.calibration, task=task,
                      run=run, sink=sink, duration_s=duration_s, progress=progress, safety=safety,
                      viewer=viewer, detector=setup.detector,
                      extra_metadata={t.METADATA_WHEELS: setup.wheels.to_metadata()})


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
    """`sanav record` in one call: :func:`open_live`, then :func:`run_live` (``wheels``:
    ``dynamixel:PORT?...`` or a robot .json)."""
    with open_live(source_spec, config=config, duration_s=duration_s, calib_path=calib_path, seed=seed,
                   scenario_for_task=scenario_for_task, wheels=wheels, safety=safety) as setup:
        return run_live(setup, out_path, config=config, duration_s=duration_s, trial=trial, seed=seed,
                        progress=progress, safety=safety, viewer=viewer)

"""The Dynamixel wheel sink against an emulated bus in its own process, as real servos are:
set-up errors before anything moves, the closed loop to the goal on both protocols, both
wheels at speed 0 on every way a run ends, the host watchdog, and SIGKILL stopped by the
Protocol 2.0 bus watchdog."""

from __future__ import annotations

import dataclasses
import errno
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from recorder.dynamixel import DynamixelSink, ServoFeedback, parse_wheels, shaft_units
from recorder.dynamixel_emulator import EmulatorProcess
from recorder.dynamixel_tables import DIRECTION_BIT, speed_rpm
from recorder.live import LiveSummary, RunInfo, record_run
from recorder.runs import task_from_scenario
from recorder.sources import CapturedFrame, SimulatorSource
from recorder.writer import BackgroundRecorder
from sanav_replay.config import PipelineConfig, SafetyParams
from sanav_replay.errors import EXIT_BAD_INPUT, UsageError, WheelsError
from sanav_replay.kinematics import RPM_TO_RAD_S
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter
from sanav_replay.world import load_scenario

pytestmark = pytest.mark.realtime  # timing-sensitive: run serially, see Makefile

MODEL = {1: 107, 2: 1020}
SAFETY = SafetyParams(track_lost_s=0.5, bus_watchdog_ms=2000, reply_margin_ms=1500.0)
"""Long bus watchdog and reply timeouts: a loaded test machine may deschedule the host for 0.5 s."""


@pytest.fixture(params=[1, 2], ids=["protocol1", "protocol2"])
def bus(request: pytest.FixtureRequest) -> Iterator[EmulatorProcess]:
    with EmulatorProcess(int(request.param)) as emulator:
        yield emulator


def _spec(bus: EmulatorProcess, extra: str = "") -> str:
    return f"dynamixel:{bus.port}?ids=1,2&protocol={bus.protocol}&baud=57600{extra}"


def _stopped(bus: EmulatorProcess) -> bool:
    snap = bus.snapshot()
    return all(s["goal"] == 0 and s["present"] == 0 for s in snap.values())


def test_spec_parsing_and_bad_specs(tmp_path: Path) -> None:
    cfg = parse_wheels("dynamixel:/dev/ttyUSB0?ids=3,4&protocol=2&baud=1000000&signs=-1,1")
    assert (cfg.port, cfg.left_id, cfg.right_id, cfg.protocol, cfg.baud) == ("/dev/ttyUSB0", 3, 4, 2, 1000000)
    assert (cfg.left_sign, cfg.right_sign) == (-1, 1)
    robot = tmp_path / "robot.json"
    robot.write_text('{"wheels": {"port": "/dev/ttyACM0", "ids": [5, 6], "protocol": 1}}')
    assert parse_wheels(str(robot)).left_id == 5
    for bad, match in (("dynamixel:/dev/x?protocol=3", "protocol 3"), ("dynamixel:/dev/x?baud=12345", "baud"),
                       ("dynamixel:/dev/x?ids=1,1", "both wheels"), ("dynamixel:/dev/x?speed=2", "unknown"),
                       ("serial:/dev/x", "neither"), (str(tmp_path / "none.json"), "does not exist")):
        with pytest.raises(UsageError, match=match):
            parse_wheels(bad)


def test_units_direction_bit_and_signs() -> None:
    p1 = parse_wheels("dynamixel:/dev/x?protocol=1")
    p2 = parse_wheels("dynamixel:/dev/x?protocol=2")
    drive = 300 * 0.111 * 2 * np.pi / 60  # the chapter's 300 units as rad/s
    assert shaft_units(drive, 1, p1, 1023) == (300, 300, False)
    assert shaft_units(drive, -1, p1, 1023) == (1324, 1324, False)  # mirrored right wheel: bit 10
    assert shaft_units(-10 * drive, 1, p1, 1023) == (2047, 2047, True)
    wire, recorded, _ = shaft_units(drive, -1, p2, 350)
    assert wire == -round(33.3 / 0.229) and recorded == 1024 + round(33.3 / 0.229)


@settings(max_examples=300, deadline=None)
@given(st.floats(-12.0, 12.0), st.sampled_from([1, -1]), st.sampled_from([1, 2]))
def test_units_round_trip_through_the_register(rate: float, sign: int, protocol: int) -> None:
    cfg = parse_wheels(f"dynamixel:/dev/x?protocol={protocol}")
    limit = 1023 if protocol == 1 else 350
    wire, recorded, saturated = shaft_units(rate, sign, cfg, limit)
    back_rad_s = sign * speed_rpm(protocol, wire, cfg.unit_rpm) * RPM_TO_RAD_S
    if saturated:
        assert abs(back_rad_s) == pytest.approx(limit * cfg.unit_rpm * RPM_TO_RAD_S)
        assert back_rad_s * rate > 0
    else:
        assert abs(back_rad_s - rate) <= 0.5 * cfg.unit_rpm * RPM_TO_RAD_S + 1e-12  # half a unit
    assert speed_rpm(1, recorded, 1.0) == pytest.approx(speed_rpm(protocol, wire, 1.0))  # recorded = sent


def test_missing_or_wrong_servo_is_one_line_before_anything_moves(bus: EmulatorProcess, tmp_path: Path) -> None:
    for extra, match in (("&ids=1,9", "right wheel servo id 9 does not answer"),
                         ("&models=29", "left wheel servo id 1 is model")):
        out = tmp_path / "run.mcap"
        proc = subprocess.run([sys.executable, "-m", "sanav_replay.cli", "record", "--source", "sim:case1",
                               "--out", str(out), "--quiet", "--wheels", _spec(bus, extra)],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == EXIT_BAD_INPUT
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and match in lines[0]
        assert not out.exists()
        assert not any(s["torque"] for s in bus.snapshot().values())


def _run(bus: EmulatorProcess, path: Path, *, scenario: str = "case1", frames_hook: object = None,
         recorder: BackgroundRecorder | None = None, duration_s: float | None = None) -> LiveSummary:
    sc = load_scenario(scenario)
    # the wheels' closed loop is under test here, not the clearance stop (test_clearance_stop.py):
    # today's CASE I plan sits at margin/2, so the stop would end the run at its first corner
    config = PipelineConfig().with_overrides(["controller.clearance_horizon_s=0"])
    source = SimulatorSource(sc, config.robot, seed=0, realtime=False, duration_s=duration_s)
    if frames_hook is not None:
        inner = source.frames

        def frames() -> Iterator[CapturedFrame]:
            for frame in inner():
                yield frames_hook(frame)  # type: ignore[operator]

        source.frames = frames  # type: ignore[method-assign]
    motors = DynamixelSink(parse_wheels(_spec(bus)), safety=SAFETY)
    motors.open()
    try:
        return record_run(source, path, config=config, calibration=source.camera.true_calibration(),
                          task=task_from_scenario(sc), run=RunInfo(sc.name, 1, 0, source.name, source.clock),
                          sink=ServoFeedback(motors, source), safety=SAFETY, recorder=recorder)
    finally:
        motors.close()


def _recorder_meta(path: Path) -> dict[str, str]:
    with LogReader(path) as reader:
        assert not reader.status.problems
        return dict(reader.metadata()["sanav.recorder"])


def test_closed_loop_reaches_the_goal_and_the_log_holds_the_wire_values(bus: EmulatorProcess, tmp_path: Path) -> None:
    path = tmp_path / "goal.mcap"
    summary = _run(bus, path)
    assert (summary.stopped_by, summary.state) == ("goal", "done")
    goal = np.array(load_scenario("case1").goal_xy_m)
    with LogReader(path) as reader:
        truth = [lm.msg for lm in reader.messages([t.GROUND_TRUTH_POSE])]
        wire = [lm.msg for lm in reader.messages([t.WHEELS_DYNAMIXEL])]
    assert np.hypot(truth[-1].x_m - goal[0], truth[-1].y_m - goal[1]) < 0.10
    moving = [w for w in wire if w.left_units or w.right_units]
    assert moving, "the wheels never moved"
    # mirrored mounting: forward = left counter-clockwise, right clockwise (bit 10 set)
    forward = [w for w in moving if w.left_units < 1024 and w.right_units >= 1024]
    assert len(forward) > len(moving) / 2
    assert _stopped(bus)
    assert not any(s["torque"] for s in bus.snapshot().values())


def test_no_path_leaves_the_wheels_at_zero(bus: EmulatorProcess, tmp_path: Path) -> None:
    summary = _run(bus, tmp_path / "nopath.mcap", scenario="nopath")
    assert (summary.state, summary.stopped_by, summary.exit_code) == ("no_path", "no_path", 1)
    assert _stopped(bus)


def test_a_lost_track_ends_the_run(bus: EmulatorProcess, tmp_path: Path) -> None:
    def blank_after_60(frame: CapturedFrame) -> CapturedFrame:
        if frame.index < 60:
            return frame
        return CapturedFrame(frame.index, frame.stamp_ns, np.zeros_like(frame.image_bgr), frame.truth)

    summary = _run(bus, tmp_path / "lost.mcap", frames_hook=blank_after_60)
    assert (summary.stopped_by, summary.exit_code) == ("track_lost", 7)
    assert _recorder_meta(tmp_path / "lost.mcap")["stopped_by"] == "track_lost"
    assert _stopped(bus)


def test_exception_in_a_stage_and_a_failing_writer_stop_the_wheels(bus: EmulatorProcess, tmp_path: Path) -> None:
    def explode_at_50(frame: CapturedFrame) -> CapturedFrame:
        if frame.index == 50:
            raise RuntimeError("stage exploded")
        return frame

    with pytest.raises(RuntimeError, match="stage exploded"):
        _run(bus, tmp_path / "boom.mcap", frames_hook=explode_at_50)
    assert _recorder_meta(tmp_path / "boom.mcap")["stopped_by"] == "error"
    assert _stopped(bus)

    class SmallDisk(LogWriter):
        def _write_parts(self, parts: list[bytes]) -> None:
            if self.bytes_written + sum(len(p) for p in parts) > 400_000:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            super()._write_parts(parts)

    path = tmp_path / "full.mcap"
    rec = BackgroundRecorder(path, deterministic=True, writer=SmallDisk(path, flush_interval_s=0.25,
                                                                         flush_clock="log_time"))
    summary = _run(bus, path, recorder=rec)
    assert (summary.stopped_by, summary.exit_code) == ("io_error", 8)
    assert summary.error is not None and "No space left" in summary.error and "\n" not in summary.error
    assert _stopped(bus)


def test_a_servo_that_stops_answering_ends_the_run_with_one_line(bus: EmulatorProcess, tmp_path: Path) -> None:
    def mute_at_40(frame: CapturedFrame) -> CapturedFrame:
        if frame.index == 40:
            bus.set_responsive(2, False)
        if frame.index >= 40:
            time.sleep(0.01)  # real time passes so the health check sees the silence
        return frame

    summary = _run(bus, tmp_path / "gone.mcap", frames_hook=mute_at_40)
    assert (summary.stopped_by, summary.exit_code) == ("wheels_error", 5)
    assert summary.error is not None and "servo id 2 does not answer" in summary.error and "\n" not in summary.error
    assert _recorder_meta(tmp_path / "gone.mcap")["stopped_by"] == "wheels_error"
    snap = bus.snapshot()
    assert snap[1]["goal"] == 0 and snap[1]["present"] == 0  # the servo that still listens was stopped


def test_host_watchdog_stops_the_wheels_on_a_frame_stall(bus: EmulatorProcess) -> None:
    safety = SafetyParams(command_timeout_s=0.2)
    with DynamixelSink(parse_wheels(_spec(bus)), safety=safety) as motors:
        motors.send_wheel_rates(2.0, 2.0)
        time.sleep(0.05)
        assert not _stopped(bus)
        time.sleep(0.35)  # no new command: a stall
        assert _stopped(bus)
        assert motors.watchdog_stops == 1


def test_a_frame_stall_mid_run_is_stopped_and_logged(bus: EmulatorProcess, tmp_path: Path) -> None:
    stalled: dict[str, object] = {}

    def stall_at_80(frame: CapturedFrame) -> CapturedFrame:
        if frame.index == 80:
            time.sleep(SAFETY.command_timeout_s + 0.35)  # the camera hangs while the robot drives
            stalled["snapshot"] = bus.snapshot()
            stalled["stamp"] = frame.stamp_ns
        return frame

    path = tmp_path / "stall.mcap"
    summary = _run(bus, path, frames_hook=stall_at_80)
    assert summary.stopped_by == "goal"  # the run went on after the stall
    snap = stalled["snapshot"]
    assert isinstance(snap, dict) and all(s["present"] == 0 for s in snap.values())
    with LogReader(path) as reader:
        events = [lm.msg for lm in reader.messages([t.EVENTS]) if lm.msg.kind == t.EVENT_WHEELS_WATCHDOG]
    # logged with the first frame after the stall (a loaded machine may add another stop elsewhere)
    assert [e for e in events if e.stamp_ns == stalled["stamp"] and "wheels stopped" in e.text]


KILL_WATCHDOG_MS = 300
"""The bus watchdog of the kill test: long enough that a loaded test machine does not trip it while driving."""


def test_an_unplugged_adapter_is_one_wheels_error() -> None:
    bus = EmulatorProcess(1)
    motors = DynamixelSink(parse_wheels(f"dynamixel:{bus.port}"), safety=SafetyParams())
    motors.open()
    try:
        motors.send_wheel_rates(1.0, 1.0)
        bus.close()  # the adapter (the pty's other end) is gone
        with pytest.raises(WheelsError, match=r"serial port .* failed|does not answer"):
            for _ in range(50):
                motors.send_wheel_rates(1.0, 1.0)
                time.sleep(0.02)
    finally:
        motors.close()


def _wait(predicate: object, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():  # type: ignore[operator]
            return True
        time.sleep(0.01)
    return False


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["sigint", "sigterm", "sigkill"])
def test_sanav_record_killed_stops_the_wheels(signum: int, tmp_path: Path) -> None:
    """SIGINT (Ctrl-C) and SIGTERM: the recorder stops the wheels and closes the log. SIGKILL (Protocol 2.0): nothing
    in the host runs any more; the servos' bus watchdog (SafetyParams.bus_watchdog_ms) stops them."""
    with EmulatorProcess(2) as bus:
        out = tmp_path / "killed.mcap"
        proc = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", "record", "--source", "sim:case1",
                                 "--out", str(out), "--quiet", "--wheels", _spec(bus),
                                 "--safety", f"bus_watchdog_ms={KILL_WATCHDOG_MS if signum == signal.SIGKILL else 2000}",
                                 "--safety", "reply_margin_ms=1500"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            assert _wait(lambda: any(s["present"] != 0 for s in bus.snapshot().values()), 60.0), "never moved"
            time.sleep(1.0)
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            kill_ns = time.monotonic_ns()
            proc.send_signal(signum)
            assert _wait(lambda: _stopped(bus), 2.0)
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if signum == signal.SIGKILL:
            fired = [e for e in bus.events if e["event"] == "watchdog"]
            assert {e["id"] for e in fired} == {1, 2}
            delay_ms = (min(int(e["mono_ns"]) for e in fired) - kill_ns) / 1e6  # type: ignore[call-overload]
            print(f"bus watchdog ({KILL_WATCHDOG_MS} ms) fired {delay_ms:.0f} ms after SIGKILL")
            # + 100 ms: the emulator process itself may wait for a CPU before it notices
            assert 0 < delay_ms <= KILL_WATCHDOG_MS + 100, f"bus watchdog fired {delay_ms:.0f} ms after SIGKILL"
        else:
            assert proc.returncode == 130  # Ctrl-C and SIGTERM alike
            assert _recorder_meta(out)["stopped_by"] == "signal"
            with LogReader(out) as reader:
                assert t.METADATA_WHEELS in reader.metadata()


def test_a_tiny_rate_either_way_is_zero_without_the_direction_bit() -> None:
    p1 = parse_wheels("dynamixel:/dev/x?protocol=1")
    p2 = parse_wheels("dynamixel:/dev/x?protocol=2")
    tiny = 0.4 * 0.111 * RPM_TO_RAD_S  # 0.4 speed units: rounds to 0
    for rate, sign in ((tiny, 1), (-tiny, 1), (tiny, -1), (-tiny, -1)):
        assert shaft_units(rate, sign, p1, 1023) == (0, 0, False)
        assert shaft_units(rate, sign, p2, 350) == (0, 0, False)
    one = 0.6 * 0.111 * RPM_TO_RAD_S  # rounds to 1 unit: clockwise gets the bit
    assert shaft_units(-one, 1, p1, 1023) == (1025, 1025, False)
    assert shaft_units(one, 1, p1, 1023) == (1, 1, False)
    assert shaft_units(float("nan"), 1, p1, 1023) == (0, 0, False)
    assert shaft_units(float("inf"), -1, p2, 350) == (0, 0, False)


@pytest.mark.parametrize("protocol", [1, 2])
def test_saturation_is_flagged_only_beyond_the_limit(protocol: int) -> None:
    # a unit of 1 rpm and a rate that converts back to exactly `limit` rpm: at the limit is not saturated
    cfg = parse_wheels(f"dynamixel:/dev/x?protocol={protocol}")
    cfg = dataclasses.replace(cfg, rpm_per_unit=1.0)
    limit = 300
    at = limit * RPM_TO_RAD_S
    assert at / RPM_TO_RAD_S == limit  # the test's premise: no rounding on the way back
    cw = DIRECTION_BIT if protocol == 1 else 0
    assert shaft_units(at, 1, cfg, limit) == (limit, limit, False)
    assert shaft_units(math.nextafter(at, math.inf), 1, cfg, limit) == (limit, limit, True)
    assert shaft_units(at * 1.5, 1, cfg, limit) == (limit, limit, True)
    wire = (limit + cw) if protocol == 1 else -limit
    assert shaft_units(-at, 1, cfg, limit) == (wire, limit + DIRECTION_BIT, False)
    assert shaft_units(at, -1, cfg, limit) == (wire, limit + DIRECTION_BIT, False)
    assert shaft_units(-at * 1.5, 1, cfg, limit) == (wire, limit + DIRECTION_BIT, True)
    assert shaft_units((limit - 0.6) * RPM_TO_RAD_S, 1, cfg, limit) == (limit - 1, limit - 1, False)

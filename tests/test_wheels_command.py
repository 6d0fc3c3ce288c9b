"""`sanav wheels check|jog` against an emulated bus in its own process."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import jsonschema
import pytest

from recorder.dynamixel_emulator import EmulatorProcess
from sanav_replay.cli import main
from sanav_replay.errors import EXIT_BAD_INPUT, EXIT_USAGE
from sanav_replay.json_output import schema


@pytest.mark.parametrize(("protocol", "model"), [(1, "EX-106+"), (2, "XM430-W350")])
def test_check_then_jog_then_check(protocol: int, model: str, capsys: pytest.CaptureFixture[str]) -> None:
    with EmulatorProcess(protocol) as bus:
        spec = f"dynamixel:{bus.port}?ids=1,2&protocol={protocol}"
        assert main(["wheels", "check", "--wheels", spec]) == 0
        out = capsys.readouterr().out
        assert out.count(model) == 2 and "14.8" in out and "off" in out
        assert main(["wheels", "jog", "--wheels", spec, "--left", "50", "--right", "50", "--seconds", "0.3"]) == 0
        out = capsys.readouterr().out
        assert "sent left 50, right 1074" in out  # mirrored right wheel: clockwise = +1024
        snap = bus.snapshot()
        assert all(s["present"] == 0 and not s["torque"] and s["wheel_mode"] for s in snap.values())


def test_missing_servo_and_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    with EmulatorProcess(1) as bus:
        assert main(["wheels", "check", "--wheels", f"dynamixel:{bus.port}?ids=1,5"]) == EXIT_BAD_INPUT
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "right wheel servo id 5 does not answer" in err[0]
        assert main(["wheels", "jog", "--wheels", f"dynamixel:{bus.port}", "--seconds", "60"]) == EXIT_USAGE
        assert "--seconds 60.0 must be in (0, 10]" in capsys.readouterr().err


@pytest.mark.parametrize(("protocol", "model_number", "model"), [(1, 107, "EX-106+"), (2, 1020, "XM430-W350")])
def test_check_json_is_typed_and_matches_its_schema(protocol: int, model_number: int, model: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    with EmulatorProcess(protocol, ids=(3, 4)) as bus:
        assert main(["wheels", "check", "--wheels", f"dynamixel:{bus.port}?ids=3,4&protocol={protocol}", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    jsonschema.validate(data, schema("wheels check"))
    assert (data["port"], data["protocol"], data["ok"]) == (bus.port, protocol, True)
    assert [(s["side"], s["id"]) for s in data["servos"]] == [("left", 3), ("right", 4)]
    for s in data["servos"]:
        assert (s["model_number"], s["model"], s["voltage_v"], s["torque_on"], s["ok"]) == (
            model_number, model, 14.8, False, True)
        assert isinstance(s["temperature_c"], int) and s["present_speed_units"] == 0 and s["present_speed_rpm"] == 0.0


def test_check_json_error_object(capsys: pytest.CaptureFixture[str]) -> None:
    with EmulatorProcess(1) as bus:
        assert main(["wheels", "check", "--wheels", f"dynamixel:{bus.port}?ids=1,5", "--json"]) == EXIT_BAD_INPUT
    data = json.loads(capsys.readouterr().out)
    jsonschema.validate(data, schema("error"))
    assert data["exit_code"] == EXIT_BAD_INPUT and "right wheel servo id 5 does not answer" in data["error"]


@pytest.mark.realtime  # a kill and the watchdog's firing
def test_check_shows_a_tripped_bus_watchdog_and_what_clears_it(capsys: pytest.CaptureFixture[str]) -> None:
    """A jog killed mid-drive: the servos' bus watchdog stops them with torque still on; `wheels check`
    says the wheel is stopped by the tripped watchdog (not torque "on") and what clears it."""
    with EmulatorProcess(2) as bus:
        spec = f"dynamixel:{bus.port}?ids=1,2&protocol=2"
        jog = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", "wheels", "jog", "--wheels", spec,
                                "--left", "50", "--right", "50", "--seconds", "10"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 60
            while not any(s["present"] for s in bus.snapshot().values()):
                assert time.monotonic() < deadline and jog.poll() is None, "the jog never drove"
                time.sleep(0.02)
            jog.kill()
            jog.wait()
            while not all(s["watchdog_tripped"] for s in bus.snapshot().values()):
                assert time.monotonic() < deadline, "the bus watchdog never fired"
                time.sleep(0.02)
        finally:
            if jog.poll() is None:
                jog.kill()
        assert all(s["torque"] and s["present"] == 0 for s in bus.snapshot().values())
        assert main(["wheels", "check", "--wheels", spec]) == 0
        out = capsys.readouterr().out
        assert out.count("stopped (bus watchdog tripped)") == 2 and " on\n" not in out
        assert out.count("its bus watchdog fired") == 2 and "`sanav wheels jog`" in out
        assert main(["wheels", "check", "--wheels", spec, "--json"]) == 0
        data = json.loads(capsys.readouterr().out)
        jsonschema.validate(data, schema("wheels check"))
        assert [(s["bus_watchdog"], s["torque_on"]) for s in data["servos"]] == [("tripped", True)] * 2
        # what the check says clears it: a jog (it writes 0 to Bus Watchdog when it starts)
        assert main(["wheels", "jog", "--wheels", spec, "--left", "20", "--right", "20", "--seconds", "0.2"]) == 0
        assert main(["wheels", "check", "--wheels", spec, "--json"]) == 0
        data = json.loads(capsys.readouterr().out.split("\n", 1)[1])  # after the jog's line
        assert [(s["bus_watchdog"], s["torque_on"]) for s in data["servos"]] == [("off", False)] * 2

"""`sanav wheels check|jog` against an emulated bus in its own process."""

from __future__ import annotations

import pytest

from recorder.dynamixel_emulator import EmulatorProcess
from sanav_replay.cli import main
from sanav_replay.errors import EXIT_BAD_INPUT, EXIT_USAGE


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

"""How a run ends is its exit code (README "Exit codes", sanav_replay/run_end.py), and a run that
never started leaves nothing under its output name.

Each fault is made the way it happens: a camera that stops sending (tests/recorder/
test_network_camera.py), a servo that goes silent or a host that stalls past the servos' bus
watchdog (the emulated bus in its own process, driven by dynamixel-sdk), Ctrl-C (SIGINT to the
process); a failed start by a missing or malformed input file.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

from recorder.dynamixel_emulator import EmulatorProcess
from sanav_replay import run_end
from sanav_replay.cli import main
from sanav_replay.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_USAGE
from sanav_replay.json_output import schema
from sanav_replay.log.reader import LogReader
from tests.recorder.test_dynamixel_sink import _wait

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_logs" / "case1_trial1.mcap"
SANAV = [sys.executable, "-m", "sanav_replay.cli"]


def _one_error_line(err: str, command: str, match: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"sanav {command}: error: ") and match in lines[0], err
    assert "Traceback" not in err


@pytest.fixture()
def inputs(tmp_path: Path) -> dict[str, Path]:
    bad_xml = tmp_path / "bad.xml"
    bad_xml.write_text("garbage\n")  # `echo garbage > bad.xml`
    bad_calib = tmp_path / "calib.json"
    bad_calib.write_text("{not json")
    bad_robot = tmp_path / "robot.json"
    bad_robot.write_text('{"wheels": {"port": "/dev/null", "speed": 3}}')
    bad_scenario = tmp_path / "lab.json"
    bad_scenario.write_text('{"name": "lab"}')
    return {"bad_xml": bad_xml, "bad_calib": bad_calib, "bad_robot": bad_robot, "bad_scenario": bad_scenario}


FAILED_STARTS = {
    # name: (command, extra arguments, exit code, text of the one line)
    "record-missing-cascade": ("record", ["--set", "tracker.cascade=nonexist.xml"], EXIT_BAD_INPUT,
                               "cascade nonexist.xml does not exist"),
    "record-malformed-cascade": ("record", ["--set", "tracker.cascade={bad_xml}"], EXIT_BAD_INPUT,
                                 "could not load the cascade XML"),
    "record-bad-calibration": ("record", ["--calib", "{bad_calib}"], EXIT_BAD_INPUT, "calibration is not valid JSON"),
    "record-bad-robot-file": ("record", ["--wheels", "{bad_robot}"], EXIT_USAGE, "unknown wheels setting 'speed'"),
    "simulate-missing-cascade": ("simulate", ["--set", "tracker.cascade=nonexist.xml"], EXIT_BAD_INPUT,
                                 "cascade nonexist.xml does not exist"),
    "simulate-malformed-cascade": ("simulate", ["--set", "tracker.cascade={bad_xml}"], EXIT_BAD_INPUT,
                                   "could not load the cascade XML"),
    "simulate-bad-scenario": ("simulate", ["--scenario", "{bad_scenario}"], EXIT_BAD_INPUT, "lab.json"),
}


@pytest.mark.parametrize("case", list(FAILED_STARTS))
def test_a_run_that_cannot_start_leaves_nothing_and_the_retry_needs_no_force(
        case: str, inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    command, extra, code, match = FAILED_STARTS[case]
    monkeypatch.chdir(tmp_path)  # nonexist.xml is relative, as a user types it
    out = tmp_path / "out"
    out.mkdir()
    target = ["--out", str(out / "x.mcap")] if command == "record" else ["--out", str(out / "runs"), "--trials", "2"]
    base = ["--source", "sim:case1"] if command == "record" else ["--scenario", "case1"]
    args = [a.format(**inputs) for a in extra]
    if "--scenario" in args:
        base = []
    assert main([command, *base, *target, "--quiet", *args]) == code
    _one_error_line(capsys.readouterr().err, command, match)
    assert list(out.rglob("*")) == [], "a run that never started left a file"
    # the retry (inputs fixed) is not refused: nothing blocks the output name
    base = ["--source", "sim:case1"] if command == "record" else ["--scenario", "case1", "--duration", "0.5"]
    assert main([command, *base, *target, "--quiet", "--duration", "0.3"]) == 0, capsys.readouterr().err
    written = sorted(out.rglob("*.mcap"))
    assert len(written) == (1 if command == "record" else 2)
    for log in written:
        with LogReader(log) as reader:
            assert reader.status.intact and reader.counts()["/camera/image/compressed"] > 0


def test_a_malformed_cascade_in_replay_is_one_line_and_no_rrd(inputs: dict[str, Path], tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    rrd = tmp_path / "run.rrd"
    assert main(["replay", str(SAMPLE), "--set", f"tracker.cascade={inputs['bad_xml']}", "--rrd", str(rrd)]) == 3
    _one_error_line(capsys.readouterr().err, "replay", f"cascade {inputs['bad_xml']}")
    assert not rrd.exists()
    binary = tmp_path / "binary.xml"
    binary.write_bytes(bytes(range(256)))
    assert main(["replay", str(SAMPLE), "--set", f"tracker.cascade={binary}", "--json"]) == 3
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    jsonschema.validate(data, schema("error"))
    assert data["exit_code"] == 3 and "is not a text (XML) file" in data["error"]


def test_a_duration_end_and_a_no_path_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["record", "--source", "sim:case1", "--duration", "0.4", "--out", str(tmp_path / "d.mcap"),
                 "--quiet", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    jsonschema.validate(data, schema("record"))
    assert (data["stopped_by"], data["exit_code"], data["end_state"]) == ("duration", 0, "following")
    with LogReader(tmp_path / "d.mcap") as reader:
        assert reader.metadata()["sanav.recorder"]["stopped_by"] == "duration"
    assert main(["record", "--source", "sim:case1", "--duration", "0.4", "--out", str(tmp_path / "e.mcap"),
                 "--quiet"]) == 0
    assert "stopped by duration, end state following" in capsys.readouterr().out

    assert main(["simulate", "--scenario", "nopath", "--trials", "2", "--duration", "1.5", "--out",
                 str(tmp_path / "np"), "--quiet"]) == 1
    captured = capsys.readouterr()
    assert captured.out.count("stopped by no_path, end state no_path") == 2
    assert captured.err.count("stopped by no_path: the planner found no path") == 2


@pytest.mark.realtime
def test_ctrl_c_ends_record_and_a_simulate_batch_with_130(tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    rec = subprocess.Popen([*SANAV, "record", "--source", "sim:case1", "--out", str(out), "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    sim_dir = tmp_path / "sim"
    sim = subprocess.Popen([*SANAV, "simulate", "--scenario", "case1", "--trials", "3", "--out", str(sim_dir),
                            "--quiet", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert _wait(lambda: out.exists() and out.stat().st_size > 100_000, 120), "record never got going"
        assert _wait(lambda: (sim_dir / "case1_trial1.mcap").exists(), 120), "simulate never got going"
        rec.send_signal(signal.SIGINT)
        sim.send_signal(signal.SIGINT)
        rec_out, rec_err = rec.communicate(timeout=60)
        sim_out, sim_err = sim.communicate(timeout=60)
    finally:
        for proc in (rec, sim):
            if proc.poll() is None:
                proc.kill()
    assert rec.returncode == EXIT_INTERRUPTED, rec_err
    assert rec_err.splitlines() == [f"sanav record: stopped by signal: {run_end.meaning('signal')}"]
    with LogReader(out, verify=True) as reader:
        assert reader.status.intact and reader.metadata()["sanav.recorder"]["stopped_by"] == "signal"
    assert sim.returncode == EXIT_INTERRUPTED, sim_err
    data = json.loads(sim_out)
    jsonschema.validate(data, schema("simulate"))
    assert data["exit_code"] == EXIT_INTERRUPTED and data["trials_asked"] == 3
    assert len(data["trials"]) < 3  # the signal ended the trial it came in, or came between two
    assert all(Path(trial["log"]).is_file() and not Path(trial["log"]).name.startswith(".") for trial in data["trials"])
    assert not (sim_dir / "case1_trial3.mcap").exists(), "the batch went on after Ctrl-C"


def _record_with_wheels(bus: EmulatorProcess, out: Path, *safety: str) -> subprocess.Popen[str]:
    spec = f"dynamixel:{bus.port}?ids=1,2&protocol={bus.protocol}"
    args = [a for s in safety for a in ("--safety", s)]
    return subprocess.Popen([*SANAV, "record", "--source", "sim:case1", "--out", str(out), "--quiet",
                             "--wheels", spec, "--safety", "reply_margin_ms=1500", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _moving(bus: EmulatorProcess) -> bool:
    return any(s["present"] != 0 for s in bus.snapshot().values())


@pytest.mark.realtime
def test_a_servo_that_goes_silent_mid_run_exits_5(tmp_path: Path) -> None:
    out = tmp_path / "silenced.mcap"
    with EmulatorProcess(1) as bus:
        proc = _record_with_wheels(bus, out, "health_period_s=0.05")
        try:
            assert _wait(lambda: _moving(bus), 90), "never moved"
            bus.set_responsive(2, False)  # the right servo's cable is pulled
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        snap = bus.snapshot()
    assert proc.returncode == run_end.exit_code("wheels_error") == 5, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("sanav record: stopped by wheels_error: ")
    assert "servo id 2 does not answer" in lines[0]
    assert "stopped by wheels_error" in stdout
    assert snap[1]["goal"] == 0 and snap[1]["present"] == 0  # the servo that still listens was stopped
    with LogReader(out) as reader:
        assert reader.status.intact and reader.metadata()["sanav.recorder"]["stopped_by"] == "wheels_error"


@pytest.mark.realtime
def test_a_host_stalled_past_the_bus_watchdog_exits_6(tmp_path: Path) -> None:
    """SIGSTOP holds the whole host while the robot drives: the servos' bus watchdog stops the
    wheels; once the host runs again it finds the watchdog fired while driving and ends the run."""
    out = tmp_path / "stalled.mcap"
    with EmulatorProcess(2) as bus:
        proc = _record_with_wheels(bus, out, "bus_watchdog_ms=200")
        try:
            assert _wait(lambda: _moving(bus), 90), "never moved"
            proc.send_signal(signal.SIGSTOP)
            assert _wait(lambda: any(e["event"] == "watchdog" for e in bus.events), 5), "no bus watchdog fired"
            assert not _moving(bus)
            proc.send_signal(signal.SIGCONT)
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == run_end.exit_code("bus_watchdog") == 6, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and "stopped by bus_watchdog: the bus watchdog of servo id" in lines[0], stderr
    with LogReader(out) as reader:
        assert reader.status.intact and reader.metadata()["sanav.recorder"]["stopped_by"] == "bus_watchdog"


@pytest.mark.realtime
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_ctrl_c_and_sigterm_end_a_replay_with_130(signum: int, jobs: str, tmp_path: Path) -> None:
    proc = subprocess.Popen([*SANAV, "replay", str(ROOT / "sample_logs"), "--jobs", jobs, "--rrd", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert _wait(lambda: any(tmp_path.glob("*.rrd")), 120), "the replay never got going"
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_INTERRUPTED, stderr
    assert stderr.strip().splitlines()[-1] == "sanav replay: interrupted" and "Traceback" not in stderr

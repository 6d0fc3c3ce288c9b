"""Every subcommand: exit code and ``--json`` schema for a good run, a usage mistake and bad input.

A new subcommand adds its cases to CASES (the completeness test fails until it does) and, when
it takes ``--json``, a schema file sanav_replay/schemas/<command>.json.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest

from sanav_replay.cli import COMMANDS, build_parser, main
from sanav_replay.json_output import schema, schema_names

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs"


@dataclass(frozen=True)
class Files:
    """Inputs made once per module: good logs, broken ones, calibration views, an output dir."""

    dir: Path
    log: Path
    """A copy of sample case1_trial1 with its golden file written by `check --update-golden`."""
    log2: Path
    moved: Path
    """A copy whose golden file was edited: `check` must find it moved."""
    garbage: Path
    truncated: Path
    bad_scenario: Path
    boards: tuple[Path, ...]
    floor_points: Path

    def out(self, name: str) -> str:
        return str(self.dir / "out" / name)


@dataclass(frozen=True)
class Case:
    argv: Callable[[Files], list[str]]
    exit_code: int
    schema: str | None = None
    """Schema the --json output must match (None: the command prints no JSON)."""
    slow: bool = False


def _boards(dir: Path) -> tuple[tuple[Path, ...], Path]:
    from sanav_replay.sim.camera import OverheadCamera
    from sanav_replay.world import load_scenario

    camera = OverheadCamera(load_scenario("case1"), seed=2)
    paths = []
    for i in range(4):
        paths.append(dir / f"board{i}.png")
        cv2.imwrite(str(paths[-1]), camera.render_checkerboard((9, 6), 0.025, i))
    marks = np.array([[0.1, 0.1], [3.5, 0.1], [3.5, 2.3], [0.1, 2.3], [1.8, 1.2]])
    points = dir / "floor.json"
    points.write_text(json.dumps({"points": [{"pixel": p.tolist(), "floor_m": f.tolist()}
                                             for p, f in zip(camera.project(marks), marks, strict=True)]}))
    return tuple(paths), points


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Files:
    d = tmp_path_factory.mktemp("cli")
    (d / "out").mkdir()
    log, log2, moved = (shutil.copy(SAMPLE / src, d / dst) for src, dst in
                        (("case1_trial1.mcap", "a.mcap"), ("case1_trial2.mcap", "b.mcap"),
                         ("case1_trial3.mcap", "moved.mcap")))
    for p in (log, moved):
        assert main(["check", str(p), "--update-golden"]) == 0
    golden = Path(moved).with_name("moved.golden.json")
    data = json.loads(golden.read_text())
    data["frames"] += 1
    golden.write_text(json.dumps(data))
    garbage = d / "garbage.mcap"
    garbage.write_text("not a log\n")
    raw = (SAMPLE / "case1_trial2.mcap").read_bytes()
    truncated = d / "killed.mcap"
    truncated.write_bytes(raw[: len(raw) * 2 // 3])
    bad_scenario = d / "bad.json"
    bad_scenario.write_text("{not json")
    (d / "junk").mkdir()
    shutil.copy(garbage, d / "junk" / "x.mcap")
    boards, floor_points = _boards(d)
    return Files(d, Path(log), Path(log2), Path(moved), garbage, truncated, bad_scenario, boards, floor_points)


CASES: dict[str, dict[str, Case]] = {
    "info": {
        "good": Case(lambda f: ["info", str(f.log), "--json"], 0, "info"),
        "usage": Case(lambda f: ["info", str(f.log), "--bogus", "--json"], 2, "error"),
        "bad": Case(lambda f: ["info", str(f.garbage), "--json"], 3, "error"),
        "truncated": Case(lambda f: ["info", str(f.truncated), "--json"], 3, "info"),
    },
    "plan": {
        "good": Case(lambda f: ["plan", "--scenario", "case1", "--set", "planner.margin_m=0.06", "--json"], 0, "plan"),
        "usage": Case(lambda f: ["plan", "--scenario", "case1", "--cell", "0", "--json"], 2, "error"),
        "usage-range": Case(lambda f: ["plan", "--scenario", "case1", "--set", "planner.margin_m=-1", "--json"],
                            2, "error"),
        "usage-scenario": Case(lambda f: ["plan", "--scenario", "case9", "--json"], 2, "error"),
        "bad": Case(lambda f: ["plan", "--scenario", str(f.bad_scenario), "--json"], 3, "error"),
        "no-path": Case(lambda f: ["plan", "--scenario", "nopath", "--json"], 1, "plan"),
    },
    "recover": {
        "good": Case(lambda f: ["recover", str(f.truncated), f.out("fixed.mcap"), "--json"], 0, "recover"),
        "usage": Case(lambda f: ["recover", str(f.truncated), "--json"], 2, "error"),
        "bad": Case(lambda f: ["recover", str(f.garbage), f.out("fixed2.mcap"), "--json"], 3, "error"),
    },
    "calibrate": {
        "good": Case(lambda f: [*map(str, f.boards), "--out", f.out("calib.json"),
                                "--floor-points", str(f.floor_points)], 0),
        "usage": Case(lambda f: [str(f.boards[0]), "--out", f.out("c.json"), "--square", "-1"], 2),
        "bad": Case(lambda f: [str(f.garbage), "--out", f.out("c.json"), "--floor-points", str(f.floor_points)], 3),
    },
    "train-detector": {
        "good": Case(lambda f: ["--out", f.out("cascade.xml"), "--no-progress"], 0, slow=True),
        "usage": Case(lambda f: ["--out", f.out("cascade.txt")], 2),
        "bad": Case(lambda f: ["--out", f.out("cascade.xml"), "--recipe", str(f.dir / "missing.json")], 3),
    },
    "simulate": {
        "good": Case(lambda f: ["--scenario", "case1", "--trials", "1", "--duration", "1", "--out", f.out("sim"),
                                "--quiet"], 0),
        "usage": Case(lambda f: ["--scenario", "case1", "--trials", "0", "--out", f.out("sim")], 2),
        "bad": Case(lambda f: ["--scenario", str(f.bad_scenario), "--out", f.out("sim")], 3),
    },
    "record": {
        "good": Case(lambda f: ["--source", "sim:case1", "--duration", "0.3", "--out", f.out("rec.mcap"), "--quiet"], 0),
        "usage": Case(lambda f: ["--source", "sim:case1", "--out", f.out("rec2.mcap"),
                                 "--set", "detection.treshold=10"], 2),
        "bad": Case(lambda f: ["--source", f"video:{f.dir / 'missing.mp4'}", "--scenario", "case1",
                               "--out", f.out("rec3.mcap")], 3),
    },
    "replay": {
        "good": Case(lambda f: ["replay", str(f.log), "--to", "3", "--set", "detection.threshold=190", "--json"],
                     0, "replay"),
        "usage": Case(lambda f: ["replay", str(f.log), "--from", "12", "--to", "5", "--json"], 2, "error"),
        "bad": Case(lambda f: ["replay", str(f.garbage), "--json"], 3, "replay"),
    },
    "check": {
        "good": Case(lambda f: ["check", str(f.log), "--json"], 0, "check"),
        "usage": Case(lambda f: ["check", str(f.log), "--jobs", "0", "--json"], 2, "error"),
        "bad": Case(lambda f: ["check", str(f.garbage), "--json"], 3, "error"),
        "moved": Case(lambda f: ["check", str(f.moved), "--json"], 1, "check"),
        "update": Case(lambda f: ["check", str(f.log2), "--update-golden", "--json"], 0, "check"),
    },
    "stats": {
        "good": Case(lambda f: ["stats", str(f.log), str(f.log2), "--out", f.out("report"), "--json"], 0, "stats"),
        "usage": Case(lambda f: ["stats", str(f.log), "--json"], 2, "error"),
        "bad": Case(lambda f: ["stats", str(f.garbage), "--out", f.out("report2"), "--json"], 3, "error"),
    },
    "demo": {
        "good": Case(lambda f: ["--out", f.out("demo")], 0, slow=True),
        "usage": Case(lambda f: ["--jobs", "0"], 2),
        "bad": Case(lambda f: ["--logs", str(f.dir / "junk"), "--out", f.out("demo2")], 3),
    },
    "wheels": {  # the good run needs the servo-bus emulator: tests/test_wheels_command.py
        "usage": Case(lambda f: ["wheels", "spin", "--wheels", "x"], 2),
        "bad": Case(lambda f: ["wheels", "check", "--wheels", f"dynamixel:{f.dir / 'no_such_tty'}?ids=1,2"], 3),
    },
    "params": {
        "good": Case(lambda f: ["params", "planner", "--json"], 0, "params"),
        "usage": Case(lambda f: ["params", "plannr", "--json"], 2, "error"),
        "usage-flag": Case(lambda f: ["params", "--jsn"], 2),
    },
}


GOOD_RUN_ELSEWHERE = {"wheels": "tests/test_wheels_command.py (against the servo-bus emulator)"}


def _argv(command: str, case: Case, files: Files) -> list[str]:
    argv = case.argv(files)
    return argv if argv and argv[0] == command else [command, *argv]


PARAMS = [pytest.param(cmd, kind, marks=[pytest.mark.slow] if case.slow else [], id=f"{cmd}-{kind}")
          for cmd, kinds in CASES.items() for kind, case in kinds.items()]


@pytest.mark.parametrize(("command", "kind"), PARAMS)
def test_exit_code_and_json_schema(command: str, kind: str, files: Files, capsys: pytest.CaptureFixture[str]) -> None:
    case = CASES[command][kind]
    code = main(_argv(command, case, files))
    out, err = capsys.readouterr()
    assert code == case.exit_code, f"{command} {kind}: exit {code}\nstdout: {out[-2000:]}\nstderr: {err[-2000:]}"
    assert "Traceback" not in out + err
    if code != 0 and case.schema != command:
        error_lines = [line for line in err.splitlines() if line.startswith(f"sanav {command}: error: ")]
        assert len(error_lines) == 1, err
    if case.schema is None:
        return
    data = json.loads(out)  # exactly one JSON document on stdout
    jsonschema.validate(data, schema(case.schema))
    if case.schema == "error" or (isinstance(data, dict) and "exit_code" in data):
        assert data["exit_code"] == code


def test_every_command_has_cases_and_every_json_command_a_schema() -> None:
    assert set(CASES) == set(COMMANDS), "add the new command's good/usage/bad cases to CASES"
    for command, kinds in CASES.items():
        assert {"good", "usage"} <= set(kinds) or command in GOOD_RUN_ELSEWHERE, command
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    with_json = {name for name, p in sub.choices.items()  # type: ignore[union-attr]
                 if any("--json" in a.option_strings for a in p._actions)}
    assert {"info", "plan", "recover", "replay", "check", "stats", "params"} <= with_json
    assert with_json <= set(schema_names())
    for name in schema_names():
        jsonschema.Draft202012Validator.check_schema(schema(name))
    for command in with_json:
        assert CASES[command]["good"].schema == command, f"{command}'s good case should check its --json schema"


def test_json_numbers_are_numbers(files: Files, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(files.log), "--to", "2", "--json"]) == 0
    log = json.loads(capsys.readouterr().out)["logs"][0]
    assert log["trial"] == 1 and isinstance(log["frames"], int)
    assert main(["check", str(files.moved), "--json"]) == 1
    frames = next(i for i in json.loads(capsys.readouterr().out)["items"] if i["quantity"] == "frames")
    assert frames["golden"] == frames["now"] + 1 and not frames["ok"]


def _help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main([*argv, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


def test_top_level_help_describes_the_tool(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help([], capsys)
    assert "thin parser" not in text and "replay them" in text
    assert "examples:" in text and "register-python-argcomplete sanav" in text and "exit codes:" in text


@pytest.mark.parametrize("command", list(COMMANDS))
def test_subcommand_help_has_examples_and_defaults(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    text = _help([command], capsys)
    examples = text.split("examples:\n", 1)[1].splitlines()
    assert examples and all(line.startswith(f"  sanav {command}") for line in examples if line.strip())
    flat = " ".join(text.split())
    parser = next(a for a in build_parser()._actions if a.dest == "command").choices[command]  # type: ignore[index]
    for action in parser._actions:
        if action.option_strings and action.default not in (None, False, [], "==SUPPRESS=="):
            assert f"(default: {action.default})" in flat or "default" in (action.help or ""), action.dest
    if any("--set" in a.option_strings for a in parser._actions):
        assert "`sanav params` lists the names" in flat


def _run(argv: list[str]) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("OPENCV_LOG_LEVEL", None)
    env.pop("COLUMNS", None)
    return subprocess.run([sys.executable, "-m", "sanav_replay.cli", *argv], env=env, capture_output=True,
                          text=True, timeout=300, check=False)


def test_a_missing_camera_is_one_line_without_opencv_warnings(tmp_path: Path) -> None:
    proc = _run(["record", "--source", "camera:97", "--calib", str(tmp_path / "c.json"), "--scenario", "case1",
                 "--out", str(tmp_path / "run.mcap")])
    assert proc.returncode == 3
    assert proc.stderr.splitlines() == [proc.stderr.strip()] and proc.stderr.startswith("sanav record: error: ")


def test_normal_use_prints_no_third_party_warnings(files: Files) -> None:
    proc = _run(["replay", str(files.log), "--to", "1"])
    assert proc.returncode == 0 and proc.stderr == ""
    assert proc.stdout.splitlines()[0].startswith("log") and files.log.name in proc.stdout

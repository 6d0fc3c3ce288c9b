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
from collections.abc import Callable, Iterator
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
    bag: Path
    """A rosbag2 MCAP (rosbags' writer) of ``log``'s first frames as CompressedImage + Twist."""
    calib: Path
    """``log``'s calibration as a file (for import)."""
    robot_box: str
    """X,Y,W,H around the robot's marker on frame 0 of ``log`` (from its ground-truth pose)."""
    wheels: str
    """--wheels spec of the servo-bus emulator (protocol 1, ids 1 and 2) running for the module."""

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


BAG_FRAMES = 12


def _bag_and_box(log: Path, dir: Path) -> tuple[Path, Path, str]:
    """A rosbag2 MCAP of the first BAG_FRAMES frames and commands of ``log`` written with rosbags'
    own writer, ``log``'s calibration as a file, and the robot's marker box on frame 0."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from sanav_replay.calibration import Calibration
    from sanav_replay.log import topics as t
    from sanav_replay.log.reader import LogReader
    from sanav_replay.sim.camera import MARKER_DISC_RADIUS_M

    ts = get_typestore(Stores.ROS2_HUMBLE)
    image_t, twist_t = "sensor_msgs/msg/CompressedImage", "geometry_msgs/msg/Twist"
    Time, Header, Vector3 = (ts.types[n] for n in ("builtin_interfaces/msg/Time", "std_msgs/msg/Header",
                                                   "geometry_msgs/msg/Vector3"))
    bag, calib = dir / "bag", dir / "calib.json"
    with LogReader(log) as reader:
        data = reader.calibration_bytes()
        assert data is not None
        calib.write_bytes(data)
        pose = next(item.msg for item in reader.messages(topics=[t.GROUND_TRUTH_POSE]))
        writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        images = writer.add_connection("/camera/image_raw/compressed", image_t, typestore=ts)
        cmds = writer.add_connection("/cmd_vel", twist_t, typestore=ts)
        frames = 0
        for item in reader.messages(topics=[t.CAMERA_IMAGE, t.CMD_VEL]):
            stamp = item.msg.stamp_ns
            if item.topic == t.CAMERA_IMAGE:
                if frames == BAG_FRAMES:
                    break
                frames += 1
                header = Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="camera")
                msg = ts.types[image_t](header=header, format="jpeg", data=np.frombuffer(item.msg.data, np.uint8))
                writer.write(images, stamp, ts.serialize_cdr(msg, image_t))
            else:
                twist = ts.types[twist_t](linear=Vector3(x=item.msg.v_m_s, y=0.0, z=0.0),
                                          angular=Vector3(x=0.0, y=0.0, z=item.msg.omega_rad_s))
                writer.write(cmds, stamp + 1_000_000, ts.serialize_cdr(twist, twist_t))
        writer.close()
    a = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
    ring = np.column_stack([pose.x_m + MARKER_DISC_RADIUS_M * np.cos(a), pose.y_m + MARKER_DISC_RADIUS_M * np.sin(a)])
    px = Calibration.from_json(data.decode()).pixel_from_floor(ring)
    (x0, y0), (x1, y1) = np.floor(px.min(axis=0)).astype(int), np.ceil(px.max(axis=0)).astype(int)
    return bag, calib, f"{x0},{y0},{x1 - x0},{y1 - y0}"


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Files]:
    from recorder.dynamixel_emulator import EmulatorProcess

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
    bag, calib, box = _bag_and_box(Path(log), d)
    with EmulatorProcess(1) as bus:
        yield Files(d, Path(log), Path(log2), Path(moved), garbage, truncated, bad_scenario, boards, floor_points,
                    bag, calib, box, f"dynamixel:{bus.port}?ids=1,2&protocol=1")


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
                                "--floor-points", str(f.floor_points), "--json"], 0, "calibrate"),
        "usage": Case(lambda f: [str(f.boards[0]), "--out", f.out("c.json"), "--square", "-1", "--json"], 2, "error"),
        "usage-contradiction": Case(lambda f: [str(f.boards[0]), "--out", f.out("c.json"), "--floor-points",
                                               str(f.floor_points), "--floor-origin", "0,0"], 2),
        "bad": Case(lambda f: [str(f.garbage), "--out", f.out("c.json"), "--floor-points", str(f.floor_points),
                               "--json"], 3, "error"),
    },
    "train-detector": {
        "good": Case(lambda f: ["--out", f.out("cascade.xml"), "--no-progress"], 0, slow=True),
        "usage": Case(lambda f: ["--out", f.out("cascade.txt")], 2),
        "bad": Case(lambda f: ["--out", f.out("cascade.xml"), "--recipe", str(f.dir / "missing.json")], 3),
    },
    "simulate": {
        "good": Case(lambda f: ["--scenario", "case1", "--trials", "1", "--duration", "1", "--out", f.out("sim"),
                                "--quiet", "--json"], 0, "simulate"),
        "no-path": Case(lambda f: ["--scenario", "nopath", "--trials", "1", "--duration", "1.5",
                                   "--out", f.out("sim_nopath"), "--quiet", "--json"], 1, "simulate"),
        "bad-cascade": Case(lambda f: ["--scenario", "case1", "--out", f.out("sim_bad"),
                                       "--set", f"tracker.cascade={f.garbage}"], 3),
        "usage": Case(lambda f: ["--scenario", "case1", "--trials", "0", "--out", f.out("sim")], 2),
        "bad": Case(lambda f: ["--scenario", str(f.bad_scenario), "--out", f.out("sim")], 3),
    },
    "record": {
        "good": Case(lambda f: ["--source", "sim:case1", "--duration", "0.3", "--out", f.out("rec.mcap"), "--quiet",
                                "--json"], 0, "record"),
        "bad-cascade": Case(lambda f: ["--source", "sim:case1", "--out", f.out("rec4.mcap"),
                                       "--set", f"tracker.cascade={f.garbage}"], 3),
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
    "wheels": {  # against the servo-bus emulator (jog: tests/test_wheels_command.py)
        "good": Case(lambda f: ["wheels", "check", "--wheels", f.wheels, "--json"], 0, "wheels_check"),
        "usage": Case(lambda f: ["wheels", "spin", "--wheels", "x", "--json"], 2, "error"),
        "bad": Case(lambda f: ["wheels", "check", "--wheels", f"dynamixel:{f.dir / 'no_such_tty'}?ids=1,2",
                               "--json"], 3, "error"),
        "bad-id": Case(lambda f: ["wheels", "check", "--wheels", f"{f.wheels.split('?')[0]}?ids=1,7", "--json"],
                       3, "error"),
    },
    "import": {
        "good": Case(lambda f: ["import", str(f.bag), "--calib", str(f.calib), "--scenario", "case1",
                                "--out", f.out("imported.mcap"), "--json"], 0, "import"),
        "usage": Case(lambda f: ["import", str(f.bag), "--scenario", "case1", "--out", f.out("imp2.mcap"),
                                 "--json"], 2, "error"),
        "usage-quality": Case(lambda f: ["import", str(f.bag), "--calib", str(f.calib), "--scenario", "case1",
                                         "--quality", "0", "--out", f.out("imp3.mcap"), "--json"], 2, "error"),
        "bad": Case(lambda f: ["import", str(f.bag), "--calib", str(f.bad_scenario), "--scenario", "case1",
                               "--out", f.out("imp4.mcap"), "--json"], 3, "error"),
        "bad-bag": Case(lambda f: ["import", str(f.garbage), "--calib", str(f.calib), "--scenario", "case1",
                                   "--out", f.out("imp5.mcap"), "--json"], 3, "error"),
    },
    "label": {
        "good": Case(lambda f: ["label", str(f.log), "--box", f.robot_box, "--max-frames", "4", "--augment", "1",
                                "--out", f.out("label")], 0),
        "usage": Case(lambda f: ["label", str(f.log), "--box", "10,10,40", "--out", f.out("label2")], 2),
        "usage-box": Case(lambda f: ["label", str(f.log), "--box", "630,10,40,40", "--out", f.out("label3")], 2),
        "bad": Case(lambda f: ["label", str(f.garbage), "--box", f.robot_box, "--out", f.out("label4")], 3),
    },
    "params": {
        "good": Case(lambda f: ["params", "planner", "--json"], 0, "params"),
        "usage": Case(lambda f: ["params", "plannr", "--json"], 2, "error"),
        "usage-flag": Case(lambda f: ["params", "--jsn"], 2),
    },
}


GOOD_RUN_ELSEWHERE: dict[str, str] = {}
"""Commands whose good run is tested in another file (command: where)."""

JSON_SCHEMA_OF = {"wheels": "wheels_check"}
"""Subcommands whose --json belongs to one action (schema file of the action)."""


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
    assert {"info", "plan", "recover", "replay", "check", "stats", "params", "import", "wheels"} <= with_json
    assert {JSON_SCHEMA_OF.get(c, c) for c in with_json} <= set(schema_names())
    for name in schema_names():
        jsonschema.Draft202012Validator.check_schema(schema(name))
    for command in with_json:
        assert CASES[command]["good"].schema == JSON_SCHEMA_OF.get(command, command), \
            f"{command}'s good case should check its --json schema"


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


def test_version_says_how_the_planner_kernels_run(capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SANAV_KERNELS", "jit")
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("sanav-replay ") and lines[1] == "planner kernels: numba JIT (SANAV_KERNELS=jit)"
    assert lines[2].startswith("JPEG frames: by rectangle with libjpeg") or lines[2].startswith(
        "JPEG frames: whole frames with OpenCV (")
    monkeypatch.setenv("SANAV_KERNELS", "bogus")
    assert main(["--version"]) == 2
    assert "SANAV_KERNELS='bogus' is not a kernel mode" in capsys.readouterr().err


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


def test_import_json_says_what_was_imported(files: Files, capsys: pytest.CaptureFixture[str]) -> None:
    out = files.out("imported_values.mcap")
    assert main(["import", str(files.bag), "--calib", str(files.calib), "--scenario", "case1", "--out", out,
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["path"] == out and data["size_bytes"] == Path(out).stat().st_size > 0
    assert (data["source_kind"], data["source_format"], data["frame_storage"]) == ("bag", "rosbag2", "jpeg")
    assert (data["image_topic"], data["cmd_topic"]) == ("/camera/image_raw/compressed", "/cmd_vel")
    assert data["frames"] == BAG_FRAMES and data["commands"] == BAG_FRAMES and not data["interrupted"]
    assert data["duration_s"] == pytest.approx((data["last_stamp_ns"] - data["first_stamp_ns"]) / 1e9)
    assert 1.0 < data["duration_s"] < 1.5  # 12 frames at the sample logs' ~10 fps
    assert main(["info", out, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"][0]["frames"] == BAG_FRAMES


def test_label_follows_the_robot_from_its_box(files: Files, capsys: pytest.CaptureFixture[str]) -> None:
    out = Path(files.out("label_values"))
    assert main(["label", str(files.log), "--box", files.robot_box, "--max-frames", "6", "--augment", "1",
                 "--out", str(out)]) == 0
    assert "labelled frames 0..5 (6)" in capsys.readouterr().out
    assert len(list((out / "positives").iterdir())) >= 6 and (out / "preview.png").exists()

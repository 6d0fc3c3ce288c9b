"""Bags written by rosbags' own writers from a native simulated run, and replay helpers."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from sanav_replay.config import PipelineConfig
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.pipeline import Pipeline
from sanav_replay.replay import load_log
from sanav_replay.vision.jpeg import gray_from_jpeg

CMD_DELAY_NS = 1_000_000
"""A command is published 1 ms after the frame it was computed from."""


@dataclass(frozen=True)
class NativeRun:
    log: Path
    calib: Path
    scenario: str
    stamps_ns: list[int]
    gray: list[np.ndarray]
    """What the native pipeline saw (its JPEG frames decoded to gray)."""
    jpeg: list[bytes]
    twists: list[tuple[float, float]]
    """(v m/s, omega rad/s) the native pipeline commanded after each frame."""


@pytest.fixture(scope="session")
def native_run(tmp_path_factory: pytest.TempPathFactory) -> NativeRun:
    from recorder.runs import simulate_trial
    from sanav_replay.world import load_scenario

    d = tmp_path_factory.mktemp("native")
    log = d / "native.mcap"
    simulate_trial(load_scenario("case1"), log, trial=1, seed=11, config=PipelineConfig(), fps=10.0, duration_s=4.0)
    stamps, gray, jpeg, twists = [], [], [], {}
    with LogReader(log) as reader:
        calib = d / "calib.json"
        data = reader.calibration_bytes()
        assert data is not None
        calib.write_bytes(data)
        for item in reader.messages(topics=[t.CAMERA_IMAGE, t.CMD_VEL]):
            if item.topic == t.CAMERA_IMAGE:
                stamps.append(item.msg.stamp_ns)
                jpeg.append(item.msg.data)
                gray.append(gray_from_jpeg(item.msg.data))
            else:
                twists[item.msg.stamp_ns] = (item.msg.v_m_s, item.msg.omega_rad_s)
    return NativeRun(log, calib, "case1", stamps, gray, jpeg, [twists[s] for s in stamps])


# --- images in ROS encodings --------------------------------------------------------------
def _bayer_rggb(bgr: np.ndarray) -> np.ndarray:
    h, w = bgr.shape[:2]
    out = np.empty((h, w), np.uint8)
    out[0::2, 0::2] = bgr[0::2, 0::2, 2]  # R
    out[0::2, 1::2] = bgr[0::2, 1::2, 1]  # G
    out[1::2, 0::2] = bgr[1::2, 0::2, 1]  # G
    out[1::2, 1::2] = bgr[1::2, 1::2, 0]  # B
    return out


def _uyvy_from_gray(gray: np.ndarray) -> np.ndarray:
    """UYVY (BT.601 studio swing) of a gray image: U = V = 128, Y = 16 + 219 g / 255."""
    h, w = gray.shape
    out = np.full((h, w, 2), 128, np.uint8)
    out[..., 1] = np.round(16 + gray.astype(float) * 219 / 255).astype(np.uint8)
    return out


def image_fields(gray: np.ndarray, encoding: str) -> tuple[bytes | np.ndarray, int, str]:
    """(data, step, format-or-encoding) of a frame in ``encoding`` (or 'jpeg'/'png' compressed)."""
    bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    w = gray.shape[1]
    if encoding == "mono8":
        return gray.ravel(), w, encoding
    if encoding == "mono16":
        return (gray.astype("<u2") * 257).view(np.uint8).ravel(), 2 * w, encoding
    if encoding == "bgr8":
        return bgr.ravel(), 3 * w, encoding
    if encoding == "rgb8":
        return bgr[..., ::-1].copy().ravel(), 3 * w, encoding
    if encoding in ("rgba8", "bgra8"):
        img = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA if encoding == "rgba8" else cv2.COLOR_BGR2BGRA)
        return img.ravel(), 4 * w, encoding
    if encoding == "bayer_rggb8":
        return _bayer_rggb(bgr).ravel(), w, encoding
    if encoding == "yuv422":
        return _uyvy_from_gray(gray).ravel(), 2 * w, encoding
    if encoding == "png":
        ok, buf = cv2.imencode(".png", gray)
        assert ok
        return buf.ravel(), 0, "png"
    raise AssertionError(encoding)


# --- bags -----------------------------------------------------------------------------------
def write_bag(path: Path, storage: str, run: NativeRun, encoding: str, *, cmd_stamped: bool = False) -> Path:
    """A bag of the native run's frames (``encoding``; 'jpeg' = the native JPEG bytes as
    CompressedImage) and its commands as Twist, written with rosbags' own writer:
    ``storage`` is 'mcap' or 'sqlite3' (rosbag2 directory) or 'ros1' (a .bag file)."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types["builtin_interfaces/msg/Time"]
    header_cls = ts.types["std_msgs/msg/Header"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    Twist = ts.types["geometry_msgs/msg/Twist"]

    def header(stamp_ns: int) -> object:
        stamp = T(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        return header_cls(seq=0, stamp=stamp, frame_id="camera") if ros1 else header_cls(stamp=stamp, frame_id="camera")

    compressed = encoding in ("jpeg", "png")
    img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    cmd_type = "geometry_msgs/msg/TwistStamped" if cmd_stamped else "geometry_msgs/msg/Twist"
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr

    def messages() -> list[tuple[str, int, object]]:
        out: list[tuple[str, int, object]] = []
        for stamp, gray, jpeg, (v, w) in zip(run.stamps_ns, run.gray, run.jpeg, run.twists, strict=True):
            if encoding == "jpeg":
                img = ts.types[img_type](header=header(stamp), format="jpeg", data=np.frombuffer(jpeg, np.uint8))
            else:
                data, step, enc = image_fields(gray, encoding)
                data = np.frombuffer(bytes(data), np.uint8)
                if compressed:
                    img = ts.types[img_type](header=header(stamp), format=enc, data=data)
                else:
                    img = ts.types[img_type](header=header(stamp), height=gray.shape[0], width=gray.shape[1],
                                             encoding=enc, is_bigendian=0, step=step, data=data)
            out.append(("/camera/image_raw" + ("/compressed" if compressed else ""), stamp, img))
            twist = Twist(linear=Vector3(x=v, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=w))
            cmd = ts.types[cmd_type](header=header(stamp), twist=twist) if cmd_stamped else twist
            out.append(("/cmd_vel", stamp + CMD_DELAY_NS, cmd))
        return out

    types = {"/cmd_vel": cmd_type}
    types["/camera/image_raw" + ("/compressed" if compressed else "")] = img_type
    writer: Any
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        target = path.with_suffix(".bag")
        writer = Writer1(target)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        target = path
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    writer.open()
    conns = {name: writer.add_connection(name, typ, typestore=ts) for name, typ in types.items()}
    for topic, stamp, msg in messages():
        writer.write(conns[topic], stamp, ser(msg, types[topic]))
    writer.close()
    return target


@dataclass(frozen=True)
class Replayed:
    """What the pipeline computed over a log's frames."""

    obstacles: tuple
    plans: dict[str, np.ndarray]
    klt: np.ndarray
    kf: np.ndarray
    wheels: np.ndarray
    recorded_wheels: np.ndarray


def replay_frames(log: Path) -> Replayed:
    run = load_log(log)
    pipe = Pipeline(run.config, run.calibration, run.task)
    obstacles: tuple = ()
    plans: dict[str, np.ndarray] = {}
    klt, kf, wheels = [], [], []
    for frame in run.frames:
        step = pipe.step(gray_from_jpeg(frame.data), frame.stamp_ns)
        if step.obstacles is not None and not obstacles:
            obstacles = step.floor_obstacles
        if step.planning is not None and step.planning.plan is not None and not plans:
            plans = {"astar": np.asarray(step.planning.plan.astar_xy_m),
                     "shape_aware": np.asarray(step.planning.plan.shape_aware_xy_m),
                     "smoothed": np.asarray(step.planning.smoothed.xy_m)}
        klt.append(step.track.klt_xy_m if step.track.klt_xy_m is not None else (np.nan, np.nan))
        kf.append(step.track.kf_xy_m)
        cmd = step.command
        wheels.append((cmd.left_rad_s, cmd.right_rad_s) if cmd is not None else (0.0, 0.0))
    return Replayed(obstacles, plans, np.asarray(klt, float), np.asarray(kf, float), np.asarray(wheels),
                    run.wheels_rad_s)


@pytest.fixture(scope="session")
def bag_writer():  # type: ignore[no-untyped-def]
    """:func:`write_bag` (conftest modules are not importable under --import-mode=importlib)."""
    return write_bag


@pytest.fixture(scope="session")
def replayer():  # type: ignore[no-untyped-def]
    """:func:`replay_frames`."""
    return replay_frames


@pytest.fixture(scope="session")
def native_replay(native_run: NativeRun) -> Replayed:
    return replay_frames(native_run.log)


# --- small recordings of any kind, by the other tools' own writers --------------------------
T0_NS = 1_700_000_000_000_000_000
"""Receive time of a small recording's first message."""


@dataclass(frozen=True)
class SmallBag:
    """A small recording and what was written into it."""

    paths: list[Path]
    counts: dict[str, int]
    types: dict[str, str]
    times_ns: dict[str, list[int]]
    """Receive times per topic, in write order."""
    frame_stamps_ns: list[int]
    """The image topic's header stamps, in write order."""


def gray_frame(k: int, w: int = 32, h: int = 24) -> np.ndarray:
    """A small gray frame that differs per k (a bright square moving right)."""
    img = np.full((h, w), 40, np.uint8)
    x = (2 * k) % (w - 6)
    img[8:14, x:x + 6] = 220
    return img


def write_small_bag(path: Path, storage: str, *, frames: int = 20, fps: float = 10.0, camera_start_s: float = 0.0,
                    duration_s: float | None = None, cmd_hz: float = 20.0, encoding: str = "mono8",
                    compression: str = "", split: int = 1, stamps_ns: list[int] | None = None,
                    width: int = 32, height: int = 24) -> SmallBag:
    """A bag with an image topic (``frames`` at ``fps``, starting ``camera_start_s`` into the bag),
    ``/cmd_vel`` Twist at ``cmd_hz`` over ``duration_s`` and ``/chatter`` strings, written with
    rosbags' own writers: ``storage`` 'mcap' / 'sqlite3' (rosbag2 directory ``path``) or 'ros1'
    (``split`` .bag files). ``compression``: 'file' / 'message' (rosbag2 zstd), 'bz2' / 'lz4' (ROS 1).
    ``encoding``: an Image encoding, or 'jpeg' / 'png' for CompressedImage (format 'jpeg'/'png')."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    V3, Twist, String = (ts.types[n] for n in ("geometry_msgs/msg/Vector3", "geometry_msgs/msg/Twist", "std_msgs/msg/String"))
    compressed = encoding in ("jpeg", "png")
    img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    img_topic = "/camera/image_raw" + ("/compressed" if compressed else "")
    types = {img_topic: img_type, "/cmd_vel": "geometry_msgs/msg/Twist", "/chatter": "std_msgs/msg/String"}
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr

    def header(ns: int) -> Any:
        stamp = T(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return H(seq=0, stamp=stamp, frame_id="cam") if ros1 else H(stamp=stamp, frame_id="cam")

    period = int(round(1e9 / fps))
    span = duration_s if duration_s is not None else camera_start_s + frames / fps
    msgs: list[tuple[int, str, Any, int | None]] = []
    for k in range(frames):
        recv = T0_NS + int(camera_start_s * 1e9) + k * period + 2_000_000
        stamp = stamps_ns[k] if stamps_ns is not None else recv - 2_000_000
        gray = gray_frame(k, width, height)
        if compressed:
            data = cv2.imencode(".jpg" if encoding == "jpeg" else ".png", gray)[1].ravel()
            msg = ts.types[img_type](header=header(stamp), format=encoding, data=data)
        else:
            data_b, step, _ = image_fields(gray, encoding) if encoding in ("mono8", "bgr8", "rgb8", "mono16") \
                else (gray.ravel(), width, encoding)
            msg = ts.types[img_type](header=header(stamp), height=height, width=width, encoding=encoding,
                                     is_bigendian=0, step=step, data=np.frombuffer(bytes(data_b), np.uint8))
        msgs.append((recv, img_topic, msg, stamp))
    n_cmd = int(span * cmd_hz)
    for k in range(n_cmd):
        twist = Twist(linear=V3(x=0.01 * k, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.1))
        msgs.append((T0_NS + int(k * 1e9 / cmd_hz), "/cmd_vel", twist, None))
    for k in range(int(span) + 1):
        msgs.append((T0_NS + k * 1_000_000_000 + 500, "/chatter", String(data=f"hello {k}"), None))
    msgs.sort(key=lambda m: m[0])
    counts: dict[str, int] = {}
    times: dict[str, list[int]] = {}
    for recv, topic, _msg, _stamp in msgs:
        counts[topic] = counts.get(topic, 0) + 1
        times.setdefault(topic, []).append(recv)
    frame_stamps = [s for _r, tp, _m, s in msgs if tp == img_topic and s is not None]
    paths: list[Path] = []
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        parts = [msgs[i::split] for i in range(split)] if split > 1 else [msgs]
        for i, part in enumerate(parts):
            target = path.with_name(f"{path.name}_{i}.bag") if split > 1 else path.with_suffix(".bag")
            w1 = Writer1(target)
            if compression:
                w1.set_compression(Writer1.CompressionFormat[compression.upper()])
            w1.chunk_threshold = 4096  # several chunks even in a small bag (cut tests)
            w1.open()
            conns = {name: w1.add_connection(name, typ, typestore=ts) for name, typ in types.items()}
            for recv, topic, msg, _ in part:
                w1.write(conns[topic], recv, ser(msg, types[topic]))
            w1.close()
            paths.append(target)
    else:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        w2 = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
        if compression:
            w2.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
        w2.open()
        conns = {name: w2.add_connection(name, typ, typestore=ts) for name, typ in types.items()}
        for recv, topic, msg, _ in msgs:
            w2.write(conns[topic], recv, ser(msg, types[topic]))
        w2.close()
        paths.append(path)
    return SmallBag(paths, counts, types, times, frame_stamps)


@pytest.fixture(scope="session")
def small_bag():  # type: ignore[no-untyped-def]
    """:func:`write_small_bag`."""
    return write_small_bag


@pytest.fixture(scope="session")
def calib_320(native_run: NativeRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The native run's calibration for 320x240 frames (the small bags' size)."""
    import json

    calib = json.loads(Path(native_run.calib).read_text())
    calib["image_size_px"] = [320, 240]
    out = tmp_path_factory.mktemp("calib") / "calib320.json"
    out.write_text(json.dumps(calib))
    return out

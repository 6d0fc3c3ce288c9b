"""ROS 2 CDR encoding and decoding, and the mapping dataclass <-> ROS 2 message dict.

Two layers:

* :class:`CdrCodec` — a schema-driven CDR (XCDR1, little endian, encapsulation
  ``00 01 00 00``) encoder/decoder compiled from concatenated ``ros2msg`` text. Messages are
  plain dicts; primitive arrays are numpy arrays (``uint8[]``/``byte[]`` are ``bytes``).
  Alignment rule of CDR: a primitive of size s starts at an offset (counted after the
  4-byte encapsulation header) that is a multiple of s; strings and sequence lengths are
  uint32; strings carry a terminating NUL counted in their length.
* :func:`to_ros` / :func:`from_ros` — a message dataclass of
  :mod:`sanav_replay.log.messages` to and from the ROS 2 dict of its topic's type.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sanav_replay.errors import CorruptLogError, DecodeBudgetError, SchemaError
from sanav_replay.limits import limits, raise_hint
from sanav_replay.log import messages as m

# ---------------------------------------------------------------------------------------------
# CDR engine
# ---------------------------------------------------------------------------------------------

# name: (struct format, size, numpy dtype)
_PRIM: dict[str, tuple[str, int, str]] = {
    "bool": ("?", 1, "?"),
    "byte": ("B", 1, "u1"),
    "char": ("B", 1, "u1"),
    "int8": ("b", 1, "i1"),
    "uint8": ("B", 1, "u1"),
    "int16": ("h", 2, "<i2"),
    "uint16": ("H", 2, "<u2"),
    "int32": ("i", 4, "<i4"),
    "uint32": ("I", 4, "<u4"),
    "int64": ("q", 8, "<i8"),
    "uint64": ("Q", 8, "<u8"),
    "float32": ("f", 4, "<f4"),
    "float64": ("d", 8, "<f8"),
}
_STRINGS = ("string", "wstring")
_ALIASES = {"time": "builtin_interfaces/Time", "duration": "builtin_interfaces/Duration"}
_TIME_FIELDS = (("sec", "int32"), ("nanosec", "uint32"))
_FIELD_RE = re.compile(r"^([A-Za-z0-9_/]+)(<=\d+)?(\[(<=)?(\d*)\])?\s+([A-Za-z0-9_]+)\s*(=)?")
_U32 = struct.Struct("<I")
CDR_HEADER = b"\x00\x01\x00\x00"


@dataclass(frozen=True)
class _Field:
    name: str
    base: str
    """Primitive name, 'string', or a full 'pkg/Type' struct name."""
    array: int | None
    """None = scalar, -1 = sequence (unbounded or bounded), n >= 0 = fixed array of n."""


_TYPE_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z0-9_]+){0,2}$")


def parse_schema(msgtype: str, schema_text: str) -> dict[str, tuple[_Field, ...]]:
    """Parse concatenated ros2msg text into {'pkg/Type': fields} (constants skipped).

    Raises SchemaError (a ValueError) for a line or type name that does not parse, or a fixed
    array larger than :attr:`Limits.fixed_array`."""
    structs: dict[str, tuple[_Field, ...]] = {}
    if not _TYPE_NAME_RE.match(msgtype):
        raise SchemaError(f"schema name {msgtype[:80]!r} is not a ROS 2 type name",
                          hint="the log is damaged or was not written by a ROS 2 writer")
    name = _short(msgtype)
    max_fixed = limits().fixed_array
    block: list[str] = []

    def flush(current: str, lines: list[str]) -> None:
        pkg = current.split("/")[0]
        fields: list[_Field] = []
        for raw in lines:
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            match = _FIELD_RE.match(line)
            if not match:
                raise SchemaError(f"cannot parse line {raw[:80]!r} of {current}",
                                  hint="the log is damaged or its schema is not ros2msg")
            ftype, _, bracket, _, size, fname, const = match.groups()
            if const:
                continue
            base = _resolve(ftype, pkg)
            array = None if bracket is None else (int(size) if size and "<=" not in bracket else -1)
            if array is not None and array > max_fixed:
                raise SchemaError(f"{current}.{fname} is a fixed array of {array} elements, more than "
                                  f"{max_fixed}", hint=raise_hint("fixed_array"))
            fields.append(_Field(fname, base, array))
        structs.setdefault(current, tuple(fields))

    for line in schema_text.splitlines():
        if re.match(r"^={3,}\s*$", line):
            flush(name, block)
            block = []
            continue
        header = re.match(r"^MSG:\s+(\S+)\s*$", line)
        if header:
            if not _TYPE_NAME_RE.match(header.group(1)):
                raise SchemaError(f"schema of {msgtype} defines type {header.group(1)[:80]!r}, "
                                  "which is not a ROS 2 type name",
                                  hint="the log is damaged or was not written by a ROS 2 writer")
            name = _short(header.group(1))
            continue
        block.append(line)
    flush(name, block)
    for time_name in ("builtin_interfaces/Time", "builtin_interfaces/Duration"):
        structs.setdefault(time_name, tuple(_Field(n, t, None) for n, t in _TIME_FIELDS))
    return structs


def _short(name: str) -> str:
    """``pkg/msg/Type`` -> ``pkg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) > 1 else name


def _resolve(ftype: str, pkg: str) -> str:
    if ftype in _PRIM or ftype in _STRINGS:
        return ftype
    if ftype in _ALIASES:
        return _ALIASES[ftype]
    if "/" in ftype:
        return _short(ftype)
    if ftype == "Header":
        return "std_msgs/Header"
    return f"{pkg}/{ftype}"


_DECODERS: dict[tuple[str, str], dict[str, Callable[[memoryview, int, list[int]], tuple[Any, int]]]] = {}
"""Generated struct decoders by (message type, schema text): every reader of a log with the
same schemas shares them (generating one costs ~0.1 ms)."""


def check_schema(msgtype: str, structs: Mapping[str, tuple[_Field, ...]]) -> dict[str, int]:
    """Check parsed structs before anything decodes with them: every type used is defined, none
    reachable from the root contains itself (at any depth), nesting is at most
    :attr:`Limits.schema_depth` deep. Returns the static work of each reachable struct: the
    elements one decode of it visits outside its sequences (1 per struct, scalar, string and
    primitive array, ``n`` times an element of a fixed array of structs or strings), which the
    decode charges against its budget. Raises SchemaError."""
    root = _short(msgtype)
    max_depth = limits().schema_depth
    cost: dict[str, int] = {}
    path: list[str] = []

    def visit(name: str) -> int:
        if name in cost:
            return cost[name]
        if name in path:
            cycle = " -> ".join([*path[path.index(name):], name])
            raise SchemaError(f"schema of {msgtype}: type {name} contains itself ({cycle})",
                              hint="the log is damaged or hostile; a message cannot contain itself")
        if len(path) >= max_depth:
            raise SchemaError(f"schema of {msgtype} nests types more than {max_depth} deep "
                              f"({' -> '.join(path[:3])} -> ... -> {name})", hint=raise_hint("schema_depth"))
        if name not in structs:
            raise SchemaError(f"schema of {msgtype}: type {name} used by {path[-1] if path else 'it'} is not defined",
                              hint="the log is damaged or its schema is incomplete")
        path.append(name)
        total = 1
        for f in structs[name]:
            base = f.base
            if base in _PRIM or (base in _STRINGS and f.array in (None, -1)):
                total += 1  # a scalar, a string, a primitive array: one step
            elif base in _STRINGS:
                total += f.array or 0
            elif f.array == -1:
                visit(base)  # checked here; its items are charged when the sequence is read
                total += 1
            else:
                sub = visit(base)
                total += sub if f.array is None else f.array * sub
        path.pop()
        cost[name] = total
        return total

    visit(root)
    return cost


class CdrCodec:
    """Encode/decode one ROS 2 type from its concatenated ros2msg schema text.

    The schema is checked when the codec is made (:func:`check_schema`); every decode has a
    work budget of ``Limits.decode_work_per_byte`` elements per payload byte plus
    ``Limits.decode_work_base``, so no payload makes a decode loop longer than its size allows
    (a fixed array of empty structs, a sequence of zero-size elements)."""

    def __init__(self, msgtype: str, schema_text: str) -> None:
        self.msgtype = msgtype
        self._structs = parse_schema(msgtype, schema_text)
        self._root = _short(msgtype)
        self._cost = check_schema(msgtype, self._structs)
        lim = limits()
        self._work_per_byte, self._work_base = lim.decode_work_per_byte, lim.decode_work_base
        self._decoders = _DECODERS.setdefault((msgtype, schema_text), {})
        for fields in self._structs.values():
            for f in fields:
                if f.base not in _PRIM and f.base not in _STRINGS and f.base not in self._structs:
                    raise SchemaError(f"{msgtype}: type {f.base} used by {f.name} is not defined",
                                      hint="the log is damaged or its schema is incomplete")

    # --- encoding -----------------------------------------------------------------------------
    def encode(self, value: Mapping[str, Any]) -> bytes:
        return b"".join(self.encode_parts(value))

    def encode_parts(self, value: Mapping[str, Any]) -> list[bytes]:
        """The encoding as a list of byte strings; large ``uint8[]`` payloads are not copied."""
        out = _Out()
        self._enc_struct(out, self._root, value)
        return out.finish()

    def _enc_struct(self, out: _Out, name: str, value: Any) -> None:
        fields = self._structs[name]
        buf = out.buf
        if not fields:  # ROS 2 adds `uint8 structure_needs_at_least_one_member`
            buf.append(0)
            return
        get = value.get if isinstance(value, Mapping) else (lambda k, d=None: getattr(value, k, d))
        for f in fields:
            buf = out.buf
            v = get(f.name, None)
            base = f.base
            if f.array is None:
                if base in _PRIM:
                    fmt, size, _ = _PRIM[base]
                    out.align(size)
                    buf += struct.pack("<" + fmt, v if v is not None else 0)
                elif base in _STRINGS:
                    out.string(v or "")
                else:
                    self._enc_struct(out, base, v if v is not None else {})
                continue
            items: Any = () if v is None else v
            n = len(items)
            if f.array >= 0:
                if n != f.array:
                    raise ValueError(f"{name}.{f.name} needs exactly {f.array} elements, got {n}")
            else:
                out.align(4)
                buf += _U32.pack(n)
            if base in _PRIM:
                _, size, dtype = _PRIM[base]
                if n:
                    out.align(size)
                    if isinstance(items, bytes) and size == 1:
                        out.blob(items)
                    elif isinstance(items, bytearray | memoryview) and size == 1:
                        buf += items
                    else:
                        buf += np.asarray(items).astype(dtype, copy=False).tobytes()
            elif base in _STRINGS:
                for s in items:
                    out.string(s)
            else:
                for item in items:
                    self._enc_struct(out, base, item)

    def layout(self, names: Iterable[str]) -> dict[str, tuple[_Field, ...] | None]:
        """The parsed fields of the named structs (None for a struct the schema lacks); the root
        struct is the short name of :attr:`msgtype` (``pkg/Type``)."""
        return {name: self._structs.get(name) for name in names}

    # --- decoding -----------------------------------------------------------------------------
    def decode(self, data: bytes | memoryview) -> dict[str, Any]:
        mv = memoryview(data)
        if len(mv) < 4 or mv[1] != 1:
            raise ValueError("not little-endian CDR (encapsulation header is not 00 01)")
        budget = self._work_per_byte * len(mv) + self._work_base
        work = [budget - self._cost[self._root]]
        if work[0] < 0:
            raise self._over_budget(len(mv))
        try:
            value, _ = self._decoder(self._root)(mv, 4, work)
        except _OverBudget:
            raise self._over_budget(len(mv)) from None
        except (struct.error, ValueError, IndexError, UnicodeDecodeError) as err:
            raise ValueError(f"{self.msgtype}: payload does not match the schema ({err})") from None
        return value  # type: ignore[no-any-return]

    def _over_budget(self, size: int) -> DecodeBudgetError:
        budget = self._work_per_byte * size + self._work_base
        return DecodeBudgetError(
            f"a {self.msgtype} message of {size} bytes would take more than {budget} decode steps "
            f"(its schema makes {self._cost[self._root]} per message before any sequence)",
            hint=raise_hint("decode_work_per_byte"))

    def _decoder(self, name: str) -> Callable[[memoryview, int, list[int]], tuple[Any, int]]:
        """The decoder of struct ``name``: ``(mv, pos, work) -> (dict, pos after it)``, generated
        once; ``work`` is ``[steps left]`` of the message's budget, charged by sequences.

        Python source is written for the struct's fields (as rosbags and genpy do) and compiled:
        a run of scalar primitives whose sizes do not grow needs no padding after its first
        field, so the run is one ``struct.unpack_from``; nested structs call their own decoder.
        The result, and the checks that raise ``ValueError``, are those of a field-by-field
        reading of the CDR rules (tests/log/test_cdr_decoder.py holds that reading and compares)."""
        fn = self._decoders.get(name)
        if fn is not None:
            return fn
        env: dict[str, Any] = {"_U32": _U32, "_dec_string": _dec_string, "np": np, "_OverBudget": _OverBudget}
        body: list[str] = []
        fields = self._structs[name]
        if not fields:  # ROS 2's `uint8 structure_needs_at_least_one_member`
            body.append("return {}, pos + 1")
        else:
            body.append("out = {}")
        i = 0
        while i < len(fields):
            f = fields[i]
            key, base = repr(f.name), f.base
            if f.array is None and base in _PRIM:
                run = [f]
                while (i + len(run) < len(fields) and fields[i + len(run)].array is None
                       and fields[i + len(run)].base in _PRIM
                       and _PRIM[fields[i + len(run)].base][1] <= _PRIM[run[-1].base][1]):
                    run.append(fields[i + len(run)])
                packer = struct.Struct("<" + "".join(_PRIM[g.base][0] for g in run))
                env[f"_s{i}"] = packer
                if _PRIM[base][1] > 1:
                    body.append(f"pos += -(pos - 4) % {_PRIM[base][1]}")
                targets = ", ".join(f"out[{g.name!r}]" for g in run)
                body.append(f"{targets}{',' if len(run) == 1 else ''} = _s{i}.unpack_from(mv, pos)")
                body.append(f"pos += {packer.size}")
                i += len(run)
                continue
            i += 1
            if f.array is None:
                if base in _STRINGS:
                    body.append(f"out[{key}], pos = _dec_string(mv, pos)")
                else:
                    env[f"_d{i}"] = self._decoder(base)
                    body.append(f"out[{key}], pos = _d{i}(mv, pos, work)")
                continue
            if f.array >= 0:
                body.append(f"n = {f.array}")
            else:
                body += ["pos += -(pos - 4) % 4", "n = _U32.unpack_from(mv, pos)[0]", "pos += 4"]
            if base in _PRIM:
                _, size, dtype = _PRIM[base]
                if size > 1:
                    body.append(f"if n: pos += -(pos - 4) % {size}")
                body.append(f"if pos + n * {size} > len(mv): "
                            f"raise ValueError(f\"array {f.name} of {{n}} runs past the end\")")
                if base in ("uint8", "byte"):
                    body.append(f"out[{key}] = bytes(mv[pos : pos + n])")
                else:
                    body.append(f"out[{key}] = np.frombuffer(mv, dtype={dtype!r}, count=n, offset=pos).copy()")
                body.append(f"pos += n * {size}")
                continue
            what = "string array" if base in _STRINGS else "sequence"
            body.append(f"if n > len(mv): raise ValueError(f\"{what} {f.name} of {{n}} runs past the end\")")
            if f.array < 0:  # a sequence: its items are charged here (fixed arrays: statically)
                body += [f"work[0] -= n * {1 if base in _STRINGS else self._cost[base]}",
                         "if work[0] < 0: raise _OverBudget"]
            if base in _STRINGS:
                body += ["items = []", "for _ in range(n):", "    v, pos = _dec_string(mv, pos)", "    items.append(v)"]
            else:
                env[f"_d{i}"] = self._decoder(base)
                body += ["items = []", "for _ in range(n):", f"    v, pos = _d{i}(mv, pos, work)", "    items.append(v)"]
            body.append(f"out[{key}] = items")
        if fields:
            body.append("return out, pos")
        source = "def decode(mv, pos, work):\n" + "".join(f"    {line}\n" for line in body)
        exec(compile(source, f"<cdr decoder of {name}>", "exec"), env)  # noqa: S102 - generated from the parsed schema
        fn = env["decode"]
        self._decoders[name] = fn
        return fn  # type: ignore[no-any-return]


class _OverBudget(Exception):
    """Internal: a decode ran out of its work budget."""


class _Out:
    """CDR output: a growing buffer plus zero-copy blobs; offsets count after the header."""

    __slots__ = ("buf", "parts", "emitted")

    def __init__(self) -> None:
        self.buf = bytearray(CDR_HEADER)
        self.parts: list[bytes] = []
        self.emitted = 0  # bytes in self.parts

    def align(self, size: int) -> None:
        pad = -(self.emitted + len(self.buf) - 4) % size
        if pad:
            self.buf += b"\x00" * pad

    def string(self, s: str) -> None:
        raw = s.encode("utf-8")
        self.align(4)
        self.buf += _U32.pack(len(raw) + 1)
        self.buf += raw
        self.buf.append(0)

    def blob(self, data: bytes) -> None:
        if len(data) < 4096:
            self.buf += data
            return
        self.parts.append(bytes(self.buf))
        self.parts.append(data)
        self.emitted += len(self.buf) + len(data)
        self.buf = bytearray()

    def finish(self) -> list[bytes]:
        if self.buf:
            self.parts.append(bytes(self.buf))
        return self.parts


def _dec_string(mv: memoryview, pos: int) -> tuple[str, int]:
    pos += -(pos - 4) % 4
    n = _U32.unpack_from(mv, pos)[0]
    pos += 4
    if pos + n > len(mv):
        raise ValueError("string runs past the end")
    raw = bytes(mv[pos : pos + n])
    return raw.rstrip(b"\x00").decode("utf-8"), pos + n


# ---------------------------------------------------------------------------------------------
# dataclass <-> ROS 2 dict
# ---------------------------------------------------------------------------------------------

_NS = 1_000_000_000


def _time(stamp_ns: int) -> dict[str, int]:
    return {"sec": stamp_ns // _NS, "nanosec": stamp_ns % _NS}


def _stamp(t: Mapping[str, Any]) -> int:
    return int(t["sec"]) * _NS + int(t["nanosec"])


def _header(stamp_ns: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": _time(stamp_ns), "frame_id": frame_id}


def _pose(x_m: float, y_m: float, theta_rad: float) -> dict[str, Any]:
    # planar heading theta about +z: q = (0, 0, sin(theta/2), cos(theta/2))
    return {
        "position": {"x": float(x_m), "y": float(y_m), "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(theta_rad / 2), "w": math.cos(theta_rad / 2)},
    }


def _yaw(q: Mapping[str, Any]) -> float:
    """Yaw of a quaternion: atan2(2(wz + xy), 1 - 2(y^2 + z^2)), in (-pi, pi]."""
    x, y, z, w = (float(q[k]) for k in ("x", "y", "z", "w"))
    return m.wrap_angle_rad(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


_COV_INDEX = (0, 1, 5)  # x, y, yaw rows/cols in the ROS 6x6 covariance
_COV_FLAT = np.array([6 * r + c for r in _COV_INDEX for c in _COV_INDEX])
"""The same 3 x 3 entries as flat indices of the row-major 6 x 6 covariance."""


def _enc_frame(msg: m.CompressedFrame) -> dict[str, Any]:
    return {"header": _header(msg.stamp_ns, msg.frame_id), "format": msg.format, "data": msg.data}


def _dec_frame(d: Mapping[str, Any]) -> m.CompressedFrame:
    h = d["header"]
    return m.CompressedFrame(_stamp(h["stamp"]), bytes(d["data"]), d["format"], h["frame_id"])


def _enc_camera_info(msg: m.CameraInfoMsg) -> dict[str, Any]:
    assert msg.projection is not None
    return {
        "header": _header(msg.stamp_ns, msg.frame_id),
        "height": msg.height_px,
        "width": msg.width_px,
        "distortion_model": msg.distortion_model,
        "d": msg.dist_coeffs,
        "k": msg.camera_matrix.ravel(),
        "r": msg.rectification.ravel(),
        "p": msg.projection.ravel(),
        "binning_x": 0,
        "binning_y": 0,
        "roi": {},
    }


def _dec_camera_info(d: Mapping[str, Any]) -> m.CameraInfoMsg:
    h = d["header"]
    return m.CameraInfoMsg(
        _stamp(h["stamp"]), int(d["width"]), int(d["height"]),
        np.asarray(d["k"]).reshape(3, 3), np.asarray(d["d"]),
        np.asarray(d["r"]).reshape(3, 3), np.asarray(d["p"]).reshape(3, 4),
        d["distortion_model"], h["frame_id"],
    )


def _enc_obstacles(msg: m.ObstacleArrayMsg) -> dict[str, Any]:
    assert msg.bbox_px is not None and msg.area_px is not None
    obstacles = []
    for i in range(len(msg)):
        bx, by, bw, bh = (int(v) for v in msg.bbox_px[i])
        obstacles.append({
            "id": int(msg.ids[i]),
            "center_x_m": float(msg.center_xy_m[i, 0]), "center_y_m": float(msg.center_xy_m[i, 1]),
            "size_x_m": float(msg.size_xy_m[i, 0]), "size_y_m": float(msg.size_xy_m[i, 1]),
            "angle_rad": float(msg.angle_rad[i]),
            "bbox_x_px": bx, "bbox_y_px": by, "bbox_w_px": bw, "bbox_h_px": bh,
            "area_px": int(msg.area_px[i]),
        })
    return {"header": _header(msg.stamp_ns, msg.frame_id), "obstacles": obstacles}


def _dec_obstacles(d: Mapping[str, Any]) -> m.ObstacleArrayMsg:
    h, obs = d["header"], d["obstacles"]
    return m.ObstacleArrayMsg(
        _stamp(h["stamp"]),
        ids=np.array([o["id"] for o in obs], dtype=np.int64),
        center_xy_m=np.array([[o["center_x_m"], o["center_y_m"]] for o in obs]).reshape(-1, 2),
        size_xy_m=np.array([[o["size_x_m"], o["size_y_m"]] for o in obs]).reshape(-1, 2),
        angle_rad=np.array([o["angle_rad"] for o in obs], dtype=float),
        bbox_px=np.array(
            [[o["bbox_x_px"], o["bbox_y_px"], o["bbox_w_px"], o["bbox_h_px"]] for o in obs]
        ).reshape(-1, 4),
        area_px=np.array([o["area_px"] for o in obs], dtype=np.int64),
        frame_id=h["frame_id"],
    )


def _enc_grid(msg: m.GridMsg) -> dict[str, Any]:
    rows, cols = msg.occupancy.shape
    return {
        "header": _header(msg.stamp_ns, msg.frame_id),
        "info": {
            "map_load_time": _time(msg.stamp_ns),
            "resolution": msg.cell_size_m,
            "width": cols,
            "height": rows,
            "origin": _pose(msg.origin_xy_m[0], msg.origin_xy_m[1], 0.0),
        },
        "data": msg.occupancy.ravel(),  # row-major, row 0 at the origin (y = 0)
    }


def _dec_grid(d: Mapping[str, Any]) -> m.GridMsg:
    h, info = d["header"], d["info"]
    rows, cols = int(info["height"]), int(info["width"])
    pos = info["origin"]["position"]
    return m.GridMsg(
        _stamp(h["stamp"]), np.asarray(d["data"]).reshape(rows, cols),
        float(info["resolution"]), (float(pos["x"]), float(pos["y"])), h["frame_id"],
    )


def _enc_path(msg: m.PathMsg) -> dict[str, Any]:
    header = _header(msg.stamp_ns, msg.frame_id)
    poses = [
        {"header": header, "pose": _pose(float(xy[0]), float(xy[1]), float(th))}
        for xy, th in zip(msg.xy_m, msg.heading_rad, strict=True)
    ]
    return {"header": header, "poses": poses}


def _dec_path(d: Mapping[str, Any]) -> m.PathMsg:
    h, poses = d["header"], d["poses"]
    xy = np.array([[p["pose"]["position"]["x"], p["pose"]["position"]["y"]] for p in poses])
    heading = np.array([_yaw(p["pose"]["orientation"]) for p in poses], dtype=float)
    return m.PathMsg(_stamp(h["stamp"]), xy.reshape(-1, 2), heading, h["frame_id"])


def _enc_twist(msg: m.TwistMsg) -> dict[str, Any]:
    return {
        "header": _header(msg.stamp_ns, msg.frame_id),
        "twist": {"linear": {"x": msg.v_m_s, "y": 0.0, "z": 0.0},
                  "angular": {"x": 0.0, "y": 0.0, "z": msg.omega_rad_s}},
    }


def _dec_twist(d: Mapping[str, Any]) -> m.TwistMsg:
    h, t = d["header"], d["twist"]
    return m.TwistMsg(_stamp(h["stamp"]), float(t["linear"]["x"]), float(t["angular"]["z"]), h["frame_id"])


def _enc_wheels(msg: m.WheelStateMsg) -> dict[str, Any]:
    from sanav_replay.log.topics import WHEEL_JOINT_NAMES

    return {
        "header": _header(msg.stamp_ns, msg.frame_id),
        "name": list(WHEEL_JOINT_NAMES),
        "position": np.zeros(0),
        "velocity": np.array([msg.left_rad_s, msg.right_rad_s]),
        "effort": np.zeros(0),
    }


def _dec_wheels(d: Mapping[str, Any]) -> m.WheelStateMsg:
    from sanav_replay.log.topics import WHEEL_JOINT_NAMES

    h, names, vel = d["header"], list(d["name"]), d["velocity"]
    try:
        left, right = (float(vel[names.index(n)]) for n in WHEEL_JOINT_NAMES)
    except (ValueError, IndexError):
        raise ValueError(f"JointState lacks velocities of {WHEEL_JOINT_NAMES}") from None
    return m.WheelStateMsg(_stamp(h["stamp"]), left, right, h["frame_id"])


def _enc_dynamixel(msg: m.DynamixelMsg) -> dict[str, Any]:
    return {
        "header": _header(msg.stamp_ns, msg.frame_id),
        "left_speed_units": msg.left_units,
        "right_speed_units": msg.right_units,
        "saturated": msg.saturated,
    }


def _dec_dynamixel(d: Mapping[str, Any]) -> m.DynamixelMsg:
    h = d["header"]
    return m.DynamixelMsg(
        _stamp(h["stamp"]), int(d["left_speed_units"]), int(d["right_speed_units"]),
        bool(d["saturated"]), h["frame_id"],
    )


def _enc_detection(msg: m.RobotDetectionMsg) -> dict[str, Any]:
    x, y, w, h = msg.bbox_px
    return {
        "header": _header(msg.stamp_ns, msg.frame_id), "found": msg.found,
        "bbox_x_px": x, "bbox_y_px": y, "bbox_w_px": w, "bbox_h_px": h, "score": msg.score,
    }


def _dec_detection(d: Mapping[str, Any]) -> m.RobotDetectionMsg:
    h = d["header"]
    bbox = (int(d["bbox_x_px"]), int(d["bbox_y_px"]), int(d["bbox_w_px"]), int(d["bbox_h_px"]))
    return m.RobotDetectionMsg(_stamp(h["stamp"]), bool(d["found"]), bbox, float(d["score"]), h["frame_id"])


def _enc_klt(msg: m.KltTrackMsg) -> dict[str, Any]:
    return {
        "header": _header(msg.stamp_ns, msg.frame_id),
        "status": m.KLT_STATUSES.index(msg.status),
        "position_x_px": float(msg.position_px[0]), "position_y_px": float(msg.position_px[1]),
        "position_x_m": float(msg.position_floor_m[0]), "position_y_m": float(msg.position_floor_m[1]),
        "valid": msg.valid,
        "points_px": msg.points_px.ravel(),
    }


def _dec_klt(d: Mapping[str, Any]) -> m.KltTrackMsg:
    h = d["header"]
    status = int(d["status"])
    if not 0 <= status < len(m.KLT_STATUSES):
        raise ValueError(f"KltTrack status {status} is not one of 0..{len(m.KLT_STATUSES) - 1}")
    return m.KltTrackMsg(
        _stamp(h["stamp"]), m.KLT_STATUSES[status],
        np.array([d["position_x_px"], d["position_y_px"]]),
        np.array([d["position_x_m"], d["position_y_m"]]),
        bool(d["valid"]), np.asarray(d["points_px"], np.float32).reshape(-1, 2), h["frame_id"],
    )


def _enc_posecov(msg: m.PoseCovMsg) -> dict[str, Any]:
    cov = np.zeros((6, 6))
    cov[np.ix_(_COV_INDEX, _COV_INDEX)] = msg.covariance_xyt
    return {
        "header": _header(msg.stamp_ns, msg.frame_id),
        "pose": {"pose": _pose(msg.x_m, msg.y_m, msg.theta_rad), "covariance": cov.ravel()},
    }


def _dec_posecov(d: Mapping[str, Any]) -> m.PoseCovMsg:
    h, p = d["header"], d["pose"]
    flat = np.asarray(p["covariance"], dtype=float).reshape(36)
    cov = flat[_COV_FLAT].reshape(3, 3)
    pos = p["pose"]["position"]
    return m.PoseCovMsg(
        _stamp(h["stamp"]), float(pos["x"]), float(pos["y"]), _yaw(p["pose"]["orientation"]),
        cov, h["frame_id"],
    )


def _enc_pose(msg: m.PoseMsg) -> dict[str, Any]:
    return {"header": _header(msg.stamp_ns, msg.frame_id), "pose": _pose(msg.x_m, msg.y_m, msg.theta_rad)}


def _dec_pose(d: Mapping[str, Any]) -> m.PoseMsg:
    h, p = d["header"], d["pose"]
    return m.PoseMsg(
        _stamp(h["stamp"]), float(p["position"]["x"]), float(p["position"]["y"]),
        _yaw(p["orientation"]), h["frame_id"],
    )


def _enc_event(msg: m.EventMsg) -> dict[str, Any]:
    return {
        "stamp": _time(msg.stamp_ns), "level": msg.level, "name": msg.kind, "msg": msg.text,
        "file": "", "function": "", "line": 0,
    }


def _dec_event(d: Mapping[str, Any]) -> m.EventMsg:
    return m.EventMsg(_stamp(d["stamp"]), d["name"], d["msg"], int(d["level"]))


_CONVERTERS: dict[type, tuple[Callable[[Any], dict[str, Any]], Callable[[Mapping[str, Any]], Any]]] = {
    m.CompressedFrame: (_enc_frame, _dec_frame),
    m.CameraInfoMsg: (_enc_camera_info, _dec_camera_info),
    m.ObstacleArrayMsg: (_enc_obstacles, _dec_obstacles),
    m.GridMsg: (_enc_grid, _dec_grid),
    m.PathMsg: (_enc_path, _dec_path),
    m.TwistMsg: (_enc_twist, _dec_twist),
    m.WheelStateMsg: (_enc_wheels, _dec_wheels),
    m.DynamixelMsg: (_enc_dynamixel, _dec_dynamixel),
    m.RobotDetectionMsg: (_enc_detection, _dec_detection),
    m.KltTrackMsg: (_enc_klt, _dec_klt),
    m.PoseCovMsg: (_enc_posecov, _dec_posecov),
    m.PoseMsg: (_enc_pose, _dec_pose),
    m.EventMsg: (_enc_event, _dec_event),
}


def to_ros(msg: Any) -> dict[str, Any]:
    """The ROS 2 message dict of a log dataclass."""
    return _CONVERTERS[type(msg)][0](msg)


def from_ros(cls: type, ros: Mapping[str, Any]) -> Any:
    """The log dataclass ``cls`` from a decoded ROS 2 message dict."""
    return _CONVERTERS[cls][1](ros)


# ---------------------------------------------------------------------------------------------
# specialised decoders of hot layouts (same result as the generic path, or None)
# ---------------------------------------------------------------------------------------------

_NS_HEAD = struct.Struct("<iII")
"""After the encapsulation header: header.stamp.sec (int32), .nanosec (uint32) and the length
of header.frame_id (uint32), at offsets 4, 8 and 12 (all 4-aligned)."""

_COMPRESSED_IMAGE_LAYOUT: dict[str, tuple[_Field, ...]] = {
    "sensor_msgs/CompressedImage": (
        _Field("header", "std_msgs/Header", None), _Field("format", "string", None),
        _Field("data", "uint8", -1)),
    "std_msgs/Header": (_Field("stamp", "builtin_interfaces/Time", None), _Field("frame_id", "string", None)),
    "builtin_interfaces/Time": (_Field("sec", "int32", None), _Field("nanosec", "uint32", None)),
}


def _fast_compressed_frame(data: bytes | memoryview) -> m.CompressedFrame | None:
    """A ``sensor_msgs/CompressedImage`` payload straight to a CompressedFrame: the generic
    decoder's checks and result, unrolled for this one layout (one copy of the image bytes).

    Layout (offsets after the 4-byte encapsulation header are 4-aligned, so every length
    field below starts at a multiple of 4 from the payload start): sec, nanosec, frame_id
    (u32 length incl. NUL, bytes), pad to 4, format (same), pad to 4, data (u32 n, n bytes).
    Returns None for anything the generic path would reject or treat differently (it then
    decodes the payload and reports the error).
    """
    mv = memoryview(data)
    size = len(mv)
    if size < 16 or mv[1] != 1:
        return None
    sec, nanosec, n = _NS_HEAD.unpack_from(mv, 4)
    pos = 16 + n
    if pos > size:
        return None
    try:
        frame_id = bytes(mv[16:pos]).rstrip(b"\x00").decode("utf-8")
        pos += -pos % 4
        (n,) = _U32.unpack_from(mv, pos)
        start, pos = pos + 4, pos + 4 + n
        if pos > size:
            return None
        fmt = bytes(mv[start:pos]).rstrip(b"\x00").decode("utf-8")
        pos += -pos % 4
        (n,) = _U32.unpack_from(mv, pos)
    except (struct.error, UnicodeDecodeError):
        return None
    pos += 4
    if pos + n > size:
        return None
    stamp_ns = sec * _NS + nanosec
    if not 0 <= stamp_ns <= m.MAX_STAMP_NS:
        return None  # the dataclass rejects it: let the generic path raise its error
    return m.CompressedFrame(stamp_ns, bytes(mv[pos:pos + n]), fmt, frame_id)


_FAST_DECODERS: dict[type, tuple[dict[str, tuple[_Field, ...]], Callable[[bytes | memoryview], Any]]] = {
    m.CompressedFrame: (_COMPRESSED_IMAGE_LAYOUT, _fast_compressed_frame),
}


class TopicCodec:
    """dataclass <-> CDR bytes for one topic type (schema text may be the file's own)."""

    def __init__(self, cls: type, msgtype: str, schema_text: str) -> None:
        self.cls = cls
        self.cdr = CdrCodec(msgtype, schema_text)
        self._enc, self._dec = _CONVERTERS[cls]
        self.fast_decode: Callable[[bytes | memoryview], Any] | None = None
        """A specialised decoder when the schema has the layout it unrolls: the message, or
        None where :meth:`decode` must be used (to get the same result or error)."""
        fast = _FAST_DECODERS.get(cls)
        if fast is not None and self.cdr.layout(fast[0]) == fast[0]:
            self.fast_decode = fast[1]

    def encode(self, msg: Any) -> bytes:
        return self.cdr.encode(self._enc(msg))

    def encode_parts(self, msg: Any) -> list[bytes]:
        return self.cdr.encode_parts(self._enc(msg))

    def decode(self, data: bytes | memoryview, *, where: str = "") -> Any:
        try:
            return self._dec(self.cdr.decode(data))
        except DecodeBudgetError as err:
            raise DecodeBudgetError(f"{err.what}{where}", hint=err.hint) from None
        except (ValueError, KeyError, TypeError, IndexError, AttributeError, ArithmeticError) as err:
            raise CorruptLogError(
                f"cannot decode {self.cdr.msgtype} message{where}: {err}",
                hint="the log is damaged or written with an incompatible schema",
            ) from None

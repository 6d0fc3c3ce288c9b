"""The generated CDR decoders read what a field-by-field reading of the CDR rules reads: the
same dict (keys, values, value types) on every topic type's messages, and a ValueError where
that reading fails, on intact and on damaged payloads. The reading below is the decoder the
generated ones replaced (one unpack per field, recursion per struct)."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sanav_replay.log import codec as c
from sanav_replay.log import topics as t
from sanav_replay.log.schemas import schema_text
from tests.log.conftest import PAYLOAD_EDITS, edited
from tests.log.test_roundtrip import MESSAGES


def _read_struct(structs: dict[str, Any], mv: memoryview, pos: int, name: str) -> tuple[Any, int]:
    fields = structs[name]
    if not fields:
        return {}, pos + 1
    out: dict[str, Any] = {}
    for f in fields:
        base = f.base
        if f.array is None:
            if base in c._PRIM:
                fmt, size, _ = c._PRIM[base]
                pos += -(pos - 4) % size
                out[f.name] = struct.unpack_from("<" + fmt, mv, pos)[0]
                pos += size
            elif base in c._STRINGS:
                out[f.name], pos = c._dec_string(mv, pos)
            else:
                out[f.name], pos = _read_struct(structs, mv, pos, base)
            continue
        if f.array >= 0:
            n = f.array
        else:
            pos += -(pos - 4) % 4
            n = c._U32.unpack_from(mv, pos)[0]
            pos += 4
        if base in c._PRIM:
            _, size, dtype = c._PRIM[base]
            if n:
                pos += -(pos - 4) % size
            if pos + n * size > len(mv):
                raise ValueError(f"array {f.name} of {n} runs past the end")
            out[f.name] = (bytes(mv[pos:pos + n]) if base in ("uint8", "byte")
                           else np.frombuffer(mv, dtype=dtype, count=n, offset=pos).copy())
            pos += n * size
        elif base in c._STRINGS:
            if n > len(mv):
                raise ValueError(f"string array {f.name} of {n} runs past the end")
            items = []
            for _ in range(n):
                s, pos = c._dec_string(mv, pos)
                items.append(s)
            out[f.name] = items
        else:
            if n > len(mv):
                raise ValueError(f"sequence {f.name} of {n} runs past the end")
            structs_out = []
            for _ in range(n):
                item, pos = _read_struct(structs, mv, pos, base)
                structs_out.append(item)
            out[f.name] = structs_out
    return out, pos


def _reference(codec: c.CdrCodec, data: bytes) -> tuple[str, Any]:
    try:
        return "ok", _read_struct(codec._structs, memoryview(data), 4, codec._root)[0]
    except (struct.error, ValueError, IndexError, UnicodeDecodeError):
        return "error", None


def _generated(codec: c.CdrCodec, data: bytes) -> tuple[str, Any]:
    try:
        return "ok", codec.decode(data)
    except ValueError:
        return "error", None


def _same(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    return bool(a == b)


CODECS = {topic: c.TopicCodec(t.topic_spec(topic).dataclass, t.topic_spec(topic).msgtype,
                              schema_text(t.topic_spec(topic).msgtype)) for topic in MESSAGES}


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), topic=st.sampled_from(sorted(MESSAGES)), changes=PAYLOAD_EDITS)
def test_generated_decoders_read_what_the_cdr_rules_read(data: st.DataObject, topic: str,
                                                         changes: list[tuple[str, int, int]]) -> None:
    codec = CODECS[topic]
    payload = edited(codec.encode(data.draw(MESSAGES[topic])), changes)
    if len(payload) < 4 or payload[1] != 1:
        return  # the encapsulation check comes first in both
    ref, got = _reference(codec.cdr, payload), _generated(codec.cdr, payload)
    assert ref[0] == got[0], (ref, got)
    assert _same(ref[1], got[1])


def test_a_run_of_primitives_is_one_unpack_and_padding_comes_before_it() -> None:
    """float64 after a uint8: the padding is paid before the float, not inside a run."""
    codec = c.CdrCodec("test_msgs/msg/Mixed", "uint8 a\nfloat64 b\nfloat64 c\nuint32 d\nuint8 e\nfloat64 f\n")
    value = {"a": 7, "b": 1.5, "c": -2.25, "d": 123456, "e": 9, "f": 3.0}
    assert codec.decode(codec.encode(value)) == value
    assert codec.decode(codec.encode(value)) == _read_struct(codec._structs, memoryview(codec.encode(value)), 4,
                                                             codec._root)[0]

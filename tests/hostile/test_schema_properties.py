"""Hypothesis over schema shapes and payload mutations: the codec refuses or decodes, in bounds."""

from __future__ import annotations

import contextlib
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sanav_replay.errors import DecodeBudgetError, SanavError, SchemaError
from sanav_replay.limits import limits
from sanav_replay.log import topics as t
from sanav_replay.log.codec import CdrCodec, TopicCodec
from sanav_replay.log.schemas import schema_text
from tests.log.conftest import PAYLOAD_EDITS, edited, sample_messages

PRIMS = ["uint8", "int32", "float64", "string", "bool"]

# one field: (kind, target, array) -- kind 'prim' names PRIMS[target], 'struct' names type T<target>;
# array None (scalar), -1 (sequence) or n >= 0 (fixed)
FIELD = st.tuples(st.sampled_from(["prim", "struct"]), st.integers(0, 5),
                  st.one_of(st.none(), st.just(-1), st.integers(0, 1200)))
SHAPES = st.lists(st.lists(FIELD, max_size=4), min_size=1, max_size=6)


def _text(shape: list[list[tuple[str, int, int | None]]]) -> str:
    blocks = []
    for i, fields in enumerate(shape):
        lines = []
        for j, (kind, target, array) in enumerate(fields):
            base = PRIMS[target % len(PRIMS)] if kind == "prim" else f"p/T{target % len(shape)}"
            suffix = "" if array is None else "[]" if array == -1 else f"[{array}]"
            lines.append(f"{base}{suffix} f{j}")
        body = "\n".join(lines)
        blocks.append(body if i == 0 else f"{'=' * 80}\nMSG: p/T{i}\n{body}")
    return "\n".join(blocks) + "\n"


def _cyclic(shape: list[list[tuple[str, int, int | None]]]) -> bool:
    """Reachable from T0, does some type contain itself (through any array kind)?"""
    n = len(shape)
    edges = {i: {t % n for k, t, _ in shape[i] if k == "struct"} for i in range(n)}
    state: dict[int, int] = {}

    def visit(i: int) -> bool:
        if state.get(i) == 1:
            return True
        if state.get(i) == 2:
            return False
        state[i] = 1
        found = any(visit(j) for j in edges[i])
        state[i] = 2
        return found

    return visit(0)


def _refused_or_decoded_in_bounds(shape: list[list[tuple[str, int, int | None]]], payload: bytes) -> None:
    text = _text(shape)
    try:
        codec = CdrCodec("p/msg/T0", text)
    except SchemaError as err:
        assert str(err).count("\n") == 0
        return
    assert not _cyclic(shape), text
    data = b"\x00\x01\x00\x00" + payload
    started = time.perf_counter()
    with contextlib.suppress(ValueError, DecodeBudgetError):
        codec.decode(data)
    # budget: 16 steps per byte + 4096; a step takes ~0.1-1 us, 50 us on the busiest machine (an
    # unbounded decode of these shapes takes 10^9 steps: minutes)
    budget = limits().decode_work_per_byte * len(data) + limits().decode_work_base
    assert time.perf_counter() - started < max(2.0, budget * 50e-6)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=SHAPES, payload=st.binary(max_size=2048))
def test_any_schema_shape_is_refused_or_decoded_in_bounds(shape: list[list[tuple[str, int, int | None]]],
                                                           payload: bytes) -> None:
    _refused_or_decoded_in_bounds(shape, payload)


@pytest.mark.slow
@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=SHAPES, payload=st.binary(max_size=8192))
def test_many_schema_shapes_slow(shape: list[list[tuple[str, int, int | None]]], payload: bytes) -> None:
    _refused_or_decoded_in_bounds(shape, payload)


@settings(max_examples=60, deadline=None)
@given(shape=SHAPES)
def test_a_cycle_is_always_refused(shape: list[list[tuple[str, int, int | None]]]) -> None:
    if not _cyclic(shape):
        return
    with pytest.raises(SchemaError, match="contains itself"):
        CdrCodec("p/msg/T0", _text(shape))


MESSAGES = sorted(sample_messages().items())


@settings(max_examples=150, deadline=None)
@given(which=st.integers(0, len(MESSAGES) - 1), changes=PAYLOAD_EDITS)
def test_mutated_payloads_decode_or_fail_in_one_line(which: int, changes: list[tuple[str, int, int]]) -> None:
    topic, msg = MESSAGES[which]
    spec = t.TOPIC_BY_NAME[topic]
    codec = TopicCodec(spec.dataclass, spec.msgtype, schema_text(spec.msgtype))
    payload = edited(codec.encode(msg), changes)
    try:
        out = codec.decode(payload, where=" (mutated)")
    except Exception as err:  # noqa: BLE001 - the assertion is on the type
        assert isinstance(err, SanavError), repr(err)
        assert "\n" not in str(err)
        return
    assert isinstance(out, spec.dataclass)


def test_amplification_is_refused_before_any_work() -> None:
    text = ("p/L0[1000] a\n" + f"{'=' * 80}\nMSG: p/L0\np/L1[1000] b\n"
            + f"{'=' * 80}\nMSG: p/L1\np/L2[1000] c\n" + f"{'=' * 80}\nMSG: p/L2\nuint8[0] z\n")
    codec = CdrCodec("p/msg/A", text)
    started = time.perf_counter()
    with pytest.raises(DecodeBudgetError, match=r"would take more than 5184 decode steps .*SANAV_DECODE_WORK_PER_BYTE"):
        codec.decode(b"\x00\x01\x00\x00" + bytes(64))
    assert time.perf_counter() - started < 0.1


def test_a_legitimate_message_is_far_inside_its_budget() -> None:
    """The largest per-byte work of every sanav type (a fixed share of the budget)."""
    for topic, msg in MESSAGES:
        spec = t.TOPIC_BY_NAME[topic]
        codec = TopicCodec(spec.dataclass, spec.msgtype, schema_text(spec.msgtype))
        data = codec.encode(msg)
        assert codec.cdr._cost[codec.cdr._root] < len(data) * 2, topic
        assert isinstance(codec.decode(data), spec.dataclass)

"""The specialised CompressedImage decoder is an optimisation only: on any payload it either
returns exactly what the generic CDR decoder returns or declines (None), and it never declines
a payload the generic decoder accepts."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay.errors import SanavError
from sanav_replay.log import codec as c
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.schemas import schema_text
from tests.log.conftest import PAYLOAD_EDITS, edited

SPEC = t.topic_spec(t.CAMERA_IMAGE)
CODEC = c.TopicCodec(SPEC.dataclass, SPEC.msgtype, schema_text(SPEC.msgtype))


def _generic(data: bytes | memoryview) -> tuple[str, object]:
    try:
        return "ok", CODEC._dec(CODEC.cdr.decode(data))
    except (ValueError, KeyError, TypeError):
        return "error", None
    except SanavError as err:
        return "error", err




@settings(max_examples=300, deadline=None)
@given(stamp=st.sampled_from([0, 1, 1_700_000_000_123_456_789, m.MAX_STAMP_NS]),
       data=st.binary(max_size=24), fmt=st.sampled_from(["jpeg", "", "png"]),
       frame_id=st.sampled_from(["", "camera", "cam\u00e9ra"]), changes=PAYLOAD_EDITS, as_view=st.booleans())
def test_fast_decoder_agrees_with_the_generic_one(stamp: int, data: bytes, fmt: str, frame_id: str,
                                                  changes: list[tuple[str, int, int]], as_view: bool) -> None:
    assert CODEC.fast_decode is not None
    enc = edited(CODEC.encode(m.CompressedFrame(stamp, data, fmt, frame_id)), changes)
    payload: bytes | memoryview = memoryview(enc) if as_view else enc
    status, generic = _generic(payload)
    fast = CODEC.fast_decode(payload)
    if fast is None:
        assert status == "error", "the fast decoder declined a payload the generic one accepts"
    else:
        assert status == "ok" and generic == fast
        assert type(fast.data) is bytes and type(fast.stamp_ns) is int

"""The official MCAP conformance inputs, every file in both open modes, against its .json.

``../shared/conformance/mcap`` holds the 416 reader inputs of the foxglove/mcap conformance
suite; beside each ``NAME.mcap``, ``NAME.json`` lists every record of the file in file order
(chunk contents flattened). A conforming reader yields exactly the Message records (in log-time
order, ties in file order), the Metadata and the Attachment records listed, knows every channel
with its schema, and reports no problem.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sanav_replay.log.reader import LogReader
from tests.log.conformance_files import CONFORMANCE, FILES


def _fields(record: dict[str, Any]) -> dict[str, Any]:
    return dict(record["fields"])


def _bytes(values: list[str]) -> bytes:
    return bytes(int(v) for v in values)


def expected(path: Path) -> dict[str, Any]:
    """What the file holds, from its .json: messages (log-time order, ties in file order),
    metadata, attachments, channels {id: (topic, encoding, metadata, schema)}."""
    records = json.loads(path.with_suffix(".json").read_text())["records"]
    schemas: dict[int, tuple[str, str, bytes]] = {}
    channels: dict[int, tuple[str, str, dict[str, str], int]] = {}
    messages, metadata, attachments = [], [], []
    for rec in records:
        f = _fields(rec)
        kind = rec["type"]
        if kind == "Schema":
            schemas[int(f["id"])] = (f["name"], f["encoding"], _bytes(f["data"]))
        elif kind == "Channel":
            channels[int(f["id"])] = (f["topic"], f["message_encoding"], dict(f["metadata"]), int(f["schema_id"]))
        elif kind == "Message":
            messages.append((int(f["channel_id"]), int(f["log_time"]), int(f["publish_time"]),
                             int(f["sequence"]), _bytes(f["data"])))
        elif kind == "Metadata":
            metadata.append((f["name"], dict(f["metadata"])))
        elif kind == "Attachment":
            attachments.append((f["name"], f["media_type"], int(f["log_time"]), int(f["create_time"]),
                                _bytes(f["data"])))
    order = sorted(range(len(messages)), key=lambda i: (messages[i][1], i))
    return {"messages": [messages[i] for i in order], "metadata": metadata, "attachments": attachments,
            "channels": {cid: (topic, enc, meta, schemas.get(sid)) for cid, (topic, enc, meta, sid)
                         in channels.items()}}


def read_all(reader: LogReader) -> dict[str, Any]:
    """The same facts as :func:`expected`, as the reader sees them."""
    messages = [(r.channel_id, r.log_time_ns, r.publish_time_ns, r.sequence, r.data)
                for r in reader.raw_messages()]
    attachments = []
    for info in reader.attachments():
        data = reader.attachment(info.name)
        attachments.append((info.name, info.media_type, info.log_time_ns, info.create_time_ns, data))
    channels = {}
    for cid, topic in reader.channel_topics().items():
        name, enc, data, msg_enc = reader.schema_of(topic) or ("", "", b"", "")
        channels[cid] = (topic, msg_enc, reader.channel_metadata(topic), (name, enc, data) if name else None)
    return {"messages": messages, "metadata": reader.metadata_records(), "attachments": attachments,
            "channels": channels}


@pytest.mark.skipif(not FILES, reason=f"MCAP conformance inputs not found ({CONFORMANCE}): "
                                      "they live in the workspace's shared/ folder, not in the repo")
@pytest.mark.parametrize(("verify", "ranged"), [(False, False), (True, False), (False, True)],
                         ids=["default", "verified", "ranged-file-object"])
def test_every_conformance_file_reads_exactly(verify: bool, ranged: bool) -> None:
    """Both open modes (``LogReader(path)``, ``LogReader(path, verify=True)``), and an open
    binary file (read with ranged reads, as remote logs are)."""
    assert len(FILES) == 416, f"expected the 416 conformance inputs, found {len(FILES)}"
    failures = []
    for path in FILES:
        want = expected(path)
        try:
            with open(path, "rb") as f, LogReader(f if ranged else path, verify=verify) as reader:
                got = read_all(reader)
                status = reader.status
        except Exception as err:  # noqa: BLE001 - collect every failure, report them together
            failures.append(f"{path.name}: {type(err).__name__}: {err}")
            continue
        diffs = [k for k in want if got[k] != want[k]]
        if status.problems:
            diffs.append(f"problems {status.problems}")
        if status.message_count != len(want["messages"]):
            diffs.append(f"message_count {status.message_count} != {len(want['messages'])}")
        if diffs:
            failures.append(f"{path.name}: {', '.join(diffs)}")
    assert not failures, f"{len(failures)}/{len(FILES)} files read wrong:\n" + "\n".join(failures[:40])

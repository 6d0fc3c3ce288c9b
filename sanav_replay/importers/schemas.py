"""Our own check of a bag's message definitions, before ``rosbags`` sees them.

A bag is untrusted input and ``rosbags`` builds its deserializers from the bag's own
definitions: a definition that contains itself, nests thousands of types deep or multiplies
empty fixed arrays makes it recurse without end, loop for hours or crash the interpreter. So
every ``ros2msg`` definition of a bag (MCAP schemas; rosbag2 SQLite ``message_definitions``) is
parsed and checked by :func:`sanav_replay.log.codec.check_schema` first (the limits of
:mod:`sanav_replay.limits`), and every message of a checked type is decoded by our own
budgeted decoder (:meth:`BagSchemas.check_message`) before ``rosbags`` deserializes it.
ROS 1 ``.bag`` definitions (another grammar) are left to ``rosbags``.
"""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Iterable, Iterator
from pathlib import Path

from sanav_replay.errors import SanavError, SchemaError
from sanav_replay.log.codec import CdrCodec


class BagSchemas:
    """The checked ``ros2msg`` codecs of a bag, by message type (``pkg/msg/Type``)."""

    def __init__(self, codecs: dict[str, CdrCodec]) -> None:
        self.codecs = codecs

    def check_message(self, msgtype: str, raw: bytes | memoryview, where: str) -> None:
        """Decode ``raw`` with our budgeted decoder (no-op for a type not checked): a payload
        whose decode would exceed its budget is refused before ``rosbags`` loops over it.
        Raises DecodeBudgetError (other decode errors are left to ``rosbags`` to report)."""
        codec = self.codecs.get(msgtype)
        if codec is None:
            return
        try:
            codec.decode(raw)
        except SanavError as err:
            raise type(err)(f"{where}: {err.what}", hint=err.hint) from None
        except ValueError:
            return  # damage rosbags reports in its own words


def _mcap_schemas(path: Path) -> Iterator[tuple[str, str, bytes]]:
    from sanav_replay.log.reader import open_log

    with open_log(path) as reader:
        seen: set[str] = set()
        for topic in reader.channel_topics().values():
            info = reader.schema_of(topic)
            if info is None or info[0] in seen:
                continue
            seen.add(info[0])
            yield info[0], info[1], info[2]


def _db3_schemas(path: Path) -> Iterator[tuple[str, str, bytes]]:
    with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
        try:
            rows = db.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions").fetchall()
        except sqlite3.Error:
            return  # an older rosbag2 without definitions: rosbags uses its own type store
        for name, encoding, text in rows:
            yield str(name), str(encoding), text.encode() if isinstance(text, str) else bytes(text or b"")


def _files(paths: Iterable[Path]) -> Iterator[Path]:
    for p in paths:
        if p.is_dir():
            yield from sorted(p.glob("*.mcap"))
            yield from sorted(p.glob("*.db3"))
        else:
            yield p


def check_bag_schemas(paths: Iterable[Path]) -> BagSchemas:
    """Parse and check every ``ros2msg`` definition of the bag files (a rosbag2 directory's
    files included). Raises SchemaError (exit 3) naming the file and the type."""
    codecs: dict[str, CdrCodec] = {}
    for path in _files(paths):
        if path.suffix == ".mcap":
            found = _mcap_schemas(path)
        elif path.suffix == ".db3":
            found = _db3_schemas(path)
        else:
            continue
        for name, encoding, data in found:
            if encoding != "ros2msg" or not data or name in codecs:
                continue
            try:
                text = data.decode("utf-8")
            except UnicodeDecodeError as err:
                raise SchemaError(f"{path}: the definition of {name[:80]} is not UTF-8 text (byte {err.start})",
                                  hint="the bag is damaged or hostile; nothing was written") from None
            try:
                codecs[name] = CdrCodec(name, text)
            except SchemaError as err:
                raise SchemaError(f"{path}: {err.what}", hint=err.hint) from None
            except ValueError as err:
                raise SchemaError(f"{path}: the definition of {name[:80]} is unusable ({err})",
                                  hint="the bag is damaged or hostile; nothing was written") from None
    return BagSchemas(codecs)

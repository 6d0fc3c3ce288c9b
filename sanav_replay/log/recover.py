"""Rewrite the readable part of a killed or damaged recording into a complete log."""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

from sanav_replay.errors import CorruptLogError, UsageError
from sanav_replay.log.output import claim_output
from sanav_replay.log.reader import open_log
from sanav_replay.log.writer import Compression, LogWriter


@dataclass(frozen=True)
class RecoveryReport:
    broken_path: str
    fixed_path: str
    input_complete: bool
    """The input already had a valid summary (nothing truncated)."""
    message_count: int
    counts: dict[str, int]
    """Recovered messages per topic."""
    first_log_time_ns: int | None
    last_log_time_ns: int | None
    input_size: int
    bytes_readable: int
    bytes_dropped: int
    """Input bytes after the readable data (the partial chunk and any lost summary)."""
    metadata_count: int
    attachment_count: int
    problems: tuple[str, ...]
    output_size: int


def recover(broken_path: str | os.PathLike[str], fixed_path: str | os.PathLike[str], *,
            overwrite: bool = False, compression: Compression = "lz4") -> RecoveryReport:
    """Copy every readable schema, channel, metadata, attachment and message to ``fixed_path``.

    The input is only read. ``fixed_path`` must differ from it; an existing output is replaced
    only with ``overwrite=True``. Messages are copied byte for byte in log-time order (with
    their publish times and sequence numbers); the output is written to ``.FIXED.<pid>.partial`` and
    renamed when complete.
    """
    src, dst = Path(broken_path), Path(fixed_path)
    if dst.resolve() == src.resolve() or (dst.exists() and src.exists() and os.path.samefile(src, dst)):
        raise UsageError(f"refusing to overwrite the input {src}", hint="give another FIXED path")
    problems: list[str] = []
    # FIXED: locked for the run, written beside it and renamed onto it when complete
    with claim_output(dst, force=overwrite) as claim, open_log(src, verify=True) as reader:
        part = claim.partial
        status = reader.status
        counts: dict[str, int] = {}
        attachments = 0
        try:
            with LogWriter(part, compression=compression, flush_interval_s=None) as writer:
                for name, values in reader.metadata_records():
                    writer.add_metadata(name, values)
                for att in reader.attachments():
                    try:
                        data = reader.attachment(att.name)
                    except CorruptLogError as err:
                        problems.append(str(err))
                        continue
                    assert data is not None
                    writer.add_attachment(att.name, att.media_type, data, att.log_time_ns,
                                          att.create_time_ns)
                    attachments += 1
                for info in reader.topics():
                    schema = reader.schema_of(info.name)
                    assert schema is not None
                    writer.register_channel(info.name, schema[0], schema[1], schema[2], schema[3],
                                            reader.channel_metadata(info.name))
                first = last = None
                for raw in reader.raw_messages():
                    writer.write_encoded(raw.topic, raw.data, raw.log_time_ns,
                                         publish_time_ns=raw.publish_time_ns, sequence=raw.sequence)
                    counts[raw.topic] = counts.get(raw.topic, 0) + 1
                    first = raw.log_time_ns if first is None else first
                    last = raw.log_time_ns
            os.replace(part, dst)
        except BaseException:
            with contextlib.suppress(OSError):
                part.unlink()
            raise
        problems = list(reader.status.problems) + problems
    return RecoveryReport(
        broken_path=str(src), fixed_path=str(dst), input_complete=status.complete,
        message_count=sum(counts.values()), counts=counts, first_log_time_ns=first,
        last_log_time_ns=last, input_size=status.file_size, bytes_readable=status.bytes_readable,
        bytes_dropped=status.file_size - status.bytes_readable if not status.complete else 0,
        metadata_count=len(reader.metadata_records()), attachment_count=attachments,
        problems=tuple(problems), output_size=dst.stat().st_size,
    )


def format_report(r: RecoveryReport) -> str:
    span = "-"
    if r.first_log_time_ns is not None and r.last_log_time_ns is not None:
        span = (f"{r.first_log_time_ns / 1e9:.3f} .. {r.last_log_time_ns / 1e9:.3f} s "
                f"({(r.last_log_time_ns - r.first_log_time_ns) / 1e9:.3f} s)")
    lines = [
        f"recovered   {r.broken_path} -> {r.fixed_path} ({r.output_size} bytes)",
        f"input       {'complete' if r.input_complete else 'truncated'}, {r.input_size} bytes, "
        f"{r.bytes_readable} readable, {r.bytes_dropped} dropped",
        f"messages    {r.message_count} over log time {span}",
        f"metadata    {r.metadata_count} records, {r.attachment_count} attachments",
    ]
    w = max([5] + [len(k) for k in r.counts])
    lines += [f"  {topic:<{w}}  {n:>7}" for topic, n in r.counts.items()]
    if r.problems:
        lines.append("lost")
        lines += [f"  - {p}" for p in r.problems]
    return "\n".join(lines)

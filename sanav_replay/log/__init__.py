"""The MCAP log of a run: topics, ROS 2 schemas, message dataclasses, writer, reader.

Start at :mod:`sanav_replay.log.topics` (the format) and :class:`LogWriter` /
:class:`LogReader`.
"""

from sanav_replay.log.reader import (
    AttachmentInfo,
    ForeignMessage,
    LogMessage,
    LogReader,
    LogStatus,
    RawMessage,
    TopicInfo,
    open_log,
)
from sanav_replay.log.recover import RecoveryReport, recover
from sanav_replay.log.topics import TOPIC_BY_NAME, TOPICS, TopicSpec
from sanav_replay.log.writer import LogWriter, flatten_config, unflatten_config

__all__ = [
    "AttachmentInfo", "ForeignMessage", "LogMessage", "LogReader", "LogStatus", "LogWriter",
    "RawMessage", "RecoveryReport", "TOPICS", "TOPIC_BY_NAME", "TopicInfo", "TopicSpec",
    "flatten_config", "open_log", "recover", "unflatten_config",
]

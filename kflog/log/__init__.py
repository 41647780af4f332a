"""kflog's log format: typed MCAP channels, a crash-safe writer, a reader, recovery.

>>> from kflog.log import LogWriter, LogReader            # doctest: +SKIP
>>> with LogWriter("run.mcap", session=info) as w:        # doctest: +SKIP
...     w.write(Topic.KEYFRAME, keyframe, log_time_ns=0)
>>> [m.message for m in LogReader("run.mcap").messages(Topic.KEYFRAME)]  # doctest: +SKIP

For writing kflog channels with another MCAP writer: ``encoder_for(model)`` (schema name,
schema bytes and encode function of a registered message), ``file_descriptor_set(model)``
and ``message_class(model)`` (the protobuf description and class kflog writes).
"""

from kflog.log._codecs import Encoder, encoder_for
from kflog.log._proto import file_descriptor_set, message_class
from kflog.log.reader import LogMessage, LogReader, RecoveredLogWarning, TopicInfo
from kflog.log.recover import RecoverReport, recover
from kflog.log.writer import SCHEMA_VERSION_KEY, LogWriter, observe_writers

__all__ = [
    "SCHEMA_VERSION_KEY",
    "Encoder",
    "LogMessage",
    "LogReader",
    "LogWriter",
    "RecoverReport",
    "RecoveredLogWarning",
    "TopicInfo",
    "encoder_for",
    "file_descriptor_set",
    "message_class",
    "observe_writers",
    "recover",
]

"""kflog's log format: typed MCAP channels, a crash-safe writer, a reader, recovery.

>>> from kflog.log import LogWriter, LogReader            # doctest: +SKIP
>>> with LogWriter("run.mcap", session=info) as w:        # doctest: +SKIP
...     w.write(Topic.KEYFRAME, keyframe, log_time_ns=0)
>>> [m.message for m in LogReader("run.mcap").messages(Topic.KEYFRAME)]  # doctest: +SKIP
"""

from kflog.log.reader import LogMessage, LogReader, RecoveredLogWarning, TopicInfo
from kflog.log.recover import RecoverReport, recover
from kflog.log.writer import SCHEMA_VERSION_KEY, LogWriter

__all__ = [
    "SCHEMA_VERSION_KEY",
    "LogMessage",
    "LogReader",
    "LogWriter",
    "RecoverReport",
    "RecoveredLogWarning",
    "TopicInfo",
    "recover",
]

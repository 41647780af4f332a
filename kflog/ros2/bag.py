"""Open a rosbag2 recording with ``rosbags`` (no ROS install) and read its topics.

A bag is a rosbag2 folder (``metadata.yaml`` plus ``*.mcap`` or ``*.db3`` files, split
bags included) or a single ``.mcap`` or ``.db3`` file. Message definitions come from the
bag (MCAP stores them, as do sqlite3 bags since ROS 2 Iron); an older sqlite3 bag without
them is read with the standard ROS 2 Jazzy definitions.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from kflog.errors import InputError

#: The standard message definitions kflog writes with (ROS 2 Jazzy, the current LTS).
STORE = Stores.ROS2_JAZZY


@functools.cache
def typestore() -> Any:
    """The rosbags Typestore of the standard ROS 2 messages (one, shared)."""
    return get_typestore(STORE)


def storage_of(path: Path) -> str:
    """``"mcap"`` or ``"sqlite3"``: the storage of a bag folder or file."""
    files = [path] if path.is_file() else sorted(path.iterdir())
    suffixes = {p.suffix for p in files}
    if ".mcap" in suffixes:
        return "mcap"
    if ".db3" in suffixes:
        return "sqlite3"
    return "unknown"


MCAP_MAGIC = b"\x89MCAP0\r\n"


def _mcap_header(path: Path) -> tuple[bool, bool, str, str]:
    """``(starts with the magic, ends with it, profile, library)`` of an MCAP file."""
    with open(path, "rb") as fh:
        head = fh.read(8 + 1 + 8 + 4096)
        size = fh.seek(0, 2)
        fh.seek(max(size - len(MCAP_MAGIC), 0))
        tail = fh.read(len(MCAP_MAGIC))
    if not head.startswith(MCAP_MAGIC):
        return False, False, "", ""
    profile = library = ""
    body = head[17:]  # magic, Header opcode (0x01), record length (uint64)
    if head[8:9] == b"\x01" and len(body) >= 4:
        n = int.from_bytes(body[:4], "little")
        profile = body[4:4 + n].decode("utf-8", "replace")
        rest = body[4 + n:]
        if len(rest) >= 4:
            m = int.from_bytes(rest[:4], "little")
            library = rest[4:4 + m].decode("utf-8", "replace")
    return True, size >= 2 * len(MCAP_MAGIC) and tail == MCAP_MAGIC, profile, library


def diagnose(path: Path) -> str | None:
    """Why the MCAP bag ``path`` (a file or a folder of them) cannot be read, in words a
    user acts on; None when none of its files shows a known problem.

    Checks, in order: a kflog log given as a bag, a file that is no MCAP file, an MCAP
    file of another tool (profile not ``ros2``), and a truncated file (no end magic: the
    recorder was killed before it wrote the index).
    """
    files = [path] if path.is_file() else sorted(path.glob("*.mcap"))
    for f in files:
        if f.suffix != ".mcap":
            continue
        try:
            magic, closed, profile, library = _mcap_header(f)
            size = f.stat().st_size
        except OSError:
            continue
        if library.startswith("kflog/"):
            return (f"{f} is a kflog log, not a ROS 2 bag: give it to `kflog learn` or "
                    "`kflog view` as it is (`kflog export ros2` makes a bag of it)")
        if not magic:
            return f"{f} is not an MCAP file (it does not start with the MCAP magic bytes)"
        if size <= 2 * len(MCAP_MAGIC):
            return (f"{f} holds no records ({size} bytes: the MCAP magic bytes and nothing "
                    "else, so not a recording): record the demonstration again")
        if profile != "ros2" and closed:
            return (f"{f} is an MCAP file of another tool (profile {profile!r}, library "
                    f"{library!r}), not a ROS 2 bag (rosbag2 writes profile 'ros2')")
        if not closed:
            return (f"{f} looks truncated (the recording was not closed, e.g. `ros2 bag "
                    "record` was killed, so the file has no index and end marker): repair it "
                    f"with `mcap recover {f} -o recovered.mcap` (the mcap CLI, "
                    "https://mcap.dev/guides/cli) and import the repaired file, or record "
                    "the demonstration again")
    return None


_LIBRARY_ERRORS = (AnyReaderError, ReaderError, SerdeError, OSError, ValueError, KeyError)


def _reason(exc: Exception) -> str:
    """``exc`` as a reason on one line: rosbags' own errors as they read, others with
    their type (a YAML parser's error spans lines: they are joined)."""
    text = " ".join(str(exc).split())
    return text if isinstance(exc, _LIBRARY_ERRORS) else f"{type(exc).__name__}: {text}"


class Bag:
    """An open rosbag2 recording; use as a context manager.

    Parameters
    ----------
    path : str or Path
        A rosbag2 folder (with ``metadata.yaml``), or a ``.mcap`` or ``.db3`` file.

    Attributes
    ----------
    path : Path
    storage : str
        ``"mcap"`` or ``"sqlite3"``.
    topics : dict of str to str
        Topic name -> message type (e.g. ``sensor_msgs/msg/PointCloud2``).
    start_ns, end_ns : int
        Receive time of the first message, and just after the last (ns since the epoch).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"{self.path}: no such bag (a rosbag2 folder, .mcap or .db3 file)")
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            files = sorted(p.name for p in self.path.iterdir() if p.suffix in (".mcap", ".db3"))
            if files:
                raise InputError(
                    f"{self.path}: the bag folder has {', '.join(files)} but no metadata.yaml "
                    f"(the recording was not closed?): try `ros2 bag reindex {self.path}`, or "
                    "give the storage file itself")
            raise InputError(f"{self.path}: a folder without metadata.yaml is no rosbag2 bag")
        if self.path.is_file() and self.path.suffix not in (".mcap", ".db3"):
            raise InputError(f"{self.path}: not a rosbag2 bag: give a folder with metadata.yaml, "
                             f"a .mcap or a .db3 file (got suffix {self.path.suffix!r})")
        self._reader = None
        reader = None
        try:
            self.storage = storage_of(self.path)
            reader = AnyReader([self.path], default_typestore=typestore())
            reader.open()
        except Exception as exc:  # rosbags' parsers raise anything on a malformed file
            with contextlib.suppress(Exception):
                if reader is not None:
                    reader.close()
            raise InputError(diagnose(self.path) or
                             f"{self.path}: cannot read the bag: {_reason(exc)}") from None
        self._reader = reader
        self.topics = {name: info.msgtype or "?" for name, info in self._reader.topics.items()}
        self.start_ns = int(self._reader.start_time) if self._reader.message_count else 0
        self.end_ns = int(self._reader.end_time) if self._reader.message_count else 0

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the bag's files (idempotent)."""
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def describe_topics(self) -> str:
        """``name (type), ...`` of every topic, for error messages."""
        return ", ".join(f"{t} ({m})" for t, m in sorted(self.topics.items())) or "(no topics)"

    def require(self, topic: str, flag: str, types: Sequence[str] = ()) -> str:
        """The message type of ``topic``; raise naming the bag's topics if it is missing.

        Parameters
        ----------
        topic : str
        flag : str
            The option that named the topic (e.g. ``--cloud-topic``), for the error.
        types : sequence of str
            Accepted message types (empty: any).
        """
        if topic not in self.topics:
            raise InputError(f"{self.path}: {flag} {topic!r} is not in the bag; its topics are "
                             f"{self.describe_topics()}")
        msgtype = self.topics[topic]
        if types and msgtype not in types:
            raise InputError(f"{self.path}: {flag} {topic!r} is {msgtype}; expected "
                             f"{' or '.join(types)}")
        return msgtype

    def raw(self, topics: Sequence[str]) -> Iterator[tuple[str, int, bytes, str]]:
        """``(topic, receive time ns, CDR bytes, message type)`` in receive-time order."""
        conns = [c for c in self._reader.connections if c.topic in set(topics)]
        if not conns:
            return
        try:
            for conn, t, data in self._reader.messages(connections=conns):
                yield conn.topic, int(t), data, conn.msgtype
        except Exception as exc:  # a truncated or corrupt chunk, whatever rosbags raises
            raise InputError(f"{self.path}: cannot read messages of {', '.join(topics)}: "
                             f"{_reason(exc)}") from None

    def deserialize(self, data: bytes, msgtype: str, topic: str) -> Any:
        """A message object from CDR bytes; errors name the bag and topic."""
        try:
            return self._reader.deserialize(data, msgtype)
        except Exception as exc:  # a corrupt message: IndexError, struct.error, ...
            raise InputError(f"{self.path}: {topic}: cannot decode a {msgtype}: "
                             f"{_reason(exc)}") from None

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
        """``(topic, receive time ns, message)`` in receive-time order."""
        for topic, t, data, msgtype in self.raw(topics):
            yield topic, t, self.deserialize(data, msgtype, topic)


def header_stamp_ns(data: bytes | memoryview) -> int:
    """The header stamp (ns) of a CDR message whose first field is a ``std_msgs/Header``.

    Reads 8 bytes after the 4-byte encapsulation, so a big cloud's stamp is known without
    decoding the cloud.
    """
    little = bytes(data[1:2]) == b"\x01"
    order = "little" if little else "big"
    sec = int.from_bytes(bytes(data[4:8]), order, signed=True)
    nsec = int.from_bytes(bytes(data[8:12]), order, signed=False)
    return sec * 1_000_000_000 + nsec


__all__ = ["STORE", "Bag", "diagnose", "header_stamp_ns", "storage_of", "typestore"]

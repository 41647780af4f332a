"""What kind of file a user passed, so that an error can name the command it belongs to.

Every command that reads a file checks its kind first: a demonstration log where a skill
file is expected (or the other way round), a rosbag2 bag where a kflog log is expected,
and says what to pass instead.
"""

from __future__ import annotations

from pathlib import Path

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


def file_kind(path: str | Path) -> str:
    """One of "missing", "bag" (a rosbag2 folder), "folder", "mcap", "sqlite", "json",
    "empty", "other"; read from the first bytes only."""
    p = Path(path)
    if p.is_dir():
        return "bag" if (p / "metadata.yaml").is_file() else "folder"
    if not p.is_file():
        return "missing"
    try:
        with p.open("rb") as f:
            head = f.read(16)
    except OSError:
        return "other"
    if not head:
        return "empty"
    if head.startswith(MCAP_MAGIC[:5]):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "sqlite"
    if head.lstrip()[:1] in (b"{", b"["):
        return "json"
    return "other"


def log_kind(path: str | Path) -> str | None:
    """The ``SessionInfo.kind`` of a kflog log ("demonstration", "improve", ...), else None."""
    import warnings

    from kflog.errors import KflogError
    from kflog.log import LogReader, RecoveredLogWarning

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecoveredLogWarning)
            session = LogReader(path).session
    except (KflogError, OSError):
        return None
    return None if session is None else session.kind


#: What each kind of kflog log is for, to name in errors.
LOG_USES = {
    "demonstration": "a demonstration log (kflog record, kflog import ros2): kflog learn "
                     "reads it",
    "improve": "a repair log (kflog improve): kflog view, kflog replay and kflog reupdate "
               "read it",
    "learn": "a learn log (kflog learn): kflog view reads it",
    "execute": "an execution log (kflog execute): kflog view reads it",
}


def not_a_skill_file(path: str | Path) -> str | None:
    """Why ``path`` is not a skill file and what to pass instead, or None when it may be."""
    kind = file_kind(path)
    if kind == "mcap":
        what = LOG_USES.get(log_kind(path) or "", "an MCAP log")
        return (f"{path} is {what}, not a skill file; pass the skill file (.json) that "
                "kflog learn writes: kflog learn LOG... --out skill.json")
    if kind == "bag":
        return (f"{path} is a rosbag2 bag, not a skill file: import it (kflog import ros2), "
                "learn a skill from the imported logs (kflog learn), then pass that skill")
    if kind == "folder":
        return f"{path} is a folder, not a skill file; pass the skill file (.json) itself"
    if kind == "sqlite":
        return f"{path} is a sqlite3 (rosbag2 .db3) file, not a skill file"
    return None


def not_a_kflog_log(path: str | Path, wanted: str = "demonstration log") -> str | None:
    """Why ``path`` is not a kflog MCAP log and what to pass instead, or None when it is one."""
    kind = file_kind(path)
    if kind == "missing":
        return f"{path}: no such {wanted}"
    if kind == "bag" or kind == "sqlite" or (kind == "mcap" and log_kind(path) is None
                                             and Path(path).suffix != ".partial"):
        if kind == "mcap" and not _is_rosbag_mcap(path):
            return None  # a kflog log without its session: the reader says what is wrong
        return (f"{path} is a rosbag2 bag, not a kflog {wanted}: import it first with "
                f"kflog import ros2 {path} --out imported/ --task ... (see kflog import ros2 "
                "--help), then use the logs in imported/")
    if kind == "folder":
        return (f"{path} is a folder, not a {wanted}; give the logs in it "
                f"({Path(path) / '*.mcap'})")
    if kind == "json":
        return (f"{path} is a JSON file (a skill file?), not a {wanted}; kflog learn reads "
                "demonstration logs (.mcap) and writes the skill file")
    if kind in ("empty", "other"):
        return f"{path} is not an MCAP file (no MCAP magic bytes), so not a {wanted}"
    return None


def _is_rosbag_mcap(path: str | Path) -> bool:
    """An MCAP file written by rosbag2 (ros2msg / cdr channels) rather than by kflog."""
    try:
        with Path(path).open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return b"ros2msg" in head or b"cdr" in head or b"ros2idl" in head

"""Open kflog logs and log them to one Rerun recording; pick the output (file, web, viewer)."""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from kflog.constants import Topic
from kflog.log import LogReader, TopicInfo
from replay import _paths
from replay.blueprint import build_blueprint
from replay.log_to_rerun import RunSummary, log_session

APPLICATION_ID = "kflog"


@dataclass(frozen=True)
class ViewedLog:
    """One log shown in the viewer: its summary and the channels kflog could not decode."""

    path: Path
    summary: RunSummary
    foreign: tuple[TopicInfo, ...]


def new_stream(recording_id: str | None = None) -> rr.RecordingStream:
    """A fresh recording stream (no global state), timelines limited to kflog's own four."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id or uuid.uuid4().hex)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    return rec


def _method(reader: LogReader) -> str | None:
    for m in reader.messages(Topic.ROLLOUT):
        return str(m.message.sampler)
    return None


def run_labels(paths: Sequence[Path], methods: Sequence[str | None]) -> list[str]:
    """Label per log: its method when that is unique among the logs, else the file stem.

    >>> run_labels([Path("a.mcap"), Path("b.mcap")], ["bo-pi2", "pi2-es-cov"])
    ['bo-pi2', 'pi2-es-cov']
    >>> run_labels([Path("a.mcap"), Path("b.mcap")], ["bo-pi2", "bo-pi2"])
    ['a', 'b']
    """
    labels = []
    for p, m in zip(paths, methods, strict=True):
        unique = m is not None and sum(x == m for x in methods) == 1
        labels.append(m if unique else p.stem)
    seen: dict[str, int] = {}
    out = []
    for lab in labels:
        n = seen.get(_paths.sanitize(lab), 0)
        seen[_paths.sanitize(lab)] = n + 1
        out.append(lab if n == 0 else f"{lab}_{n}")
    return out


def _foreign_text(viewed: Sequence[ViewedLog]) -> str:
    lines = [
        "# Channels kflog could not decode",
        "",
        "Files with no kflog channel at all go through Rerun's own MCAP importer, which",
        "decodes Foxglove and ROS 2 schemas (entities named after the topics, timeline",
        "`message_log_time`). Channels of mixed files are only listed here; convert them",
        "with `rerun mcap convert FILE -o FILE.rrd`.",
        "",
        "| log | topic | schema | encoding | messages |",
        "|---|---|---|---|---|",
    ]
    for v in viewed:
        for f in v.foreign:
            lines.append(
                f"| {v.path.name} | {f.topic} | {f.schema_name or '-'} | {f.encoding} | {f.count} |"
            )
    return "\n".join(lines)


def log_files(
    rec: rr.RecordingStream,
    paths: Sequence[str | Path],
    *,
    progress: Callable[[str], None] | None = None,
) -> list[ViewedLog]:
    """Log every file to ``rec``, then send the blueprint built from what was logged.

    Parameters
    ----------
    rec : rr.RecordingStream
        Target stream; its sink is already set by the caller.
    paths : sequence of path
        kflog logs (demonstration, learn, improve) or foreign MCAP files.
    progress : callable, optional
        Called with one line per file as it is logged.

    Returns
    -------
    list of ViewedLog
    """
    paths = [Path(p) for p in paths]
    readers = [LogReader(p) for p in paths]
    labels = run_labels(paths, [_method(r) for r in readers])
    viewed = []
    for i, (path, reader, label) in enumerate(zip(paths, readers, labels, strict=True)):
        if progress:
            progress(f"[{i + 1}/{len(paths)}] {path} ({reader.size / 1e6:.1f} MB) as '{label}'")
        messages = ((m.topic, m.log_time_ns, m.message) for m in reader.messages())
        color = _paths.RUN_COLORS[i % len(_paths.RUN_COLORS)]
        summary = log_session(rec, messages, run=label, label=label, color=color)
        viewed.append(ViewedLog(path, summary, tuple(reader.foreign_channels)))
    foreign = sorted({f.topic for v in viewed for f in v.foreign})
    for v in viewed:
        if v.foreign and not v.summary.counts:
            # nothing kflog could decode: let Rerun's MCAP importer decode what it knows
            rec.log_file_from_path(v.path)
    if foreign:
        rec.log(
            _paths.FOREIGN,
            rr.TextDocument(_foreign_text(viewed), media_type="text/markdown"),
            static=True,
        )
    rec.send_blueprint(build_blueprint([v.summary for v in viewed], foreign_topics=foreign))
    return viewed

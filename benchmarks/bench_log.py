"""Throughput and memory of kflog's log I/O against the plain ``mcap`` writer and reader.

Workloads (the same message bytes on both sides, up to kflog's 8-byte width/height
trailer on organised clouds):

- clouds: organised 640x480 clouds, float32 x, y, z + packed rgba (4.9 MB each);
- poses: ``EndEffectorPose`` messages (10 Hz log times), written as fast as possible.

"plain" is the single-threaded ``mcap.writer.Writer`` (zstd chunks) fed protobuf
messages built from the same arrays/values, at zstd level 3 (``mcap``'s own, which
calls ``zstandard.compress(data)``) and at level 1 (the same writer with that call
given level 1), and ``mcap.reader`` with the ``mcap_protobuf`` decoder reading the
same file (protobuf objects, no validation, no CRC check). Every kflog writer row is
compared with the plain writer at the same zstd level; kflog's default is threaded,
level 1. Reads are of the file kflog writes with its defaults. kflog's times include
encoding from pydantic models, validation on read, numpy arrays out, and ``close()``
(so "sustained", not just enqueueing).

Every method runs once per round, the methods of a workload interleaved within a
round so a change of machine load hits them alike; the table has medians over the
rounds. "messages/s" is wall clock; "CPU ms/message" is process CPU time summed over
all threads, which a busy shared machine distorts much less. Both ratios are
plain / kflog time (median time of plain over median time of kflog), so > 1 means
kflog is faster (or cheaper).

Usage::

    .venv/bin/python benchmarks/bench_log.py            # full table (~3-5 min)
    .venv/bin/python benchmarks/bench_log.py --quick    # smaller runs, 2 rounds
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from unittest import mock

import mcap.writer
import numpy as np
import zstandard
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud as PbPointCloud
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame as PbPoseInFrame
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

import schemas as s
from kflog.constants import Topic
from kflog.log import LogReader, LogWriter

H, W = 480, 640


def make_clouds(n_distinct: int, seed: int = 0) -> list[s.PointCloud]:
    """Organised clouds of a tilted plane with depth noise, a few invalid (NaN) pixels."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W]
    out = []
    for _ in range(n_distinct):
        z = 1.0 + 0.3 * u / W + 0.005 * rng.normal(size=(H, W))
        pts = np.stack([(u - W / 2) * z / 525.0, (v - H / 2) * z / 525.0, z], -1).reshape(-1, 3)
        pts[rng.random(H * W) < 0.02] = np.nan
        rgb = np.stack([u % 256, v % 256, (u + v) % 256, np.full_like(u, 255)], -1)
        out.append(s.PointCloud(points=pts, colors=rgb.reshape(-1, 4), width=W, height=H))
    return out


def _plain_cloud_bytes(c: s.PointCloud, t: int) -> bytes:
    buf = np.empty((c.points.shape[0], 16), np.uint8)
    buf[:, :12] = c.points.view(np.uint8).reshape(-1, 12)
    buf[:, 12:] = c.colors
    f32, u8 = PackedElementField.NumericType.FLOAT32, PackedElementField.NumericType.UINT8
    fields = [PackedElementField(name=n, offset=4 * i, type=f32) for i, n in enumerate("xyz")]
    fields += [
        PackedElementField(name=n, offset=12 + i, type=u8)
        for i, n in enumerate(("red", "green", "blue", "alpha"))
    ]
    pb = PbPointCloud(frame_id=c.frame_id, point_stride=16, fields=fields, data=buf.tobytes())
    pb.timestamp.FromNanoseconds(t)
    pb.pose.orientation.w = 1.0
    return pb.SerializeToString()


def _plain_pose_bytes(m: s.EndEffectorPose, t: int) -> bytes:
    pb = PbPoseInFrame(frame_id=m.frame_id)
    pb.timestamp.FromNanoseconds(t)
    p, q = m.pose.position, m.pose.orientation
    pb.pose.position.x, pb.pose.position.y, pb.pose.position.z = p
    o = pb.pose.orientation
    o.x, o.y, o.z, o.w = q
    return pb.SerializeToString()


class _ZstdAtLevel:
    """Stands in for the ``zstandard`` module inside ``mcap.writer``: compress at ``level``."""

    def __init__(self, level: int) -> None:
        self.level = level

    def compress(self, data: bytes) -> bytes:
        return zstandard.compress(data, self.level)


def plain_write(
    path: Path, topic: str, msgs: list, n: int, pb_cls, encode: Callable, level: int = 3
) -> None:
    """The plain single-threaded mcap+zstd writer writes ``n`` messages at zstd ``level``."""
    with (
        mock.patch.object(mcap.writer, "zstandard", _ZstdAtLevel(level)),
        open(path, "wb") as fh,
    ):
        w = McapWriter(fh, chunk_size=4 << 20, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema(
            pb_cls.DESCRIPTOR.full_name, "protobuf",
            build_file_descriptor_set(pb_cls).SerializeToString(),
        )
        cid = w.register_channel(topic, "protobuf", sid)
        for i in range(n):
            t = i * 100_000_000
            w.add_message(cid, t, encode(msgs[i % len(msgs)], t), t)
        w.finish()


def kflog_write(
    path: Path, topic: str, msgs: list, n: int, threaded: bool = True, level: int = 1,
    compress_threads: int = 0,
) -> None:
    """LogWriter writes ``n`` messages and closes (fsync on, as by default)."""
    with LogWriter(
        path, threaded=threaded, compression_level=level, compress_threads=compress_threads,
        overwrite=True,
    ) as w:
        for i in range(n):
            w.write(topic, msgs[i % len(msgs)], i * 100_000_000)


def plain_read(path: Path) -> None:
    """mcap's reader + the mcap_protobuf decoder over every message."""
    with open(path, "rb") as fh:
        for _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            pass


def kflog_read(path: Path, verify_crcs: bool = True) -> None:
    """LogReader decodes and validates every message."""
    for _ in LogReader(path, verify_crcs=verify_crcs).messages():
        pass


def _median_times(methods: dict[str, Callable[[], None]], rounds: int) -> dict[str, tuple]:
    """Median wall-clock and CPU (all threads) seconds of each method, interleaved."""
    walls: dict[str, list[float]] = {k: [] for k in methods}
    cpus: dict[str, list[float]] = {k: [] for k in methods}
    for _ in range(rounds):
        for name, fn in methods.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            walls[name].append(time.perf_counter() - w0)
            cpus[name].append(time.process_time() - c0)
    return {k: (statistics.median(walls[k]), statistics.median(cpus[k])) for k in methods}


Row = tuple[str, str, float, float, float, float, str]


def throughput_rows(tmp: Path, quick: bool) -> list[Row]:
    """(workload, method, messages/s, ratio, CPU ms/message, CPU ratio, file MB) rows."""
    rows = []
    n_cloud = 30 if quick else 90
    n_pose = 5_000 if quick else 20_000
    rounds = 2 if quick else 5
    pose = [
        s.EndEffectorPose(pose=s.Pose(position=[0.1 * i, 0.2, 0.3], orientation=[0, 0, 0, 1]))
        for i in range(10)
    ]
    work = [
        ("clouds 640x480", Topic.OBJECT_CLOUD, make_clouds(4), n_cloud, PbPointCloud,
         _plain_cloud_bytes),
        ("poses", Topic.EE_POSE, pose, n_pose, PbPoseInFrame, _plain_pose_bytes),
    ]
    for w in work:
        rows += _workload_rows(tmp, rounds, *w)
    return rows


def _row(name: str, method: str, n: int, t: tuple, base: tuple, size: str = "") -> Row:
    return (name, method, n / t[0], base[0] / t[0], 1e3 * t[1] / n, base[1] / t[1], size)


#: (label, threaded, zstd level, compress threads) of the kflog writer rows; the first
#: is the default.
_KFLOG_WRITERS = (
    ("threaded, zstd 1: default", True, 1, 0),
    ("threaded + 2 zstd threads, zstd 1", True, 1, 2),
    ("caller's thread, zstd 1", False, 1, 0),
    ("threaded, zstd 3", True, 3, 0),
    ("caller's thread, zstd 3", False, 3, 0),
)


def _workload_rows(tmp, rounds, name, topic, msgs, n, pb_cls, enc) -> list[Row]:
    paths = {}

    def job(label: str, fn: Callable[[Path], None]) -> Callable[[], None]:
        paths[label] = tmp / f"{name}.{len(paths)}.mcap"
        return lambda: fn(paths[label])

    writers = {
        f"plain mcap+zstd {lv}": job(
            f"plain mcap+zstd {lv}",
            lambda p, lv=lv: plain_write(p, topic, msgs, n, pb_cls, enc, lv),
        )
        for lv in (3, 1)
    }
    for label, threaded, lv, ct in _KFLOG_WRITERS:
        writers[f"kflog ({label})"] = job(
            f"kflog ({label})",
            lambda p, th=threaded, lv=lv, ct=ct: kflog_write(p, topic, msgs, n, th, lv, ct),
        )
    times = _median_times(writers, rounds)
    rows = []
    for lv in (3, 1):
        base = times[f"plain mcap+zstd {lv}"]
        rows.append(_row(name, f"write: plain mcap+zstd {lv}", n, base, base,
                         _mb(paths[f"plain mcap+zstd {lv}"])))
        for label, _, level, _ in _KFLOG_WRITERS:
            if level == lv:
                key = f"kflog ({label})"
                rows.append(_row(name, f"write: {key} vs plain zstd {lv}", n, times[key], base,
                                 _mb(paths[key])))
    default = paths[f"kflog ({_KFLOG_WRITERS[0][0]})"]
    kflog_write(default, topic, msgs, n)  # the file every reader reads
    readers = {
        "plain mcap+protobuf": lambda: plain_read(default),
        "kflog (validated, CRC checked: default)": lambda: kflog_read(default),
        "kflog (validated, no CRC check)": lambda: kflog_read(default, False),
    }
    times = _median_times(readers, rounds)
    base = times["plain mcap+protobuf"]
    rows += [_row(name, f"read: {k}", n, t, base) for k, t in times.items()]
    return rows


def _mb(path: Path) -> str:
    return f"{path.stat().st_size / 1e6:,.1f}"


_CHILD = """
import sys
from pathlib import Path
sys.path.insert(0, {here!r})
import bench_log as b
from kflog.log import LogReader, LogWriter
mode, n = sys.argv[1], int(sys.argv[2])
clouds = b.make_clouds(2)
path = Path({path!r})
if mode == "write":
    with LogWriter(path, overwrite=True) as w:
        for i in range(n):
            w.write("/camera/object_cloud", clouds[i % 2], i * 100_000_000)
else:
    for _ in LogReader(path).messages():
        pass
# VmHWM: this process's peak RSS (ru_maxrss would include the forking parent's).
print([ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0].split()[1])
"""


def memory_rows(tmp: Path, quick: bool) -> list[tuple[int, float, float]]:
    """(clouds in the log, peak RSS MB writing, peak RSS MB reading) per log length."""
    rows = []
    here = str(Path(__file__).resolve().parent)
    for n in (10, 40) if quick else (10, 40, 160):
        path = tmp / f"mem{n}.mcap"
        code = _CHILD.format(here=here, path=str(path))
        peaks = []
        for mode in ("write", "read"):
            out = subprocess.run(
                [sys.executable, "-c", code, mode, str(n)], capture_output=True, text=True,
                check=True,
            ).stdout
            peaks.append(int(out.split()[-1]) / 1024)
        rows.append((n, peaks[0], peaks[1]))
        path.unlink()
    return rows


def main() -> int:
    """Run the benchmark and print markdown tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer messages, one repeat")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        load0 = os.getloadavg()[0]
        rows = throughput_rows(tmp, args.quick)
        print(f"load average (1 min) before / after: {load0:.1f} / {os.getloadavg()[0]:.1f} "
              f"on {os.cpu_count()} cores\n")
        print("| workload | method | messages/s | ratio vs plain | CPU ms/message | CPU ratio "
              "| file MB |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for name, method, rate, ratio, cpu, cpu_ratio, size in rows:
            print(f"| {name} | {method} | {rate:,.1f} | {ratio:.2f}x | {cpu:.3f} | "
                  f"{cpu_ratio:.2f}x | {size} |")
        print()
        print("| clouds in log | log size | peak RSS writing | peak RSS reading |")
        print("|---:|---:|---:|---:|")
        for n, w_mb, r_mb in memory_rows(tmp, args.quick):
            print(f"| {n} | {n * 4.9:.0f} MB raw | {w_mb:.0f} MB | {r_mb:.0f} MB |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

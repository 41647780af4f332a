"""Throughput and memory of kflog's log I/O against the plain ``mcap`` writer and reader.

Workloads (the same message bytes on both sides, up to kflog's 8-byte width/height
trailer on organised clouds):

- clouds: organised 640x480 clouds, float32 x, y, z + packed rgba (4.9 MB each);
- poses: ``EndEffectorPose`` messages (10 Hz log times), written as fast as possible.

"plain" is the single-threaded ``mcap.writer.Writer`` (zstd chunks) fed protobuf
messages built from the same arrays/values, and ``mcap.reader`` with the
``mcap_protobuf`` decoder reading the same file (protobuf objects, no validation).
kflog's times include encoding from pydantic models, validation on read, numpy
arrays out, and ``close()`` (so "sustained", not just enqueueing).

"messages/s" is wall clock (best of 3); "CPU ms/message" is process CPU time summed
over all threads (best of 3), which a busy shared machine distorts much less. Both
ratios are plain / kflog time, so > 1 means kflog is faster (or cheaper).

Usage::

    .venv/bin/python benchmarks/bench_log.py            # full table (~1-2 min)
    .venv/bin/python benchmarks/bench_log.py --quick    # smaller runs
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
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


def plain_write(path: Path, topic: str, msgs: list, n: int, pb_cls, encode: Callable) -> None:
    """The plain single-threaded mcap+zstd writer writes ``n`` messages."""
    with open(path, "wb") as fh:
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
    path: Path, topic: str, msgs: list, n: int, threaded: bool, level: int = 3
) -> None:
    """LogWriter writes ``n`` messages and closes (fsync on, as by default)."""
    with LogWriter(path, threaded=threaded, compression_level=level) as w:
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


def _best(fn: Callable[[], None], repeat: int) -> tuple[float, float]:
    """Smallest wall-clock and smallest CPU (all threads) seconds over ``repeat`` runs."""
    walls, cpus = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


Row = tuple[str, str, float, float, float, float, str]


def throughput_rows(tmp: Path, quick: bool) -> list[Row]:
    """(workload, method, messages/s, ratio, CPU ms/message, CPU ratio) rows."""
    rows = []
    n_cloud = 30 if quick else 90
    n_pose = 5_000 if quick else 20_000
    repeat = 1 if quick else 3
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
        rows += _workload_rows(tmp, repeat, *w)
    return rows


def _row(name: str, method: str, n: int, t: tuple, base: tuple, path: Path | None = None) -> Row:
    size = f"{path.stat().st_size / 1e6:,.1f}" if path is not None else ""
    return (name, method, n / t[0], base[0] / t[0], 1e3 * t[1] / n, base[1] / t[1], size)


def _workload_rows(tmp, repeat, name, topic, msgs, n, pb_cls, enc) -> list[Row]:
    p_plain, p_kflog = tmp / f"{name}.plain.mcap", tmp / f"{name}.kflog.mcap"
    base = _best(lambda: plain_write(p_plain, topic, msgs, n, pb_cls, enc), repeat)
    rows = [_row(name, "write: plain mcap+zstd", n, base, base, p_plain)]
    for threaded, level in ((True, 1), (True, 3), (False, 3)):
        t = _best(lambda th=threaded, lv=level: kflog_write(p_kflog, topic, msgs, n, th, lv),
                  repeat)
        label = "threaded" if threaded else "caller's thread"
        rows.append(_row(name, f"write: kflog ({label}, zstd {level})", n, t, base, p_kflog))
    base = _best(lambda: plain_read(p_kflog), repeat)
    rows.append(_row(name, "read: plain mcap+protobuf", n, base, base))
    for crc in (True, False):
        t = _best(lambda c=crc: kflog_read(p_kflog, c), repeat)
        label = "validated" + ("" if crc else ", no CRC check")
        rows.append(_row(name, f"read: kflog ({label})", n, t, base))
    return rows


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
    with LogWriter(path) as w:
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

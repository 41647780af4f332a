"""Fuzzing ``kflog import ros2`` with real rosbag2 bags (MCAP and sqlite3).

Each example writes a small bag of one demonstration with the ``rosbags`` writer, as a
lab's recorder would: ``/tf_static`` (base -> tag, base -> cam), ``/tf`` (base -> arm at
10 Hz, arm -> hand), a PointCloud2 topic of a box on a table (5 Hz), a keyframe topic and
a JointState topic; then one part of it is varied by hypothesis: the cloud's layout
(field order, offsets, point_step, datatypes, endianness, NaN/inf points, height, width
and row_step that disagree with the data, empty and truncated clouds), the tf tree
(missing parents, cycles, 1e300 and NaN translations, non-unit quaternions, repeated and
out-of-order stamps), the keyframe topic (its type, repeated, out-of-order, zero or
missing stamps), the joint states, or the bag's files themselves (bit flips,
truncation).

Every import must end in a log that ``kflog learn`` reads, or in a
:class:`kflog.errors.KflogError` naming the bag (the CLI: exit status 1 and one
``kflog import: error:`` line); never another exception, a warning other than
:class:`kflog.errors.DataWarning`, or a hang (each import runs under an alarm). The bag's
files keep their bytes, and a refused import leaves nothing in the output folder (no
empty log, ``.part`` or ``.partial``). Hypothesis runs derandomized with a bounded
number of examples (88 fuzzed imports) and no database; the file takes about 28 s of
CPU. ``KFLOG_FUZZ_SCALE`` and ``KFLOG_FUZZ_MESSAGES`` (below) are for deeper searches.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import signal
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from kflog.app.cli import main
from kflog.errors import DataWarning, KflogError
from kflog.ros2 import ImportConfig, ImportOptions, import_bag
from kflog.ros2.bag import typestore
from kflog.ros2.pointcloud2 import DATATYPES
from kflog.skill.demos import read_demonstration

T = typestore()
S = 1_000_000_000
EPOCH = 1_700_000_000 * S
#: The demonstration: 2 s, keyframes at these seconds, tf at 10 Hz, clouds at 5 Hz.
DURATION_S = 2.0
KEYFRAMES_S = (0.4, 1.0, 1.6)
TF_HZ, CLOUD_HZ = 10, 5
CLOUD_TOPIC, KEYFRAME_TOPIC, JOINT_TOPIC = "/points", "/keyframe", "/joint_states"
EE_TOPIC, POSE_STAMPED = "/ee_pose", "geometry_msgs/msg/PoseStamped"
KEYFRAME_MSGTYPES = {"header": "std_msgs/msg/Header", "pose": POSE_STAMPED,
                     "empty": "std_msgs/msg/Empty", "bool": "std_msgs/msg/Bool",
                     "string": "std_msgs/msg/String", "joy": "sensor_msgs/msg/Joy"}
KEYFRAME_TYPES = list(KEYFRAME_MSGTYPES)
#: Seconds one import may take before it counts as a hang (a normal one takes 0.1-1 s).
HANG_S = 60


#: ``KFLOG_FUZZ_SCALE=20 pytest tests/test_fuzz_ros2.py``: 20 times the examples, for a
#: deeper search than ``make test``'s (still derandomized).
SCALE = max(1, int(os.environ.get("KFLOG_FUZZ_SCALE", "1")))
#: ``KFLOG_FUZZ_MESSAGES=FILE``: append every refusal's message to FILE (bag path as
#: ``BAG``), to read what users would be told.
MESSAGES = os.environ.get("KFLOG_FUZZ_MESSAGES", "")


def fuzz(n: int, deadline_ms: int = 20_000) -> settings:
    """Hypothesis settings of this file: derandomized, ``n`` examples (times
    :data:`SCALE`), no database, and no explain phase (which re-runs a failing case a
    hundred times)."""
    return settings(max_examples=n * SCALE, deadline=deadline_ms, derandomize=True,
                    database=None,
                    phases=[Phase.explicit, Phase.generate, Phase.shrink],
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ----------------------------------------------------------------- messages
def _time(sec: int, nanosec: int) -> Any:
    return T.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _split(ns: int) -> tuple[int, int]:
    return ns // S, ns % S


def _header(stamp: tuple[int, int], frame: str) -> Any:
    return T.types["std_msgs/msg/Header"](stamp=_time(*stamp), frame_id=frame)


def _transform(stamp: tuple[int, int], parent: str, child: str, p: tuple, q: tuple) -> Any:
    t = T.types
    return t["geometry_msgs/msg/TransformStamped"](
        header=_header(stamp, parent), child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
            rotation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def _pose_stamped(stamp: tuple[int, int], frame: str, p: tuple, q: tuple) -> Any:
    t = T.types
    return t["geometry_msgs/msg/PoseStamped"](
        header=_header(stamp, frame), pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def _scene() -> np.ndarray:
    """A 0.1 m box standing on a table (z = 0), in the object frame: (n, 3), n = 468."""
    g = np.mgrid[-0.12:0.24:0.02, -0.14:0.14:0.02].reshape(2, -1).T
    table = np.c_[g, np.zeros(len(g))]
    b = np.mgrid[0:0.1:0.01, 0:0.1:0.01].reshape(2, -1).T
    box = np.concatenate([np.c_[b, np.full(len(b), 0.1)], np.c_[b[:, 0], np.zeros(len(b)),
                                                                   b[:, 1]],
                          np.c_[np.zeros(len(b)), b]])
    pts = np.concatenate([table, box])
    return pts[: len(pts) // 12 * 12]


SCENE = _scene()
IDENTITY = (0.0, 0.0, 0.0, 1.0)
#: Where the object (tag) and camera frames are in the base frame; the camera looks at
#: the scene with the identity rotation, so its points are the object frame's + 0.
TAG_IN_BASE = (0.5, 0.0, 0.0)


def _hand_in_base(i: int) -> tuple[float, float, float]:
    return (0.5 + 0.1 * np.cos(i / 10), 0.02 * i / 20, 0.3 - 0.005 * i)


# ----------------------------------------------------------------- a bag as data
#: A bag plan: messages as plain data, varied by the strategies below, then written.
Plan = dict[str, Any]


def base_plan(storage: str = "mcap", keyframes: str = "header") -> Plan:
    """The valid demonstration every strategy starts from."""
    at = dict(recv=EPOCH, stamp=_split(EPOCH))
    static = [dict(at, parent="base", child="tag", p=TAG_IN_BASE, q=IDENTITY),
              dict(at, parent="base", child="cam", p=TAG_IN_BASE, q=IDENTITY),
              dict(at, parent="arm", child="hand", p=(0.0, 0.0, 0.1), q=IDENTITY)]
    n_tf = int(DURATION_S * TF_HZ) + 1
    dynamic = [dict(recv=EPOCH + i * S // TF_HZ, stamp=_split(EPOCH + i * S // TF_HZ),
                    parent="base", child="arm", p=_hand_in_base(i), q=IDENTITY)
               for i in range(n_tf)]
    n_clouds = int(DURATION_S * CLOUD_HZ) + 1
    clouds = [dict(recv=EPOCH + i * S // CLOUD_HZ + 1000,
                   stamp=_split(EPOCH + i * S // CLOUD_HZ)) for i in range(n_clouds)]
    marks = [dict(recv=EPOCH + int(k * S) + 2000, stamp=_split(EPOCH + int(k * S)),
                  press=True, frame="base", p=_hand_in_base(int(k * TF_HZ)), q=IDENTITY)
             for k in KEYFRAMES_S]
    if keyframes in ("joy", "bool"):  # a button's release (Joy: a press is 0 -> 1)
        marks += [dict(m, recv=m["recv"] + S // 10, stamp=_split(EPOCH + int(k * S) + S // 10),
                       press=False) for m, k in zip(marks, KEYFRAMES_S, strict=True)]
        marks.sort(key=lambda m: m["recv"])
    joints = [dict(recv=EPOCH + i * S // TF_HZ + 500, stamp=_split(EPOCH + i * S // TF_HZ),
                   names=["j1", "j2"], position=[0.1 * i, -0.2], velocity=[0.0, 0.0],
                   effort=[]) for i in range(n_tf)]
    return dict(storage=storage, single_file=False, static=static, static_topic="/tf_static",
                dynamic=dynamic, extra_tf=[], clouds=clouds, cloud=dict(CLEAN_CLOUD),
                keyframe_type=keyframes, marks=marks, joy_buttons=4, button=1,
                joints=joints, joint_type="sensor_msgs/msg/JointState",
                topics_absent=[], object_cloud_hz=2.0, ee_topic=False)


#: The clean cloud layout: x, y, z float32 then an rgb float32, point_step 16.
CLEAN_CLOUD = dict(fields=[("x", 7), ("y", 7), ("z", 7), ("rgb", 7)], gaps=[0, 0, 0, 0],
                   tail=0, height=1, bad_fraction=0.0, bad_value=float("nan"),
                   big_endian=False, mutations=[], which="all", frame="cam", seed=0)

SIZES = {d: np.dtype(v).itemsize for d, v in DATATYPES.items()}


def _cloud_message(spec: dict, stamp: tuple[int, int]) -> Any:
    """A PointCloud2 of the scene in the layout ``spec``, then its mutations applied to
    what the header declares (the data keeps the real layout)."""
    rng = np.random.default_rng(spec["seed"])
    pts = SCENE.copy()
    n = len(pts)
    k = int(round(spec["bad_fraction"] * n))
    if k:
        rows = rng.choice(n, k, replace=False)
        pts[rows, rng.integers(0, 3, k)] = spec["bad_value"]
    end = ">" if spec["big_endian"] else "<"
    offsets, off = [], 0
    for (_, dt), gap in zip(spec["fields"], spec["gaps"], strict=True):
        off += gap
        offsets.append(off)
        off += SIZES.get(dt, 1)
    step = off + spec["tail"]
    buf = np.zeros((n, step), np.uint8)
    for (name, dt), o in zip(spec["fields"], offsets, strict=True):
        fmt = end + DATATYPES.get(dt, "u1")
        if name in "xyz":
            with np.errstate(invalid="ignore", over="ignore"):
                vals = pts[:, "xyz".index(name)].astype(fmt)
        else:
            vals = rng.integers(0, 256, (n, SIZES.get(dt, 1)), dtype=np.uint8).view(fmt)
        buf[:, o:o + SIZES.get(dt, 1)] = np.asarray(vals).view(np.uint8).reshape(n, -1)
    height = spec["height"]
    width = n // height
    pf = T.types["sensor_msgs/msg/PointField"]
    fields = [[name, o, dt, 1] for (name, dt), o in zip(spec["fields"], offsets, strict=True)]
    decl = dict(width=width, height=height, point_step=step, row_step=width * step)
    pad = 0
    data = buf.reshape(-1)
    for m, v in spec["mutations"]:
        i = v % len(fields) if fields else 0
        if m == "width+":
            decl["width"] += 1 + v
        elif m == "height+":
            decl["height"] += 1 + v % 3
        elif m == "huge":
            decl["width"] = decl["height"] = 2**32 - 1
        elif m == "row_step-":
            decl["row_step"] = max(decl["row_step"] - 1 - v, 0)
        elif m == "row_step+pad" and not pad:
            pad = 1 + v % 16
            decl["row_step"] += pad
            data = np.concatenate([buf.reshape(height, -1), np.full((height, pad), 0xEE,
                                                                    np.uint8)], axis=1)
            data = data.reshape(-1)
        elif m == "row_step+":
            decl["row_step"] += 1 + v
        elif m == "row_step0":
            decl["row_step"] = 0
        elif m == "point_step-":
            decl["point_step"] = max(decl["point_step"] - 1 - v % 8, 0)
        elif m == "point_step+":
            decl["point_step"] += 1 + v % 8
        elif m == "point_step0":
            decl["point_step"] = 0
        elif m == "empty":
            decl.update(width=0, height=v % 2, row_step=0)
            data = data[:0]
        elif m == "no_data":
            data = data[:0]
        elif m == "truncate":
            data = data[: (len(data) * (v % 100)) // 100]
        elif m == "offset" and fields:
            fields[i][1] = v % (2 * step + 8)
        elif m == "count" and fields:
            fields[i][3] = (0, 2, 3, 2**32 - 1)[v % 4]
        elif m == "datatype" and fields:
            fields[i][2] = v % 256
        elif m == "duplicate" and fields:
            fields.append([fields[i][0], (fields[i][1] + 4) % step, fields[i][2], 1])
        elif m == "rename" and fields:
            fields[i][0] = ("X", "", "x ", "\u00e9", "x\n")[v % 5]
        elif m == "no_fields":
            fields = []
    return T.types["sensor_msgs/msg/PointCloud2"](
        header=_header(stamp, spec["frame"]), height=decl["height"], width=decl["width"],
        fields=[pf(name=nm, offset=o, datatype=dt, count=c) for nm, o, dt, c in fields],
        is_bigendian=spec["big_endian"], point_step=decl["point_step"],
        row_step=decl["row_step"], data=np.ascontiguousarray(data, dtype=np.uint8),
        is_dense=False)


def _mark_message(plan: Plan, mark: dict) -> tuple[str, Any]:
    kind = plan["keyframe_type"]
    t = T.types
    if kind == "header":
        return "std_msgs/msg/Header", _header(mark["stamp"], "base")
    if kind == "pose":
        return "geometry_msgs/msg/PoseStamped", _pose_stamped(mark["stamp"], mark["frame"],
                                                             mark["p"], mark["q"])
    if kind == "empty":
        return "std_msgs/msg/Empty", t["std_msgs/msg/Empty"]()
    if kind == "bool":
        return "std_msgs/msg/Bool", t["std_msgs/msg/Bool"](data=bool(mark["press"]))
    if kind == "string":
        return "std_msgs/msg/String", t["std_msgs/msg/String"](data="keyframe")
    if kind == "joy":
        buttons = np.zeros(plan["joy_buttons"], dtype=np.int32)
        if plan["joy_buttons"]:
            buttons[plan["button"] % plan["joy_buttons"]] = int(mark["press"])
        return "sensor_msgs/msg/Joy", t["sensor_msgs/msg/Joy"](
            header=_header(mark["stamp"], "joy"), axes=np.zeros(2, dtype=np.float32),
            buttons=buttons)
    raise AssertionError(kind)


def messages(plan: Plan) -> list[tuple[int, str, str, Any]]:
    """``(receive ns, topic, type, message)`` of a plan, in the order they are written."""
    out: list[tuple[int, str, str, Any]] = []
    tf = "tf2_msgs/msg/TFMessage"
    static = [_transform(e["stamp"], e["parent"], e["child"], e["p"], e["q"])
              for e in plan["static"]]
    out.append((EPOCH, plan["static_topic"], tf, T.types[tf](transforms=static)))
    for e in plan["dynamic"] if plan["ee_topic"] else ():  # the hand's pose, not /tf
        out.append((e["recv"], EE_TOPIC, POSE_STAMPED,
                    _pose_stamped(e["stamp"], e["parent"], e["p"], e["q"])))
    for e in [*([] if plan["ee_topic"] else plan["dynamic"]), *plan["extra_tf"]]:
        out.append((e["recv"], e.get("topic", "/tf"), tf, T.types[tf](transforms=[
            _transform(e["stamp"], e["parent"], e["child"], e["p"], e["q"])] if e["child"]
            is not None else [])))
    which = plan["cloud"]["which"]
    for i, c in enumerate(plan["clouds"]):
        mutated = which == "all" or (which == "middle" and i == len(plan["clouds"]) // 2) or (
            which == "first" and i == 0)
        spec = plan["cloud"] if mutated else CLEAN_CLOUD
        out.append((c["recv"], CLOUD_TOPIC, "sensor_msgs/msg/PointCloud2",
                    _cloud_message(spec, c["stamp"])))
    for m in plan["marks"]:
        msgtype, msg = _mark_message(plan, m)
        out.append((m["recv"], KEYFRAME_TOPIC, msgtype, msg))
    js = plan["joint_type"]
    for j in plan["joints"]:
        if js == "sensor_msgs/msg/JointState":
            msg = T.types[js](header=_header(j["stamp"], ""), name=list(j["names"]),
                              position=np.asarray(j["position"], dtype=np.float64),
                              velocity=np.asarray(j["velocity"], dtype=np.float64),
                              effort=np.asarray(j["effort"], dtype=np.float64))
        else:
            msg = T.types[js](data="j1")
        out.append((j["recv"], JOINT_TOPIC, js, msg))
    return [r for r in out if r[1] not in plan["topics_absent"]]


def write_bag(plan: Plan, path: Path) -> Path:
    """Write the plan as a rosbag2 bag at ``path`` (a folder); return what to import (the
    folder, or its single storage file)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(path, version=9, storage_plugin=StoragePlugin[plan["storage"].upper()]) as w:
        conns: dict[str, Any] = {}
        # topics the recorder subscribed to, with or without messages
        for topic, msgtype in ((KEYFRAME_TOPIC, KEYFRAME_MSGTYPES[plan["keyframe_type"]]),
                               (JOINT_TOPIC, plan["joint_type"])):
            if topic not in plan["topics_absent"]:
                conns[topic] = w.add_connection(topic, msgtype, typestore=T)
        for recv, topic, msgtype, msg in sorted(messages(plan), key=lambda r: r[0]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=T)
            w.write(conns[topic], recv, T.serialize_cdr(msg, msgtype))
    if plan["single_file"]:
        return next(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
    return path


def options(plan: Plan, **kw: Any) -> ImportOptions:
    """The import options of a plan (the flags a user would give)."""
    args: dict[str, Any] = dict(
        task="close-box-1", cloud_topic=CLOUD_TOPIC, keyframe_topic=KEYFRAME_TOPIC,
        object_frame="tag", ee_frame=None if plan["ee_topic"] else "hand",
        ee_topic=EE_TOPIC if plan["ee_topic"] else None, joint_states_topic=JOINT_TOPIC,
        keyframe_button=plan["button"] if plan["keyframe_type"] == "joy" else None,
        config=ImportConfig(object_cloud_hz=plan["object_cloud_hz"]))
    args.update(kw)
    return ImportOptions(**args)


def cli_args(plan: Plan, bags: list[Path], out: Path) -> list[str]:
    """``kflog import ros2`` with the plan's options."""
    argv = ["import", "ros2", *map(str, bags), "--out", str(out), "--task", "close-box-1",
            "--cloud-topic", CLOUD_TOPIC, "--keyframe-topic", KEYFRAME_TOPIC,
            "--object-frame", "tag", "--joint-states-topic", JOINT_TOPIC,
            *(["--ee-topic", EE_TOPIC] if plan["ee_topic"] else ["--ee-frame", "hand"])]
    if plan["keyframe_type"] == "joy":
        argv += ["--keyframe-button", str(plan["button"])]
    return argv


# ----------------------------------------------------------------- the checks
class Hang(BaseException):
    """An import that ran past :data:`HANG_S` (a BaseException, so that no ``except
    Exception`` in the importer turns it into an error message)."""


@contextlib.contextmanager
def no_hang(seconds: float = HANG_S) -> Iterator[None]:
    """Raise :class:`Hang` in the block after ``seconds`` (SIGALRM; main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def fire(signum: int, frame: object) -> None:
        raise Hang(f"the import ran for more than {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def digest(path: Path) -> str:
    """A hash of the names and bytes of every file of a bag: the files under ``path``, or
    for a single storage file, every file in its folder (so that a journal or lock file
    left beside it counts too)."""
    root = path.parent if path.is_file() else path
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        h.update(str(p.relative_to(root)).encode() + b"\0")
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@contextlib.contextmanager
def only_data_warnings() -> Iterator[list[warnings.WarningMessage]]:
    """Collect warnings; fail on any but DataWarning (e.g. numpy's overflow warnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught
    other = [f"{w.category.__name__}: {w.message}" for w in caught
             if not issubclass(w.category, DataWarning)]
    assert not other, other


def check_import(bag: Path, out_dir: Path, opts: ImportOptions) -> str:
    """Import ``bag`` with the library; return ``"imported"`` or ``"refused"``.

    A success writes a log ``kflog learn`` reads (one keyframe per result pose, finite
    poses, non-empty clouds) and nothing else; a refusal is a KflogError naming the bag
    and leaves the output folder empty. Either way the bag keeps its bytes.
    """
    before = digest(bag)
    out_dir.mkdir()
    log = out_dir / "demo.mcap"
    with only_data_warnings(), no_hang():
        try:
            result = import_bag(bag, log, opts)
        except KflogError as exc:
            msg = str(exc)
            assert str(bag) in msg, msg
            assert "\n" not in msg, msg  # one line
            assert "cannot import the bag (" not in msg, msg  # an unexpected exception
            assert sorted(out_dir.iterdir()) == [], (msg, sorted(out_dir.iterdir()))
            outcome = "refused"
            if MESSAGES:
                with open(MESSAGES, "a") as fh:
                    fh.write(msg.replace(str(bag), "BAG") + "\n")
        else:
            assert sorted(out_dir.iterdir()) == [log]
            demo = read_demonstration(log)
            assert len(demo.poses) == len(result.poses) >= 1
            assert np.isfinite(demo.poses).all()
            assert all(len(c) for c in demo.clouds)
            outcome = "imported"
    assert digest(bag) == before, "the import changed its input bag"
    return outcome


def check_cli(argv: list[str], bags: list[Path], out_dir: Path) -> tuple[int, list[str]]:
    """Run ``kflog import ros2``; return the exit status and its error lines.

    Exit status 0 or 1, stderr only ``kflog import: warning:`` and ``kflog import:
    error:`` lines (no traceback), one error line per refused bag naming it, and the bags
    keep their bytes.
    """
    before = [digest(b) for b in bags]
    err, out = io.StringIO(), io.StringIO()
    with only_data_warnings(), no_hang(), contextlib.redirect_stderr(err), \
            contextlib.redirect_stdout(out):
        code = main(argv)
    lines = err.getvalue().splitlines()
    assert code in (0, 1), (code, lines)
    errors = [ln for ln in lines if ln.startswith("kflog import: error: ")]
    assert all(ln.startswith(("kflog import: warning: ", "kflog import: error: "))
               for ln in lines), lines
    assert "Traceback" not in err.getvalue()
    assert not any("cannot import the bag (" in ln for ln in errors), errors
    assert (code == 1) == bool(errors), (code, lines)
    for ln in errors:
        assert any(str(b) in ln for b in bags), ln
    assert [digest(b) for b in bags] == before, "the import changed an input bag"
    left = {p.name for p in out_dir.iterdir()} if out_dir.exists() else set()
    assert not any(n.endswith((".part", ".partial")) for n in left), left
    return code, errors


# ----------------------------------------------------------------- strategies
STORAGE = st.sampled_from(["mcap", "sqlite3"])
#: The stream of segmented clouds costs 5 segmentations a bag: on in a quarter of cases.
CLOUD_HZ_OPTION = st.sampled_from([0.0, 0.0, 0.0, 2.0])
EXTRA_FIELDS = {"rgb": 7, "rgba": 6, "intensity": 7, "r": 2, "g": 2, "b": 2, "ring": 4,
                "time": 8}
XYZ_TYPES = st.sampled_from([7] * 8 + [8] * 3 + [1, 2, 3, 4, 5, 6])
CLOUD_MUTATIONS = ["width+", "height+", "huge", "row_step-", "row_step+pad", "row_step+",
                   "row_step0", "point_step-", "point_step+", "point_step0", "empty",
                   "no_data", "truncate", "offset", "count", "datatype", "duplicate",
                   "rename", "no_fields"]
BAD_FLOATS = st.sampled_from([float("nan"), float("inf"), float("-inf"), 1e300, -1e300,
                              1e38, 3.5e38, 100.5, -99.9, 5e-324, 0.0])


@st.composite
def cloud_specs(draw: st.DrawFn) -> dict:
    """A PointCloud2 layout and what is wrong with it (often nothing)."""
    extras = draw(st.lists(st.sampled_from(sorted(EXTRA_FIELDS)), unique=True, max_size=3))
    xyz = draw(XYZ_TYPES)
    per_axis = draw(st.integers(0, 5)) == 0
    fields = [(c, draw(XYZ_TYPES) if per_axis else xyz) for c in "xyz"]
    fields += [(n, EXTRA_FIELDS[n]) for n in extras]
    fields = draw(st.permutations(fields))
    return dict(
        fields=fields, gaps=draw(st.lists(st.integers(0, 6), min_size=len(fields),
                                          max_size=len(fields))),
        tail=draw(st.integers(0, 12)), height=draw(st.sampled_from([1, 1, 2, 3, 4, 12])),
        bad_fraction=draw(st.sampled_from([0.0, 0.0, 0.05, 0.5, 1.0])),
        bad_value=draw(BAD_FLOATS), big_endian=draw(st.integers(0, 7)) == 0,
        mutations=draw(st.lists(st.tuples(st.sampled_from(CLOUD_MUTATIONS),
                                          st.integers(0, 2**16)), max_size=2)),
        which=draw(st.sampled_from(["all", "all", "middle", "first"])),
        frame=draw(st.sampled_from(["cam"] * 6 + ["", "/cam", "nowhere", "cam\x1b[2J"])),
        seed=draw(st.integers(0, 2**16)))


BAD_QUATS = st.sampled_from([(0.0, 0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 1.0),
                             (0.0, 0.0, 0.0, 2.0), (1e-8, 0.0, 0.0, 0.0),
                             (1e-12, 0.0, 0.0, 0.0), (5e-324, 0.0, 0.0, 0.0),
                             (1e300, 1e300, 1e300, 1e300), (1e200, 0.0, 0.0, 0.0),
                             (float("inf"), 0.0, 0.0, 0.0), (0.3, 0.3, 0.3, 0.3),
                             (-0.0, -0.0, -0.0, -1.0)])
TF_MUTATIONS = ["drop", "orphan", "cycle", "two_parents", "both_topics", "translation",
                "rotation", "repeat_stamp", "repeat_exactly", "reverse", "zero_stamp",
                "extreme_stamp", "slash", "single", "short", "no_dynamic", "empty_message",
                "control_name", "static_on_tf"]
EDGES = ["tag", "cam", "hand", "arm"]


def apply_tf(plan: Plan, mutations: list[tuple[str, str, int, float, tuple]]) -> None:
    """Vary the plan's tf tree (and the hand's poses) in place."""
    for m, edge, i, value, quat in mutations:
        dyn = plan["dynamic"]
        statics = {e["child"]: e for e in plan["static"]}
        target = statics.get(edge) or (dyn[i % len(dyn)] if dyn else None)
        if m == "drop":
            if edge in statics:
                plan["static"].remove(statics[edge])
            else:
                plan["dynamic"] = []
        elif m == "orphan" and target:
            target["parent"] = "nowhere"
        elif m == "cycle":
            plan["extra_tf"].append(dict(recv=EPOCH + 1, stamp=_split(EPOCH), parent=edge,
                                         child="base", p=(0.0, 0.0, 0.0), q=IDENTITY,
                                         topic="/tf_static"))
        elif m == "two_parents" and target:
            plan["extra_tf"].append(dict(target, recv=EPOCH + 3, parent="cam"))
        elif m == "both_topics" and target:
            topic = "/tf" if edge in statics else "/tf_static"
            plan["extra_tf"].append(dict(target, recv=EPOCH + 5, stamp=_split(EPOCH + 5),
                                         topic=topic))
        elif m == "translation" and target:
            p = list(target["p"])
            p[i % 3] = value
            target["p"] = tuple(p)
        elif m == "rotation" and target:
            target["q"] = quat
        elif m == "repeat_stamp" and len(dyn) > 1:
            dyn[i % (len(dyn) - 1) + 1]["stamp"] = dyn[i % (len(dyn) - 1)]["stamp"]
        elif m == "repeat_exactly" and dyn:
            dyn.append(dict(dyn[i % len(dyn)], recv=dyn[i % len(dyn)]["recv"] + 7))
        elif m == "reverse":
            recvs = [e["recv"] for e in dyn]
            for e, r in zip(dyn, reversed(recvs), strict=True):
                e["recv"] = r
        elif m == "zero_stamp" and dyn:
            dyn[i % len(dyn)]["stamp"] = (0, 0)
        elif m == "extreme_stamp" and dyn:
            dyn[i % len(dyn)]["stamp"] = [(-2**31, 0), (2**31 - 1, 2**32 - 1),
                                          (-1, 999_999_999), (0, 2**32 - 1)][i % 4]
        elif m == "slash":
            for e in [*plan["static"], *dyn]:
                e["parent"], e["child"] = "/" + e["parent"], "/" + e["child"]
        elif m == "single" and dyn:
            plan["dynamic"] = [dyn[i % len(dyn)]]
        elif m == "short":
            plan["dynamic"] = dyn[: 1 + i % max(len(dyn) - 1, 1)]
        elif m == "no_dynamic":
            plan["topics_absent"] += ["/tf", EE_TOPIC]
        elif m == "empty_message":
            plan["extra_tf"].append(dict(recv=EPOCH + 9, child=None))
        elif m == "control_name" and target:
            target["child" if i % 2 else "parent"] = ("a\nb", "\x1b[2J", "", " ")[i % 4]
        elif m == "static_on_tf":
            plan["static_topic"] = "/tf"


TF_CHANGES = st.lists(st.tuples(st.sampled_from(TF_MUTATIONS), st.sampled_from(EDGES),
                                st.integers(0, 100), BAD_FLOATS, BAD_QUATS),
                      min_size=1, max_size=3)

KEYFRAME_ANOMALIES = ["repeat_stamp", "duplicate", "reverse", "shuffle", "zero_stamp",
                      "negative_stamp", "huge_nsec", "far", "before", "at_the_ends",
                      "bad_position", "bad_quaternion", "frame", "drop", "drop_all",
                      "release", "many", "buttons", "button_option"]


def apply_keyframes(plan: Plan, anomalies: list[tuple[str, int, float, tuple]]) -> None:
    """Vary the plan's keyframe marks in place."""
    for a, i, value, quat in anomalies:
        marks = plan["marks"]
        m = marks[i % len(marks)] if marks else None
        if a == "repeat_stamp" and len(marks) > 1:
            marks[i % (len(marks) - 1) + 1]["stamp"] = marks[i % (len(marks) - 1)]["stamp"]
        elif a == "duplicate" and m:
            marks.append(dict(m, recv=m["recv"] + 11))
        elif a == "reverse":
            for mk, r in zip(marks, reversed([x["recv"] for x in marks]), strict=True):
                mk["recv"] = r
        elif a == "shuffle" and marks:
            stamps = [x["stamp"] for x in marks]
            for j, mk in enumerate(marks):
                mk["stamp"] = stamps[(j + i) % len(stamps)]
        elif a == "zero_stamp" and m:
            m["stamp"] = (0, 0)
        elif a == "negative_stamp" and m:
            m["stamp"] = (-5, 0)
        elif a == "huge_nsec" and m:
            m["stamp"] = (m["stamp"][0], 2**32 - 1)
        elif a == "far" and m:
            m["stamp"] = (m["stamp"][0] + 50, m["stamp"][1])
        elif a == "before" and m:
            m["stamp"] = _split(EPOCH - S)
        elif a == "at_the_ends" and m:
            m["stamp"] = _split(EPOCH + (0 if i % 2 else int(DURATION_S * S)))
        elif a == "bad_position" and m:
            m["p"] = (value, 0.0, 0.3)
        elif a == "bad_quaternion" and m:
            m["q"] = quat
        elif a == "frame" and m:
            m["frame"] = ("tag", "hand", "", "nowhere", "base\n")[i % 5]
        elif a == "drop" and m:
            marks.remove(m)
        elif a == "drop_all":
            marks.clear()
        elif a == "release" and m:
            m["press"] = False
        elif a == "many":
            marks += [dict(marks[0] if marks else base_plan()["marks"][0],
                           recv=EPOCH + S // 4 + j * S // 50,
                           stamp=_split(EPOCH + S // 4 + j * S // 50)) for j in range(20)]
        elif a == "buttons":
            plan["joy_buttons"] = (0, 1, 2)[i % 3]
        elif a == "button_option":
            plan["button"] = (0, 3, 7, 1023)[i % 4]


KEYFRAME_CHANGES = st.lists(st.tuples(st.sampled_from(KEYFRAME_ANOMALIES), st.integers(0, 100),
                                      BAD_FLOATS, BAD_QUATS), max_size=3)

JOINT_ANOMALIES = ["bad_position", "bad_velocity", "bad_effort", "fewer_positions",
                   "more_positions", "velocity_length", "repeat_names", "no_names",
                   "control_name", "zero_stamp", "repeat_stamp", "reverse", "far_stamp",
                   "no_messages", "one_message", "wrong_type", "absent"]


def apply_joints(plan: Plan, anomalies: list[tuple[str, int, float]]) -> None:
    """Vary the plan's joint states in place."""
    for a, i, value in anomalies:
        rows = plan["joints"]
        r = rows[i % len(rows)] if rows else None
        if a == "bad_position" and r:
            r["position"] = [value, *r["position"][1:]]
        elif a == "bad_velocity" and r:
            r["velocity"] = [value] * len(r["names"])
        elif a == "bad_effort" and r:
            r["effort"] = [value] * len(r["names"])
        elif a == "fewer_positions" and r:
            r["position"] = r["position"][:-1]
        elif a == "more_positions" and r:
            r["position"] = [*r["position"], 0.5]
        elif a == "velocity_length" and r:
            r["velocity"] = [0.0] * (len(r["names"]) + 1 + i % 2)
        elif a == "repeat_names":
            for row in rows:
                row["names"] = ["j1", "j1"]
        elif a == "no_names" and r:
            r.update(names=[], position=[], velocity=[], effort=[])
        elif a == "control_name" and r:
            r["names"] = ["j1\x1b[2J", "\n"]
        elif a == "zero_stamp" and r:
            r["stamp"] = (0, 0)
        elif a == "repeat_stamp" and len(rows) > 1:
            rows[i % (len(rows) - 1) + 1]["stamp"] = rows[i % (len(rows) - 1)]["stamp"]
        elif a == "reverse":
            for row, recv in zip(rows, reversed([x["recv"] for x in rows]), strict=True):
                row["recv"] = recv
        elif a == "far_stamp" and r:
            r["stamp"] = [(-2**31, 0), (2**31 - 1, 0), (1, 0)][i % 3]
        elif a == "no_messages":
            plan["joints"] = []
        elif a == "one_message" and r:
            plan["joints"] = [r]
        elif a == "wrong_type":
            plan["joint_type"] = "std_msgs/msg/String"
        elif a == "absent":
            plan["topics_absent"].append(JOINT_TOPIC)


JOINT_CHANGES = st.lists(st.tuples(st.sampled_from(JOINT_ANOMALIES), st.integers(0, 100),
                                   BAD_FLOATS), min_size=1, max_size=3)


@st.composite
def plans(draw: st.DrawFn, part: str | None = None, keyframes: str | None = None) -> Plan:
    """A bag plan with one part varied (``part``; drawn when None)."""
    part = part or draw(st.sampled_from(["cloud", "tf", "keyframes", "joints"]))
    kind = keyframes or draw(st.sampled_from(KEYFRAME_TYPES))
    plan = base_plan(draw(STORAGE), kind)
    plan["single_file"] = draw(st.integers(0, 3)) == 0
    plan["object_cloud_hz"] = draw(CLOUD_HZ_OPTION)
    if part == "cloud":
        plan["cloud"] = draw(cloud_specs())
    elif part == "tf":
        plan["ee_topic"] = draw(st.integers(0, 3)) == 0
        apply_tf(plan, draw(TF_CHANGES))
    elif part == "keyframes":
        apply_keyframes(plan, draw(KEYFRAME_CHANGES))
    else:
        apply_joints(plan, draw(JOINT_CHANGES))
    return plan


# ----------------------------------------------------------------- tests
def test_the_unvaried_bags_import(tmp_path):
    """The fuzz starts from valid input: each storage, keyframe type and end-effector
    source imports, and the logs have every keyframe and the object's cloud."""
    for i, kind in enumerate(KEYFRAME_TYPES):
        plan = base_plan(("mcap", "sqlite3")[i % 2], kind)
        plan["single_file"] = i % 3 == 1
        plan["ee_topic"] = i % 3 == 2
        bag = write_bag(plan, tmp_path / f"bag{i}")
        assert check_import(bag, tmp_path / f"out{i}", options(plan)) == "imported", kind
        demo = read_demonstration(tmp_path / f"out{i}" / "demo.mcap")
        assert len(demo.poses) == 3 and min(len(c) for c in demo.clouds) > 100


@fuzz(22)
@given(plan=plans("cloud"))
def test_fuzzed_pointcloud2_layouts(tmp_path_factory, plan):
    """Clouds in any layout, with NaN/inf points, sizes that disagree with the data,
    empty and truncated ones: imported or refused naming the bag and cloud topic."""
    tmp = tmp_path_factory.mktemp("cloud")
    outcome = check_import(write_bag(plan, tmp / "bag"), tmp / "out", options(plan))
    event(outcome)
    spec = plan["cloud"]
    if spec["which"] == "all" and spec["big_endian"]:
        assert outcome == "refused", "a big-endian cloud was imported"


@fuzz(22)
@given(plan=plans("tf"))
def test_fuzzed_tf_trees(tmp_path_factory, plan):
    """Missing parents, cycles, 1e300 / NaN / inf, non-unit quaternions, repeated and
    out-of-order stamps, stamps decades away, odd frame names."""
    tmp = tmp_path_factory.mktemp("tf")
    event(check_import(write_bag(plan, tmp / "bag"), tmp / "out", options(plan)))


@pytest.mark.parametrize("kind", KEYFRAME_TYPES)
@fuzz(3)
@given(data=st.data())
def test_fuzzed_keyframe_topics(tmp_path_factory, kind, data):
    """Each keyframe message type with repeated, out-of-order, zero, negative and missing
    stamps, marks outside the recording, bad PoseStamped poses, Joy buttons."""
    plan = data.draw(plans("keyframes", kind), label="plan")
    tmp = tmp_path_factory.mktemp("kf")
    event(check_import(write_bag(plan, tmp / "bag"), tmp / "out", options(plan)))


@fuzz(10)
@given(plan=plans("joints"))
def test_fuzzed_joint_states(tmp_path_factory, plan):
    """Joint states whose names and values disagree, NaN, odd stamps, a wrong type."""
    tmp = tmp_path_factory.mktemp("js")
    event(check_import(write_bag(plan, tmp / "bag"), tmp / "out", options(plan)))


#: Damage to one file of a bag: bit flips (at fractions of the file), a zeroed run, or a
#: truncation.
BAG_DAMAGE = st.tuples(
    st.sampled_from(["storage", "storage", "storage", "metadata"]),
    st.one_of(
        st.tuples(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)), min_size=1,
                           max_size=6), st.none(), st.none()),
        st.tuples(st.just([]), st.tuples(st.floats(0, 1), st.integers(1, 256)), st.none()),
        st.tuples(st.just([]), st.none(), st.floats(0, 1))))


def _damage(path: Path, flips: list, zero: tuple | None, keep: float | None) -> None:
    b = bytearray(path.read_bytes())
    n = len(b)
    for at, bit in flips:
        b[min(int(at * n), n - 1)] ^= 1 << bit
    if zero is not None:
        at = min(int(zero[0] * n), n - 1)
        b[at: at + zero[1]] = bytes(len(b[at: at + zero[1]]))
    if keep is not None:
        b = b[: int(keep * n)]
    path.write_bytes(bytes(b))


@fuzz(10)
@given(storage=STORAGE, single=st.booleans(), damage=BAG_DAMAGE)
def test_damaged_bag_files(tmp_path_factory, storage, single, damage):
    """Bit flips, zeroed runs and truncation of the storage file or metadata.yaml."""
    tmp = tmp_path_factory.mktemp("damaged")
    plan = base_plan(storage)
    plan["object_cloud_hz"] = 0.0
    bag = write_bag(plan, tmp / "bag")
    where, how = damage
    if where == "metadata":
        _damage(bag / "metadata.yaml", *how)
    else:
        target = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
        _damage(target, *how)
        bag = target if single else bag
    event(f"{storage} {where}: {check_import(bag, tmp / 'out', options(plan))}")


@fuzz(6)
@given(plan=plans())
def test_kflog_import_ros2_on_fuzzed_bags(tmp_path_factory, plan):
    """The command line: exit status 0 with the log, or 1 with one error line naming the
    bag; no traceback, nothing left in --out after a refusal."""
    tmp = tmp_path_factory.mktemp("cli")
    bag = write_bag(plan, tmp / "bag")
    out = tmp / "imported"
    code, errors = check_cli(cli_args(plan, [bag], out), [bag], out)
    assert len(errors) == code
    log = out / f"{bag.stem if bag.is_file() else bag.name}.mcap"
    if code == 0:
        assert sorted(out.iterdir()) == [log] and read_demonstration(log).poses.shape[0]
    else:
        assert not out.exists() or sorted(out.iterdir()) == []
    event(f"exit {code}")


def _bad_bags(tmp: Path) -> list[Path]:
    """Four bags the import refuses, each for another reason."""
    bad = []
    truncated = write_bag(base_plan("mcap"), tmp / "truncated")
    _damage(next(truncated.glob("*.mcap")), [], None, 0.5)
    bad.append(truncated)
    plan = base_plan("sqlite3")
    plan["cloud"] = dict(CLEAN_CLOUD, big_endian=True)
    bad.append(write_bag(plan, tmp / "big_endian"))
    plan = base_plan("mcap")
    apply_tf(plan, [("translation", "cam", 0, float("nan"), IDENTITY)])
    bad.append(write_bag(plan, tmp / "nan_tf"))
    plan = base_plan("sqlite3")
    apply_keyframes(plan, [("drop_all", 0, 0.0, IDENTITY)])
    bad.append(write_bag(plan, tmp / "no_keyframes"))
    return bad


def test_bad_bags_in_a_batch_stop_none_of_the_good_ones(tmp_path):
    good = [write_bag(base_plan(("mcap", "sqlite3")[i % 2]), tmp_path / f"good{i}")
            for i in range(3)]
    bad = _bad_bags(tmp_path)
    bags = [bad[0], good[0], bad[1], bad[2], good[1], bad[3], good[2]]
    out = tmp_path / "imported"
    code, errors = check_cli(cli_args(base_plan(), bags, out), bags, out)
    assert code == 1 and len(errors) == len(bad)
    for b, line in zip(bad, errors, strict=True):  # in the order of the bags
        assert str(b) in line
    assert sorted(p.name for p in out.iterdir()) == [f"{g.name}.mcap" for g in good]
    for g in good:
        assert len(read_demonstration(out / f"{g.name}.mcap").poses) == 3


# ----------------------------------------------------------------- what the fuzzing found
def test_a_tf_stamp_decades_away_is_refused_not_allocated(tmp_path):
    """One /tf sample stamped 1901 (sec = -2**31) made the 10 Hz end-effector stream span
    122 years: a 287 GiB allocation and a MemoryError traceback. Now refused, naming the
    edge and its stamps."""
    for i, stamp in enumerate([(-2**31, 0), (2**31 - 1, 0)]):
        plan = base_plan(("mcap", "sqlite3")[i])
        plan["dynamic"][i]["stamp"] = stamp
        bag = write_bag(plan, tmp_path / f"bag{i}")
        with pytest.raises(KflogError, match=r": /tf: the transforms 'base' -> 'arm' are stamped "
                           r"from t = .* s apart; one demonstration lasts at most 24 h"):
            import_bag(bag, tmp_path / f"out{i}.mcap", options(plan))
        assert not (tmp_path / f"out{i}.mcap").exists()
    plan = base_plan("mcap")  # the same through the PoseStamped end-effector topic
    plan["ee_topic"] = True
    plan["dynamic"][0]["stamp"] = (1, 0)
    bag = write_bag(plan, tmp_path / "ee")
    with pytest.raises(KflogError, match=r": /ee_pose: the transforms 'base' -> "
                       r"'ee_pose \(PoseStamped\)' are stamped from t = 1000000000 ns"):
        import_bag(bag, tmp_path / "ee.mcap", options(plan))


def test_a_bad_joint_state_names_the_field_not_pydantics_url(tmp_path):
    """The error quoted the last line of pydantic's message, its documentation link."""
    plan = base_plan("mcap")
    apply_joints(plan, [("bad_position", 3, float("nan"))])
    bag = write_bag(plan, tmp_path / "bag")
    with pytest.raises(KflogError) as exc:
        import_bag(bag, tmp_path / "out.mcap", options(plan))
    assert str(exc.value).endswith(": not a usable joint state (field positions.0: must be "
                                   "a finite number (got nan))")
    assert "pydantic" not in str(exc.value)


def test_joint_states_on_another_clock_are_left_out_with_a_warning(tmp_path):
    """A joint state stamped 1901 made the log's time origin negative: a pydantic
    ValidationError traceback from SessionInfo. Samples of the joint-state topic more
    than 24 h from the keyframes are now left out, and a warning counts them."""
    plan = base_plan("sqlite3")
    apply_joints(plan, [("far_stamp", 0, 0.0)])  # (-2**31 s, 0): 1901
    bag = write_bag(plan, tmp_path / "bag")
    with pytest.warns(DataWarning, match=r"/joint_states: 1 joint state\(s\) stamped more "
                      r"than 24 h from the keyframes or before 1970 \(the first at t = "
                      r"-2147483648000000000 ns"):
        result = import_bag(bag, tmp_path / "out.mcap", options(plan))
    assert result.time_origin_ns == EPOCH and len(result.warnings) == 1
    assert check_import(bag, tmp_path / "again", options(plan)) == "imported"


def test_keyframes_a_day_apart_are_refused(tmp_path):
    plan = base_plan("mcap")
    plan["marks"][-1]["stamp"] = _split(EPOCH + 30 * 3600 * S)
    bag = write_bag(plan, tmp_path / "bag")
    with pytest.raises(KflogError, match=r"/keyframe: the keyframes are stamped from t = "
                       r"1700000000400000000 ns .* 108000 s apart; one demonstration lasts at "
                       r"most 24 h"):
        import_bag(bag, tmp_path / "out.mcap", options(plan))


def test_a_quaternion_of_1e300_is_normalised_without_overflow(tmp_path):
    """The norm of (1e300, 1e300, 1e300, 1e300) overflowed (a RuntimeWarning, an error
    under ``filterwarnings = error``); it is the rotation (0.5, 0.5, 0.5, 0.5), as any
    non-zero finite quaternion is normalised, in /tf and in a PoseStamped keyframe."""
    plans_ = []
    for q in [(1e300,) * 4, (0.5,) * 4]:
        plan = base_plan("mcap", "pose")
        plan["static"][1]["q"] = q  # base -> cam
        plan["marks"][0]["q"] = q
        plans_.append(plan)
    poses = []
    for i, plan in enumerate(plans_):
        bag = write_bag(plan, tmp_path / f"bag{i}")
        with only_data_warnings():
            poses.append(import_bag(bag, tmp_path / f"out{i}.mcap", options(plan)).poses)
    np.testing.assert_allclose(poses[0], poses[1], atol=1e-12)


def test_errors_stay_on_one_line(tmp_path):
    """A damaged metadata.yaml gave rosbags' multi-line YAML error, and a frame or field
    name with a line break read from the bag split the message: each is one line now,
    names quoted where they need it."""
    plan = base_plan("mcap")
    bag = write_bag(plan, tmp_path / "yaml")
    meta = bag / "metadata.yaml"
    meta.write_bytes(meta.read_bytes()[:40] + b"\0" + meta.read_bytes()[41:])
    with pytest.raises(KflogError, match=r"yaml: cannot read the bag: Could not load YAML from "
                       r".*metadata.yaml: unacceptable character #x0000: special characters "
                       r"are not allowed in \"<unicode string>\", position 40$"):
        import_bag(bag, tmp_path / "out.mcap", options(plan))
    plan = base_plan("sqlite3")
    apply_tf(plan, [("control_name", "cam", 0, 0.0, IDENTITY)])  # 'a\nb' -> cam
    plan["cloud"] = dict(CLEAN_CLOUD, frame="nowhere")
    bag = write_bag(plan, tmp_path / "frames")
    with pytest.raises(KflogError, match=r"frame 'nowhere' is not in /tf or /tf_static; known "
                       r"frames: 'a\\nb', arm, base, cam, hand, tag \(the cloud on /points"):
        import_bag(bag, tmp_path / "out.mcap", options(plan))
    plan = base_plan("mcap")
    plan["cloud"] = dict(CLEAN_CLOUD, mutations=[("rename", 4)])  # field x is called 'x\n'
    bag = write_bag(plan, tmp_path / "fields")
    with pytest.raises(KflogError, match=r"the cloud has no x field\(s\); its fields are "
                       r"'x\\n' \(FLOAT32\), y \(FLOAT32\), z \(FLOAT32\), rgb \(FLOAT32\)$"):
        import_bag(bag, tmp_path / "out.mcap", options(plan))

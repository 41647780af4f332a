"""Fuzzing the inputs kflog reads (issue 17): skill files, ``--perturb``, command-line
numbers, and corrupted or truncated logs.

Every case must end in success or in a clear error: a :class:`kflog.errors.KflogError`
(``InputError``, ``LogFormatError`` ...) from the library, exit status 1 with a
``kflog <command>: error:`` line from the CLI, or argparse's exit status 2 with one
line. Never another exception, and never more than the deadline. Hypothesis runs
derandomized (the same examples on every run) with a bounded number of examples; the
file takes 10-40 s on the shared 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import schemas as s
from kflog.app.cli import _types as ty
from kflog.app.cli import build_parser, main
from kflog.constants import Topic
from kflog.errors import InputError, KflogError
from kflog.execution import MAX_PERTURBATION_M, parse_perturbations
from kflog.log import LogReader, LogWriter
from kflog.skill import load_skill, skill_from_json

SKILL = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())["skill"]
RAW = json.loads(SKILL)


def fuzz(n: int, deadline_ms: int = 2000):
    """Hypothesis settings of this file: derandomized, ``n`` examples, no database."""
    return settings(max_examples=n, deadline=deadline_ms, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ----------------------------------------------------------------- skill files
def _paths(node, prefix=()):
    """Every path into the JSON tree; long arrays contribute their first 3 entries only."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:3]):
            yield from _paths(v, (*prefix, i))


PATHS = [p for p in _paths(RAW) if p]

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20)
    | st.sampled_from([0, -1, 1e300, -1e300, 1e-300, "1", "", "../../etc/passwd"]),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8),
                                                                      children, max_size=3),
    max_leaves=8)


def _mutate(raw, path, op, value):
    raw = json.loads(json.dumps(raw))
    *parents, last = path
    node = raw
    for p in parents:
        node = node[p]
    if op == "delete":
        del node[last]
    elif op == "add" and isinstance(node, dict):
        node[f"unknown_{last}"] = value
    elif op == "scale" and isinstance(node[last], float | int) and not isinstance(node[last],
                                                                              bool):
        node[last] = node[last] * (value if isinstance(value, float) else 1e300)
    else:
        node[last] = value
    return raw


def _usable(skill) -> None:
    """A skill that loads can generate its trajectory and goal features."""
    traj = skill.trajectory()
    assert np.all(np.isfinite(traj.poses))
    assert np.all(np.isfinite(skill.goal_features(np.zeros((10, 3), np.float32))))


@fuzz(200)
@given(path=st.sampled_from(PATHS), op=st.sampled_from(["replace", "delete", "add", "scale"]),
       value=JSON_VALUES)
def test_a_mutated_skill_file_loads_or_is_refused_clearly(path, op, value):
    text = json.dumps(_mutate(RAW, path, op, value), allow_nan=True)
    try:
        skill = skill_from_json(text, source="fuzz.json")
    except InputError as e:
        assert str(e).startswith("fuzz.json: ")
        event("refused")
        return
    event("loaded")
    _usable(skill)


@fuzz(100)
@given(data=st.data())
def test_a_truncated_or_bit_flipped_skill_file_loads_or_is_refused(data):
    blob = bytearray(SKILL.encode())
    if data.draw(st.booleans(), label="truncate"):
        blob = blob[: data.draw(st.integers(0, len(blob) - 1), label="length")]
    for _ in range(data.draw(st.integers(1, 4), label="flips")):
        i = data.draw(st.integers(0, max(len(blob) - 1, 0)), label="at")
        if blob:
            blob[i] ^= 1 << data.draw(st.integers(0, 7), label="bit")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "skill.json"
        path.write_bytes(bytes(blob))
        try:
            skill = load_skill(path)
        except InputError as e:
            assert str(e).startswith(str(path))
            event("refused")
            return
    event("loaded")
    _usable(skill)


# ----------------------------------------------------------------- --perturb
PERTURB_ALPHABET = "0123456789.,;:-+e naifNIpr"


@fuzz(300, 500)
@given(text=st.text(PERTURB_ALPHABET, max_size=40) | st.text(max_size=20)
       | st.lists(st.tuples(st.integers(-3, 1200), st.lists(st.floats(), min_size=2,
                                                            max_size=4)), max_size=4).map(
           lambda items: ";".join(f"{k}:{','.join(map(str, v))}" for k, v in items)))
def test_perturb_strings_parse_to_bounded_offsets_or_are_refused(text):
    try:
        out = parse_perturbations(text)
    except InputError as e:
        assert str(e).startswith("--perturb")
        return
    for k, off in out.items():
        assert 0 <= k < 1000 and off.shape == (3,)
        assert np.all(np.isfinite(off)) and np.linalg.norm(off) <= MAX_PERTURBATION_M


# ----------------------------------------------------------------- CLI numbers
def _numeric_options() -> list[tuple[str, str, object]]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [(name, a.option_strings[0], a.type) for name, p in sorted(sub.choices.items())
            for a in p._actions
            if a.option_strings and getattr(a.type, "__module__", "") == ty.__name__]


OPTIONS = _numeric_options()
NUMBER_TEXT = (st.integers(-(2**65), 2**65).map(str) | st.floats().map(repr)
               | st.text("0123456789-+.eEinfaINF_ x", max_size=12))


@fuzz(400, 500)
@given(option=st.sampled_from(OPTIONS), text=NUMBER_TEXT)
def test_every_numeric_option_gives_a_bounded_value_or_a_message(option, text):
    _, _, parse = option
    try:
        value = parse(text)
    except argparse.ArgumentTypeError as e:
        assert "must be" in str(e) and repr(text) in str(e)
        return
    assert isinstance(value, int | float) and math.isfinite(value)
    if isinstance(value, int):
        assert abs(value) <= ty.MAX_SEED


@fuzz(25, 2000)
@given(option=st.sampled_from([o for o in OPTIONS if o[0] in ("improve", "record")]),
       text=NUMBER_TEXT)
def test_bad_numbers_stop_the_command_line_with_one_message(option, text):
    command, flag, parse = option
    try:
        parse(text)
    except argparse.ArgumentTypeError:
        pass
    else:
        assume(False)  # only bad values: good ones would start the command
    required = {"improve": ["s.json", "--task", "close-box-1", "--out", "o.mcap"],
                "record": ["--task", "close-box-1"]}[command]
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([command, *required, f"{flag}={text}"])
    assert exc.value.code == 2


# ----------------------------------------------------------------- logs
def _cloud(angle: float, rng: np.random.Generator) -> np.ndarray:
    body = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], (150, 3))
    u, v = rng.uniform(0, 0.2, 100), rng.uniform(-0.1, 0.1, 100)
    lid = np.stack([0.1 - u * np.cos(angle), v, 0.1 + u * np.sin(angle)], axis=1)
    return np.concatenate([body, lid]).astype(np.float32)


def _write_demo(path: Path, seed: int) -> None:
    """A small real demonstration log: 4 keyframes and their clouds, 10 Hz poses."""
    rng = np.random.default_rng(seed)
    session = s.SessionInfo(task="close-box-1", object_name="box", teacher="expert",
                            software_version="test", seed=seed)
    base = np.array([[0.2, 0, 0.35], [0.05, 0, 0.3], [-0.02, 0, 0.22], [-0.05, 0, 0.13]])
    with LogWriter(path, session=session, threaded=False, fsync=False) as w:
        for i, (p, a) in enumerate(zip(base, np.linspace(np.pi / 2, 0, 4), strict=True)):
            t = (i + 1) * 1_000_000_000
            pose = s.Pose(position=(p + rng.normal(0, 0.005, 3)).tolist(),
                          orientation=[1.0, 0, 0, 0])
            w.write(Topic.EE_POSE, s.EndEffectorPose(pose=pose), t - 50_000_000)
            w.write(Topic.KEYFRAME, s.Keyframe(index=i, pose=pose, label=f"k{i}"), t)
            w.write(Topic.KEYFRAME_CLOUD, s.PointCloud(points=_cloud(a, rng),
                                                       frame_id="object"), t)


class _Blobs(list):
    """The bytes of the valid logs (a short repr in hypothesis reports)."""

    def __repr__(self) -> str:
        return f"<{len(self)} demonstration logs>"


@pytest.fixture(scope="module")
def demo_logs(tmp_path_factory) -> list[bytes]:
    d = tmp_path_factory.mktemp("fuzz_logs")
    out = _Blobs()
    for seed in range(3):
        _write_demo(d / f"demo{seed}.mcap", seed)
        out.append((d / f"demo{seed}.mcap").read_bytes())
    return out


#: A corruption: bit flips at fractions of the file, a zeroed run, a truncation length
#: (fractions of the file, so every part of it is hit, header, chunks and summary).
CORRUPTION = st.tuples(
    st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)), max_size=8),
    st.none() | st.tuples(st.floats(0, 1), st.integers(1, 64)),
    st.none() | st.floats(0, 1),
).filter(lambda c: c[0] or c[1] is not None or c[2] is not None)


def _corrupt(plan, blob: bytes) -> bytes:
    flips, zero, keep = plan
    b = bytearray(blob)
    n = len(b)
    for at, bit in flips:
        b[min(int(at * n), n - 1)] ^= 1 << bit
    if zero is not None:
        at = min(int(zero[0] * n), n - 1)
        b[at: at + zero[1]] = bytes(len(b[at: at + zero[1]]))
    if keep is not None:
        b = b[: int(keep * n)]
    return bytes(b)


def _read_all(path: Path) -> None:
    reader = LogReader(path)
    for _ in reader.messages():
        pass


#: A truncated log is read with a warning, as it should be (README "Crash safety").
RECOVERED = pytest.mark.filterwarnings("ignore::kflog.log.reader.RecoveredLogWarning")


@RECOVERED
@fuzz(150, 3000)
@given(plan=CORRUPTION)
def test_a_corrupted_log_reads_or_raises_a_kflog_error(demo_logs, plan):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bad.mcap"
        path.write_bytes(_corrupt(plan, demo_logs[0]))
        try:
            _read_all(path)
        except KflogError as e:
            assert str(path) in str(e)
            event(f"refused: {type(e).__name__}")
        else:
            event("read")


@RECOVERED
@fuzz(60, 8000)
@given(plan=CORRUPTION, view=st.booleans())
def test_kflog_learn_and_view_on_a_corrupted_log_succeed_or_say_why(demo_logs, plan, view):
    with tempfile.TemporaryDirectory() as d:
        paths = []
        for i, blob in enumerate(demo_logs):
            p = Path(d) / f"demo{i}.mcap"
            p.write_bytes(_corrupt(plan, blob) if i == 0 else blob)
            paths.append(str(p))
        code = main(["learn", *paths, "--out", str(Path(d) / "skill.json"),
                     "--goal-states", "2"])
        assert code in (0, 1)
        event(f"learn exit {code}")
        if view:
            code = main(["view", paths[0], "--out", str(Path(d) / "v.rrd")])
            assert code in (0, 1)


def test_the_fuzzed_log_writer_output_is_itself_valid(demo_logs, tmp_path):
    """The uncorrupted logs load and learn: the fuzz starts from real, valid input."""
    paths = []
    for i, blob in enumerate(demo_logs):
        paths.append(tmp_path / f"demo{i}.mcap")
        paths[-1].write_bytes(blob)
    assert len(list(LogReader(paths[0]).messages())) == 13  # 4 x 3 + the session
    assert main(["learn", *map(str, paths), "--out", str(tmp_path / "s.json"),
                 "--goal-states", "2"]) == 0
    assert load_skill(tmp_path / "s.json").task == "close-box-1"

"""Shared test factories (small and generic), expensive inputs made once per test run,
and how ``make test`` spreads the tests over pytest-xdist workers.

Made once per run (:func:`recorded_demos`, :func:`learned_skill`, :func:`sim_skill`):
recordings and skills that several tests learn the same way, with the same arguments.
The first test that needs one makes it, under a file lock in a folder every xdist worker
of the run shares; the others wait for it and read it. Tests must not write into it
(the files are made read-only).

A Ray head (:func:`ray_head`) is started once for the tests that use it, which run one
after another (group ``ray``), and stopped after the last of them.

Scheduling (``make test`` runs ``-n auto --dist loadgroup``), by ``xdist_group`` markers
added here to tests that name no group themselves: the tests of a module that share a
module-scoped fixture of that module run on one worker, so the fixture is built once;
so do the users of each once-per-run fixture above (:data:`SHARED`), so that no worker
waits for another to make it. Modules with a test marked ``slow`` are collected first, so
the long runs start first and the workers finish together.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

import schemas as s


def make_pose(x: float = 0.1, y: float = 0.2, z: float = 0.3) -> s.Pose:
    """A pose at (x, y, z) with the identity orientation."""
    return s.Pose(position=[x, y, z], orientation=[0.0, 0.0, 0.0, 1.0])


def make_session(**overrides: object) -> s.SessionInfo:
    """A valid SessionInfo; keyword arguments override fields."""
    fields = {"task": "close-box-1", "object_name": "box", "software_version": "test"}
    fields.update(overrides)
    return s.SessionInfo(**fields)


def make_cloud(n: int = 12, seed: int = 0, organised: bool = False) -> s.PointCloud:
    """A small coloured cloud of ``n`` points (organised as a 2-row image if asked)."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3))
    if organised:
        points[0] = np.nan  # an invalid pixel
    colors = rng.integers(0, 256, size=(n, 4))
    return s.PointCloud(
        points=points, colors=colors, width=n // 2 if organised else 0, height=2 if organised else 0
    )


@pytest.fixture
def session() -> s.SessionInfo:
    """A valid SessionInfo."""
    return make_session()


@pytest.fixture(name="make_pose")
def _make_pose_fixture():
    """The ``make_pose`` factory."""
    return make_pose


@pytest.fixture(name="make_cloud")
def _make_cloud_fixture():
    """The ``make_cloud`` factory."""
    return make_cloud


# --- expensive inputs, made once per test run --------------------------------------------


@pytest.fixture(scope="session")
def shared_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of this test run that every xdist worker sees (the session's own without
    xdist)."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # pytest-N/, shared by pytest-N/popen-gw0, popen-gw1, ...
    d = root / "shared"
    d.mkdir(exist_ok=True)
    return d


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` + ".lock" (across processes)."""
    with open(path.with_name(path.name + ".lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _made_once(folder: Path, make: Callable[[Path], None]) -> Path:
    """``folder`` after ``make(folder)`` ran once in this test run (by any worker)."""
    done = folder / ".done"
    with _locked(folder):
        if not done.exists():
            folder.mkdir(exist_ok=True)
            make(folder)
            for f in folder.rglob("*"):
                if f.is_file():
                    f.chmod(0o444)  # read only: a test writing here would fail loudly
            done.touch()
    return folder


@pytest.fixture(scope="session")
def recorded_demos(shared_dir: Path) -> Callable[..., list[Path]]:
    """``recorded_demos(task, seed, n_demos=6)``: the logs of
    ``kflog.app.pipeline.record_demonstrations(task=task, teacher="expert", n_demos=n_demos,
    seed=seed)`` at the learning camera (80 x 60), recorded once per test run. Read only."""

    def get(task: str, seed: int, n_demos: int = 6) -> list[Path]:
        from kflog.app.pipeline import record_demonstrations

        def make(d: Path) -> None:
            record_demonstrations(task=task, teacher="expert", n_demos=n_demos, seed=seed,
                                  out_dir=d, show_progress=False, overwrite=True)

        d = _made_once(shared_dir / f"demos-{task}-s{seed}-n{n_demos}", make)
        return sorted(d.glob("*.mcap"))

    return get


@pytest.fixture(scope="session")
def learned_skill(shared_dir: Path, recorded_demos) -> Callable[..., tuple[list[Path], Path]]:
    """``learned_skill(task, seed)``: (:func:`recorded_demos` of ``task`` and ``seed``, the
    ``skill.json`` ``kflog.app.pipeline.learn_skill_from_logs`` learns from them with
    ``random_state=seed``), made once per test run. Read only."""

    def get(task: str, seed: int) -> tuple[list[Path], Path]:
        from kflog.app.pipeline import learn_skill_from_logs

        logs = recorded_demos(task, seed)

        def make(d: Path) -> None:
            learn_skill_from_logs(logs, out=d / "skill.json", random_state=seed)

        return logs, _made_once(shared_dir / f"skill-{task}-s{seed}", make) / "skill.json"

    return get


@pytest.fixture(scope="session")
def sim_skill(shared_dir: Path) -> Callable[..., object]:
    """``sim_skill(task, seed=..., n_demos=..., camera=...)``: a new copy of what
    ``kflog.record.learn_sim_skill`` returns for those arguments, learned once per test run
    (the camera given as a CameraConfig or None for the learning camera)."""

    def get(task: str, *, seed: int, n_demos: int | None = None, camera=None):
        from kflog.record import learn_sim_skill
        from kflog.sim.camera import learning_camera

        cam = camera or learning_camera()
        kw = {} if n_demos is None else {"n_demos": n_demos}
        key = hashlib.sha256(repr((task, seed, n_demos, cam)).encode()).hexdigest()[:16]
        name = f"sim-skill-{task}-s{seed}-{key}"

        def make(d: Path) -> None:
            skill = learn_sim_skill(task, seed=seed, camera=cam, **kw)
            (d / "skill.pickle").write_bytes(pickle.dumps(skill))

        return pickle.loads((_made_once(shared_dir / name, make) / "skill.pickle").read_bytes())

    return get


@pytest.fixture(scope="session")
def small_repairs(shared_dir: Path) -> dict:
    """Small real logs of close-box-1, made once per test run (read only): three expert
    demonstrations (seed 0) at 40 x 30 (``"demos"``), the skill ``learn_skill`` fits to
    them with 3 goal states (``"skill"``, a new copy per call, and ``"summary"``) and its
    learn log (``"learn"``), and the repairs of the paper's perturbation by each method
    (``"bo-pi2"``, ``"pi2-es-cov"``: seed 0, one episode of two rollouts, 40 x 30)."""
    from kflog.sim.camera import CameraConfig

    camera = CameraConfig(width=40, height=30)
    task = "close-box-1"

    def make(d: Path) -> None:
        from kflog.record import record_demonstrations
        from kflog.repair.session import improve
        from kflog.sim.teachers import PAPER_PERTURBATIONS
        from kflog.skill.demos import read_demonstration
        from kflog.skill.learn import learn_skill, write_learn_log

        recorded = record_demonstrations(task, "expert", 3, 0, d / "demos", camera=camera)
        demos = [read_demonstration(r.path) for r in recorded]
        skill, summary = learn_skill(demos, n_goal_states=3)
        write_learn_log(d / "learn.mcap", skill, demos, summary)
        (d / "skill.pickle").write_bytes(pickle.dumps((skill, summary)))
        for method in ("bo-pi2", "pi2-es-cov"):
            improve(skill, task, dict(PAPER_PERTURBATIONS[task]), method, 0,
                    out=str(d / f"{method}.mcap"), camera=camera, show_progress=False,
                    settings={"rollouts_per_episode": 2}, max_episodes=1)

    d = _made_once(shared_dir / "small-repairs-close-box-1", make)
    skill, summary = pickle.loads((d / "skill.pickle").read_bytes())
    return {"demos": sorted((d / "demos").glob("*.mcap")), "skill": skill, "summary": summary,
            "learn": d / "learn.mcap", "bo-pi2": d / "bo-pi2.mcap",
            "pi2-es-cov": d / "pi2-es-cov.mcap"}


# --- one Ray head for the tests that use it ----------------------------------------------

#: The running head: (process, "127.0.0.1:PORT", its temporary folder), or None.
_ray_head: tuple[subprocess.Popen, str, str] | None = None


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _start_ray_head() -> tuple[subprocess.Popen, str, str]:
    ray_exe = Path(sys.executable).with_name("ray")
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="kfr", dir="/tmp")  # short: Ray's socket paths are long
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}  # keep the node on 127.0.0.1
    head = subprocess.Popen(
        [str(ray_exe), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
         "--include-dashboard=false", "--num-cpus", "1", "--temp-dir", temp, "--block"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    for line in head.stdout:
        lines.append(line)
        if "Ray runtime started" in line:
            return head, f"127.0.0.1:{port}", temp
    _stop_ray_head((head, "", temp))
    pytest.fail("ray start --head failed:\n" + "".join(lines[-20:]))


def _stop_ray_head(started: tuple[subprocess.Popen, str, str] | None = None) -> None:
    """SIGTERM the head (which stops only this head, where ``ray stop`` would stop every
    Ray on the machine) and remove its folder."""
    global _ray_head
    if started is None:
        started, _ray_head = _ray_head, None
    if started is None:
        return
    head, _, temp = started
    head.send_signal(signal.SIGTERM)
    try:
        head.wait(timeout=60)
    except subprocess.TimeoutExpired:
        head.kill()
        head.wait()
    head.stdout.close()
    shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture
def ray_head() -> tuple[subprocess.Popen, str]:
    """(the ``ray start --head --block`` process, its GCS address ``127.0.0.1:PORT``): a Ray
    cluster head on 127.0.0.1 with one CPU, started by the first test that uses it and
    stopped after the last one (they run one after another) or at the end of the session.
    """
    pytest.importorskip("ray")
    global _ray_head
    if _ray_head is None:
        _ray_head = _start_ray_head()
    return _ray_head[0], _ray_head[1]


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None):
    """Stop the Ray head once the next test does not use it (an idle head costs CPU)."""
    try:
        return (yield)
    finally:
        if _ray_head is not None and (nextitem is None
                                      or "ray_head" not in nextitem.fixturenames):
            _stop_ray_head()


def pytest_sessionfinish(session: pytest.Session) -> None:
    _stop_ray_head()


# --- scheduling over xdist workers ---------------------------------------------------------


#: Fixtures made once per run and shared across modules: the tests using one of them (or a
#: module fixture of a module that does) run on one worker, one after another, so none
#: waits for another worker to make it. In this order: ``learned_skill`` users also use
#: ``recorded_demos`` and join its group.
SHARED = ("recorded_demos", "sim_skill", "small_repairs")


def _module(item: pytest.Item) -> str:
    return item.nodeid.split("::", 1)[0]


def _uses_module_fixture(item: pytest.Item) -> bool:
    """True if ``item`` uses a module-scoped fixture defined in its own module."""
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs if info is not None else {}
    return any(fd.scope == "module" and fd.baseid == _module(item)
               for fixturedefs in defs.values() for fd in fixturedefs)


def _shared_group(item: pytest.Item) -> str | None:
    return next((f"shared-{name}" for name in SHARED if name in item.fixturenames), None)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """xdist groups: the Ray head's users ("ray", next to one another where the first is),
    the users of a :data:`SHARED` fixture, the users of a module's own module-scoped
    fixtures (with the module's shared group if it has one, else one named after it).
    Modules with a slow test are moved first."""
    module_group: dict[str, str] = {}
    for item in items:
        group = _shared_group(item)
        if group is not None:
            module_group.setdefault(_module(item), group)
    slow_modules = set()
    for item in items:
        module = _module(item)
        if item.get_closest_marker("slow") is not None:
            slow_modules.add(module)
        if "ray_head" in item.fixturenames:
            item.add_marker(pytest.mark.xdist_group("ray"))
        if item.get_closest_marker("xdist_group") is not None:
            continue
        group = _shared_group(item)
        if group is None and _uses_module_fixture(item):
            group = module_group.get(module, module)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
    # a stable sort: modules stay whole and keep their order within each half
    items.sort(key=lambda item: _module(item) not in slow_modules)
    head_users = [item for item in items if "ray_head" in item.fixturenames]
    if head_users:
        at = items.index(head_users[0])
        rest = [item for item in items if "ray_head" not in item.fixturenames]
        items[:] = rest[:at] + head_users + rest[at:]

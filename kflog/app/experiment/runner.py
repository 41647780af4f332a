"""Run a sweep of cases in parallel, resumably, isolating crashes.

Every case runs in its own worker process (``python -m kflog.app.experiment.worker``), so a
crash, even a segfault in the simulator, is reported and does not stop the others. A
case's method is finished once its ``<method>.json`` exists; re-running the same command
skips finished work. ``--backend ray`` runs the same worker function as Ray tasks, which
send their files back to the driver (:mod:`kflog.app.experiment.remote`), so a cluster needs
no shared filesystem.

Safety (:mod:`kflog.app.experiment.safety`): a lock refuses a second run on the same
results directory, workers die with the sweep, and every invocation's wall time is kept.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path

from kflog.app.experiment.config import JOBS, Backend, Case, ExperimentConfig
from kflog.app.experiment.safety import (
    PARENT_ENV,
    WallClock,
    reap_descendants_with_us,
    sweep_lock,
)
from kflog.errors import InputError
from kflog.progress_bar import progress_bar


@dataclass(frozen=True)
class CaseOutcome:
    """What happened to one case in this invocation."""

    case: Case
    status: str  # "done", "skipped" (already finished), "crashed"
    seconds: float
    detail: str = ""


def cases_of(config: ExperimentConfig) -> list[Case]:
    """Every case of the sweep, in a stable order."""
    return [Case(config.suite, t, s) for t in config.tasks for s in config.seeds]


def is_finished(case: Case, config: ExperimentConfig, out: Path) -> bool:
    """True when every method of ``case`` has a result, or the case was excluded."""
    d = case.directory(out)
    meta = d / "case.json"
    if meta.exists():
        try:
            if json.loads(meta.read_text()).get("excluded"):
                return True
        except json.JSONDecodeError:
            return False
    else:
        return False  # not even prepared (a sweep of no method only prepares the cases)
    return all((d / f"{m}.json").exists() for m in config.methods)


def prepare_output(config: ExperimentConfig, out: Path) -> None:
    """Create ``out`` and store the config; refuse to resume with a different one."""
    out.mkdir(parents=True, exist_ok=True)
    cfg = out / "config.json"
    if cfg.exists():
        old = ExperimentConfig.from_json(cfg.read_text())
        same = {k: v for k, v in vars(old).items() if k not in ("tasks", "seeds")}
        new = {k: v for k, v in vars(config).items() if k not in ("tasks", "seeds")}
        if same != new:
            raise InputError(
                f"{cfg}: this results directory was made with other settings "
                f"({old.to_json()}); use another --out or the same settings"
            )
        merged = ExperimentConfig(
            **{
                **vars(config),
                "tasks": tuple(dict.fromkeys(old.tasks + config.tasks)),
                "seeds": tuple(sorted(set(old.seeds) | set(config.seeds))),
            }
        )
        cfg.write_text(merged.to_json())
    else:
        cfg.write_text(config.to_json())


def worker_env(jobs: int) -> dict[str, str]:
    """Environment of a worker: native thread pools sized to this worker's share of cores.

    numpy/scipy (OpenBLAS), scikit-learn and open3d (OpenMP) otherwise each start one
    thread per core in every worker, and ``--jobs 2`` on 2 cores ran slower than 1.
    """
    threads = str(max(1, (os.cpu_count() or 1) // max(1, jobs)))
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, threads)
    env[PARENT_ENV] = str(os.getpid())  # the worker dies with this process (safety.py)
    return env


def _run_subprocess(case: Case, out: Path, jobs: int) -> CaseOutcome:
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "kflog.app.experiment.worker", str(out), case.suite, case.task,
           str(case.seed)]
    log = case.directory(out) / "worker.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as fh:
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=False,
                              env=worker_env(jobs))
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = log.read_text(errors="replace").strip().splitlines()[-1:] or [""]
        return CaseOutcome(case, "crashed", dt, f"exit {proc.returncode}: {tail[0]} (see {log})")
    return CaseOutcome(case, "done", dt)


#: Environment variable Ray reads at import: "0" makes a node started by ``ray.init`` use
#: the loopback address (its servers then listen on 127.0.0.1 only; ray 2.61 otherwise
#: picks the machine's address and listens on every interface).
_RAY_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


#: Watcher that kills the local Ray node's processes if this process is killed.
_ray_reaper: subprocess.Popen | None = None


def _is_loopback_address(address: str) -> bool:
    host = address.split("://")[-1].rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "127.0.0.1", "::1") or host.startswith("127.")


@contextmanager
def _ray_keeps_loopback() -> Iterator[None]:
    """While ``ray.init`` runs, keep 127.0.0.1 as it is.

    ray 2.61 on Linux replaces a loopback node address (``_node_ip_address``, or the
    host of ``address``) with the machine's network address unless its private switch
    ``ray_constants.ENABLE_RAY_CLUSTER`` (what :data:`_RAY_LOOPBACK_ENV` sets at import)
    is off; ray may be imported already, so the switch is turned off here.
    """
    from ray._private import ray_constants

    saved = getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    if saved is not None:
        ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if saved is not None:
            ray_constants.ENABLE_RAY_CLUSTER = saved


#: Longest the TCP connection to ``--ray-address`` may take (s).
RAY_CONNECT_TIMEOUT_S = 5.0
#: Hard limit (s) of the GCS probe, a child process asking the head for its cluster id
#: (ray's own client retries for 10 s and more, whatever its timeout argument says; a loaded
#: machine needs several seconds just to import ray in the child).
GCS_PROBE_TIMEOUT_S = 20.0  # with the TCP check, a wrong address fails within 30 s
_GCS_PROBE = """
import sys
try:
    from ray._raylet import InnerGcsClient
    probe = InnerGcsClient.standalone
except (ImportError, AttributeError):
    sys.exit(3)  # this ray has no such client: nothing to check
probe(sys.argv[1], None, 2000)
"""


def _host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``HOST:PORT`` (or ``ray://HOST:PORT``); None for ``auto``."""
    rest = address.split("://", 1)[-1].strip()
    if rest in ("auto", "local", ""):
        return None
    host, sep, port = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--ray-address {address!r}: expected HOST:PORT of the cluster's "
                         "head (its GCS, e.g. 127.0.0.1:6379)")
    return host, int(port)


def check_ray_address(address: str, *, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Fail fast, with a clear error, when no Ray head answers at ``address``.

    ``ray.init(address=...)`` retries an unreachable head for minutes (ray 2.61: about
    35 s per attempt, 20 attempts). This first opens a TCP connection (at most
    ``timeout_s``), then asks the GCS for its cluster id in a child process killed after
    :data:`GCS_PROBE_TIMEOUT_S`, so a wrong address fails in well under 30 s, before the
    sweep touches its results directory.

    Raises
    ------
    InputError
        If the address is malformed, nothing accepts connections there, or what accepts
        them is not a Ray GCS.
    """
    hp = _host_port(address)
    if hp is None:
        return
    try:
        with socket.create_connection(hp, timeout=timeout_s):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise InputError(
            f"--ray-address {address}: no Ray head there (connecting to {hp[0]}:{hp[1]}: "
            f"{why}); start one with `ray start --head --port {hp[1]}` or fix the address"
        ) from None
    if "://" in address:
        return  # a Ray Client server (ray://), not a GCS: ray.init checks it
    target = f"{hp[0]}:{hp[1]}"
    env = {**os.environ, "RAY_gcs_rpc_server_connect_timeout_s": "2"}
    try:
        probe = subprocess.run([sys.executable, "-c", _GCS_PROBE, target], env=env,
                               capture_output=True, text=True, timeout=GCS_PROBE_TIMEOUT_S,
                               check=False)
    except subprocess.TimeoutExpired:
        why = f"no answer in {GCS_PROBE_TIMEOUT_S:.0f} s"
    else:
        if probe.returncode in (0, 3):
            return
        lines = [x for x in probe.stderr.strip().splitlines() if not x.startswith("[")]
        why = lines[-1] if lines else f"exit {probe.returncode}"
    raise InputError(
        f"--ray-address {address}: {target} accepts connections but no Ray GCS answered "
        f"({why!s:.300}); give HOST:PORT of the head's GCS (`ray start --head --port PORT`)"
    )


def start_ray(address: str | None, jobs: int) -> bool:
    """Connect to the cluster at ``address``, or start a local node on 127.0.0.1.

    Returns True when this call initialised Ray (so the sweep shuts it down at the end).

    Raises
    ------
    InputError
        If ray is not installed, or no Ray head answers at ``address`` (within 30 s:
        :func:`check_ray_address`).
    """
    if "ray" not in sys.modules and (address is None or _is_loopback_address(address)):
        os.environ.setdefault(_RAY_LOOPBACK_ENV, "0")
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        msg = "--backend ray needs the optional extra: pip install 'kflog[ray]'"
        raise InputError(msg) from exc
    if ray.is_initialized():
        return False
    if address is not None:
        check_ray_address(address)
        keep = _ray_keeps_loopback() if _is_loopback_address(address) else nullcontext()
        try:
            with keep:
                ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise InputError(f"--ray-address {address}: cannot join the Ray cluster "
                             f"({exc})") from exc
        return True
    with _ray_keeps_loopback():
        ray.init(_node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False,
                 num_cpus=max(1, jobs))
    global _ray_reaper
    _ray_reaper = reap_descendants_with_us()  # the node's processes die with the sweep
    gcs = ray.get_runtime_context().gcs_address
    if not gcs.startswith("127.0.0.1:"):
        print(f"warning: the local Ray node listens on {gcs}, not only on 127.0.0.1 (this "
              "version of ray ignored the loopback address)", file=sys.stderr)
    return True


@contextmanager
def ray_connection(address: str | None, jobs: int) -> Iterator[None]:
    """Ray initialised for the block: joined at ``address`` or a local node started.

    Enter it before taking a results directory's lock, so an unreachable cluster fails
    (:func:`check_ray_address`) with the directory left as it was. Nested blocks, or Ray
    already initialised by the caller, neither start nor shut down anything.
    """
    started = start_ray(address, jobs)
    try:
        yield
    finally:
        if started:
            import ray

            ray.shutdown()
            _stop_reaper()


def _run_ray(cases: list[Case], out: Path, on_done: Callable[[CaseOutcome], None], *,
             address: str | None = None, jobs: int = JOBS) -> None:
    with ray_connection(address, jobs):
        _run_ray_tasks(cases, out, on_done)


def _run_ray_tasks(cases: list[Case], out: Path,
                   on_done: Callable[[CaseOutcome], None]) -> None:
    import ray

    from kflog.app.experiment.remote import pack_case, run_case_remote, unpack_case

    config_json = (out / "config.json").read_text()
    remote = ray.remote(run_case_remote)
    pending = {remote.remote(config_json, c.suite, c.task, c.seed, pack_case(c, out)): c
               for c in cases}
    t0 = time.perf_counter()
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            case = pending.pop(ref)
            try:
                result = ray.get(ref)
                unpack_case(case, out, result["files"])
                err = result["error"]
                status = "crashed" if err else "done"
            except Exception as exc:  # noqa: BLE001 - a crashed task is reported, not raised
                status, err = "crashed", repr(exc)
            if err:
                log = case.directory(out) / "worker.log"
                tail = err.strip().splitlines()[-1:] or [""]
                err = f"{tail[0]} (see {log})" if log.exists() else err
            on_done(CaseOutcome(case, status, time.perf_counter() - t0, err or ""))


def _stop_reaper() -> None:
    global _ray_reaper
    if _ray_reaper is not None:
        _ray_reaper.kill()
        _ray_reaper.wait()
        _ray_reaper = None


def run_sweep(
    config: ExperimentConfig,
    out: Path,
    *,
    jobs: int = JOBS,
    backend: Backend = "local",
    show_progress: bool = True,
    ray_address: str | None = None,
) -> list[CaseOutcome]:
    """Run every unfinished case of ``config``, writing results below ``out``.

    Holds ``out``'s lock and records this invocation's wall time in
    ``out/wall_times.json`` (:mod:`kflog.app.experiment.safety`). ``ray_address`` joins an
    existing Ray cluster (``--backend ray``); without it a local node is started on
    127.0.0.1. Ray is joined before ``out`` is touched, so a cluster that does not
    answer (InputError within 30 s) leaves ``out`` as it was. Returns the outcome of
    each case (finished ones as ``skipped``).
    """
    ray = ray_connection(ray_address, jobs) if backend == "ray" else nullcontext()
    with ray, sweep_lock(out), WallClock(out) as clock:
        return _sweep(config, out, jobs=jobs, backend=backend, show_progress=show_progress,
                      ray_address=ray_address, clock=clock)


def _sweep(config: ExperimentConfig, out: Path, *, jobs: int, backend: Backend,
           show_progress: bool, ray_address: str | None, clock: WallClock) -> list[CaseOutcome]:
    prepare_output(config, out)
    all_cases = cases_of(config)
    todo = [c for c in all_cases if not is_finished(c, config, out)]
    outcomes = [CaseOutcome(c, "skipped", 0.0) for c in all_cases if c not in todo]
    bar = progress_bar(enabled=None if show_progress else False, total=len(all_cases),
                       initial=len(outcomes), desc="sweep", unit="case")

    def done(o: CaseOutcome) -> None:
        outcomes.append(o)
        bar.set_postfix_str(f"{o.case.name} {o.status} {o.seconds:.0f}s")
        bar.update(1)
        clock.tick()
        if o.status == "crashed":
            bar.write(f"case {o.case.name} crashed: {o.detail}")

    if backend == "ray":
        _run_ray(todo, out, done, address=ray_address, jobs=jobs)
    else:
        _run_local(todo, out, jobs, done)
    bar.close()
    return outcomes


def _run_local(
    cases: Iterable[Case], out: Path, jobs: int, on_done: Callable[[CaseOutcome], None]
) -> None:
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = [pool.submit(_run_subprocess, c, out, jobs) for c in cases]
        for f in as_completed(futures):
            on_done(f.result())

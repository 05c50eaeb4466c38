"""The experiment on Ray: every (seed, method) unit of the protocol as a Ray task.

    ros2 run dart_bringup experiment --profile paper --ray            # local Ray, a worker a core
    ros2 run dart_bringup experiment --profile paper --ray HOST:6379  # a running Ray cluster
    ros2 run dart_bringup experiment --profile paper --ray --methods bc --alphas 0.5 1 3 6 10

A seed's shared phase (its clean and validation demonstrations and the first fit, which give
Sigma_hat_1) is one task; each of its methods is a task on that task's result, which Ray starts
once the shared phase is done. So the methods of a seed, and the seeds, run side by side. Each
task's graphs run on a ROS_DOMAIN_ID of their own (launch.free_domain: a lock per domain on the
host), DDS kept on the host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).

Each task holds `threads` of Ray's CPUs and runs torch and the nodes it starts with that many
threads (experiment.set_threads): its rows are those of the sequential run with the same
`--threads`, bit for bit, with the in-process evaluation and with the graph's, whose sim
waits for the labeller's label of every state (tests/test_experiment.py). The thread
count changes floating-point sums, so another count gives other digits (and, through DAgger's
rollouts, other episodes).

The rows come back to the driver, which writes the same results.json and report as the
sequential run, in the same order. The sessions, checkpoints and node logs are written by the
worker under `out`: on a cluster, put `out` on a filesystem every node shares, and start every
node's Ray (`ray start`) from a shell with `source launch_scripts/env.sh` in the same checkout
path, so that its workers import this project. A unit that fails is reported with its error and
the others go on (`failed` in results.json; the command exits 1). A task is never retried: a
second try would record into the sessions the first one left.
"""

import contextlib
import os
import re
import socket
import time
from pathlib import Path

from dart_bringup.config import METHODS, Profile
from dart_bringup.experiment import Experiment, SeedPhase, set_threads

__all__ = ["RayUnavailable", "run_on_ray"]

OBJECT_STORE_BYTES = 128 * 2**20  # rows and shared phases are small; Ray's floor is ~75 MiB
ADDRESS = re.compile(r"(?P<host>[^:/\s]+):(?P<port>\d{1,5})")
CONNECT_TIMEOUT = 5.0  # s: Ray itself retries an address that does not answer for many minutes


class RayUnavailable(RuntimeError):
    """Ray is not installed, or the cluster at the address cannot be reached."""


def _shared_phase(profile: Profile, out: str, seed: int, threads: int) -> SeedPhase:
    set_threads(threads)
    return Experiment(profile, Path(out)).run_shared(seed)


def _unit(profile: Profile, out: str, method_id: str, shared: SeedPhase, threads: int) -> dict:
    set_threads(threads)
    return Experiment(profile, Path(out)).run_unit(METHODS[method_id], shared)


def start_ray(address: str | None, workers: int | None):
    """ray, initialised: a local instance with `workers` CPUs (default: every core), or the
    cluster at `address`. RayUnavailable says why not."""
    try:
        import ray
    except ImportError as err:
        raise RayUnavailable(f"--ray needs the ray package ({err}); run: make setup") from None
    os.environ.setdefault("RAY_COLOR_PREFIX", "0")  # workers' lines in plain text in logs
    options = {"include_dashboard": False, "log_to_driver": True}
    if address is None:
        # "local": a new instance even where `ray start` left a cluster (or its stale
        # /tmp/ray/ray_current_cluster) or RAY_ADDRESS names one; a plain ray.init() would
        # join it, and refuse num_cpus there.
        ray.init(address="local", num_cpus=workers or os.cpu_count(),
                 object_store_memory=OBJECT_STORE_BYTES, **options)  # fmt: skip
        return ray
    _check_reachable(address)
    try:
        ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise RayUnavailable(f"--ray {address}: cannot join a Ray cluster there: {err}") from None
    return ray


def _check_reachable(address: str) -> None:
    """RayUnavailable unless `address` is "auto" (the cluster `ray start` began on this host)
    or HOST:PORT where something accepts a connection. Not ray://: Ray Client needs
    ray[client] (grpcio), which the project does not install."""
    if address == "auto":
        return
    if address.startswith("ray://"):
        raise RayUnavailable(f"--ray {address}: Ray Client (ray://) needs ray[client], not "
                             f"installed here; give the head's GCS address, HOST:6379")  # fmt: skip
    match = ADDRESS.fullmatch(address)
    if not match:
        raise RayUnavailable(f"--ray {address!r}: ADDRESS must be HOST:PORT (a Ray head's GCS "
                             f"port, 6379 unless `ray start --port` said otherwise) or "
                             f"auto")  # fmt: skip
    try:
        socket.create_connection((match["host"], int(match["port"])), CONNECT_TIMEOUT).close()
    except OSError as err:
        raise RayUnavailable(f"--ray {address}: no Ray cluster answers there ({err}); start "
                             f"one with `ray start --head` or leave ADDRESS out for a local "
                             f"Ray") from None  # fmt: skip


def _timed(name: str, fn, *args):
    """fn(*args) as the task `name`, with where and when it ran: (value, schedule entry).
    `node` is the Ray node's id (several nodes can share a host)."""
    import ray

    node = ray.get_runtime_context().get_node_id()
    entry = {"unit": name, "host": socket.gethostname(), "node": node, "pid": os.getpid(),
             "start": time.time()}  # fmt: skip
    value = fn(*args)
    return value, {**entry, "end": time.time()}


def _after_shared(name: str, fn, profile, out, method_id, shared, threads):
    """A method's unit on its seed's shared phase (a _timed pair)."""
    return _timed(name, fn, profile, out, method_id, shared[0], threads)


def run_on_ray(
    profile: Profile, out: Path, *, address: str | None = None, workers: int | None = None,
    threads: int = 1, log=print, shared_phase=_shared_phase, unit=_unit,
) -> dict:  # fmt: skip
    """Every unit of `profile` as a Ray task: {"results": the rows in the sequential run's
    order, "failed": [{seed, method, error}], "schedule": [{unit, host, node, pid, start, end}] of
    the tasks that ended}. `shared_phase(profile, out, seed, threads)` and `unit(profile, out,
    method_id, shared, threads)` are the tasks (the experiment's)."""
    ray = start_ray(address, workers)
    try:
        log(f"ray: {ray.cluster_resources().get('CPU', 0):g} CPUs, {threads} a task")
        shared_task = ray.remote(max_retries=0, num_cpus=threads)(_timed)
        unit_task = ray.remote(max_retries=0, num_cpus=threads)(_after_shared)
        methods = METHODS.select(profile.methods)
        units, shared_refs = {}, []
        for seed in profile.seeds:
            name = f"shared_s{seed}"
            shared = shared_task.options(name=name).remote(
                name, shared_phase, profile, str(out), seed, threads
            )
            shared_refs.append(shared)
            for method in methods:
                name = f"{method.id}_s{seed}"
                ref = unit_task.options(name=name).remote(
                    name, unit, profile, str(out), method.id, shared, threads
                )
                units[ref] = (seed, method.id)
        rows, failed, schedule, pending = {}, [], [], list(units)
        started = time.monotonic()
        while pending:
            (ref,), pending = ray.wait(pending, num_returns=1)
            seed, method_id = units[ref]
            try:
                rows[seed, method_id], entry = ray.get(ref)
                schedule.append(entry)
            except ray.exceptions.RayError as err:
                error = _last_line(err)
                failed.append({"seed": seed, "method": method_id, "error": error})
                log(f"ray: unit {method_id}_s{seed} FAILED: {error}")
            log(f"ray: {len(rows) + len(failed)}/{len(units)} units done "
                f"({time.monotonic() - started:.0f} s)")  # fmt: skip
        for ref in shared_refs:
            with contextlib.suppress(ray.exceptions.RayError):  # its units' failures say why
                schedule.append(ray.get(ref)[1])
        order = [(s, m.id) for s in profile.seeds for m in methods]
        return {
            "results": [rows[key] for key in order if key in rows],
            "failed": failed,
            "schedule": sorted(schedule, key=lambda e: e["start"]),
        }
    finally:
        ray.shutdown()


def _last_line(err) -> str:
    """The error a task raised, as its last line says it (or Ray's own, for a lost worker)."""
    cause = getattr(err, "cause", None)
    if cause is not None:
        return f"{type(cause).__name__}: {cause}"
    lines = [line for line in str(err).splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__

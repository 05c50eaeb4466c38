"""Experiment sweeps on Ray (dart_bringup.sweep): a failed unit or shared phase, and addresses
that cannot be used, on a real local Ray. The experiment's own units on Ray: test_experiment.py."""

import re
import subprocess
import sys
import time

import pytest
from ray import cloudpickle

from dart_bringup.config import load_profile
from dart_bringup.sweep import RayUnavailable, run_on_ray

# The tasks below are this module's functions: Ray's workers get them by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def shared_phase(profile, out, seed, threads):
    if seed == 1:
        raise RuntimeError("seed 1's clean demonstrations did not finish")
    return {"seed": seed}


def unit(profile, out, method_id, shared, threads):
    if method_id == "dart3":
        raise ValueError(f"{method_id} broke on seed {shared['seed']}")
    time.sleep(0.2)
    return {"method_id": method_id, "seed": shared["seed"], "threads": threads}


def test_a_failed_unit_is_reported_and_the_others_go_on(tmp_path, monkeypatch):
    # Without an address the sweep starts its own Ray, even where the environment names a
    # cluster (as a killed `ray start` leaves one named in /tmp/ray/ray_current_cluster).
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    profile = load_profile("debug").override({"seeds": [0, 1, 2],
                                              "methods": ["bc", "dart3", "dagger"]})  # fmt: skip
    lines = []
    sweep = run_on_ray(profile, tmp_path, workers=2, log=lines.append,
                       shared_phase=shared_phase, unit=unit)  # fmt: skip
    # The rows that came back, in the sequential run's order (seed, then method).
    assert sweep["results"] == [
        {"method_id": m, "seed": s, "threads": 1} for s in (0, 2) for m in ("bc", "dagger")
    ]
    errors = {(f["seed"], f["method"]): f["error"] for f in sweep["failed"]}
    # A seed whose shared phase failed fails each of its units with that phase's error.
    lost = "RuntimeError: seed 1's clean demonstrations did not finish"
    assert errors == {
        (0, "dart3"): "ValueError: dart3 broke on seed 0",
        (2, "dart3"): "ValueError: dart3 broke on seed 2",
        **{(1, m): lost for m in ("bc", "dart3", "dagger")},
    }
    assert "ray: 2 CPUs, 1 a task" in lines and "ray: 9/9 units done" in lines[-1][:20]
    assert "ray: unit dart3_s0 FAILED: ValueError: dart3 broke on seed 0" in lines
    schedule = {e["unit"] for e in sweep["schedule"]}
    assert schedule == {"shared_s0", "shared_s2", "bc_s0", "dagger_s0", "bc_s2", "dagger_s2"}


def test_an_address_where_no_cluster_answers_is_refused_at_once():
    for address, message in [
        ("127.0.0.1:1", "--ray 127.0.0.1:1: no Ray cluster answers there"),
        ("localhost", "--ray 'localhost': ADDRESS must be HOST:PORT"),
        ("http://h:6379", "ADDRESS must be HOST:PORT"),
        ("ray://h:10001", "Ray Client (ray://) needs ray[client]"),
    ]:
        with pytest.raises(RayUnavailable, match=re.escape(message)):
            run_on_ray(load_profile("debug"), "/nonexistent", address=address)


def test_the_experiment_says_so_and_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    run = subprocess.run(
        ["ros2", "run", "dart_bringup", "experiment", "--profile", "debug", "--ray",
         "127.0.0.1:1", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert "experiment: --ray 127.0.0.1:1: no Ray cluster answers there" in run.stderr
    assert "ray start --head" in run.stderr and not out.exists()

"""The in-process screen (ros2 run dart_bringup screen) runs the protocol and writes its
numbers, with the experiment's methods and start seeds."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def screen(out: Path, *flags: str) -> subprocess.CompletedProcess:
    """A tiny debug-profile screen of seed 0 (64 px images, one epoch) writing `out`."""
    run = subprocess.run(
        [sys.executable, str(ROOT / "launch_scripts" / "screen.py"), "--profile", "debug",
         "--n0", "3", "--epochs", "1", "--image-size", "64", "--seeds", "0", "--out", str(out),
         *flags],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    return run


def test_screen_runs_bc_and_dart_and_writes_json(tmp_path):
    out = tmp_path / "screen.json"
    run = screen(out, "--n1", "2", "--evaluations", "2", "--horizon", "20",
                 "--methods", "bc", "dart3")  # fmt: skip
    written = json.loads(out.read_text())
    (result,) = written["runs"]
    assert set(result["methods"]) == {"bc", "dart3"}
    assert written["profile"]["demos_initial"] == 3 and written["profile"]["seeds"] == [0]
    for numbers in result["methods"].values():
        assert 0 <= numbers["successes"] <= 2 and 0 <= numbers["supervisor_successes"] <= 2
        assert numbers["robot_loss"] > 0
    assert "DART (alpha=3)" in run.stdout and "95% interval" in run.stdout


def test_screen_runs_dagger_with_the_policy_in_the_loop(tmp_path):
    """DAgger refits after every demonstration but the last and executes the policy about
    half the time (beta 0.5); DAgger-B keeps the round-1 policy: one fit, the final one."""
    out = tmp_path / "screen.json"
    run = screen(out, "--n1", "3", "--evaluations", "1", "--horizon", "15",
                 "--methods", "dagger", "dagger_b")  # fmt: skip
    (result,) = json.loads(out.read_text())["runs"]
    dagger, dagger_b = result["methods"]["dagger"], result["methods"]["dagger_b"]
    assert dagger["fits"] == 3 and dagger_b["fits"] == 1
    for numbers in (dagger, dagger_b):
        # Nothing intended, but the executed commands are the policy's on about half the
        # steps: they differ from the labels.
        assert np.trace(numbers["sigma_intended"]) == 0 and numbers["realised_fraction"] is None
        assert np.trace(numbers["sigma_realised"]) > 1e-5 and numbers["fit_cpu_s"] > 0
    assert "DAgger" in run.stdout


@pytest.mark.parametrize(
    ("methods", "message"),
    [
        (["dagger_c"], r"methods: unknown method 'dagger_c'; known: \['bc', 'dart3'"),
    ],
)
def test_screen_refuses_a_method_it_cannot_run(methods, message):
    run = subprocess.run(
        [sys.executable, str(ROOT / "launch_scripts" / "screen.py"), "--methods", *methods],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2 and re.search(message, run.stderr), run.stderr

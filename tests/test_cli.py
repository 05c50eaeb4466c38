"""Every executable answers --help without starting anything; misspelt parameters are refused."""

import subprocess

import pytest
from test_workspace import PACKAGES, console_scripts

from dart_bringup.launch import ros_args


def executables() -> list[tuple[str, str]]:
    """(package, executable) of every console script the packages install."""
    return [(p, name) for p in PACKAGES for name in console_scripts(p)]


def test_the_executables_are_found():
    names = {f"{p} {e}" for p, e in executables()}
    assert {"hsr_sim sim", "dart_teleop injector", "dart_teleop recorder", "dart_trainer train",
            "dart_trainer replay", "dart_bringup collect"} <= names  # fmt: skip


@pytest.mark.parametrize(("package", "executable"), executables())
def test_help_starts_nothing(tmp_path, package, executable):
    run = subprocess.run(["ros2", "run", package, executable, "--help"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "usage" in run.stdout.lower()
    assert list(tmp_path.iterdir()) == []  # no session, no run directory, nothing


@pytest.mark.parametrize(
    ("package", "executable", "params", "known"),
    [
        ("hsr_sim", "sim", {"width": 0}, "image_width"),
        ("dart_teleop", "injector", {"sigmaa": [0.0] * 9}, "sigma"),
        ("dart_teleop", "teleop", {"sorce": "algorithmic"}, "source"),
        ("dart_trainer", "trainer", {"epoch": 3}, "epochs"),
        ("dart_trainer", "policy", {"check_point": "x"}, "checkpoint"),
    ],
)
def test_a_misspelt_parameter_is_refused_with_the_known_names(
    tmp_path, domain, package, executable, params, known
):
    run = subprocess.run(["ros2", "run", package, executable, *ros_args(params)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 2, run.stdout + run.stderr
    (wrong,) = params
    assert f"unknown parameter ['{wrong}']" in run.stderr and known in run.stderr

"""The bad-input matrix of docs/bad_input.md (issue 12), the rows done so far: each gives exit
2 and a message naming the field and what it expects, never a traceback, and writes nothing."""

import contextlib
import subprocess

import pytest

from dart_bringup.launch import ros_args

FILE_ERROR = "is a file; expected a directory for sessions"


def run(command, cwd):
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=120)
    return done.returncode, done.stdout + done.stderr


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "not_a_dir"
    path.write_text("x")
    return path


@contextlib.contextmanager
def read_only_dir(path):
    path.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(path)],
                             capture_output=True, text=True)  # fmt: skip
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=False)


@pytest.mark.parametrize(
    ("command", "data_dir", "expected"),
    [
        (["ros2", "run", "dart_teleop", "recorder"], "file", FILE_ERROR),
        (["ros2", "run", "dart_teleop", "recorder"], "under_file", "Not a directory"),
        (["ros2", "run", "dart_bringup", "collect"], "file", FILE_ERROR),
        (["ros2", "run", "dart_bringup", "collect"], "under_file", "Not a directory"),
        (["ros2", "run", "dart_bringup", "session"], "file", FILE_ERROR),
    ],
)
def test_a_data_dir_that_cannot_hold_sessions_is_refused_with_exit_2(
    tmp_path, domain, a_file, command, data_dir, expected
):
    path = a_file if data_dir == "file" else a_file / "data"
    if command[-1] == "recorder":
        command = [*command, *ros_args({"data_dir": str(path)})]
    else:
        command = [*command, "--data-dir", str(path)]
    code, output = run(command, tmp_path)
    assert code == 2, output
    assert "data_dir" in output and expected in output, output
    assert "Traceback" not in output
    assert a_file.read_text() == "x"  # untouched


def test_a_read_only_data_dir_is_refused_with_exit_2(tmp_path, domain):
    with read_only_dir(tmp_path / "ro") as ro:
        params = ros_args({"data_dir": str(ro / "data")})
        code, output = run(["ros2", "run", "dart_teleop", "recorder", *params], tmp_path)
    assert code == 2, output
    assert "data_dir: cannot create" in output and "Read-only file system" in output
    assert "Traceback" not in output


def test_a_noise_mode_without_a_sigma_says_it_runs_without_noise(tmp_path, domain):
    from dart_bringup.launch import NodeProcess

    with NodeProcess("dart_teleop", "injector", {"mode": "gaussian"}, domain=domain,
                     log_dir=tmp_path) as injector:  # fmt: skip
        assert injector.wait_for_log("with an all-zero sigma: labels are executed without "
                                     "noise until a Sigma comes", 30), injector.log()  # fmt: skip
    assert injector.returncode == 0


def test_a_negative_snapshot_seed_is_refused_naming_it(tmp_path):
    code, output = run(["ros2", "run", "hsr_sim", "snapshot", "--seed", "-1", "--out",
                        str(tmp_path / "s.png")], tmp_path)  # fmt: skip
    assert code == 2 and "--seed must be an integer in [0, 2147483647]; got -1" in output, output
    assert "Traceback" not in output and not (tmp_path / "s.png").exists()


def test_the_env_refuses_a_seed_out_of_range_naming_it():
    from hsr_sim.env import HsrClutterEnv

    with HsrClutterEnv(image_width=16, image_height=16) as env:
        for seed in (-1, 2**31, 1.5, True):
            with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2147483647\]"):
                env.reset(seed)
        assert env.reset(3).step == 0

"""The suite's hang guard (conftest.py): a test that waits forever on a process it started
fails with a report naming it and the process, which is killed; a test whose own main thread
never comes back ends the run with every thread's stack. Run in an inner pytest with short
limits, on a copy of the suite's conftest."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

CONFTEST = Path(__file__).with_name("conftest.py")


def inner_pytest(tmp_path, body: str, limit="2", grace="3"):
    shutil.copy(CONFTEST, tmp_path / "conftest.py")
    (tmp_path / "test_inner.py").write_text(body)
    env_args = {"DART_TEST_LIMIT": limit, "DART_TEST_GRACE": grace}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir",
         str(tmp_path), "-c", os.devnull, str(tmp_path / "test_inner.py")],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
        env={**os.environ, **env_args},
    )  # fmt: skip


def test_a_test_waiting_on_a_stuck_child_fails_and_the_child_is_killed(tmp_path):
    run = inner_pytest(
        tmp_path,
        """
import subprocess

def test_waits_forever():
    subprocess.run(["sleep", "987"])

def test_after_it():
    pass
""",
    )
    out = run.stdout + run.stderr
    assert run.returncode == 1, out
    assert "hang guard: test_inner.py::test_waits_forever still running after 2 s" in out
    assert "sleep 987" in out  # the process table names what it waited on
    assert "2 passed, 1 error" in out  # the hung one errs in teardown; the next one runs
    assert "hung: still running after DART_TEST_LIMIT=2 s" in out
    left = subprocess.run(["pgrep", "-f", "sleep 987"], capture_output=True, text=True)
    assert left.stdout == "", left.stdout


def test_a_stuck_main_thread_ends_the_run_with_its_stack(tmp_path):
    run = inner_pytest(
        tmp_path,
        """
def spin():
    while True:
        pass

def test_never_returns():
    spin()
""",
        grace="2",
    )
    out = run.stdout + run.stderr
    assert run.returncode == 1, out
    assert "hang guard: test_inner.py::test_never_returns still running" in out
    assert "Timeout (0:00:02)!" in out  # faulthandler's dump, then its exit
    assert "in spin" in out and "test_never_returns" in out

"""The suite's hang guard (conftest.py, hang_watchdog.py): a test that waits forever on a
process it started fails with a report naming it and the process, which is killed; so does a
module fixture's; a test whose main thread is stuck in C code holding the GIL (what a Fast DDS
call that never returns does to rclpy) ends the run with every thread's stack. Run in an
inner pytest with short limits, on a copy of the suite's conftest and watchdog."""

import ctypes
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent


def load_watchdog():
    """hang_watchdog.py as a module (it is a script beside the tests, not a package's)."""
    spec = importlib.util.spec_from_file_location("hang_watchdog", HERE / "hang_watchdog.py")
    watchdog = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(watchdog)
    return watchdog


def marks() -> set[Path]:
    """The watchdog's marks of hung tests in the temporary directory."""
    return set(Path(tempfile.gettempdir()).glob("dart-hang-guard-*"))


def inner_pytest(tmp_path, body: str, limit="2", grace="3"):
    for name in ("conftest.py", "hang_watchdog.py"):
        shutil.copy(HERE / name, tmp_path / name)
    (tmp_path / "test_inner.py").write_text(body)
    env_args = {"DART_TEST_LIMIT": limit, "DART_TEST_GRACE": grace}
    before = marks()
    # The report may take gdb's timeout for pytest and for each of the busiest processes: the
    # run must outlast that (it was 120 s in all, as long as the gdb calls alone could take).
    watchdog = load_watchdog()
    timeout = (1 + watchdog.BACKTRACES) * watchdog.GDB_TIMEOUT + 120
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir",
         str(tmp_path), "-c", os.devnull, str(tmp_path / "test_inner.py")],
        capture_output=True, text=True, timeout=timeout, cwd=tmp_path,
        env={**os.environ, **env_args},
    )  # fmt: skip
    # No mark is left behind, even by an aborted run: a later run must never read one (with
    # marks named by pid alone, a reused pid once failed a test that had not hung).
    assert marks() <= before, marks() - before
    return run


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
    assert "native backtrace of pytest" in out  # where pytest itself was
    left = subprocess.run(["pgrep", "-f", "sleep 987"], capture_output=True, text=True)
    assert left.stdout == "", left.stdout


def test_a_hung_module_fixture_fails_its_first_test(tmp_path):
    run = inner_pytest(
        tmp_path,
        """
import subprocess
import pytest

@pytest.fixture(scope="module")
def stuck():
    subprocess.run(["sleep", "986"])

def test_uses_it(stuck):
    pass
""",
    )
    out = run.stdout + run.stderr
    assert run.returncode == 1, out
    assert "hang guard: test_inner.py::test_uses_it still running after 2 s" in out
    assert "sleep 986" in out and "1 passed, 1 error" in out


def test_a_main_thread_stuck_holding_the_gil_ends_the_run_with_its_stack(tmp_path):
    run = inner_pytest(
        tmp_path,
        """
import ctypes

def hold_the_gil():
    ctypes.PyDLL(None).sleep(985)  # a C call that keeps the GIL, as rclpy's calls do

def test_never_returns():
    hold_the_gil()
""",
        grace="2",
    )
    out = run.stdout + run.stderr
    assert run.returncode == -6, out  # SIGABRT, after faulthandler's dump
    assert "hang guard: test_inner.py::test_never_returns still running after 2 s" in out
    assert "pytest's main thread is stuck" in out
    assert "Fatal Python error: Aborted" in out
    assert "in hold_the_gil" in out and "test_never_returns" in out


def test_a_watchdog_killed_from_outside_is_restarted_and_still_guards(tmp_path):
    run = inner_pytest(
        tmp_path,
        """
import os
import signal
import subprocess
import time

def test_kills_the_watchdog():
    found = subprocess.run(["pgrep", "-P", str(os.getpid()), "-f", "hang_watchdog.py"],
                           capture_output=True, text=True, check=True)
    pid = int(found.stdout.split()[0])
    os.kill(pid, signal.SIGKILL)
    # Until it has exited (a zombie: pytest has not reaped it). Before that its pipe is open,
    # and on a loaded machine the next tests' lines went into it and were lost with it.
    while open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z":
        time.sleep(0.01)

def test_after_it():
    pass

def test_waits_forever():
    subprocess.run(["sleep", "984"])
""",
    )
    out = run.stdout + run.stderr
    assert run.returncode == 1, out
    assert "hang guard: the watchdog had exited (-9); restarted" in out
    assert "hang guard: test_inner.py::test_waits_forever still running after 2 s" in out
    assert "3 passed, 1 error" in out  # the killer and the next pass; the hung one errs


def test_the_report_names_the_syscall_and_path_a_thread_is_blocked_in(tmp_path):
    """What the report says of a thread stuck in the kernel (for every thread in D state):
    shown here on one blocked in open() of a FIFO nobody writes to (S state, not D: no test
    can make a D state on purpose, but /proc describes both alike)."""
    watchdog = load_watchdog()
    fifo = tmp_path / "no-writer"
    os.mkfifo(fifo)
    child = subprocess.Popen([sys.executable, "-c", f"open({str(fifo)!r})"])
    try:
        deadline = time.monotonic() + 20
        said = ""
        while "path" not in said and time.monotonic() < deadline:
            time.sleep(0.1)
            said = watchdog.describe(child.pid, child.pid)
        assert f"pid {child.pid} tid {child.pid} (python" in said, said
        assert f"syscall openat path {str(fifo)!r}" in said, said
        assert "fifo_open" in said  # the wait channel, or the kernel stack where readable
    finally:
        child.kill()
        child.wait()
    assert (os.getpid(), os.getpid()) not in watchdog.uninterruptible()


def test_a_stopped_pytest_is_continued_after_the_report_and_the_run_goes_on(tmp_path):
    """gdb's attach stops its target; a gdb ended at its timeout used to leave pytest stopped,
    and the run was killed at the grace instead of failing one test (a CI run today)."""
    run = inner_pytest(
        tmp_path,
        """
import os
import signal

def test_stops_itself():
    os.kill(os.getpid(), signal.SIGSTOP)  # stopped as a dead gdb leaves it; the report continues it

def test_after_it():
    pass
""",
        grace="30",
    )
    out = run.stdout + run.stderr
    assert run.returncode == 1, out  # one test failed; the run was not killed
    assert "hang guard: test_inner.py::test_stops_itself still running after 2 s" in out
    assert "2 passed, 1 error" in out  # it passes once continued, then errs as hung


def test_a_hung_test_fails_though_it_ends_while_the_report_is_gathered(tmp_path):
    """The report continues a stopped pytest (gdb's detach) and then takes a second or more for
    the child's backtrace: the hung test ends meanwhile, and must fail all the same, not the
    test after it (the mark used to be written after the report)."""
    run = inner_pytest(
        tmp_path,
        """
import os
import signal
import subprocess

def test_stops_itself_beside_a_child():
    subprocess.Popen(["sleep", "983"])  # the busiest below pytest: its backtrace comes last
    os.kill(os.getpid(), signal.SIGSTOP)

def test_after_it():
    pass
""",
        grace="30",
    )
    out = run.stdout + run.stderr
    assert run.returncode == 1, out
    assert "2 passed, 1 error" in out, out
    assert "ERROR at teardown of test_stops_itself_beside_a_child" in out, out


def test_a_path_is_read_from_the_process_memory_or_the_report_says_why_not():
    """describe() names the path a blocked syscall was given by reading the caller's memory;
    an address it cannot read gives the reason in its place, never an exception in the report."""
    watchdog = load_watchdog()
    path = ctypes.create_string_buffer(b"/dev/shm/fastrtps_port7000\0trailing")
    assert watchdog.c_string(os.getpid(), ctypes.addressof(path)) == "/dev/shm/fastrtps_port7000"
    assert watchdog.c_string(os.getpid(), 0).startswith("(unreadable: ")  # page 0: never mapped
    assert watchdog.c_string(os.getpid(), 1 << 70).startswith("(unreadable: ")  # past off_t
    assert watchdog.c_string(2**22 + 7, 0).startswith("(unreadable: ")  # above pid_max: no such

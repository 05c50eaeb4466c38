"""Shared fixtures: a ROS domain of the test's own, and an rclpy context on it; and a guard
that turns a hung test into a failure with a diagnosis instead of a stalled suite.

The guard (pytest's runtest hooks) tells a watchdog process (hang_watchdog.py) when each
test begins and ends. A test still running `DART_TEST_LIMIT` seconds (420) after it began
gets a report on the run's real stdout and stderr (the test's name, every process below
pytest with its CPU share, pytest's own threads with their kernel wait channels, and gdb's
native backtraces of pytest and of the busiest few below it); then every process below
pytest is SIGKILLed, so that whatever the test waits on returns, and the test fails. If it
is still not done `DART_TEST_GRACE` seconds (120) later, pytest's main thread is stuck (in C
code, holding the GIL, where no thread of pytest's own could act): SIGABRT, faulthandler
prints every thread's Python stack, and the run ends. A process of its own, because rclpy
holds the GIL in every call but a wait set's wait: a Fast DDS call that never returns
freezes every Python thread.
"""

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from dart_bringup.launch import free_domain
from dart_bringup.shm import clean_zombie_segments

TEST_LIMIT = float(os.environ.get("DART_TEST_LIMIT", "420"))
TEST_GRACE = float(os.environ.get("DART_TEST_GRACE", "120"))
_watchdog: subprocess.Popen | None = None
# The watchdog's mark that the running test hung: a name of this run's own (a pid alone is
# reused, and an aborted run leaves its mark behind).
_fired = Path(tempfile.gettempdir()) / f"dart-hang-guard-{os.getpid()}-{time.time_ns()}"


@pytest.fixture
def domain():
    """A ROS_DOMAIN_ID no concurrent test run holds, localhost discovery only."""
    with free_domain() as domain_id:
        yield domain_id


@pytest.fixture
def ros_context(domain):
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    yield context
    context.try_shutdown()


def pytest_configure(config):
    """Start the watchdog with the run's real stdout and stderr (global capture is suspended
    here); it ends when pytest does (EOF on its stdin)."""
    global _watchdog
    out, err = os.dup(1), os.dup(2)
    _watchdog = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("hang_watchdog.py")), str(os.getpid()),
         str(TEST_LIMIT), str(TEST_GRACE), str(_fired)],
        stdin=subprocess.PIPE, stdout=out, stderr=err, start_new_session=True,
    )  # fmt: skip
    os.close(out)
    os.close(err)


def pytest_unconfigure(config):
    if _watchdog is not None:
        _watchdog.stdin.close()  # EOF: it exits, unless in a report (gdb), then killed
        try:
            _watchdog.wait(timeout=30)
        except subprocess.TimeoutExpired:
            _watchdog.kill()
    _fired.unlink(missing_ok=True)


def pytest_sessionfinish(session, exitstatus):
    """The tests kill nodes on purpose, some outside the launcher: remove the shared memory
    they left (dart_bringup.shm), which would otherwise stay in RAM until reboot."""
    clean_zombie_segments()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """A test's time runs from its setup (module fixtures' included) to its teardown's end."""
    _tell(f"start\t{item.nodeid}")
    return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if call.when == "teardown":
        _tell("end")
        if _fired.exists():
            _fired.unlink()
            report.outcome = "failed"
            report.longrepr = (f"hung: still running after DART_TEST_LIMIT={TEST_LIMIT:g} s; "
                               "the hang guard's report is on stdout and stderr")  # fmt: skip
    return report


def _tell(line: str) -> None:
    _watchdog.stdin.write(line.encode() + b"\n")
    _watchdog.stdin.flush()

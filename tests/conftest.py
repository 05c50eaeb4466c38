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
freezes every Python thread. A watchdog killed from outside is restarted at the next test,
with a line on the terminal saying so.
"""

import contextlib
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
_config: pytest.Config | None = None
_real_fds: tuple[int, ...] = ()  # the run's stdout and stderr, duplicated at configure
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


@pytest.fixture
def reset_server(domain):
    """A stand-in for the sim's hsr/reset and hsr/episode on the test's domain, whose answers
    can be held back (tests/reset_server.py)."""
    from reset_server import ResetServer

    server = ResetServer(domain)
    yield server
    server.close()


def pytest_configure(config):
    """Start the watchdog with the run's real stdout and stderr (global capture is suspended
    here: keep them for a restart); it ends when pytest does (EOF on its stdin)."""
    global _watchdog, _config, _real_fds
    _config = config
    _real_fds = os.dup(1), os.dup(2)
    _watchdog = _start_watchdog()


def _start_watchdog() -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("hang_watchdog.py")), str(os.getpid()),
         str(TEST_LIMIT), str(TEST_GRACE), str(_fired)],
        stdin=subprocess.PIPE, stdout=_real_fds[0], stderr=_real_fds[1], start_new_session=True,
    )  # fmt: skip


def pytest_unconfigure(config):
    if _watchdog is not None:
        _watchdog.stdin.close()  # EOF: it exits, unless in a report (gdb), then killed
        try:
            _watchdog.wait(timeout=30)
        except subprocess.TimeoutExpired:
            _watchdog.kill()
    for fd in _real_fds:
        os.close(fd)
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
    """Tell the watchdog; one that has died (killed from outside) is said so and restarted,
    so that later tests are still guarded rather than each failing on a broken pipe."""
    global _watchdog
    try:
        _send(line)
    except BrokenPipeError:
        with contextlib.suppress(BrokenPipeError):  # flushing fails again; closed all the same
            _watchdog.stdin.close()
        code = _watchdog.wait()
        terminal = _config.pluginmanager.get_plugin("terminalreporter")
        terminal.write_line(f"hang guard: the watchdog had exited ({code}); restarted")
        _watchdog = _start_watchdog()
        _send(line)


def _send(line: str) -> None:
    _watchdog.stdin.write(line.encode() + b"\n")
    _watchdog.stdin.flush()

"""Shared fixtures: a ROS domain of the test's own, and an rclpy context on it; and a guard
that turns a hung test into a failure with a diagnosis instead of a stalled suite.

The guard (autouse): a test still running `DART_TEST_LIMIT` seconds (420) after it started
gets a report on the real stderr (the test's name, every process it started with its CPU
share, and gdb's native backtraces of the busiest few), then every such process is SIGKILLed,
so that whatever the test waits on returns and it fails. If the test is still not done
`DART_TEST_GRACE` seconds (120) later, its own main thread is stuck (in C code, holding the
GIL): faulthandler prints every thread's Python stack and ends the run with exit code 1.
"""

import contextlib
import faulthandler
import os
import shutil
import signal
import subprocess
import threading

import pytest

from dart_bringup.launch import free_domain
from dart_bringup.shm import clean_zombie_segments

TEST_LIMIT = float(os.environ.get("DART_TEST_LIMIT", "420"))
TEST_GRACE = float(os.environ.get("DART_TEST_GRACE", "120"))
BACKTRACES = 3  # processes whose native stacks the report shows, busiest first
REPORT_BUDGET = 200  # s the report may take (gdb on BACKTRACES processes, 60 s each at most)
_stderr = None  # the run's real stderr, duplicated before any test's capture
_arming = threading.Lock()  # the backstop is armed by the watcher, disarmed by the teardown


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
    global _stderr
    _stderr = os.fdopen(os.dup(2), "w", buffering=1)  # global capture is suspended here


def pytest_sessionfinish(session, exitstatus):
    """The tests kill nodes on purpose, some outside the launcher: remove the shared memory
    they left (dart_bringup.shm), which would otherwise stay in RAM until reboot."""
    clean_zombie_segments()


@pytest.fixture(autouse=True)
def _hang_guard(request):
    done = threading.Event()
    fired = threading.Event()
    watcher = threading.Thread(target=_watch, args=(request.node.nodeid, done, fired),
                               daemon=True)  # fmt: skip
    watcher.start()
    yield
    with _arming:
        done.set()
        faulthandler.cancel_dump_traceback_later()
    if fired.is_set():
        pytest.fail(f"hung: still running after DART_TEST_LIMIT={TEST_LIMIT:g} s; the hang "
                    "guard's report is on stderr", pytrace=False)  # fmt: skip


def _watch(test: str, done: threading.Event, fired: threading.Event) -> None:
    if done.wait(TEST_LIMIT):
        return
    with _arming:  # not after the test's teardown has disarmed it
        if done.is_set():
            return
        fired.set()  # armed at once, in case this thread never runs again; re-armed below
        faulthandler.dump_traceback_later(TEST_GRACE + REPORT_BUDGET, exit=True, file=_stderr)
    pids = descendants(os.getpid())
    out = [f"\n=== hang guard: {test} still running after {TEST_LIMIT:g} s; its processes:"]
    out += [_ps(pids)]
    if shutil.which("gdb"):
        for pid in _busiest(pids)[:BACKTRACES]:
            out += [f"--- native backtrace of pid {pid}:", _backtrace(pid)]
    out += [f"=== hang guard: SIGKILL to {sorted(pids)}; the test fails\n"]
    _stderr.write("\n".join(out))
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    with _arming:
        if not done.is_set():
            faulthandler.dump_traceback_later(TEST_GRACE, exit=True, file=_stderr)


def descendants(root: int) -> set[int]:
    """Every living process below `root` (by parent pid, from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry))
    found, todo = set(), [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _ps(pids: set[int]) -> str:
    if not pids:
        return "(none)"
    run = subprocess.run(["ps", "-o", "pid,ppid,stat,pcpu,etime,args", "-p",
                          ",".join(map(str, sorted(pids)))],
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    return run.stdout


def _busiest(pids: set[int]) -> list[int]:
    ticks = {}
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            ticks[pid] = int(fields[11]) + int(fields[12])  # utime + stime
        except OSError:
            continue
    return sorted(ticks, key=ticks.get, reverse=True)


def _backtrace(pid: int) -> str:
    try:
        run = subprocess.run(["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt 12"],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    except subprocess.TimeoutExpired:
        return "(gdb timed out)"
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith(("#", "Thread"))]
    return "\n".join(lines[:400]) or run.stderr[-2000:]

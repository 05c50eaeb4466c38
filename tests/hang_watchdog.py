"""The suite's hang watchdog: a process of its own beside pytest (started by conftest.py), so
that it sees a hang even when pytest's main thread is stuck in C code holding the GIL (rclpy
holds it in every call but a wait set's wait: a Fast DDS call that never returns freezes
every Python thread of the process, a watcher thread included).

    python hang_watchdog.py PYTEST_PID LIMIT GRACE FIRED_FILE

Reads lines from stdin: `start<TAB>nodeid` when a test begins, `end` when it is done; EOF
when pytest exits (the watchdog then exits too). A test still running LIMIT seconds after it
began gets a report on stdout (the run's real one): its name, every process below pytest
with its CPU, the threads of pytest and of the busiest few below it with their CPU and kernel
wait channel, every thread of the machine in uninterruptible sleep (D) with its syscall, the
path that names and its kernel stack, and gdb's native backtraces of pytest and of the
busiest few below it (not of a process with a thread in D state: gdb would wait on it).
FIRED_FILE is written before the report (the test's teardown fails it), and after it every
process below pytest is SIGKILLed, so that whatever the test waits on returns. A test still
not done GRACE seconds later has a main thread that cannot come back: SIGABRT to pytest,
whose faulthandler prints every thread's Python stack, and the run ends.
"""

import contextlib
import os
import select
import shutil
import signal
import subprocess
import sys
import time

BACKTRACES = 3  # processes below pytest whose native stacks the report shows, busiest first
GDB_TIMEOUT = 30


def main(pytest_pid: int, limit: float, grace: float, fired_file: str) -> None:
    lines = Lines(sys.stdin.buffer.raw)
    test, deadline = None, None
    while True:
        timeout = None if deadline is None else deadline - time.monotonic()
        line = lines.next(timeout)
        if line is None:  # the deadline passed with the test still running
            fire(pytest_pid, test, limit, fired_file)
            line = lines.next(grace)  # its teardown's `end` comes before any next `start`
            if line is None:
                abort(pytest_pid, test, grace)
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(fired_file)  # nobody is left to read it
                return
        if line == "":  # EOF: pytest is gone
            return
        if line.startswith("start\t"):
            test, deadline = line.split("\t", 1)[1], time.monotonic() + limit
        elif line == "end":
            test, deadline = None, None


class Lines:
    """Lines from a pipe, each waited for with a timeout: None on timeout, "" on EOF."""

    def __init__(self, pipe):
        self.pipe, self.buffer, self.eof = pipe, b"", False

    def next(self, timeout: float | None) -> str | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while b"\n" not in self.buffer and not self.eof:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not select.select([self.pipe], [], [], left)[0]:
                return None
            chunk = os.read(self.pipe.fileno(), 4096)
            self.buffer += chunk
            self.eof = not chunk
        if b"\n" not in self.buffer:
            return ""
        line, self.buffer = self.buffer.split(b"\n", 1)
        return line.decode(errors="replace")


def fire(pytest_pid: int, test: str, limit: float, fired_file: str) -> None:
    # The mark first: gdb's detach (and backtrace's SIGCONT) lets a stopped pytest go on, and
    # under load its teardown came before a mark written after the report, so the hung test
    # passed (seen with make test's two test processes on 2 cores).
    with open(fired_file, "w") as f:
        f.write(test)
    pids = descendants(pytest_pid) - {os.getpid()}
    out = [f"\n=== hang guard: {test} still running after {limit:g} s; its processes:",
           ps(pids | {pytest_pid}),
           f"--- pytest's threads (pid {pytest_pid}) and where the kernel has them waiting:",
           threads(pytest_pid)]  # fmt: skip
    top = busiest(pids)[:BACKTRACES]
    for pid in top:
        out += [f"--- threads of pid {pid} (busiest first):", threads(pid, by_cpu=True)]
    stuck = uninterruptible()
    out += ["--- threads in uninterruptible sleep (D), system-wide: what they wait in:",
            "\n".join(describe(*t) for t in stuck) or "(none)"]  # fmt: skip
    if shutil.which("gdb"):
        held = {pid for pid, _ in stuck}
        for pid in [pytest_pid, *top]:
            who = "pytest" if pid == pytest_pid else f"pid {pid}"
            trace = "(skipped: a thread of it is in D state, which gdb waits on)"
            if pid not in held:
                trace = backtrace(pid)
            out += [f"--- native backtrace of {who}:", trace]
    out += [f"=== hang guard: SIGKILL to {sorted(pids)}; the test fails\n"]
    emit("\n".join(out))
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def abort(pytest_pid: int, test: str, grace: float) -> None:
    emit(f"\n=== hang guard: {test} still not done {grace:g} s after its processes were "
         "killed: pytest's main thread is stuck; SIGABRT to pytest, whose faulthandler prints "
         "every thread's Python stack\n")  # fmt: skip
    with contextlib.suppress(ProcessLookupError):
        os.kill(pytest_pid, signal.SIGCONT)  # a stopped process would not act on the abort
        os.kill(pytest_pid, signal.SIGABRT)
        deadline = time.monotonic() + 15
        while alive(pytest_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        if alive(pytest_pid):
            os.kill(pytest_pid, signal.SIGKILL)  # faulthandler off, or stuck itself


def stat(pid: int, tid: int | None = None) -> list[str] | None:
    """The fields of /proc/PID/stat (or of its thread TID) after the command's name (state,
    ppid, ...); None when the process is gone."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    try:
        with open(path) as f:
            return f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None


def alive(pid: int) -> bool:
    """Running (not gone, nor a zombie its parent has yet to reap)."""
    fields = stat(pid)
    return fields is not None and fields[0] != "Z"


def emit(text: str) -> None:
    for stream in (sys.stdout, sys.stderr):  # stdout: what CI shows; stderr: the run's log
        with contextlib.suppress(OSError):
            stream.write(text)
            stream.flush()


def descendants(root: int) -> set[int]:
    """Every living process below `root` (by parent pid, from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        fields = stat(int(entry)) if entry.isdigit() else None
        if fields is not None:
            children.setdefault(int(fields[1]), []).append(int(entry))
    found, todo = set(), [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def ps(pids: set[int]) -> str:
    return run(
        ["ps", "-o", "pid,ppid,stat,pcpu,etime,args", "-p", ",".join(map(str, sorted(pids)))]
    )


def threads(pid: int, *, by_cpu: bool = False) -> str:
    sort = ["--sort=-pcpu"] if by_cpu else []
    return run(["ps", "-L", "-o", "tid,stat,pcpu,time,wchan:32,comm", *sort, "-p", str(pid)])


# Syscalls that name a path, by number (x86-64): their name, and which argument the path is.
PATH_SYSCALLS = {2: ("open", 0), 4: ("stat", 0), 6: ("lstat", 0), 21: ("access", 0),
                 82: ("rename", 0), 83: ("mkdir", 0), 84: ("rmdir", 0), 87: ("unlink", 0),
                 257: ("openat", 1), 262: ("newfstatat", 1), 263: ("unlinkat", 1),
                 332: ("statx", 1)}  # fmt: skip


def uninterruptible() -> list[tuple[int, int]]:
    """(pid, tid) of every thread on the machine in D state (a kernel wait no signal ends)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        with contextlib.suppress(OSError):
            for tid in os.listdir(f"/proc/{entry}/task"):
                fields = stat(int(entry), int(tid))
                if fields is not None and fields[0] == "D":
                    found.append((int(entry), int(tid)))
    return found


def describe(pid: int, tid: int) -> str:
    """A thread blocked in the kernel: its names, wait channel, syscall (with the path it
    names, read from the process's memory) and kernel stack, as far as /proc shows them."""
    base = f"/proc/{pid}/task/{tid}"
    parts = [f"pid {pid} tid {tid} ({read(f'/proc/{pid}/comm')}/{read(f'{base}/comm')}) "
             f"waiting in {read(f'{base}/wchan') or '?'}"]  # fmt: skip
    call = read(f"{base}/syscall").split()
    if call and call[0].isdigit():
        name, argument = PATH_SYSCALLS.get(int(call[0]), (call[0], None))
        line = f"  syscall {name}"
        if argument is not None and len(call) > argument + 1:
            line += f" path {c_string(pid, int(call[argument + 1], 16))!r}"
        parts.append(line)
    parts += [f"  {ln}" for ln in read(f"{base}/stack").splitlines()[:12]]
    return "\n".join(parts)


def c_string(pid: int, address: int) -> str:
    """The NUL-terminated string at `address` in process `pid` (root reads any), or why not."""
    try:
        with open(f"/proc/{pid}/mem", "rb") as mem:
            mem.seek(address)
            return mem.read(512).split(b"\0", 1)[0].decode(errors="replace")
    except (OSError, ValueError, OverflowError) as e:
        return f"(unreadable: {e})"


def read(path: str) -> str:
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return ""


def busiest(pids: set[int]) -> list[int]:
    ticks = {}
    for pid in pids:
        if (fields := stat(pid)) is not None:
            ticks[pid] = int(fields[11]) + int(fields[12])  # utime + stime
    return sorted(ticks, key=ticks.get, reverse=True)


def backtrace(pid: int) -> str:
    out = run(["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt 16"], GDB_TIMEOUT)
    # A gdb killed at its timeout leaves the process it attached to stopped (T), and a stopped
    # pytest ends the run instead of failing one test (seen in CI): let it go on either way.
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGCONT)
    lines = [ln[:240] for ln in out.splitlines() if ln.startswith(("#", "Thread"))]
    return "\n".join(lines[:400]) or out[-2000:]


def run(command: list[str], timeout: float = 30) -> str:
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"({command[0]}: {e})"
    return done.stdout or done.stderr


if __name__ == "__main__":
    main(int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4])

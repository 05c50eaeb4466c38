"""Start nodes as real processes on a ROS domain of their own (there is no ros2 launch on PyPI).

    with free_domain() as domain:
        with NodeProcess("dart_teleop", "injector", {"mode": "gaussian"}, domain=domain) as inj:
            ...  # talk to it over DDS with ROS_DOMAIN_ID=domain
        inj.returncode  # 0 after a clean SIGINT shutdown

Each node runs through `ros2 run` in its own session (process group), logging to a file, and
is stopped with SIGINT, then SIGTERM, then SIGKILL, so that no process outlives its owner.
A node that exits with a non-zero code (killed, crashed) may leave its Fast DDS segment in
/dev/shm (32 MiB of RAM): the launcher removes such zombies then (dart_bringup.shm).
A launcher that is itself SIGKILLed cannot stop anything, so every node also dies with it:
a small preexec sets prctl(PR_SET_PDEATHSIG, SIGTERM) in the child (kept across the exec of
`ros2 run` and of the node; SIGTERM so that the node still shuts down cleanly and the
recorder closes its bags), and a child whose launcher is already gone stops at once.

The same preexec gives the child the default SIGINT, SIGQUIT and SIGTERM (and unblocks them):
a launcher started as `cmd &` from a non-interactive shell runs with SIGINT and SIGQUIT
ignored, an ignored disposition survives fork and exec, and Popen's restore_signals only
restores SIGPIPE, SIGXFZ and SIGXFSZ. Without it a node (or `ros2 topic hz`) would not stop on
Ctrl-C and a SIGQUIT would not kill it. `default_signals` is that reset alone, for a test's own
Popen (preexec_fn=default_signals).

Restart policy (ROS launch's `respawn`): a NodeSpec with `respawn=True` is started again
`respawn_delay` seconds after it exits, at most `respawn_max_retries` times (-1: always);
the respawned one gets `respawn_params` on top of its parameters (the recorder's
`resume:=true`: repair what the dead one left open, then record on) and appends to the same
log. Graph.check() applies it (every GraphProbe.wait calls check): a node that exits and
may restart is no failure; one that exits for good raises ChildDied. `restart_decision` is
the policy itself, free of processes.
"""

import contextlib
import ctypes
import fcntl
import json
import os
import random
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dart_bringup.shm import clean_zombie_segments

LOCK_DIR = Path(tempfile.gettempdir()) / "dart_teleop-ros-domains"
DOMAIN_IDS = range(1, 101)  # valid with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST


_HELD: dict[int, int] = {}  # domain -> the descriptor of its lock, while free_domain holds it


@contextlib.contextmanager
def free_domain():
    """Hold a ROS_DOMAIN_ID no other user of this module holds; set it in this process too.

    The lock is an flock on LOCK_DIR/<domain>.lock. Every process started on the domain from
    this process (`Process`) inherits the lock's descriptor, and an flock lasts while any
    descriptor of it is open: the domain stays taken until its last node has exited, also when
    the holder dies first (SIGKILLed, its nodes still shutting down on their death signal), so
    another run never starts a graph among a dying one's nodes. The node holds it because the
    project's `ros2 run` (launch_scripts' stand-in) execs the node; ros2cli's `ros2 run` starts
    it as a child with inherited descriptors closed, and there only the wrapper holds the lock,
    as only the wrapper gets the death signal. A node that never exits keeps its domain taken
    (one of DOMAIN_IDS' 100)."""
    LOCK_DIR.mkdir(exist_ok=True)
    ids = list(DOMAIN_IDS)
    random.shuffle(ids)
    for domain in ids:
        handle = open(LOCK_DIR / f"{domain}.lock", "w")  # noqa: SIM115 (held until exit)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
        os.environ.update(graph_env(domain))
        _HELD[domain] = handle.fileno()
        try:
            yield domain
        finally:
            _HELD.pop(domain, None)
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
            handle.close()
        return
    raise RuntimeError(f"every ROS_DOMAIN_ID in {DOMAIN_IDS} is held by another run")


# Callbacks a wait runs, once its time is up, before it says that what it waited for did not
# come (last_look): 100 idle turns take about 20 ms.
LAST_LOOK = 100


def spin_until(executor, done, timeout: float, period: float = 0.01) -> bool:
    """Spin `executor` until `done()` is true (True) or `timeout` seconds pass (False)."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            return last_look(executor, done)
        executor.spin_once(timeout_sec=period)
    return True


def last_look(executor, done) -> bool:
    """`done()` after running what is ready now, up to LAST_LOOK callbacks. A process that ran
    late (starved of CPU) past a wait's end has what it waited for delivered but not yet
    taken in: without this look, the wait would give up on an answer that is there."""
    for _ in range(LAST_LOOK):
        if done():
            return True
        executor.spin_once(timeout_sec=0)
    return done()


def graph_env(domain: int) -> dict[str, str]:
    return {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def ros_value(value) -> str:
    """A parameter value as `-p name:=VALUE` wants it: floats always with a decimal point.

    rcl's YAML parser refuses a list mixing integers and doubles, and reads 1e-05 as a string.
    A list with a float is all floats; strings in a list are double-quoted, so that a path or
    "1" stays a string.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str) and not value:
        return '""'  # rcl refuses `-p name:=` with nothing after it
    if isinstance(value, float | np.floating):
        return np.format_float_positional(float(value), trim="0")
    if isinstance(value, list | tuple | np.ndarray):
        if any(isinstance(v, float | np.floating) for v in value):  # [0.1, 0] is all doubles
            value = [float(v) for v in value]
        items = (json.dumps(v) if isinstance(v, str) else ros_value(v) for v in value)
        return "[" + ", ".join(items) + "]"
    return str(value)


def ros_args(params: dict | None = None, remaps: dict | None = None) -> list[str]:
    args = ["--ros-args"]
    for name, value in (params or {}).items():
        args += ["-p", f"{name}:={ros_value(value)}"]
    for old, new in (remaps or {}).items():
        args += ["-r", f"{old}:={new}"]
    return args


PR_SET_PDEATHSIG = 1  # linux/prctl.h
DEATH_SIGNAL = signal.SIGTERM  # a clean node shutdown (run_node), bags closed
try:  # looked up here: after fork, the child only calls it (no dlopen in a forked child)
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # not Linux
    _PRCTL = None


CHILD_SIGNALS = (signal.SIGINT, signal.SIGQUIT, signal.SIGTERM)  # default in every child


def default_signals() -> None:
    """In a forked child before exec: CHILD_SIGNALS back to SIG_DFL and unblocked, whatever
    the launcher inherited (`cmd &` in a script ignores SIGINT and SIGQUIT)."""
    for sig in CHILD_SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, CHILD_SIGNALS)


def _die_with(parent: int):
    """A preexec for Popen: default signals (default_signals), and the child gets
    DEATH_SIGNAL when its launcher (`parent`) dies.

    The kernel sends it when the thread that forked the child exits, so start and restart
    nodes from the launcher's main thread. Where prctl is missing (not Linux) only the
    signals are reset.
    """

    def preexec():
        default_signals()
        if _PRCTL is None:
            return
        _PRCTL(PR_SET_PDEATHSIG, int(DEATH_SIGNAL), 0, 0, 0)
        if os.getppid() != parent:  # the launcher died before prctl: nobody would signal
            os.kill(os.getpid(), DEATH_SIGNAL)

    return preexec


class Process:
    """A node process started from `command`, in its own session, logging to a file."""

    def __init__(self, command: list[str], *, name: str, domain: int, log_dir=None,
                 terminal: bool = False, append: bool = False,
                 env: dict | None = None):  # fmt: skip
        """`terminal`: the process reads and writes the terminal this one runs in (stdin and
        stdout inherited: the keyboard teleop); its stderr (the ROS log) still goes to the log.
        `append`: add to an existing log (a respawned node) instead of starting it afresh.
        `env`: more environment for this process (its DDS-Security enclave: security.py)."""
        self.name = name
        # Without a log_dir the log goes to a temporary directory of its own, removed when the
        # process leaves its `with` block cleanly (exit code 0, no exception) and kept otherwise,
        # so that a failure can still be read.
        self._own_log_dir = None if log_dir else Path(tempfile.mkdtemp(prefix="dart_teleop-"))
        log_dir = Path(log_dir or self._own_log_dir)
        self.log_path = log_dir / f"{name}.log"
        env = {**os.environ, **graph_env(domain), **(env or {}), "PYTHONUNBUFFERED": "1"}
        env["RCUTILS_COLORIZED_OUTPUT"] = "0"
        self.command = command
        with open(self.log_path, "ab" if append else "wb") as log:
            self.process = subprocess.Popen(
                command,
                stdout=None if terminal else log,
                stderr=log if terminal else subprocess.STDOUT,
                stdin=None if terminal else subprocess.DEVNULL,
                env=env,
                start_new_session=True,
                preexec_fn=_die_with(os.getpid()),
                pass_fds=(_HELD[domain],) if domain in _HELD else (),  # free_domain says why
            )
        self.pid = self.process.pid

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        code = self.stop()
        if self._own_log_dir and exc_type is None and code == 0:
            shutil.rmtree(self._own_log_dir, ignore_errors=True)

    @property
    def returncode(self):
        return self.process.poll()

    def alive(self) -> bool:
        return self.process.poll() is None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_for_log(self, text: str, timeout: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log():
                return True
            if not self.alive():
                return text in self.log()
            time.sleep(0.05)
        return False

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (a clean rclpy shutdown), then SIGTERM, then SIGKILL, to the whole group."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.process.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.process.pid, signal.SIGKILL)  # any child it left behind
        code = self.process.wait()
        if code != 0:  # killed, or crashed: its DDS segment may be left in /dev/shm
            clean_zombie_segments()
        return code


def node_command(package, executable, params=None, remaps=None, args=()) -> list[str]:
    """`ros2 run PACKAGE EXECUTABLE --ros-args ARGS -p name:=value ... -r from:=to ...`.

    `args` (a `--params-file`) go first: rcl lets the later argument win, so the parameters
    given one by one override the file's, as a user who passes both means."""
    return ["ros2", "run", package, executable, "--ros-args", *args,
            *ros_args(params, remaps)[1:]]  # fmt: skip


class NodeProcess(Process):
    """A node started with `node_command`, named by its executable."""

    def __init__(self, package, executable, params=None, *, domain, log_dir=None, remaps=None,
                 args=(), terminal: bool = False, append: bool = False,
                 env: dict | None = None, prefix: tuple = ()):  # fmt: skip
        """`prefix`: a command the node runs under (ROS launch's prefix), e.g. ("ip", "netns",
        "exec", "hostb") or ("nice", "-n", "10"); it must exec the node in its own process,
        so that the node's signals and exit code are the prefix's."""
        command = [*prefix, *node_command(package, executable, params, remaps, args)]
        super().__init__(command, name=executable, domain=domain, log_dir=log_dir,
                         terminal=terminal, append=append, env=env)  # fmt: skip


@dataclass(frozen=True)
class NodeSpec:
    """One node of a graph: what `ros2 run` starts, with which parameters, and whether it is
    started again when it exits (ROS launch's respawn, respawn_delay, respawn_max_retries)."""

    package: str
    executable: str
    params: dict = field(default_factory=dict)
    args: tuple = ()  # more ROS arguments after the parameters: ("--params-file", PATH)
    terminal: bool = False  # reads the terminal (the keyboard teleop): stdin/stdout inherited
    respawn: bool = False  # start it again when it exits
    respawn_delay: float = 0.0  # s after its exit is noticed
    respawn_max_retries: int = -1  # restarts at most (-1: no limit)
    respawn_params: dict = field(default_factory=dict)  # on top of `params` when respawned
    env: dict = field(default_factory=dict)  # more environment (its security enclave)
    prefix: tuple = ()  # a command it runs under (ROS launch's prefix): ("ip", "netns", ...)

    def __post_init__(self):
        if self.respawn_delay < 0:
            raise ValueError(f"{self.executable}: respawn_delay must be >= 0 s; got "
                             f"{self.respawn_delay}")  # fmt: skip
        if self.respawn_max_retries < -1:
            raise ValueError(f"{self.executable}: respawn_max_retries must be -1 (no limit) "
                             f"or >= 0; got {self.respawn_max_retries}")  # fmt: skip


class ChildDied(RuntimeError):
    pass


def restart_decision(spec: NodeSpec, restarts: int, since_exit: float, *,
                     expected: bool = False, code: int | None = None) -> str:  # fmt: skip
    """What to do with `spec`'s exited process: "restart", "wait" (its delay runs) or "end".

    `restarts`: how often it was restarted already; `since_exit`: seconds since its exit was
    noticed; `expected` with exit `code` 0: a node whose clean exit ends its part (the teleop's
    quit) is never restarted, whatever its policy.
    """
    if expected and code == 0:
        return "end"
    if not spec.respawn:
        return "end"
    if 0 <= spec.respawn_max_retries <= restarts:
        return "end"
    return "restart" if since_exit >= spec.respawn_delay else "wait"


class Graph:
    """Nodes started together on one domain and stopped together, last-started first."""

    def __init__(self, specs: list[NodeSpec], *, domain: int, log_dir):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.domain = domain
        self.specs = {spec.executable: spec for spec in specs}
        self.nodes = {}
        self.codes = {}  # exit codes, once stopped
        self.restarts = {spec.executable: 0 for spec in specs}  # respawns so far
        self.exits = {}  # name -> monotonic time its exit was noticed (its delay runs)
        self.events = []  # what check() did, one line each (see check)
        self.stopping = False
        try:
            for spec in specs:
                self.nodes[spec.executable] = self._start(spec)
        except BaseException:
            self.stop()
            raise

    def _start(self, spec: NodeSpec, respawn: bool = False) -> NodeProcess:
        params = {**spec.params, **spec.respawn_params} if respawn else spec.params
        return NodeProcess(
            spec.package, spec.executable, params, domain=self.domain, log_dir=self.log_dir,
            args=spec.args, terminal=spec.terminal, append=respawn, env=spec.env,
            prefix=spec.prefix,
        )  # fmt: skip

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    def pids(self) -> dict[str, int]:
        return {name: node.pid for name, node in self.nodes.items()}

    def check(self, expected: tuple[str, ...] = ()) -> list[str]:
        """Restart the exited nodes whose policy says so; return the new `events` lines.

        Raise ChildDied naming the first node that exited for good, with the end of its log;
        a node in `expected` that exited with code 0 is left as it is (its part is over).
        """
        new = []
        for name, node in list(self.nodes.items()):
            if self.stopping or node.alive():
                continue
            code = node.returncode
            seen = self.exits.setdefault(name, time.monotonic())
            # A process put into `nodes` by hand has no spec: it is never restarted.
            spec = self.specs.get(name) or NodeSpec("", name)
            decision = restart_decision(spec, self.restarts.get(name, 0),
                                        time.monotonic() - seen,
                                        expected=name in expected, code=code)  # fmt: skip
            if decision == "end" and name in expected and code == 0:
                continue
            if decision == "end":
                tail = "\n".join(node.log().splitlines()[-15:])
                again = f" (after {self.restarts[name]} restarts)" if spec.respawn else ""
                raise ChildDied(f"{name} exited with code {code}{again}:\n{tail}")
            if decision == "wait":
                continue
            if code != 0:
                clean_zombie_segments()  # what the dead one left in /dev/shm (shm.py)
            self.restarts[name] += 1
            del self.exits[name]
            limit = self.specs[name].respawn_max_retries
            with open(node.log_path, "a") as log:
                log.write(f"\n--- launch: {name} exited with code {code}; respawn "
                          f"{self.restarts[name]} ---\n")  # fmt: skip
            self.nodes[name] = self._start(self.specs[name], respawn=True)
            count = f"{self.restarts[name]}" + (f" of {limit}" if limit >= 0 else "")
            new.append(f"{name} exited with code {code}; restarted ({count}) as pid "
                       f"{self.nodes[name].pid}")  # fmt: skip
        self.events += new
        return new

    def stop(self, first: tuple[str, ...] = ()) -> dict[str, int]:
        """Stop `first` (in order), then the rest, newest first; return the exit codes."""
        self.stopping = True  # nothing is restarted from here on
        order = [n for n in first if n in self.nodes]
        order += [n for n in reversed(self.nodes) if n not in order]
        self.codes = {name: self.nodes[name].stop() for name in order}
        return self.codes

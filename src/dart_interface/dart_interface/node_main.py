"""The `main` of every node: `--help`, build, spin, shut down cleanly.

    def main(args=None):
        return run_node(Injector, "injector", args, params=PARAMS, doc=__doc__)

`-h`/`--help` (before any `--ros-args`) prints the node's description and parameter table and
exits 0 without starting anything. Ctrl-C and SIGTERM only ask for a stop, taken between
callbacks: rclpy's own handler would raise KeyboardInterrupt wherever Python is, in the middle
of a bag write or close too, and leave the recorder's bags half closed. Invalid start-up
parameters (ValueError or rclpy's ParameterException from the node's constructor) exit 2 with
the reason on stderr: a node running with settings other than the ones asked for would record
mislabelled data; so do ROS arguments rcl cannot parse (`-p session:=` without a value).
A node that steps on its own (replay) passes `step`: called after every
spin, it returns the next spin's timeout, or None once the node is done. The exit code after
a clean stop is the node's `exit_code` attribute when it has one (replay: 2 when the
subscribers it waited for never came), else 0.

A node that must not lose what the middleware already delivered to it (the recorder) passes
`drain`: after a stop signal, before the node goes, the executor runs on while `drain(node)`
(a count of what the node has taken in) keeps changing, until it has waited DRAIN_QUIET s in
all without a change (time in other callbacks, a slow flush, does not count), at most
DRAIN_MOST s: a node starved of CPU when Ctrl-C comes has its backlog waiting, which a stop
at the next callback would throw away. What arrives meanwhile is taken in too (a graph still
running sends on: up to DRAIN_MOST s of it).

A node asked to stop always stops: `stop_grace` seconds (20) after the first Ctrl-C or
SIGTERM, a node still in its shutdown (a middleware teardown or a renderer that hangs) says so
on stderr and exits EXIT_STUCK (3) at once. A node orphaned by a SIGKILLed launcher gets only
the kernel's one SIGTERM (PR_SET_PDEATHSIG), so nothing else would ever end it; the recorder's
bag left open by such an exit is what `--repair` salvages.
"""

import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.signals import SignalHandlerOptions

from dart_interface.params import ParamSpec, help_text

RCLError = rclpy_implementation.RCLError
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
POLL = 0.1  # s: the longest a stop request waits for the executor to come back
STOP_GRACE = 20.0  # s from the first stop signal to a forced exit
DRAIN_QUIET = 0.2  # s without a new message that end a drain
DRAIN_MOST = 2.0  # s a drain lasts at most (a live graph keeps sending)
EXIT_STUCK = 3

__all__ = ["RCLError", "asks_for_help", "run_node"]


def asks_for_help(argv: Sequence[str]) -> bool:
    """`-h` or `--help` among the arguments before `--ros-args`."""
    own = list(argv)
    if "--ros-args" in own:
        own = own[: own.index("--ros-args")]
    return "-h" in own or "--help" in own


def usage(name: str, params: Sequence[ParamSpec] = (), doc: str | None = None) -> str:
    head = (doc or "").strip().splitlines()[:1]
    lines = [f"usage: {name} [--ros-args -p NAME:=VALUE ... -r FROM:=TO ...]", *head]
    if params:
        lines += ["", help_text(params)]
    return "\n".join(lines)


def run_node(
    factory,
    name: str,
    args=None,
    *,
    params: Sequence[ParamSpec] = (),
    doc: str | None = None,
    step: Callable | None = None,
    stop_grace: float = STOP_GRACE,
    executor_class=SingleThreadedExecutor,
    drain: Callable | None = None,
) -> int:
    """Spin `factory()` until Ctrl-C or SIGTERM (both end in a clean shutdown, exit 0).

    `executor_class`: the recorder's is rclpy's EventsExecutor (recorder.py says why).
    `drain`: see the module doc."""
    argv = sys.argv[1:] if args is None else list(args)
    if asks_for_help(argv):
        print(usage(name, params, doc))
        return 0
    stop = threading.Event()

    def on_signal(signum, _frame) -> None:
        if not stop.is_set():
            stop.set()
            threading.Thread(target=_exit_if_stuck, args=(name, signum, stop_grace),
                             daemon=True).start()  # fmt: skip

    previous = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as err:  # rcl could not parse the --ros-args (`-p name:=` without a value)
        print(f"{name}: invalid ROS arguments: {err}", file=sys.stderr)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        return 2
    try:
        node = factory()
    except (ValueError, ParameterException) as err:
        print(f"{name}: invalid start-up parameters: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        return 2
    executor = executor_class()
    executor.add_node(node)
    timeout = POLL
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=timeout)
            if step is not None:
                timeout = step(node, executor)
                if timeout is None:
                    break
                timeout = min(timeout, POLL)
        if drain is not None and stop.is_set() and rclpy.ok():
            start, taken = time.monotonic(), _drain(executor, lambda: drain(node))
            if taken:
                seconds = time.monotonic() - start
                node.get_logger().info(f"took in {taken} message(s) while draining after the "
                                       f"stop signal ({seconds:.2f} s)")  # fmt: skip
    except ExternalShutdownException:
        pass
    except RCLError:
        if rclpy.ok():  # else the context was shut down under the executor: a clean stop
            raise
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return getattr(node, "exit_code", 0)


def _drain(executor, taken: Callable[[], int]) -> int:
    """Spin until `taken()` has stayed the same through DRAIN_QUIET s of waiting, or for
    DRAIN_MOST s in all; how much it grew. A spin counts as waiting for at most its timeout:
    one that ran a slow callback other than a message's is no sign that the backlog is gone."""
    wait = DRAIN_QUIET / 4
    start, idle = time.monotonic(), 0.0
    first = count = taken()
    while idle < DRAIN_QUIET and time.monotonic() - start < DRAIN_MOST:
        began = time.monotonic()
        executor.spin_once(timeout_sec=wait)
        if (new := taken()) != count:
            count, idle = new, 0.0
        else:
            idle += min(time.monotonic() - began, wait)
    return count - first


def _exit_if_stuck(name: str, signum: int, grace: float) -> None:
    """Runs beside the shutdown; a daemon thread, so a clean exit never waits for it."""
    time.sleep(grace)
    print(f"{name}: still shutting down {grace:g} s after {signal.Signals(signum).name}; "
          f"exiting now with code {EXIT_STUCK}", file=sys.stderr, flush=True)  # fmt: skip
    os._exit(EXIT_STUCK)

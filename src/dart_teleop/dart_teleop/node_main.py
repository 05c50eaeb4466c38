"""The `main` of every dart_teleop / dart_trainer node: build, spin, shut down cleanly."""

import signal
import sys
import threading

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.signals import SignalHandlerOptions

RCLError = rclpy_implementation.RCLError
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
POLL = 0.1  # s: the longest a stop request waits for the executor to come back


def run_node(factory, name: str, args=None) -> int:
    """Spin `factory()` until Ctrl-C or SIGTERM (both end in a clean shutdown, exit 0).

    The signals only ask for a stop, taken between callbacks: rclpy's own handler would
    raise KeyboardInterrupt wherever Python is, in the middle of a bag write or close too,
    and leave the recorder's bags half closed. Invalid start-up parameters (ValueError or
    rclpy's ParameterException from the node's constructor) exit 2 with the reason on
    stderr: a node running with settings other than the ones asked for would record
    mislabelled data.
    """
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = factory()
    except (ValueError, ParameterException) as err:
        print(f"{name}: invalid start-up parameters: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=POLL)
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
    return 0

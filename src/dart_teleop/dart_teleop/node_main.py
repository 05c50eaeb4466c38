"""The `main` of every dart_teleop / dart_trainer node: build, spin, shut down cleanly."""

import sys

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation

RCLError = rclpy_implementation.RCLError


def run_node(factory, name: str, args=None) -> int:
    """Spin `factory()` until Ctrl-C or SIGTERM (both end in a clean shutdown, exit 0).

    Invalid start-up parameters (ValueError or rclpy's ParameterException from the node's
    constructor) exit 2 with the reason on stderr: a node running with settings other than
    the ones asked for would record mislabelled data.
    """
    rclpy.init(args=args)
    try:
        node = factory()
    except (ValueError, ParameterException) as err:
        print(f"{name}: invalid start-up parameters: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGINT/SIGTERM can shut the context down while the executor builds its wait set:
        # that is the same clean stop; anything else is a real error.
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0

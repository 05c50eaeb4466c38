"""Benchmark baseline: a bare raw subscriber; prints the count of all it took at exit.

Subscribes to the TOPIC arguments (`python benchmarks/raw_counter.py [--write FILE] [TOPIC
...]`), by default to the head image. `--write FILE`: also append every message's bytes to
FILE, as they come (the least a recorder must do: the bare write path, no bag format). It
keeps freed memory as the recorder does (dart_interface.memory), so that a comparison with
the recorder measures the recorder's own work.
"""

import argparse
import contextlib

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from dart_interface.memory import keep_freed_memory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", metavar="FILE", help="append every message's bytes to FILE")
    parser.add_argument("topics", nargs="*", default=["hsr/head_camera/image_raw"])
    args = parser.parse_args()
    keep_freed_memory()
    rclpy.init()
    node = rclpy.create_node("raw_counter")
    count = [0]
    with contextlib.ExitStack() as stack:
        out = stack.enter_context(open(args.write, "wb")) if args.write else None

        def received(data: bytes) -> None:
            count[0] += 1
            if out is not None:
                out.write(data)

        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)  # the recorder's
        for topic in args.topics:
            node.create_subscription(Image, topic, received, qos, raw=True)
        with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
            rclpy.spin(node)
    print(f"received {count[0]}", flush=True)


if __name__ == "__main__":
    main()

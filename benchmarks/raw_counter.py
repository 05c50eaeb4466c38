"""Benchmark baseline: a bare raw subscriber; prints the count of all it took at exit.

Subscribes to the TOPIC arguments (`python benchmarks/raw_counter.py [TOPIC ...]`), by
default to the head image.
"""

import contextlib
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("raw_counter")
    count = [0]

    def received(_data: bytes) -> None:
        count[0] += 1

    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)  # the recorder's depth
    for topic in sys.argv[1:] or ["hsr/head_camera/image_raw"]:
        node.create_subscription(Image, topic, received, qos, raw=True)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        rclpy.spin(node)
    print(f"received {count[0]}", flush=True)


if __name__ == "__main__":
    main()

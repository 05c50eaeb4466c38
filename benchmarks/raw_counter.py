"""Benchmark baseline: a bare raw subscriber to the head image; prints its count at exit."""

import contextlib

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
    node.create_subscription(Image, "hsr/head_camera/image_raw", received, qos, raw=True)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        rclpy.spin(node)
    print(f"received {count[0]}", flush=True)


if __name__ == "__main__":
    main()

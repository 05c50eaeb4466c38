"""Benchmark source: VGA rgb8 images, each followed by its hsr/episode status, as the sim does.

    python benchmarks/image_source.py --rate 30 --seconds 60   (rate 0: as fast as possible)
Prints the number of images published.
"""

import argparse
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import Image

from dart_interface.qos import LATCHED_QOS, SENSOR_QOS

IMAGE_QOS = SENSOR_QOS  # as the sim's camera
LATCHED = LATCHED_QOS


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rate", type=float, default=0.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--subscribers", type=int, default=2, help="wait for this many")
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("image_source")
    images = node.create_publisher(Image, "hsr/head_camera/image_raw", IMAGE_QOS)
    status = node.create_publisher(DiagnosticStatus, "hsr/episode", LATCHED)
    while images.get_subscription_count() < args.subscribers:
        time.sleep(0.05)
    time.sleep(1.0)
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8).tobytes()
    msg = Image(height=480, width=640, encoding="rgb8", step=640 * 3, data=frame)
    start = time.perf_counter()
    count = 0
    while time.perf_counter() - start < args.seconds:
        stamp_ns = 10**9 + count * 10**6
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        images.publish(msg)
        values = {"episode": 0, "seed": 0, "step": count, "done": "false", "stamp": stamp_ns}
        status.publish(
            DiagnosticStatus(values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        )
        count += 1
        if args.rate > 0:
            time.sleep(max(0.0, start + count / args.rate - time.perf_counter()))
    print(count, flush=True)
    time.sleep(2.0)  # let reliable deliveries finish
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()

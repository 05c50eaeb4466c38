"""Benchmark source: VGA rgb8 images, each followed by its hsr/episode status, as the sim does.

    python benchmarks/image_source.py --rate 30 --seconds 60   (rate 0: as fast as possible)
    python benchmarks/image_source.py --rate 30 --cameras 3    (and hsr/camera_1, hsr/camera_2)
Prints the number of images published, all cameras together. Every camera's image of an
observation carries the observation's stamp, as a multi-camera sim stamps them.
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


def camera_topics(cameras: int) -> list[str]:
    """The head camera's image topic, then hsr/camera_K/image_raw for K = 1 .. cameras - 1."""
    return ["hsr/head_camera/image_raw"] + [f"hsr/camera_{k}/image_raw" for k in range(1, cameras)]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rate", type=float, default=0.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--subscribers", type=int, default=2, help="wait for this many")
    parser.add_argument("--cameras", type=int, default=1, help="the head camera and N-1 more")
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("image_source")
    topics = camera_topics(args.cameras)
    images = [node.create_publisher(Image, topic, IMAGE_QOS) for topic in topics]
    status = node.create_publisher(DiagnosticStatus, "hsr/episode", LATCHED)
    while min(p.get_subscription_count() for p in images) < args.subscribers:
        time.sleep(0.05)
    time.sleep(1.0)
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8).tobytes()
    msg = Image(height=480, width=640, encoding="rgb8", step=640 * 3, data=frame)
    start = time.perf_counter()
    count = published = 0
    while time.perf_counter() - start < args.seconds:
        stamp_ns = 10**9 + count * 10**6
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        for publisher in images:
            publisher.publish(msg)
        values = {"episode": 0, "seed": 0, "step": count, "done": "false", "stamp": stamp_ns}
        status.publish(
            DiagnosticStatus(values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        )
        count += 1
        published += len(images)
        if args.rate > 0:
            time.sleep(max(0.0, start + count / args.rate - time.perf_counter()))
    print(published, flush=True)
    time.sleep(2.0)  # let reliable deliveries finish
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()

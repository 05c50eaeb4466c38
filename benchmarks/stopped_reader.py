"""A stopped reader of the camera (Ctrl-Z on a viewer, a debugger) versus the lockstep loop.

The lockstep sim steps when its observation is answered; the answerer here acts as the teleop
does, by the images. A second reader of the images is SIGSTOPped for 15 steps, 3 times over.
Reported: the longest wait for a new image while it is stopped versus while nothing is
stopped, each run under the Fast DDS profile of launch_scripts/env.sh (fastdds.xml, a 32 MiB
shared-memory segment) and, as the baseline, under Fast DDS's default (512 KiB). With the
default, the stopped reader pins the segment's buffers, images are lost to the answerer too
and come back only on the writer's repair: the loop stalls for seconds. Target: with the
profile, the longest wait while stopped at most 5x the free-running one; exit 1 when missed.
The sim and the stopped reader run under each profile; the answerer (this process) under
Fast DDS's defaults both times (Fast DDS reads its profile once per process, at the first
participant: the default run's).
`--json PATH` writes the rows for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/stopped_reader.py
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from bench_result import add_json_argument, finish, row
from geometry_msgs.msg import TwistStamped

from dart_bringup.launch import NodeProcess, free_domain
from dart_bringup.probe import SimProbe
from dart_interface import names

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "src" / "dart_interface" / "dart_interface" / "fastdds.xml"
TARGET = 5.0
READER = """
import signal, sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
rclpy.init()
node = rclpy.create_node("stopped_reader")
deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
node.create_subscription(Image, "hsr/head_camera/image_raw", lambda m: None, deep)
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


def answer_images(probe, publisher, steps: int, timeout: float = 30.0) -> float:
    """Answer `steps` new images by their stamps (again every 1.5 s while none comes); the
    longest wait (s) for a new one, or `timeout` when they did not all come within it (with
    the default segment the loop can stall until the stopped reader runs again)."""
    start = last_image = last_sent = time.monotonic()
    answered, worst, done = None, 0.0, 0
    while done < steps:
        if time.monotonic() - start > timeout:
            print(f"  stalled: {done} of {steps} steps in {timeout:g} s", flush=True)
            return timeout
        probe.spin_for(0.002)
        newest, now = max(probe.images), time.monotonic()
        if newest != answered:
            worst, last_image, answered, done = max(worst, now - last_image), now, newest, done + 1
        elif now - last_sent <= 1.5:
            continue
        last_sent = now
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = newest
        publisher.publish(msg)
    return worst


def run(profile: str, image: int, log_dir: Path) -> tuple[float, float]:
    """(longest wait free-running, longest wait with the reader stopped) under `profile`."""
    env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": profile}
    if not profile:
        env.pop("FASTRTPS_DEFAULT_PROFILES_FILE")
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)  # this process's participant too
    try:
        with free_domain() as domain:
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=domain)
            reader = subprocess.Popen([sys.executable, "-c", READER],
                                      env={**env, "ROS_DOMAIN_ID": str(domain)})  # fmt: skip
            params = {"lockstep": True, "horizon": 1000, "wait_for_subscribers": 2,
                      "image_width": image, "image_height": image}  # fmt: skip
            try:
                with NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=log_dir):
                    probe = SimProbe(context)
                    drive = probe.node.create_publisher(TwistStamped, names.EXECUTED_CMD, 10)
                    probe.wait(lambda: probe.images, 60, "the first observation")
                    free = answer_images(probe, drive, 45)
                    stopped = 0.0
                    for _ in range(3):
                        reader.send_signal(signal.SIGSTOP)
                        stopped = max(stopped, answer_images(probe, drive, 15))
                        reader.send_signal(signal.SIGCONT)
                        probe.spin_for(0.2)
                    probe.destroy()
            finally:
                reader.send_signal(signal.SIGCONT)
                reader.terminate()
                reader.wait(30)
                context.try_shutdown()
    finally:
        os.environ.clear()
        os.environ.update(saved)
    return free, stopped


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image", type=int, default=128, help="image width and height")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="dart-stopped-") as tmp:
        default = run("", args.image, Path(tmp))
        ours = run(str(PROFILE), args.image, Path(tmp))
    for name, (free, stopped) in (("default 512 KiB", default), ("fastdds.xml", ours)):
        print(f"{name:>16}: longest wait for an image {free * 1e3:7.1f} ms free-running, "
              f"{stopped * 1e3:7.1f} ms with a reader stopped ({stopped / free:.1f}x)")  # fmt: skip
    ratio = ours[1] / ours[0]
    print(f"with fastdds.xml: {ratio:.1f}x (target <= {TARGET}: "
          f"{'met' if ratio <= TARGET else 'NOT met'})")  # fmt: skip
    size = f"{args.image}x{args.image}"
    return finish(args, [
        row(f"longest image wait, a reader stopped, {size}, fastdds.xml (vs free-running)",
            ours[1] * 1e3, ours[0] * 1e3, unit="ms", target=TARGET),
        row(f"longest image wait, a reader stopped, {size}, default segment (vs free-running)",
            default[1] * 1e3, default[0] * 1e3, unit="ms"),
    ])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())

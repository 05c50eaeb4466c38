"""Control steps per second of the sim node in lockstep versus the bare core loop.

Core: HsrClutterEnv.step (physics, RGB render, success scoring) in a plain loop, no ROS.
Node: `ros2 run hsr_sim sim` in lockstep as a separate process, answered by an instant
responder in this process that subscribes to the head image (raw) and replies with a command
stamped like it, over real DDS. Both use the same image size and a zero command (the episode
never ends), measured in alternating windows of the same run. Target: node/core >= 0.7; exit
1 when missed. `--json PATH` writes the rows for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/sim_rate.py [--seconds 10]
"""

import argparse
import sys
import time

import numpy as np
import rclpy
from bench_result import add_json_argument, finish, row
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from dart_bringup.launch import NodeProcess, free_domain
from dart_teleop.cdr import header_stamp
from hsr_sim.env import HsrClutterEnv

TARGET = 0.7
HORIZON = 100_000  # the largest the sim accepts: the zero-command episode never ends


def measure(seconds: float, windows: int, width: int, height: int) -> tuple[list, list]:
    """Steps/s of the core loop and of the node, in alternating windows of `seconds`.

    Alternating (core, node, core, node, ...) exposes both to the same machine load; the
    sim process idles in lockstep while the responder holds its answer.
    """
    core_rates, node_rates = [], []
    with (
        free_domain() as domain,
        HsrClutterEnv(image_width=width, image_height=height, horizon=HORIZON) as env,
    ):
        env.reset(0)
        params = {"image_width": width, "image_height": height, "horizon": HORIZON, "seed": 0}
        with NodeProcess("hsr_sim", "sim", params, domain=domain) as sim:
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=domain)
            try:
                node = rclpy.create_node("instant_responder", context=context)
                executor = SingleThreadedExecutor(context=context)
                executor.add_node(node)
                qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
                pub = node.create_publisher(TwistStamped, "hsr/cmd_vel", qos)
                state = {"answering": True, "answered": 0, "latest": None}

                def reply(stamp_ns: int) -> None:
                    command = TwistStamped()
                    stamp = command.header.stamp
                    stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
                    pub.publish(command)
                    state["answered"] += 1

                def answer(image: bytes) -> None:
                    # Instant: the stamp straight from the serialized header, no deserializing.
                    state["latest"] = header_stamp(image)
                    if state["answering"]:
                        reply(state["latest"])

                node.create_subscription(Image, "hsr/head_camera/image_raw", answer, qos, raw=True)
                deadline = time.monotonic() + 60
                while state["answered"] < 20:  # connected and warm (the sim resends unanswered)
                    if time.monotonic() > deadline or not sim.alive():
                        raise RuntimeError(f"the sim did not answer: {sim.log()}")
                    executor.spin_once(timeout_sec=0.1)
                for _ in range(windows):
                    state["answering"] = False
                    executor.spin_once(timeout_sec=0.05)  # the last answer's image, if in flight
                    steps, start = 0, time.perf_counter()
                    while time.perf_counter() - start < seconds:
                        env.step(np.zeros(3))
                        steps += 1
                    core_rates.append(steps / (time.perf_counter() - start))
                    state["answering"] = True
                    reply(state["latest"])
                    first, start = state["answered"], time.perf_counter()
                    while time.perf_counter() - start < seconds:
                        executor.spin_once(timeout_sec=0.1)
                    node_rates.append((state["answered"] - first) / (time.perf_counter() - start))
            finally:
                context.try_shutdown()
    return core_rates, node_rates


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="length of each window")
    parser.add_argument("--windows", type=int, default=8, help="windows of each kind")
    parser.add_argument("--width", type=int, default=128)
    parser.add_argument("--height", type=int, default=128)
    add_json_argument(parser)
    args = parser.parse_args(argv)
    core_rates, node_rates = measure(args.seconds, args.windows, args.width, args.height)
    core, node = float(np.median(core_rates)), float(np.median(node_rates))
    ratio = node / core
    print(
        f"image {args.width}x{args.height}, {args.windows} alternating windows of "
        f"{args.seconds:g} s each; medians"
    )
    print(f"core loop (step + render, no ROS): {core:8.1f} steps/s")
    print(f"sim node, lockstep over DDS:       {node:8.1f} steps/s")
    verdict = "met" if ratio >= TARGET else "NOT met"
    print(f"ratio node/core: {ratio:.3f} (target >= {TARGET}: {verdict})")
    figure = f"sim node lockstep rate, {args.width}x{args.height} (vs bare core loop)"
    return finish(args, [row(figure, node, core, unit="steps/s", target=TARGET, op=">=")])


if __name__ == "__main__":
    sys.exit(main())

"""Latency of the injector hop versus a plain relay node, measured in the same run.

Both run as separate processes on one ROS domain. A probe sends one label at a time and
waits for its answer (ping-pong), alternating between the relay and the injector (gaussian
mode), so both see the same machine load. Prints p50/p99 round trips and the injector/relay
ratios. Target: p50 and p99 ratios <= 1.3, and no injector round trip lost; exit 1 when
missed. `--json PATH` writes the rows for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/injector_latency.py [--samples 3000]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from bench_result import add_json_argument, finish, row
from geometry_msgs.msg import TwistStamped

from dart_bringup.launch import NodeProcess, Process, free_domain
from dart_bringup.probe import GraphProbe
from dart_interface import names, qos

HERE = Path(__file__).resolve().parent
TARGET = 1.3
SIGMA = [4e-4, 1e-4, 0.0, 1e-4, 2e-4, 0.0, 0.0, 0.0, 9e-4]


class PingPong(GraphProbe):
    """Sends one label at a time on each hop and times its answer."""

    def __init__(self, context, hops: dict[str, tuple[str, str]]):
        super().__init__(context, "latency_probe")
        self.pubs, self.answered = {}, None
        for name, (out_topic, in_topic) in hops.items():
            self.pubs[name] = self.node.create_publisher(TwistStamped, out_topic, qos.COMMAND_QOS)
            self.node.create_subscription(TwistStamped, in_topic, self._answer, qos.COMMAND_QOS)

    def _answer(self, msg):
        self.answered = msg.header.stamp.nanosec

    def wait_connected(self, timeout=30.0):
        def connected():
            return all(p.get_subscription_count() > 0 for p in self.pubs.values())

        self.wait(connected, timeout, "both hops to connect")
        for name in self.pubs:  # warm up both paths
            for i in range(50):
                self.round_trip(name, i)

    def round_trip(self, name: str, index: int) -> float:
        msg = TwistStamped()
        msg.header.stamp.nanosec = index
        msg.twist.linear.x, msg.twist.angular.z = 0.05, -0.02
        self.answered = None
        start = time.perf_counter()
        self.pubs[name].publish(msg)
        deadline = start + 2.0
        while self.answered != index:
            self.executor.spin_once(timeout_sec=0.5)
            if time.perf_counter() > deadline:
                return float("nan")  # lost: counted, not silently dropped
        return time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=3000, help="round trips per hop")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    with free_domain() as domain:
        relay = Process(
            [
                sys.executable,
                str(HERE / "relay_node.py"),
                "--ros-args",
                "-r",
                "in:=bench/relay/in",
                "-r",
                "out:=bench/relay/out",
            ],
            name="relay",
            domain=domain,
        )
        injector = NodeProcess(
            "dart_teleop",
            "injector",
            {"mode": "gaussian", "sigma": SIGMA, "seed": 1},
            domain=domain,
        )
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            probe = PingPong(
                context,
                {
                    "relay": ("bench/relay/in", "bench/relay/out"),
                    "injector": (names.SUPERVISOR_CMD, names.EXECUTED_CMD),
                },
            )
            probe.wait_connected()
            times = {"relay": [], "injector": []}
            for i in range(args.samples):
                for name in ("relay", "injector") if i % 2 else ("injector", "relay"):
                    times[name].append(probe.round_trip(name, 1000 + i))
        finally:
            context.try_shutdown()
            relay.stop()
            injector.stop()
    stats, lost = {}, {}
    print(f"round trips per hop: {args.samples} (ping-pong, interleaved)")
    print(f"{'hop':10s} {'p50 us':>9s} {'p99 us':>9s} {'lost':>5s}")
    for name, values in times.items():
        values = np.array(values)
        lost[name] = int(np.isnan(values).sum())
        p50, p99 = np.nanpercentile(values, [50, 99]) * 1e6
        stats[name] = (p50, p99)
        print(f"{name:10s} {p50:9.1f} {p99:9.1f} {lost[name]:5d}")
    r50 = stats["injector"][0] / stats["relay"][0]
    r99 = stats["injector"][1] / stats["relay"][1]
    ok = r50 <= TARGET and r99 <= TARGET and lost["injector"] == 0
    print(
        f"ratio injector/relay: p50 {r50:.3f}  p99 {r99:.3f}  (target <= {TARGET}, none lost: "
        f"{'met' if ok else 'NOT met'})"
    )
    rows = [
        row(f"injector hop round trip {q} (vs relay node)", stats["injector"][i],
            stats["relay"][i], unit="us", target=TARGET, ok=lost["injector"] == 0)
        for i, q in enumerate(("p50", "p99"))
    ]  # fmt: skip
    return finish(args, rows)


if __name__ == "__main__":
    sys.exit(main())

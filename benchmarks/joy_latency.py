"""Stop latency of the joy source: from the operator's release to a zero command on hsr/cmd_vel.

The graph: the sim in real time (tiny image), the teleop with source:=joy and the shipped Xbox
layout, the injector (mode none), and for the device path the joy node reading a FIFO the
benchmark writes js_event structs into. Each trial drives the robot until hsr/cmd_vel moves,
then lets go and times the first zero command on hsr/cmd_vel (probe-side clock, one process):

  deadman   a Joy with the deadman released                     target <= 100 ms
  stale     Joy messages stop (the driver died)                 target <= joy_timeout + 50 ms
  device    the joy node's device goes away (FIFO closed)       target <= joy_timeout + 50 ms

Baseline, in the same run: the bare DDS hop, a round trip probe -> relay node -> probe (two
hops; the stop path has three: Joy -> teleop -> injector -> probe). A target is met when the
p95 is at most the target; the exit code is 1 when one is missed (or a trial never stopped).
`--json PATH` writes the rows for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/joy_latency.py [--trials 20]
"""

import argparse
import os
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from bench_result import add_json_argument, finish, row
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import Joy

from dart_bringup.launch import Graph, NodeProcess, NodeSpec, Process, free_domain
from dart_bringup.probe import GraphProbe
from dart_interface import names, qos
from dart_interface.messages import twist_to_action
from dart_teleop.joy import layout_path
from dart_teleop.joy_device import JS_EVENT, JS_EVENT_AXIS, JS_EVENT_BUTTON

HERE = Path(__file__).resolve().parent
JOY_TIMEOUT = 0.5  # the joy source's default
DEADMAN_TARGET = 0.100
LOSS_TARGET = JOY_TIMEOUT + 0.050
LB, LY = 4, 1
MOVING_JOY = ([0.0, 1.0] + [0.0] * 6, [1 if i == LB else 0 for i in range(11)])
RELEASED_JOY = ([0.0, 1.0] + [0.0] * 6, [0] * 11)
TRIAL_TIMEOUT = 3.0  # s: a trial whose zero never comes counts as missed


class StopProbe(GraphProbe):
    """Publishes Joy and relay pings; timestamps every hsr/cmd_vel on arrival."""

    def __init__(self, context, graph):
        super().__init__(context, "joy_latency_probe", graph=graph)
        self.joy_pub = self.node.create_publisher(Joy, names.JOY, 10)
        self.relay_pub = self.node.create_publisher(TwistStamped, "bench/relay/in",
                                                    qos.COMMAND_QOS)  # fmt: skip
        self.commands = []  # (perf_counter at arrival, action)
        self.pong = None
        self.node.create_subscription(TwistStamped, names.EXECUTED_CMD, self._command,
                                      qos.COMMAND_QOS)  # fmt: skip
        self.node.create_subscription(TwistStamped, "bench/relay/out", self._pong,
                                      qos.COMMAND_QOS)  # fmt: skip

    def _command(self, msg):
        self.commands.append((time.perf_counter(), twist_to_action(msg.twist)))

    def _pong(self, msg):
        self.pong = (time.perf_counter(), msg.header.stamp.nanosec)

    def publish_joy(self, joy) -> float:
        msg = Joy(axes=joy[0], buttons=joy[1])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        start = time.perf_counter()
        self.joy_pub.publish(msg)
        return start

    def moving(self) -> bool:
        return bool(self.commands) and bool(self.commands[-1][1].any())

    def first_zero_after(self, start: float):
        found = [t for t, a in self.commands if t >= start and not a.any()]
        return found[0] if found else None

    def wait_stop(self, start: float) -> float:
        self.spin_until(lambda: self.first_zero_after(start) is not None, TRIAL_TIMEOUT)
        end = self.first_zero_after(start)
        return float("nan") if end is None else end - start

    def drive_joy(self, period=0.05, timeout=10.0) -> float:
        """Publish MOVING_JOY at 20 Hz until hsr/cmd_vel moves; the last publish time."""
        last = 0.0

        def step():
            nonlocal last
            if time.perf_counter() - last >= period:
                last = self.publish_joy(MOVING_JOY)
            return self.moving()

        self.wait(step, timeout, "hsr/cmd_vel to move")
        last = self.publish_joy(MOVING_JOY)  # the last Joy: the staleness clock starts here
        self.spin_for(random.uniform(0.0, 0.1))  # not in step with the sim's frames
        return last

    def ping(self, index: int) -> float:
        msg = TwistStamped()
        msg.header.stamp.nanosec = index
        self.pong = None
        start = time.perf_counter()
        self.relay_pub.publish(msg)
        self.spin_until(lambda: self.pong is not None and self.pong[1] == index, 2.0)
        return self.pong[0] - start if self.pong and self.pong[1] == index else float("nan")


def js_report(deadman: bool) -> bytes:
    return JS_EVENT.pack(0, -32767, JS_EVENT_AXIS, LY) + JS_EVENT.pack(
        0, int(deadman), JS_EVENT_BUTTON, LB
    )


def device_trial(probe: StopProbe, fifo: Path) -> float:
    """One device-loss trial: the FIFO appears, the stick moves the robot, the FIFO goes."""
    os.mkfifo(fifo)
    fd = os.open(fifo, os.O_RDWR)
    try:
        os.write(fd, js_report(deadman=True))
        probe.wait(probe.moving, 10.0, "the fake device to move the robot")
        probe.spin_for(random.uniform(0.05, 0.15))
        start = time.perf_counter()
        os.close(fd)
        fd = None
        fifo.unlink()
        return probe.wait_stop(start)
    finally:
        if fd is not None:
            os.close(fd)
        if fifo.exists():
            fifo.unlink()


def summary(name: str, values, target: float | None, baseline: float | None = None) -> dict:
    """Prints one path's line; its result row (p95 in ms against the target, the baseline's)."""
    values = np.asarray(values, dtype=float)
    lost = int(np.isnan(values).sum())
    med, p95 = (np.nanpercentile(values, [50, 95]) * 1e3) if lost < len(values) else (np.nan,) * 2
    figure = f"joy stop latency p95, {name} (vs relay round trip p95)"
    if target is None:
        print(f"{name:10s} {len(values):4d} {med:9.1f} {p95:9.1f} {'-':>9s} {'-':>7s} {lost:5d}")
        return row(figure, p95, unit="ms")
    ratio = p95 / (target * 1e3)
    ok = lost == 0 and ratio <= 1.0
    print(f"{name:10s} {len(values):4d} {med:9.1f} {p95:9.1f} {target * 1e3:9.0f} {ratio:7.2f} "
          f"{lost:5d}  {'met' if ok else 'NOT met'}")  # fmt: skip
    return row(figure, p95, baseline, unit="ms", target=target * 1e3, on="measured", ok=lost == 0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20, help="trials per stop path")
    parser.add_argument("--pings", type=int, default=200, help="baseline round trips")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    times = {"baseline": [], "deadman": [], "stale": [], "device": []}
    with free_domain() as domain, tempfile.TemporaryDirectory(prefix="joy_latency-") as tmp:
        logs, fifo = Path(tmp), Path(tmp) / "js0"
        sim = {"lockstep": False, "image_width": 32, "image_height": 32,
               "control_rate_hz": 10.0, "horizon": 100000}  # fmt: skip
        graph = Graph([
            NodeSpec("hsr_sim", "sim", sim),
            NodeSpec("dart_teleop", "injector", {"mode": "none"}),
            # The layout's file, and joy_timeout by name over it (node_command: -p wins).
            NodeSpec("dart_teleop", "teleop", {"source": "joy", "joy_timeout": JOY_TIMEOUT},
                     args=("--params-file", str(layout_path("xbox")))),
        ], domain=domain, log_dir=logs)  # fmt: skip
        graph.nodes["relay"] = Process([sys.executable, str(HERE / "relay_node.py"),
                                        "--ros-args", "-r", "in:=bench/relay/in", "-r",
                                        "out:=bench/relay/out"], name="relay", domain=domain,
                                       log_dir=logs)  # fmt: skip
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        probe = StopProbe(context, graph)
        try:
            probe.wait(lambda: probe.joy_pub.get_subscription_count() >= 1
                       and probe.relay_pub.get_subscription_count() >= 1
                       and probe.commands, 60, "the graph to come up")  # fmt: skip
            for i in range(args.pings):
                times["baseline"].append(probe.ping(i))
            for _ in range(args.trials):
                probe.drive_joy()
                times["deadman"].append(probe.wait_stop(probe.publish_joy(RELEASED_JOY)))
                last = probe.drive_joy()
                times["stale"].append(probe.wait_stop(last))
                probe.publish_joy(RELEASED_JOY)  # after a timeout the robot waits for a release
            probe.publish_joy(RELEASED_JOY)
            joy = NodeProcess("dart_teleop", "joy", {"device": str(fifo)}, domain=domain,
                              log_dir=logs)  # fmt: skip
            graph.nodes["joy"] = joy
            for _ in range(args.trials):
                times["device"].append(device_trial(probe, fifo))
                probe.spin_for(0.1)
        finally:
            probe.destroy()
            context.try_shutdown()
            graph.stop()
    print(f"stop latency, release -> first zero on {names.EXECUTED_CMD} "
          f"(joy_timeout {JOY_TIMEOUT} s; load average {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} cores)")  # fmt: skip
    print(f"{'path':10s} {'n':>4s} {'median ms':>9s} {'p95 ms':>9s} {'target':>9s} "
          f"{'p95/tgt':>7s} {'lost':>5s}")  # fmt: skip
    base = summary("baseline", times["baseline"], None)["measured"]
    rows = [summary(name, times[name], target, base)
            for name, target in (("deadman", DEADMAN_TARGET), ("stale", LOSS_TARGET),
                                 ("device", LOSS_TARGET))]  # fmt: skip
    print("all targets met" if all(r["pass"] for r in rows) else "a target was missed")
    return finish(args, rows)


if __name__ == "__main__":
    sys.exit(main())

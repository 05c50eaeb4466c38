"""Stop latency of the keyboard source: key release -> zero command on hsr/cmd_vel.

The teleop (source:=keyboard) runs in a pseudo-terminal this script plays (dart_teleop.terminal's
PseudoTerminal), beside a real-time sim (tiny images) and the injector (mode none), each its own
process on one ROS domain. Trials:

- kitty: a kitty-protocol terminal; press `i` (CSI 105 u), wait until hsr/cmd_vel moves, then
  release (CSI 105;1:3 u) and time until the first zero on hsr/cmd_vel. key_timeout is 10 s,
  so only the release explains the stop. Target: at most 100 ms.
- plain: a plain terminal (device attributes answered, no kitty): `i` once, then after a 0.5 s
  delay every `--period` (auto-repeat), then nothing (the release sends nothing); time from the
  last byte to the first zero. Target: at most repeat_timeout + 50 ms.
- baseline, interleaved with both: a label published straight on dart/supervisor/cmd_vel,
  timed to its arrival on hsr/cmd_vel: the injector's own DDS hop, the floor under both.

Prints median and p95 (ms) of each, the targets, p95/target ratios; exits 1 when a p95 misses
its target. `--json PATH` writes the rows for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/keyboard_latency.py [--trials 20]
"""

import argparse
import bisect
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from bench_result import add_json_argument, finish, row
from geometry_msgs.msg import TwistStamped

from dart_bringup.launch import NodeProcess, Process, free_domain, graph_env, ros_args
from dart_bringup.probe import DEEP, GraphProbe
from dart_interface import names, qos
from dart_interface.messages import twist_to_action
from dart_teleop.terminal import PseudoTerminal

KITTY_TARGET = 0.100  # s
PLAIN_MARGIN = 0.050  # s over repeat_timeout
SIM = {"lockstep": False, "image_width": 32, "image_height": 32, "control_rate_hz": 10.0,
       "horizon": 100000}  # fmt: skip
FORWARD = [0.2, 0.0, 0.0]  # `i` at the starting speeds
PRESS, REPEAT, RELEASE = b"\x1b[105u", b"\x1b[105;1:2u", b"\x1b[105;1:3u"


class TeleopOnPty(Process):
    """The keyboard teleop with a PseudoTerminal as its stdin and stdout."""

    def __init__(self, answer: str, params: dict, *, domain: int):
        self.terminal = PseudoTerminal(answer)
        self.name, self._own_log_dir = f"teleop-{answer}", None
        self.log_path = Path(tempfile.mkdtemp(prefix="keyboard_latency-")) / f"{self.name}.log"
        self.command = ["ros2", "run", "dart_teleop", "teleop",
                        *ros_args({"source": "keyboard", **params})]  # fmt: skip
        env = {**os.environ, **graph_env(domain), "PYTHONUNBUFFERED": "1"}
        with open(self.log_path, "wb") as log:
            self.process = self.terminal.spawn(self.command, env=env, stderr=log)
        if not self.terminal.wait_output(f"keyboard: {answer}".encode(), 60):
            self.stop()
            raise RuntimeError(f"{self.name} did not start: {self.log()[-2000:]}")

    def stop(self, timeout: float = 10.0) -> int:
        code = super().stop(timeout)
        self.terminal.close()
        return code


class Probe(GraphProbe):
    """hsr/cmd_vel with arrival times; publishes baseline labels on dart/supervisor/cmd_vel."""

    def __init__(self, context):
        super().__init__(context, "keyboard_latency_probe")
        self.commands = []  # (perf_counter at arrival, [vx, vy, wz])
        self.subscribe(TwistStamped, names.EXECUTED_CMD, self._command, DEEP)
        self.label_pub = self.node.create_publisher(TwistStamped, names.SUPERVISOR_CMD,
                                                    qos.COMMAND_QOS)  # fmt: skip

    def _command(self, msg):
        self.commands.append((time.perf_counter(), twist_to_action(msg.twist).tolist()))

    def forward(self) -> bool:
        """hsr/cmd_vel says what `i` asks for (not a baseline label)."""
        return bool(self.commands) and self.commands[-1][1] == FORWARD

    def first_after(self, start: float, predicate, timeout: float = 5.0) -> float:
        """Seconds from `start` to the first command after it that fits `predicate` (nan)."""
        seen = bisect.bisect_left(self.commands, (start,))  # arrivals are in order
        deadline = start + timeout
        while True:
            for arrival, action in self.commands[seen:]:
                if predicate(action):
                    return arrival - start
            seen = len(self.commands)
            if time.perf_counter() > deadline:
                return float("nan")  # lost: counted, not dropped
            self.executor.spin_once(timeout_sec=0.002)

    def baseline(self, index: int) -> float:
        """One label straight to the injector: its hop, in s."""
        value = round(0.01 + 0.001 * (index % 100), 6)
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, index  # a stamp no sim gives
        msg.twist.linear.x = value
        start = time.perf_counter()
        self.label_pub.publish(msg)
        return self.first_after(start, lambda a: abs(a[0] - value) < 1e-9, timeout=2.0)


def kitty_trials(probe: Probe, domain: int, trials: int, base: list) -> list:
    teleop = TeleopOnPty("kitty", {"key_timeout": 10.0}, domain=domain)
    times = []
    try:
        for i in range(trials + 1):  # the first one warms up (discovery), not counted
            teleop.terminal.send(PRESS)
            probe.wait(probe.forward, 30, "hsr/cmd_vel to move")
            for _ in range(5):  # held: a few repeats
                probe.spin_for(0.03)
                teleop.terminal.send(REPEAT)
            probe.spin_for(0.05)
            start = time.perf_counter()
            teleop.terminal.send(RELEASE)
            times.append(probe.first_after(start, lambda a: not any(a)))
            if i == 0:
                times.pop()
            probe.spin_for(0.1)
            base.append(probe.baseline(len(base) + 1000 * i))
            probe.spin_for(0.1)
    finally:
        teleop.stop()
    return times


def plain_trials(probe: Probe, domain: int, trials: int, base: list, args) -> list:
    params = {"key_timeout": args.key_timeout, "repeat_timeout": args.repeat_timeout}
    teleop = TeleopOnPty("plain", params, domain=domain)
    times = []
    try:
        for i in range(trials + 1):  # the first one warms up (discovery), not counted
            teleop.terminal.send(b"i")
            probe.spin_for(0.5)  # the auto-repeat delay
            end = time.perf_counter() + args.hold
            while True:
                last = time.perf_counter()
                teleop.terminal.send(b"i")
                if last > end:
                    break
                probe.spin_for(args.period)
            moved = probe.forward()
            times.append(probe.first_after(last, lambda a: not any(a)))
            if i == 0:
                times.pop()
            elif not moved:  # the robot was not moving at the release: not a trial
                times[-1] = float("nan")
            probe.spin_for(args.key_timeout)  # the next press is a first press again
            base.append(probe.baseline(len(base) + 1000 * i + 500))
            probe.spin_for(0.1)
    finally:
        teleop.stop()
    return times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20, help="releases per terminal kind")
    parser.add_argument("--period", type=float, default=0.03, help="s between auto-repeats")
    parser.add_argument("--hold", type=float, default=0.5, help="s of repeats before release")
    parser.add_argument("--repeat-timeout", type=float, default=0.12, help="teleop param")
    parser.add_argument("--key-timeout", type=float, default=0.8, help="teleop param")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    base = []
    with free_domain() as domain:
        sim = NodeProcess("hsr_sim", "sim", SIM, domain=domain)
        injector = NodeProcess("dart_teleop", "injector", {"mode": "none"}, domain=domain)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            probe = Probe(context)
            probe.wait(lambda: probe.label_pub.get_subscription_count() > 0, 60,
                       "the injector")  # fmt: skip
            warm = [probe.baseline(10_000 + i) for i in range(20)]  # discovery, warm-up
            if np.isnan(warm[-5:]).any():
                raise RuntimeError("the injector does not forward labels to hsr/cmd_vel")
            kitty = kitty_trials(probe, domain, args.trials, base)
            plain = plain_trials(probe, domain, args.trials, base, args)
        finally:
            context.try_shutdown()
            injector.stop()
            sim.stop()
    plain_target = args.repeat_timeout + PLAIN_MARGIN
    rows = [("baseline (injector hop)", base, None), ("kitty release", kitty, KITTY_TARGET),
            ("plain timeout", plain, plain_target)]  # fmt: skip
    print(f"trials: {args.trials} per terminal; plain: repeats every {args.period * 1e3:.0f} ms, "
          f"repeat_timeout {args.repeat_timeout * 1e3:.0f} ms")  # fmt: skip
    print(f"{'release -> zero on hsr/cmd_vel':32s} {'median ms':>10s} {'p95 ms':>8s} "
          f"{'lost':>5s} {'target ms':>10s} {'p95/target':>11s}")  # fmt: skip
    missed, results, base_p95 = False, [], float("nan")
    for name, values, target in rows:
        values = np.array(values, dtype=float)
        lost = int(np.isnan(values).sum())
        median, p95 = np.nanpercentile(values, [50, 95]) * 1e3 if lost < len(values) else (
            float("nan"), float("nan"))  # fmt: skip
        if target is None:
            print(f"{name:32s} {median:10.1f} {p95:8.1f} {lost:5d}")
            base_p95 = p95
            continue
        ratio = p95 / (target * 1e3)
        ok = lost == 0 and ratio <= 1.0
        missed |= not ok
        print(f"{name:32s} {median:10.1f} {p95:8.1f} {lost:5d} {target * 1e3:10.0f} "
              f"{ratio:11.2f}  {'met' if ok else 'NOT met'}")  # fmt: skip
        results.append(row(f"keyboard stop latency p95, {name} (vs injector hop p95)", p95,
                           base_p95, unit="ms", target=target * 1e3, on="measured",
                           ok=lost == 0))  # fmt: skip
    return finish(args, results)


if __name__ == "__main__":
    sys.exit(main())

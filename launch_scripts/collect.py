"""A collection session: sim, teleop, injector and recorder; N episodes into rosbag2.

    source launch_scripts/env.sh
    python launch_scripts/collect.py --episodes 10 --mode gaussian \
        --sigma 0.0004 0 0 0 0.0004 0 0 0 0.0004 --data-dir data --session demo

Starts the graph on a free ROS_DOMAIN_ID, drives /hsr/reset, prints progress and a summary.
Ctrl-C, SIGTERM or the death of any node stops every node cleanly (the recorder last, so it
closes its bag with everything the others sent); exit code 1 when a node died.
"""

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from dart_launch import ChildDied, Graph, NodeSpec, free_domain
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from dart_teleop.interface import (
    EXECUTED_CMD,
    RECORDER_STATUS,
    SIGMA,
    SIGMA_QOS,
    SUPERVISOR_CMD,
    sigma_to_msg,
)

LATCHED = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def collection_graph(args) -> list[NodeSpec]:
    """The declarative description of a collection session."""
    return [
        NodeSpec(
            "dart_teleop",
            "recorder",
            {"data_dir": str(args.data_dir), "session": args.session, "storage": args.storage},
        ),
        NodeSpec(
            "hsr_sim",
            "sim",
            {"seed": args.seed, "autostart": False, "horizon": args.horizon, "lockstep": True},
        ),
        NodeSpec(
            "dart_teleop",
            "injector",
            {
                "mode": args.mode,
                "sigma": [float(v) for v in args.sigma],
                "beta": args.beta,
                "epsilon": args.epsilon,
                "seed": args.seed,
                "max_linear": args.max_linear,
                "max_angular": args.max_angular,
            },
        ),
        NodeSpec("dart_teleop", "teleop", {"source": args.source}),
    ]


# What the recorder must hear before episodes start: the sim's observations and status, the
# supervisor's labels and the executed commands (the injector's, or the policy's).
RECORDED = ("hsr/head_camera/image_raw", "hsr/episode", SUPERVISOR_CMD, EXECUTED_CMD)
RECORDER_LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


class Driver:
    """Resets episodes and watches hsr/episode, checking the graph while it waits."""

    def __init__(self, context, graph: Graph):
        self.graph = graph
        self.node = rclpy.create_node("collect", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.status = {}  # episode -> latest values
        self.node.create_subscription(DiagnosticStatus, "hsr/episode", self._status, LATCHED)
        self.recorder_matched = {}  # resolved topic -> publishers the recorder is matched to
        self.node.create_subscription(
            DiagnosticStatus, RECORDER_STATUS, self._recorder_status, RECORDER_LATCHED
        )
        self.reset_client = self.node.create_client(Trigger, "hsr/reset")
        # The session's Sigma, latched on /dart/sigma as a user (or the trainer) would publish
        # it: the injector applies it and the recorder writes it at the start of every bag.
        self.sigma_pub = self.node.create_publisher(Float64MultiArray, SIGMA, SIGMA_QOS)

    def publish_sigma(self, sigma) -> None:
        self.sigma_pub.publish(sigma_to_msg(np.reshape(sigma, (3, 3))))

    def _recorder_status(self, msg):
        self.recorder_matched = {kv.key: int(kv.value) for kv in msg.values}

    def _status(self, msg):
        values = {kv.key: kv.value for kv in msg.values}
        self.status[int(values["episode"])] = values

    def wait(self, done, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while not done():
            self.graph.check()
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout:.0f}s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def wait_ready(self, image_subscribers: int = 1, recorded=RECORDED) -> None:
        """Until the graph is connected: as this driver sees it, and as the recorder does.

        The recorder must be matched with a publisher of each of `recorded` before the first
        reset, or the bag loses what they send until discovery ends (under load, seconds).
        """
        wanted = [self.node.resolve_topic_name(topic) for topic in recorded]

        def ready():
            # The recorder (and this driver) listen to hsr/episode; the teleop to the sim.
            return (
                self.reset_client.service_is_ready()
                and self.node.count_subscribers("hsr/episode") >= 2
                and self.node.count_subscribers("hsr/objects") >= 1
                and self.node.count_subscribers("hsr/cmd_vel") >= 2
                and self.node.count_subscribers("hsr/head_camera/image_raw") >= image_subscribers
                and all(self.recorder_matched.get(topic, 0) >= 1 for topic in wanted)
            )

        try:
            self.wait(ready, 60, "the graph to connect")
        except TimeoutError as err:
            missing = [t for t in wanted if self.recorder_matched.get(t, 0) < 1]
            raise TimeoutError(f"{err}; the recorder has no publisher on {missing}") from err

    def wait_closed(self, session_dir: Path, episodes: int, timeout: float = 60.0) -> None:
        """Until the recorder has closed the session's first `episodes` bags: stopping it
        sooner would cut off what it still has queued (under load, seconds of it)."""
        manifest = Path(session_dir) / "manifest.json"

        def closed():
            if not manifest.exists():
                return False
            listed = json.loads(manifest.read_text())["episodes"]
            return sum(e["status"] != "recording" for e in listed) >= episodes

        self.wait(closed, timeout, f"the recorder to close {episodes} episodes")

    def run_episode(self, episode: int, timeout: float) -> dict:
        future = self.reset_client.call_async(Trigger.Request())
        self.wait(future.done, 30, "/hsr/reset")
        self.wait(
            lambda: self.status.get(episode, {}).get("done") == "true",
            timeout,
            f"episode {episode} to end",
        )
        return self.status[episode]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--source", default="algorithmic")
    parser.add_argument("--mode", default="gaussian")
    parser.add_argument(
        "--sigma", nargs=9, type=float, default=[4e-4, 0, 0, 0, 4e-4, 0, 0, 0, 4e-4]
    )
    parser.add_argument("--beta", type=float, default=0.5)
    parser.add_argument("--epsilon", type=float, default=0.1)
    parser.add_argument("--max-linear", type=float, default=0.2)
    parser.add_argument("--max-angular", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=0, help="first episode's seed; then +1")
    parser.add_argument("--horizon", type=int, default=150)
    parser.add_argument("--data-dir", type=Path, default=Path("data"))
    parser.add_argument("--session", default=time.strftime("session_%Y%m%d_%H%M%S"))
    parser.add_argument("--storage", default="mcap", choices=["mcap", "sqlite3"])
    parser.add_argument("--episode-timeout", type=float, default=300.0)
    args = parser.parse_args(argv)
    session_dir = args.data_dir.resolve() / args.session
    if session_dir.exists():
        print(f"collect: {session_dir} exists already; choose another --session", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # unwinds into the cleanup below

    successes, code = 0, 0
    with free_domain() as domain:
        print(f"collect: {args.episodes} episodes, mode {args.mode}, ROS_DOMAIN_ID={domain}")
        graph = Graph(
            collection_graph(args),
            domain=domain,
            log_dir=session_dir.with_name(f".{args.session}.logs"),
        )
        context = rclpy.Context()
        rclpy.init(
            context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
        )
        try:
            driver = Driver(context, graph)
            driver.publish_sigma(args.sigma)
            driver.wait_ready()
            for k in range(args.episodes):
                status = driver.run_episode(k, args.episode_timeout)
                successes += status["success"] == "true"
                outcome = "success" if status["success"] == "true" else "failure"
                print(
                    f"episode {k + 1} of {args.episodes}: seed {status['seed']} {outcome} "
                    f"in {status['step']} steps; success so far {successes}/{k + 1}",
                    flush=True,
                )
            driver.wait_closed(session_dir, args.episodes)
        except ChildDied as err:
            print(f"collect: a node died, stopping the session: {err}", file=sys.stderr)
            code = 1
        except TimeoutError as err:
            print(f"collect: {err}", file=sys.stderr)
            code = 1
        finally:
            context.try_shutdown()
            codes = graph.stop(first=("teleop", "injector", "sim"))
    print_summary(session_dir, codes)
    return code


def print_summary(session_dir: Path, codes: dict) -> None:
    manifest = session_dir / "manifest.json"
    if not manifest.exists():
        print(f"collect: no manifest in {session_dir}; node exit codes {codes}")
        return
    episodes = json.loads(manifest.read_text())["episodes"]
    unmatched = sum(sum(e["unmatched"].values()) for e in episodes)
    print(
        f"summary: {len(episodes)} episodes recorded in {session_dir}, "
        f"{sum(e['success'] for e in episodes)} successful, "
        f"{sum(e['steps'] for e in episodes)} steps, {unmatched} unmatched samples; "
        f"statuses {sorted({e['status'] for e in episodes})}; node exit codes {codes}"
    )


if __name__ == "__main__":
    sys.exit(main())

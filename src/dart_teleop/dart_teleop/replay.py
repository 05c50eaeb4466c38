"""The replay node: publishes a recorded bag's messages on their topics at the recorded pace.

  pub  every topic of the bag (or of param `topics`), with the QoS it was recorded with
  pub  /clock (rosgraph_msgs/Clock) at each message's log time, with clock:=true

    ros2 run dart_teleop replay --ros-args -p bag:=data/s1/episode_0000 -p rate:=2.0

(`ros2 run dart_trainer replay` is the same executable.) Messages go out as their recorded CDR
bytes (never deserialised), each at its log time's offset from the first one divided by
`rate`. The first waits, `start_delay` s at least, until discovery has settled: another node
is in the graph, the graph has not changed for 0.5 s, and every subscriber the graph shows on
a replayed topic is matched with this node's publisher, so that a subscriber listening before
the replay started gets every message; with `wait_for_subscribers` N, until every replayed
topic has N matched subscribers too. After `match_timeout` s it names the topics that lack
matches and goes on, or exits 2 when N was asked for and not reached. Recorded names are
published relative to the recorded graph's namespace (`/robot2/hsr/cmd_vel` as `hsr/cmd_vel`),
so `-r __ns:=/robot3` moves them, as for every node of the graph. The node ends by itself,
exit 0, `linger` s after the last message (latched topics stay available to late subscribers
until then) once its reliable subscribers have acknowledged everything, and logs how many
messages it sent on each topic.
"""

import importlib
import sys
import time
from collections import Counter
from pathlib import Path

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rosbags.highlevel import AnyReader, AnyReaderError
from rosgraph_msgs.msg import Clock

from dart_interface import names
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_teleop.bag import TYPESTORE, recorded_namespace
from dart_teleop.cdr import qos_from_bag

# All read-only: a replay is set up once.
PARAMS = (
    ParamSpec("bag", "", "rosbag2 directory to replay (an episode of a session)", read_only=True),
    ParamSpec("rate", 1.0, "speed factor over the recorded pace (2.0: twice as fast)",
              low=0.01, high=100.0, read_only=True),
    ParamSpec("topics", Parameter.Type.STRING_ARRAY, "topics to replay (relative names in the "
              "recorded namespace); unset or []: all", read_only=True),
    ParamSpec("start_delay", 1.0, "s to wait at least before the first message",
              low=0.0, high=60.0, read_only=True),
    ParamSpec("wait_for_subscribers", 0, "start once every replayed topic has this many "
              "matched subscribers (exit 2 if not within match_timeout)",
              low=0, high=1000, read_only=True),
    ParamSpec("match_timeout", 10.0, "s to wait for discovery and matching before going on",
              low=0.0, high=600.0, read_only=True),
    ParamSpec("depth", 0, "least queue depth of volatile topics; 0: as recorded. Deeper lets "
              "slow or late-matched reliable subscribers catch up on every message",
              low=0, high=100_000, read_only=True),
    ParamSpec("linger", 0.5, "s to stay after the last message (latched topics stay available)",
              low=0.0, high=60.0, read_only=True),
    ParamSpec("clock", False, "publish /clock at each message's log time", read_only=True),
)  # fmt: skip
PROGRESS_PERIOD = 2.0  # s of wall time between progress lines
MAX_WAIT = 0.1  # s: the longest spin between two checks for due messages
SETTLE = 0.5  # s without a change in the graph before discovery counts as settled
# s to wait for reliable subscribers' acknowledgements (Fast DDS heartbeats every 3 s)
ACK_TIMEOUT = 4.0
ACK_POLL = Duration(nanoseconds=10_000_000)


def message_class(msgtype: str):
    """`sensor_msgs/msg/Image` -> sensor_msgs.msg.Image; ValueError when it is not installed."""
    module, _, name = msgtype.rpartition("/")
    try:
        return getattr(importlib.import_module(module.replace("/", ".")), name)
    except (ImportError, AttributeError, ValueError) as err:
        raise ValueError(f"message type {msgtype} is not installed: {err}") from err


def open_bag(bag: Path) -> AnyReader:
    """An open reader of one episode bag; ValueError saying why not."""
    if not str(bag) or str(bag) == ".":
        raise ValueError("bag: name the rosbag2 directory to replay (-p bag:=DIR)")
    if not bag.is_dir():
        raise ValueError(f"bag {bag}: no such directory")
    if (bag / "manifest.json").exists():
        raise ValueError(f"bag {bag} is a session directory; name one of its episodes")
    try:
        reader = AnyReader([bag], default_typestore=TYPESTORE)
        reader.open()
    except (AnyReaderError, OSError) as err:
        raise ValueError(f"bag {bag}: cannot read it: {err}") from err
    return reader


def relative(topic: str, namespace: str) -> str:
    """A recorded topic's name relative to the recorded graph's namespace (/clock stays)."""
    prefix = namespace.rstrip("/") + "/"
    if topic == names.CLOCK or not topic.startswith(prefix):
        return topic
    return topic[len(prefix) :]


class Replay(Node):
    """Plays one bag; `step()` after every spin drives it, until it returns None."""

    def __init__(self):
        super().__init__("replay")
        p = declare_parameters(self, PARAMS)
        self.rate, self.bag = p["rate"], Path(p["bag"])
        self.reader = open_bag(self.bag)
        try:
            self._setup(p)
        except BaseException:
            self.reader.close()
            raise

    def _setup(self, p: dict) -> None:
        by_topic = {}
        for conn in self.reader.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        namespace = recorded_namespace(by_topic)
        wanted = [names.resolve(t, namespace) for t in p["topics"]] or sorted(by_topic)
        if missing := [t for t in wanted if t not in by_topic]:
            raise ValueError(
                f"topics {missing} are not in bag {self.bag}; it has {sorted(by_topic)}"
            )
        if p["clock"] and names.CLOCK in wanted:
            raise ValueError(f"clock: bag {self.bag} has /clock already; it is replayed as is")
        self.publishers_by_id = {}
        for topic in wanted:
            conns = by_topic[topic]
            if len({c.msgtype for c in conns}) > 1:
                raise ValueError(f"topic {topic} has several types in {self.bag}: "
                                 f"{sorted({c.msgtype for c in conns})}")  # fmt: skip
            qos = qos_from_bag([q for c in conns for q in c.ext.offered_qos_profiles])
            if qos.durability == DurabilityPolicy.VOLATILE:  # latched ones keep their depth
                qos.depth = max(qos.depth, p["depth"])
            msg_class = message_class(conns[0].msgtype)
            publisher = self.create_publisher(msg_class, relative(topic, namespace), qos)
            self.publishers_by_id.update({c.id: publisher for c in conns})
        self.clock_pub = self.create_publisher(Clock, names.CLOCK, 10) if p["clock"] else None
        self.outputs = list(dict.fromkeys(self.publishers_by_id.values()))
        self.outputs += [self.clock_pub] if self.clock_pub else []
        self.clock_ns = -1
        connections = [c for t in wanted for c in by_topic[t]]
        self.total = sum(c.msgcount for c in connections)
        self.messages = self.reader.messages(connections=connections)
        self.next = next(self.messages, None)
        self.first_ns = self.next[1] if self.next else 0
        self.sent = Counter()  # topic -> messages published
        self.start_delay, self.linger = p["start_delay"], p["linger"]
        self.wait_for, self.match_timeout = p["wait_for_subscribers"], p["match_timeout"]
        self.phase = "matching"  # then playing, lingering, acking, done (or failed)
        self.created = self.graph_changed = time.monotonic()
        self.graph = None  # the last graph snapshot seen while matching
        self.start = None  # monotonic time of the first message
        self.linger_end = self.ack_deadline = 0.0  # monotonic ends of lingering and acking
        self.exit_code = 0
        span = (self.reader.end_time - self.first_ns) / 1e9 if self.next else 0.0
        self.get_logger().info(
            f"replaying {self.total} messages on {len(wanted)} topics from {self.bag} "
            f"({span:.2f} s recorded) at rate {self.rate}, once discovery settles "
            f"({self.start_delay} s at least)"
        )

    @property
    def published(self) -> int:
        return sum(self.sent.values())

    def step(self) -> float | None:
        """One turn after a spin: the next spin's timeout, or None once the replay is over."""
        now = time.monotonic()
        if self.phase == "matching":
            return self._match(now)
        if self.phase == "playing":
            return self._publish_due(now)
        if self.phase == "lingering" and now < self.linger_end:
            return min(MAX_WAIT, self.linger_end - now)
        if self.phase == "lingering":
            self.phase, self.ack_deadline = "acking", now + ACK_TIMEOUT
        return self._acknowledged(now)

    # --- matching ---------------------------------------------------------------------------
    def _match(self, now: float) -> float | None:
        """Start once discovery has settled and every known subscriber is matched."""
        graph = self._graph()
        if graph != self.graph:
            self.graph, self.graph_changed = graph, now
        lacking = self._lacking()
        settled = bool(graph[0]) and now - self.graph_changed >= SETTLE
        if now - self.created >= self.start_delay and settled and not lacking:
            return self._play(now)
        if now - self.created < max(self.start_delay, self.match_timeout):
            if lacking and now - self.created >= self.start_delay:
                self.get_logger().info(f"waiting for {'; '.join(lacking)}",
                                       throttle_duration_sec=5.0)  # fmt: skip
            return MAX_WAIT
        short = [p.topic_name for p in self.outputs if p.get_subscription_count() < self.wait_for]
        if short:
            print(f"replay: after match_timeout={self.match_timeout} s, fewer than "
                  f"wait_for_subscribers={self.wait_for} subscribers are matched on {short}; "
                  f"{'; '.join(lacking)}", file=sys.stderr)  # fmt: skip
            self.phase, self.exit_code = "failed", 2
            return None
        why = "; ".join(lacking) if lacking else "no other node appeared in the graph"
        self.get_logger().warning(f"after match_timeout={self.match_timeout} s, going on: {why}")
        return self._play(now)

    def _graph(self) -> tuple:
        """What discovery has found: the other nodes, and per topic the subscribers the graph
        shows and those matched with this node's publisher."""
        me = (self.get_name(), self.get_namespace())
        others = tuple(sorted(n for n in self.get_node_names_and_namespaces() if n != me))
        return others, tuple(
            (p.topic_name, self.count_subscribers(p.topic_name), p.get_subscription_count())
            for p in self.outputs
        )

    def _lacking(self) -> list[str]:
        """Topics with a subscriber not matched yet (or fewer than wait_for), in words."""
        lacking = []
        for publisher in self.outputs:
            shown = self.count_subscribers(publisher.topic_name)
            matched = publisher.get_subscription_count()
            if matched < max(shown, self.wait_for):
                lacking.append(f"{publisher.topic_name}: {matched} matched of "
                               f"{max(shown, self.wait_for)} subscribers")  # fmt: skip
        return lacking

    # --- playing ------------------------------------------------------------------------------
    def _play(self, now: float) -> float:
        self.phase, self.start, self.last_progress = "playing", now, now
        return self._publish_due(now)

    def _publish_due(self, now: float) -> float:
        """Publish every message due by now; the seconds until the next one (at most MAX_WAIT)."""
        while self.next is not None:
            conn, log_ns, raw = self.next
            if self._due(log_ns) > now:
                break
            if self.clock_pub is not None and log_ns > self.clock_ns:
                self.clock_ns = log_ns
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(log_ns, 1_000_000_000)
                self.clock_pub.publish(clock)
            publisher = self.publishers_by_id[conn.id]
            publisher.publish(bytes(raw))
            self.sent[publisher.topic_name] += 1
            self.next = next(self.messages, None)
        if self.next is None:
            elapsed = time.monotonic() - self.start
            per_topic = ", ".join(f"{t} {n}" for t, n in sorted(self.sent.items()))
            self.get_logger().info(f"done: published {self.published} messages in "
                                   f"{elapsed:.2f} s: {per_topic}")  # fmt: skip
            self.phase, self.linger_end = "lingering", time.monotonic() + self.linger
            return 0.0
        if now - self.last_progress >= PROGRESS_PERIOD:
            self.last_progress = now
            self.get_logger().info(f"published {self.published}/{self.total}")
        return min(MAX_WAIT, max(0.0, self._due(self.next[1]) - time.monotonic()))

    def _due(self, log_ns: int) -> float:
        return self.start + (log_ns - self.first_ns) / 1e9 / self.rate

    def _acknowledged(self, now: float) -> float | None:
        """Until reliable subscribers have acknowledged everything (or ACK_TIMEOUT)."""
        waiting = [p for p in self.outputs
                   if p.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                   and not p.wait_for_all_acked(ACK_POLL)]  # fmt: skip
        if waiting and now < self.ack_deadline:
            return MAX_WAIT
        for publisher in waiting:
            self.get_logger().warning(f"{publisher.topic_name}: not all acknowledged")
        self.phase = "done"
        return None

    def destroy_node(self):
        if self.phase in ("matching", "playing"):
            self.get_logger().info(f"interrupted after {self.published}/{self.total} messages")
        if self.reader.stack is not None:
            self.reader.close()
        return super().destroy_node()


def main(args=None):
    return run_node(Replay, "replay", args, params=PARAMS, doc=__doc__,
                    step=lambda node, _executor: node.step())  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())

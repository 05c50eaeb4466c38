"""The replay node: publishes a recorded bag's messages on their topics at the recorded pace.

  pub  every topic of the bag (or of param `topics`), with the QoS it was recorded with
  pub  /clock (rosgraph_msgs/Clock) at each message's log time, with clock:=true

    ros2 run dart_trainer replay --ros-args -p bag:=data/s1/episode_0000 -p rate:=2.0

Messages go out as their recorded CDR bytes (never deserialised), each at its log time's
offset from the first one divided by `rate`, `start_delay` seconds after start-up (or, with
`wait_for_subscribers` N, after every replayed topic has N subscribers). Recorded names are
published relative (`hsr/cmd_vel`), so `-r __ns:=/robot2` moves them, as for every node of
the graph. The node ends by itself, exit 0, `linger` seconds after the last message (latched
topics stay available to late subscribers until then) once its reliable subscribers have
acknowledged everything.
"""

import importlib
import sys
import time
from pathlib import Path

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Qos
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock

from dart_teleop.node_main import RCLError

PROGRESS_PERIOD = 2.0  # s of wall time between progress lines
MAX_WAIT = 0.1  # s: the longest spin between two checks for due messages
# s to wait for reliable subscribers' acknowledgements (Fast DDS heartbeats every 3 s)
ACK_TIMEOUT = 4.0


def _range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


PARAMETERS = {
    # name: (default, descriptor); all read-only: a replay is set up once
    "bag": ("", ParameterDescriptor(description="rosbag2 directory to replay", read_only=True)),
    "rate": (
        1.0,
        ParameterDescriptor(
            description="speed factor over the recorded pace (2.0: twice as fast)",
            floating_point_range=_range(0.01, 100.0),
            read_only=True,
        ),
    ),
    "topics": (
        Parameter.Type.STRING_ARRAY,
        ParameterDescriptor(description="topics to replay; unset or []: all", read_only=True),
    ),
    "start_delay": (
        1.0,
        ParameterDescriptor(
            description="s to wait before the first message, for subscribers to connect",
            floating_point_range=_range(0.0, 60.0),
            read_only=True,
        ),
    ),
    "wait_for_subscribers": (
        0,
        ParameterDescriptor(
            description="start once every replayed topic has this many subscribers",
            integer_range=[IntegerRange(from_value=0, to_value=1000, step=1)],
            read_only=True,
        ),
    ),
    "depth": (
        0,
        ParameterDescriptor(
            description="least queue depth of volatile topics; 0: as recorded. Deeper lets slow "
            "or late-matched reliable subscribers catch up on every message",
            integer_range=[IntegerRange(from_value=0, to_value=100_000, step=1)],
            read_only=True,
        ),
    ),
    "linger": (
        0.5,
        ParameterDescriptor(
            description="s to stay after the last message (latched topics stay available)",
            floating_point_range=_range(0.0, 60.0),
            read_only=True,
        ),
    ),
    "clock": (False, ParameterDescriptor(description="publish /clock at log time", read_only=True)),
}


def qos_from_bag(offered: list[Qos]) -> QoSProfile:
    """One publisher's QoS for the recorded publishers' profiles, as `ros2 bag play` adapts them.

    Best effort if any was (a system default or unknown counts as reliable, DDS's default),
    transient_local if all were, keep_all if all were; the largest depth. Without a recorded
    depth (rosbag2 records 0), 1 for transient_local (latched: the last message), else 10.
    """

    def every(attr: str, value: str) -> bool:
        return bool(offered) and all(getattr(q, attr).name == value for q in offered)

    latched = every("durability", "TRANSIENT_LOCAL")
    best_effort = any(q.reliability.name == "BEST_EFFORT" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if every("history", "KEEP_ALL") else HistoryPolicy.KEEP_LAST,
        depth=max((q.depth for q in offered), default=0) or (1 if latched else 10),
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def message_class(msgtype: str):
    """`sensor_msgs/msg/Image` -> sensor_msgs.msg.Image; ValueError when it is not installed."""
    module, _, name = msgtype.rpartition("/")
    try:
        return getattr(importlib.import_module(module.replace("/", ".")), name)
    except (ImportError, AttributeError, ValueError) as err:
        raise ValueError(f"message type {msgtype} is not installed: {err}") from err


class Replay(Node):
    def __init__(self):
        super().__init__("replay")
        params = {
            name: self.declare_parameter(name, default, descriptor).value
            for name, (default, descriptor) in PARAMETERS.items()
        }
        self.rate = params["rate"]
        self.bag = Path(params["bag"])
        self.reader = self._open(self.bag)
        try:
            self._setup(params)
        except BaseException:
            self.reader.close()
            raise

    @staticmethod
    def _open(bag: Path) -> AnyReader:
        if not str(bag) or str(bag) == ".":
            raise ValueError("bag: name the rosbag2 directory to replay (-p bag:=DIR)")
        if not bag.is_dir():
            raise ValueError(f"bag {bag}: no such directory")
        if (bag / "manifest.json").exists():
            raise ValueError(f"bag {bag} is a session directory; name one of its episodes")
        try:
            reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
            reader.open()
        except (AnyReaderError, OSError) as err:
            raise ValueError(f"bag {bag}: cannot read it: {err}") from err
        return reader

    def _setup(self, params: dict) -> None:
        by_topic = {}
        for conn in self.reader.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        wanted = ["/" + t.lstrip("/") for t in params["topics"] or []] or sorted(by_topic)
        if missing := [t for t in wanted if t not in by_topic]:
            raise ValueError(
                f"topics {missing} are not in bag {self.bag}; it has {sorted(by_topic)}"
            )
        if params["clock"] and "/clock" in wanted:
            raise ValueError(f"clock: bag {self.bag} has /clock already; it is replayed as is")
        self.publishers_by_id = {}
        for topic in wanted:
            conns = by_topic[topic]
            if len({c.msgtype for c in conns}) > 1:
                raise ValueError(f"topic {topic} has several types in {self.bag}: "
                                 f"{sorted({c.msgtype for c in conns})}")  # fmt: skip
            offered = [q for c in conns for q in c.ext.offered_qos_profiles]
            name = topic if topic == "/clock" else topic.lstrip("/")
            qos = qos_from_bag(offered)
            if qos.durability == DurabilityPolicy.VOLATILE:  # latched ones keep their depth
                qos.depth = max(qos.depth, params["depth"])
            publisher = self.create_publisher(message_class(conns[0].msgtype), name, qos)
            self.publishers_by_id.update({c.id: publisher for c in conns})
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if params["clock"] else None
        self.clock_ns = -1
        connections = [c for t in wanted for c in by_topic[t]]
        self.total = sum(c.msgcount for c in connections)
        self.messages = self.reader.messages(connections=connections)
        self.next = next(self.messages, None)
        self.first_ns = self.next[1] if self.next else 0
        self.published = 0
        self.start = None  # monotonic time of the first message, once subscribers are there
        self.start_delay, self.linger = params["start_delay"], params["linger"]
        self.wait_for = params["wait_for_subscribers"]
        span = (self.reader.end_time - self.first_ns) / 1e9 if self.next else 0.0
        waiting = f" once each topic has {self.wait_for} subscribers" if self.wait_for else ""
        self.get_logger().info(
            f"replaying {self.total} messages on {len(wanted)} topics from {self.bag} "
            f"({span:.2f} s recorded) at rate {self.rate}, {self.start_delay} s{waiting}"
        )

    @property
    def done(self) -> bool:
        return self.next is None

    def publish_due(self) -> float:
        """Publish every message due by now; the seconds until the next one (at most MAX_WAIT)."""
        now = time.monotonic()
        if self.start is None:
            if lacking := self._lacking_subscribers():
                self.get_logger().info(
                    f"waiting for {self.wait_for} subscribers on {lacking}",
                    throttle_duration_sec=5.0,
                )
                return MAX_WAIT
            self.start = self.last_progress = now + self.start_delay
        while self.next is not None:
            conn, log_ns, raw = self.next
            if self._due(log_ns) > now:
                break
            if self.clock_pub is not None and log_ns > self.clock_ns:
                self.clock_ns = log_ns
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(log_ns, 1_000_000_000)
                self.clock_pub.publish(clock)
            self.publishers_by_id[conn.id].publish(bytes(raw))
            self.published += 1
            self.next = next(self.messages, None)
        if now - self.last_progress >= PROGRESS_PERIOD and self.next is not None:
            self.last_progress = now
            self.get_logger().info(f"published {self.published}/{self.total}")
        if self.next is None:
            return 0.0
        return min(MAX_WAIT, max(0.0, self._due(self.next[1]) - time.monotonic()))

    def _lacking_subscribers(self) -> list[str]:
        publishers = set(self.publishers_by_id.values())
        return sorted(
            p.topic_name for p in publishers if p.get_subscription_count() < self.wait_for
        )

    def _due(self, log_ns: int) -> float:
        return self.start + (log_ns - self.first_ns) / 1e9 / self.rate

    def finish(self, executor) -> None:
        """Linger, then wait for reliable subscribers to acknowledge what was published."""
        elapsed = time.monotonic() - (self.start or time.monotonic())
        self.get_logger().info(f"done: published {self.published} messages in {elapsed:.2f} s")
        end = time.monotonic() + self.linger
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=min(MAX_WAIT, end - time.monotonic()))
        deadline = time.monotonic() + ACK_TIMEOUT  # for all publishers together
        for publisher in set(self.publishers_by_id.values()):
            if publisher.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                continue
            left = Duration(nanoseconds=max(0, int((deadline - time.monotonic()) * 1e9)))
            if not publisher.wait_for_all_acked(left):
                self.get_logger().warning(f"{publisher.topic_name}: not all acknowledged")

    def destroy_node(self):
        if self.reader.stack is not None:
            self.reader.close()
        return super().destroy_node()


def main(args=None):
    rclpy.init(args=args)
    try:
        node = Replay()
    except (ValueError, ParameterException) as err:
        print(f"replay: invalid start-up parameters: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not node.done:
            executor.spin_once(timeout_sec=node.publish_due())
        node.finish(executor)
    except (KeyboardInterrupt, ExternalShutdownException, RCLError) as err:
        if isinstance(err, RCLError) and rclpy.ok():
            raise  # not the shutdown signal racing the executor: a real error
        node.get_logger().info(f"interrupted after {node.published}/{node.total} messages")
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

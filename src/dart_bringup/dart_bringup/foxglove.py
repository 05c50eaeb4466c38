"""The Foxglove bridge: the contract's topics, live in Foxglove, over its WebSocket protocol.

    ros2 run dart_bringup foxglove                       # ws://127.0.0.1:8765
    ros2 run dart_bringup foxglove --ros-args -p port:=8766 -p address:=0.0.0.0

Then in Foxglove (desktop app or app.foxglove.dev): Open connection -> Foxglove WebSocket ->
ws://127.0.0.1:8765, and Layouts -> Import from file -> docs/foxglove/dart_session_layout.json.

The server is the `foxglove-sdk` package's own (`foxglove.start_server`, in a Context of this
node's). Every topic of `topics` becomes one channel named by its resolved name
(`/hsr/cmd_vel`, `/robot2/hsr/cmd_vel` under `__ns:=/robot2`), with message encoding `cdr` and
a `ros2msg` schema: the type's .msg definition followed by those of the types it nests, as
rosbag2 writes them in MCAP files, so Foxglove decodes and plots the fields itself. Messages
are taken with `raw=True` and logged as the CDR bytes they arrived in: the bridge never
deserialises a message. The contract's topics have their types and QoS in CONTRACT and are
advertised at start, publishers or not; another name given in `topics` is advertised once the
ROS graph shows its type. Latched topics (Sigma, the episode and node statuses) keep their last
message, and it is sent again when a client subscribes, as a late ROS subscriber gets it (the
clients subscribed before get that message once more).
Clients come and go (or drop mid-frame) without the bridge noticing more than a log line:
the SDK handles each connection and drops the oldest messages of a client that falls behind.
foxglove-sdk 0.30 negotiates the subprotocol `foxglove.sdk.v1` (or `.v1.1`) and refuses a
client that offers only the older name `foxglove.websocket.v1` (HTTP 400): use a current
Foxglove app.
"""

import contextlib
import functools
import re
import sys
import threading
from pathlib import Path

import foxglove
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.node import Node

from dart_bringup.ros2cli.graph import CliError, message_class
from dart_interface import names
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.qos import COMMAND_QOS, EVENT_LOG_QOS, LATCHED_QOS, SENSOR_QOS

DEFAULT_PORT = 8765
STATUS = "diagnostic_msgs/msg/DiagnosticStatus"
TWIST = "geometry_msgs/msg/TwistStamped"
# name -> (type, QoS to subscribe with): the contract (docs/interface.md), /clock and /joy too.
CONTRACT = {
    names.CLOCK: ("rosgraph_msgs/msg/Clock", SENSOR_QOS),
    names.IMAGE: ("sensor_msgs/msg/Image", SENSOR_QOS),
    names.CAMERA_INFO: ("sensor_msgs/msg/CameraInfo", SENSOR_QOS),
    names.JOINT_STATES: ("sensor_msgs/msg/JointState", SENSOR_QOS),
    names.OBJECTS: ("geometry_msgs/msg/PoseArray", SENSOR_QOS),
    names.EPISODE: (STATUS, LATCHED_QOS),
    names.SUPERVISOR_CMD: (TWIST, COMMAND_QOS),
    names.EXECUTED_CMD: (TWIST, COMMAND_QOS),
    names.ROBOT_CMD: (TWIST, COMMAND_QOS),
    names.CONSOLE_CMD: (TWIST, COMMAND_QOS),
    names.SIGMA: ("std_msgs/msg/Float64MultiArray", LATCHED_QOS),
    names.JOY: ("sensor_msgs/msg/Joy", SENSOR_QOS),
    names.OPERATOR_KEY: ("std_msgs/msg/String", SENSOR_QOS),
    names.RECORDER_STATUS: (STATUS, LATCHED_QOS),
    names.TRAINER_CHECKPOINT: ("std_msgs/msg/String", LATCHED_QOS),
    names.TRAINER_STATUS: (STATUS, LATCHED_QOS),
    names.TELEOP_STATUS: (STATUS, LATCHED_QOS),
    names.INJECTOR_STATUS: (STATUS, LATCHED_QOS),
    names.EPISODE_END: (STATUS, EVENT_LOG_QOS),  # each end as it comes
    names.KEY_RESULTS: (STATUS, EVENT_LOG_QOS),  # each episode key's result as it comes
}

PARAMS = (
    ParamSpec("port", DEFAULT_PORT, "WebSocket port (0: one the OS picks; the log says which)",
              low=0, high=65535, read_only=True),
    ParamSpec("address", "127.0.0.1", "address to listen on (0.0.0.0: every interface; the "
              "protocol has no authentication)", read_only=True),
    ParamSpec("topics", list(CONTRACT), "topics to bridge (relative names resolve in the "
              "node's namespace); a name outside the contract waits for its type in the graph",
              read_only=True),
    ParamSpec("backlog", 1024, "messages buffered per client before its oldest are dropped",
              low=16, high=100000, read_only=True),
)  # fmt: skip

SEPARATOR = "=" * 80
PRIMITIVES = frozenset(("bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                        "uint16", "int32", "uint32", "int64", "uint64", "string",
                        "wstring"))  # fmt: skip


def _field_type(line: str, package: str) -> str | None:
    """The nested message type (`pkg/Type`) of a .msg line; None for primitives, constants
    and comments."""
    line = line.split("#", 1)[0].strip()
    if not line:
        return None
    base = re.sub(r"\[[^\]]*\]$", "", line.split()[0])  # uint8[], T[3], T[<=3]
    base = re.sub(r"<=\d+$", "", base)  # string<=8
    if base in PRIMITIVES:
        return None
    return base if "/" in base else f"{package}/{base}"


@functools.cache
def msg_definition(type_name: str) -> str:
    """The .msg text of `pkg/Type` or `pkg/msg/Type`, from the package's share directory: the
    ament index's, else the venv's (the ROS wheels install theirs in `<venv>/share/<pkg>`)."""
    package, _, name = type_name.replace("/msg/", "/").partition("/")
    shares = [Path(sys.prefix) / "share" / package]
    with contextlib.suppress(PackageNotFoundError, ValueError):
        shares.insert(0, Path(get_package_share_directory(package)))
    for share in shares:
        if (path := share / "msg" / f"{name}.msg").is_file():
            return path.read_text()
    raise ValueError(f"no {name}.msg for type {type_name!r} in {[str(s) for s in shares]}")


@functools.cache
def ros2msg_schema(type_name: str) -> str:
    """Foxglove's `ros2msg` schema of `type_name`: its definition, then each nested type's
    once, depth first, after a line of 80 `=` and `MSG: pkg/Type`."""
    main = msg_definition(type_name)
    seen, parts = set(), []

    def visit(text: str, package: str) -> None:
        for line in text.splitlines():
            nested = _field_type(line, package)
            if nested is None or nested in seen:
                continue
            seen.add(nested)
            body = msg_definition(nested)
            parts.append(f"{SEPARATOR}\nMSG: {nested}\n{body}")
            visit(body, nested.partition("/")[0])

    visit(main, type_name.partition("/")[0])
    return "\n".join([main, *parts])


class Listener(foxglove.websocket.ServerListener):
    """Notes which channels clients subscribe to, for the node to resend their latched message
    (from its own thread: the SDK calls this one from the server's)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.subscribed: list[int] = []

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.subscribed.append(channel.id)

    def take(self) -> list[int]:
        with self.lock:
            taken, self.subscribed = self.subscribed, []
        return taken


class FoxgloveBridge(Node):
    def __init__(self):
        super().__init__("foxglove")
        p = declare_parameters(self, PARAMS)
        self.channels: dict[str, foxglove.Channel] = {}  # resolved name -> channel
        self.by_id: dict[int, foxglove.Channel] = {}
        self.latched: dict[int, bytes] = {}  # channel id -> last message of a latched topic
        self.pending: set[str] = set()  # resolved names whose type the graph has not shown yet
        self.fox_context = foxglove.Context()
        self.listener = Listener()
        try:
            self.server = foxglove.start_server(
                name=f"dart_teleop {self.get_fully_qualified_name()}",
                host=p["address"],
                port=p["port"],
                server_listener=self.listener,
                context=self.fox_context,
                message_backlog_size=p["backlog"],
            )
        except Exception as err:  # the SDK's FoxgloveError: address in use, unknown host, ...
            raise ValueError(
                f"address/port: cannot listen on {p['address']}:{p['port']} ({err}); expected an "
                "address of this machine and a free port (0: any free one)"
            ) from None
        for topic in p["topics"]:
            resolved = self.resolve_topic_name(topic)
            known = CONTRACT.get(topic) or CONTRACT.get(resolved)
            if known:
                self._bridge(resolved, *known)
            else:
                self.pending.add(resolved)
        self.create_timer(0.1, self._tick)
        url = f"ws://{p['address']}:{self.server.port}"
        waiting = f"; waiting for the types of {sorted(self.pending)}" if self.pending else ""
        self.get_logger().info(
            f"serving {len(self.channels)} channels on {url} (Foxglove: Open connection -> "
            f"Foxglove WebSocket -> {url}){waiting}"
        )

    def _bridge(self, resolved: str, type_name: str, qos) -> None:
        try:
            cls = message_class(type_name)
            schema = ros2msg_schema(type_name)
        except (ValueError, CliError) as err:
            self.get_logger().error(f"{resolved}: not bridged: {err}")
            return
        channel = foxglove.Channel(
            resolved,
            schema=foxglove.Schema(name=type_name, encoding="ros2msg", data=schema.encode()),
            message_encoding="cdr",
            context=self.fox_context,
        )
        self.channels[resolved] = self.by_id[channel.id()] = channel
        latched = qos is LATCHED_QOS
        self.create_subscription(
            cls,
            resolved,
            functools.partial(self._forward, channel, latched),
            qos,
            raw=True,
        )

    def _forward(self, channel, latched: bool, data: bytes) -> None:
        if latched:
            self.latched[channel.id()] = data
        channel.log(data)

    def _tick(self) -> None:
        for channel_id in self.listener.take():
            if channel_id in self.latched:
                self.by_id[channel_id].log(self.latched[channel_id])
        if self.pending:
            self._discover()

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.pending and types:
                offered = self.get_publishers_info_by_topic(name)
                durable = any(i.qos_profile.durability == LATCHED_QOS.durability for i in offered)
                self.pending.discard(name)
                self._bridge(name, types[0], LATCHED_QOS if durable else SENSOR_QOS)
                self.get_logger().info(f"{name}: bridged as {types[0]}")

    def destroy_node(self):
        self.server.stop()
        super().destroy_node()


def main(args=None):
    return run_node(FoxgloveBridge, "foxglove", args, params=PARAMS, doc=__doc__)


__all__ = ["CONTRACT", "PARAMS", "FoxgloveBridge", "main", "ros2msg_schema"]

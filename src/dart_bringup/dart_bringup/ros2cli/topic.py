"""`ros2 topic list | info | echo | hz`, printing what ros2cli's ros2topic prints.

    ros2 topic list [-t] [-c]        /name per line, sorted; -t adds ` [pkg/msg/Type]`
    ros2 topic info TOPIC [-v]       Type, Publisher count, Subscription count (-v: endpoints)
    ros2 topic echo TOPIC [TYPE]     each message as YAML, then `---`
    ros2 topic hz TOPIC [-w N]       `average rate: ...` once a second

echo picks its QoS as ros2cli's does when none is given: reliable if every publisher offers
reliable, transient_local if every one is (so a latched topic's last message comes at once),
else best effort and volatile, which match any publisher. hz subscribes best effort (sensor
data) to the raw bytes and measures receipt times over the last `--window` intervals.
"""

import argparse
import collections
import math
import sys
import time

from . import CliError
from .graph import absolute, cli_node, is_hidden, message_class, settle, wait_for
from .yaml_format import message_to_yaml


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 topic",
        description="Various topic related sub-commands (dart_teleop's stand-in for ros2topic)",
    )
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)
    listing = verbs.add_parser("list", help="Output a list of available topics")
    listing.add_argument(
        "-t", "--show-types", action="store_true", help="Additionally show the topic type"
    )
    listing.add_argument(
        "-c",
        "--count-topics",
        action="store_true",
        help="Only display the number of topics discovered",
    )
    listing.add_argument("--include-hidden-topics", action="store_true")
    info = verbs.add_parser("info", help="Print information about a topic")
    info.add_argument("topic_name")
    info.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="Print detailed information "
        "like the node name, node namespace, topic type, GUID and QoS Profile",
    )
    echo = verbs.add_parser("echo", help="Output messages from a topic")
    echo.add_argument("topic_name")
    echo.add_argument(
        "message_type",
        nargs="?",
        help="Type of the ROS message (e.g. "
        "'std_msgs/msg/String'); found from the graph when left out",
    )
    echo.add_argument("--qos-depth", type=int, help="Queue size setting to subscribe with")
    echo.add_argument("--qos-history", choices=("system_default", "keep_last", "keep_all"))
    echo.add_argument("--qos-reliability", choices=("system_default", "reliable", "best_effort"))
    echo.add_argument("--qos-durability", choices=("system_default", "transient_local", "volatile"))
    echo.add_argument(
        "--once", action="store_true", help="Print the first message received and then exit"
    )
    echo.add_argument("--field", help="Echo a selected field of a message, e.g. twist.linear")
    echo.add_argument(
        "-l",
        "--truncate-length",
        type=int,
        default=128,
        help="The length to truncate arrays, bytes, and strings to (default: 128)",
    )
    echo.add_argument(
        "-f",
        "--full-length",
        action="store_true",
        help="Output all elements for arrays, bytes, and strings",
    )
    echo.add_argument("--no-arr", action="store_true", help="Don't print array fields")
    echo.add_argument("--no-str", action="store_true", help="Don't print string fields")
    echo.add_argument("--flow-style", action="store_true", help="Print in flow style")
    hz = verbs.add_parser("hz", help="Print the average publishing rate to screen")
    hz.add_argument("topic_name")
    hz.add_argument(
        "-w",
        "--window",
        type=int,
        default=10000,
        help="window size, in # of messages, for calculating rate (default: 10000)",
    )
    return parser


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if args.verb == "echo" and args.truncate_length < 0:
        raise CliError(f"--truncate-length must be >= 0; got {args.truncate_length}")
    if args.verb == "hz" and args.window < 1:
        raise CliError(f"--window must be >= 1; got {args.window}")
    with cli_node() as (node, executor):
        settle(node, executor)
        return {"list": list_topics, "info": info, "echo": echo, "hz": hz}[args.verb](
            node, executor, args
        )


def list_topics(node, executor, args) -> int:
    topics = sorted(
        (name, types)
        for name, types in node.get_topic_names_and_types()
        if args.include_hidden_topics or not is_hidden(name)
    )
    if args.count_topics:
        print(len(topics))
    for name, types in [] if args.count_topics else topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def topic_types(node, name: str) -> list[str] | None:
    return dict(node.get_topic_names_and_types()).get(name) or None


def topic_type(node, executor, name: str, limit: float = 5.0) -> str | None:
    """The type of `name`, waiting up to `limit` s for discovery to show it."""
    types = wait_for(executor, lambda: topic_types(node, name), limit)
    return types[0] if types else None


def info(node, executor, args) -> int:
    name = absolute(args.topic_name)
    types = wait_for(executor, lambda: topic_types(node, name))
    if not types:
        raise CliError(f"Unknown topic '{name}'")
    end = "\n\n" if args.verbose else "\n"
    print(f"Type: {types[0] if len(types) == 1 else types}", end=end)
    print(f"Publisher count: {node.count_publishers(name)}", end=end)
    for endpoint in node.get_publishers_info_by_topic(name) if args.verbose else ():
        print(endpoint, end=end)
    print(f"Subscription count: {node.count_subscribers(name)}", end=end)
    for endpoint in node.get_subscriptions_info_by_topic(name) if args.verbose else ():
        print(endpoint, end=end)
    return 0


def choose_qos(node, name: str, args):
    """ros2cli's choice: the QoS given, else one that matches every publisher of `name`."""
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        QoSProfile,
        ReliabilityPolicy,
        qos_profile_sensor_data,
    )

    given = (args.qos_depth, args.qos_history, args.qos_reliability, args.qos_durability)
    if any(v is not None for v in given):
        profile = QoSProfile(
            **{
                "history": qos_profile_sensor_data.history,
                "depth": qos_profile_sensor_data.depth,
                "reliability": qos_profile_sensor_data.reliability,
                "durability": qos_profile_sensor_data.durability,
            }
        )
        if args.qos_depth is not None:
            profile.depth = args.qos_depth
        if args.qos_history:
            profile.history = HistoryPolicy[args.qos_history.upper()]
        if args.qos_reliability:
            profile.reliability = ReliabilityPolicy[args.qos_reliability.upper()]
        if args.qos_durability:
            profile.durability = DurabilityPolicy[args.qos_durability.upper()]
        return profile
    profile = QoSProfile(depth=10)
    publishers = node.get_publishers_info_by_topic(name)
    if not publishers:
        return profile
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    profile.reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    profile.durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return profile


def echo(node, executor, args) -> int:
    name = absolute(args.topic_name)
    type_name = args.message_type or topic_type(node, executor, name)
    if type_name is None:
        print(f"WARNING: topic [{name}] does not appear to be published yet", file=sys.stderr)
        raise CliError("Could not determine the type for the passed topic")
    msg_class = message_class(type_name)
    fields = args.field.split(".") if args.field else []
    truncate = None if args.full_length else args.truncate_length
    received = []

    def callback(msg):
        value = msg
        for field in fields:
            if not hasattr(value, "get_fields_and_field_types") or field not in (
                value.get_fields_and_field_types()
            ):
                known = (
                    list(value.get_fields_and_field_types())
                    if hasattr(value, "get_fields_and_field_types")
                    else []
                )
                raise CliError(
                    f"Invalid field '{args.field}': no field {field!r} (the fields there: {known})"
                )
            value = getattr(value, field)
        if hasattr(value, "get_fields_and_field_types"):
            text = message_to_yaml(value, truncate, args.no_arr, args.no_str, args.flow_style)
            print(text, end="---\n", flush=True)
        else:
            print(value, end="\n---\n", flush=True)
        received.append(True)

    node.create_subscription(msg_class, name, callback, choose_qos(node, name, args))
    while not (args.once and received):
        executor.spin_once(timeout_sec=0.1)
    return 0


def hz(node, executor, args) -> int:
    name = absolute(args.topic_name)
    warned = False
    while (type_name := topic_type(node, executor, name, limit=1.0)) is None:
        if not warned:
            print(f"WARNING: topic [{name}] does not appear to be published yet", file=sys.stderr)
            warned = True
        executor.spin_once(timeout_sec=0.1)
    from rclpy.qos import qos_profile_sensor_data

    intervals = collections.deque(maxlen=args.window)
    state = {"last": None, "count": 0, "printed": 0}

    def callback(_raw):
        now = time.monotonic()
        if state["last"] is not None:
            intervals.append(now - state["last"])
        state["last"] = now
        state["count"] += 1

    def report():
        if not intervals:
            return
        if state["count"] == state["printed"]:
            print("no new messages", flush=True)
            return
        state["printed"] = state["count"]
        n = len(intervals)
        mean = sum(intervals) / n
        std_dev = math.sqrt(sum((x - mean) ** 2 for x in intervals) / n)
        print(
            f"average rate: {1.0 / mean if mean > 0 else 0.0:.3f}\n\tmin: {min(intervals):.3f}s "
            f"max: {max(intervals):.3f}s std dev: {std_dev:.5f}s window: {n + 1}",
            flush=True,
        )

    node.create_subscription(
        message_class(type_name), name, callback, qos_profile_sensor_data, raw=True
    )
    node.create_timer(1.0, report)
    while True:
        executor.spin_once(timeout_sec=0.1)

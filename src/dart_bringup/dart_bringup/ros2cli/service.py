"""`ros2 service list | call`, printing what ros2cli's ros2service prints.

    ros2 service list [-t]                 /name per line, sorted; -t adds ` [pkg/srv/Type]`
    ros2 service call SERVICE TYPE [YAML]  the request's and the response's repr

    ros2 service call hsr/reset std_srvs/srv/Trigger
    ros2 service call dart/recorder/pause std_srvs/srv/SetBool "{data: true}"

The request is filled from YAML field by field, as rosidl_runtime_py's set_message_fields: an
unknown field or a value of the wrong type is refused naming the field and what it takes.
"""

import argparse
import re
import time

import yaml

from . import CliError
from .graph import (
    absolute,
    cli_node,
    is_hidden,
    message_class,
    service_class,
    settle,
    wait_for,
)

FLOATS = {"float", "double"}
INTEGERS = {f"int{bits}": (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) for bits in (8, 16, 32, 64)}
INTEGERS |= {f"uint{bits}": (0, 2**bits - 1) for bits in (8, 16, 32, 64)}
SEQUENCE_OF = re.compile(r"(?:sequence<([^,>]+)(?:, \d+)?>|(.+)\[\d+\])$")


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 service",
        description="Various service related sub-commands (dart_teleop's stand-in for ros2service)",
    )
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)
    listing = verbs.add_parser("list", help="Output a list of available services")
    listing.add_argument(
        "-t", "--show-types", action="store_true", help="Additionally show the service type"
    )
    listing.add_argument(
        "-c",
        "--count-services",
        action="store_true",
        help="Only display the number of services discovered",
    )
    listing.add_argument("--include-hidden-services", action="store_true")
    call = verbs.add_parser("call", help="Call a service")
    call.add_argument(
        "service_name", help="Name of the ROS service to call to (e.g. '/add_two_ints')"
    )
    call.add_argument("service_type", help="Type of the ROS service (e.g. 'std_srvs/srv/Empty')")
    call.add_argument(
        "values",
        nargs="?",
        default="{}",
        help="Values to fill the service request with in YAML format (e.g. '{a: 1, b: 2}')",
    )
    call.add_argument("-r", "--rate", type=float, help="Repeat the call at a specific rate in Hz")
    return parser


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if args.verb == "call":
        if args.rate is not None and args.rate <= 0:
            raise CliError(f"--rate must be > 0 (Hz); got {args.rate}")
        request = service_class(args.service_type).Request()
        try:
            values = yaml.safe_load(args.values)
        except yaml.YAMLError as error:
            raise CliError(f"the request values are not YAML: {error}") from None
        fill(request, {} if values is None else values)
    with cli_node() as (node, executor):
        if args.verb == "list":
            settle(node, executor)
            return list_services(node, args)
        return call(node, executor, args, request)
    return 0


def list_services(node, args) -> int:
    services = sorted(
        (name, types)
        for name, types in node.get_service_names_and_types()
        if args.include_hidden_services or not is_hidden(name)
    )
    if args.count_services:
        print(len(services))
    for name, types in [] if args.count_services else services:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def primitive(value, field_type: str, where: str):
    """`value` as a field of `field_type` takes it, or CliError naming the field and the type
    (rclpy itself checks nothing unless ROS_PYTHON_CHECK_FIELDS is set)."""
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if field_type == "boolean" and isinstance(value, bool):
        return value
    if field_type in FLOATS and number:
        return float(value)
    if field_type in INTEGERS and isinstance(value, int) and not isinstance(value, bool):
        low, high = INTEGERS[field_type]
        if low <= value <= high:
            return value
    if field_type in ("octet", "byte") and isinstance(value, int) and 0 <= value <= 255:
        return bytes([value])
    if field_type.split("<")[0] in ("string", "wstring") and isinstance(value, str):
        return value
    expected = {"boolean": "true or false", "octet": "an integer in [0, 255]"}.get(
        field_type,
        f"a {field_type}" + (f" in {list(INTEGERS[field_type])}" if field_type in INTEGERS else ""),
    )
    raise CliError(f"Failed to populate field {where!r}: expected {expected}, got {value!r}")


def fill(msg, data, path: str = "") -> None:
    """Set `msg`'s fields from the YAML mapping `data`; CliError naming a field that won't fit."""
    fields = msg.get_fields_and_field_types()
    if not isinstance(data, dict):
        raise CliError(
            f"Failed to populate field {path or 'of the request'}: expected a mapping "
            f"of the fields {list(fields)}, got {data!r}"
        )
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise CliError(
                f"Failed to populate field {where!r}: {type(msg).__name__} has no "
                f"such field (its fields: {list(fields)})"
            )
        field_type = fields[key]
        current = getattr(msg, key)
        if hasattr(current, "get_fields_and_field_types"):
            fill(current, value, where)
            continue
        if item := SEQUENCE_OF.match(field_type):
            item_type = item.group(1) or item.group(2)
            if not isinstance(value, list):
                raise CliError(
                    f"Failed to populate field {where!r}: expected a list "
                    f"({field_type}), got {value!r}"
                )
            items = []
            for i, entry in enumerate(value):
                if "/" in item_type:
                    items.append(message_class(item_type)())
                    fill(items[-1], entry, f"{where}[{i}]")
                else:
                    items.append(primitive(entry, item_type, f"{where}[{i}]"))
            value = items
        else:
            value = primitive(value, field_type, where)
        try:
            setattr(msg, key, value)
        except (AssertionError, TypeError, ValueError) as error:
            raise CliError(
                f"Failed to populate field {where!r} ({field_type}): got {value!r}: {error}"
            ) from None


def call(node, executor, args, request) -> int:
    name = absolute(args.service_name)
    offered = wait_for(executor, lambda: dict(node.get_service_names_and_types()).get(name))
    wanted = (
        args.service_type.replace("/", "/srv/", 1)
        if args.service_type.count("/") == 1
        else args.service_type
    )
    if offered and wanted not in offered:
        raise CliError(f"service {name} has the type {', '.join(offered)}, not {wanted}")
    client = node.create_client(service_class(args.service_type), name)
    while not client.wait_for_service(timeout_sec=1.0):
        print("waiting for service to become available...", flush=True)
    while True:
        print(f"requester: making request: {request!r}\n", flush=True)
        started = time.monotonic()
        future = client.call_async(request)
        executor.spin_until_future_complete(future)
        if future.result() is not None:
            print(f"response:\n{future.result()!r}\n", flush=True)
        else:
            raise CliError(f"Exception while calling service: {future.exception()!r}")
        if args.rate is None:
            return 0
        time.sleep(max(0.0, 1.0 / args.rate - (time.monotonic() - started)))

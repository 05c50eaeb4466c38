"""`ros2 param list | get | set` over a node's standard parameter services, as ros2param's.

    ros2 param list [/NODE]          `  name` per line, sorted (every node's, under `/node:`)
    ros2 param get /NODE NAME        `Integer value is: 5`, `Double values are: array('d', ...)`
    ros2 param set /NODE NAME VALUE  `Set parameter successful` / `Setting parameter failed: ...`

VALUE is read as YAML, as ros2param reads it: `5` an integer, `5.0` a double, `true` a bool,
`[0.1, 0.2]` a double array, anything else a string (an empty `[]` takes the parameter's own
array type, which ros2param would send as a bool array). The node's answer decides: rclpy
refuses a value of another type, out of its range, or for a read-only parameter, naming the
parameter. Unlike ros2param, a failed set exits 1, so a script can tell.
"""

import argparse
import sys

import yaml

from . import CliError
from .graph import call, cli_node, is_hidden, settle

ARRAY_TYPES = (6, 7, 8, 9)  # rcl_interfaces ParameterType: BOOL_ARRAY ... STRING_ARRAY

# A YAML list's item type -> the ParameterType and ParameterValue field of the array.
ARRAY_OF = {
    bool: ("PARAMETER_BOOL_ARRAY", "bool_array_value"),
    int: ("PARAMETER_INTEGER_ARRAY", "integer_array_value"),
    float: ("PARAMETER_DOUBLE_ARRAY", "double_array_value"),
    str: ("PARAMETER_STRING_ARRAY", "string_array_value"),
}


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 param",
        description="Various param related sub-commands (dart_teleop's stand-in for ros2param)",
    )
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)
    listing = verbs.add_parser("list", help="Output a list of available parameters")
    listing.add_argument("node_name", nargs="?", help="Name of the ROS node (all when left out)")
    get = verbs.add_parser("get", help="Get parameter")
    get.add_argument("node_name", help="Name of the ROS node")
    get.add_argument("parameter_name", help="Name of the parameter")
    get.add_argument("--hide-type", action="store_true", help="Hide the type information")
    put = verbs.add_parser("set", help="Set parameter")
    put.add_argument("node_name", help="Name of the ROS node")
    put.add_argument("parameter_name", help="Name of the parameter")
    put.add_argument("value", help="Value of the parameter (YAML)")
    return parser


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    with cli_node() as (node, executor):
        settle(node, executor)
        return {"list": list_params, "get": get, "set": put}[args.verb](node, executor, args)


def node_name(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def service(node, executor, args, suffix: str, srv_type, request):
    name = node_name(args.node_name)
    missing = f"Node not found: {name} (no service {name}/{suffix}; see ros2 node list)"
    return call(node, executor, srv_type, f"{name}/{suffix}", request, missing)


def list_params(node, executor, args) -> int:
    from rcl_interfaces.srv import ListParameters

    one = args.node_name is not None
    if one:
        targets = [node_name(args.node_name)]
    else:
        names = (f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces())
        targets = sorted(t for t in names if not is_hidden(t))
    request = ListParameters.Request(depth=ListParameters.Request.DEPTH_RECURSIVE)
    for target in targets:
        args.node_name = target
        response = service(node, executor, args, "list_parameters", ListParameters, request)
        if not one:
            print(f"{target}:")
        for name in sorted(response.result.names):
            print(f"  {name}")
    return 0


def describe(value) -> tuple[str, object]:
    """ros2param's label and value for a ParameterValue."""
    from rcl_interfaces.msg import ParameterType as T

    labels = {
        T.PARAMETER_BOOL: ("Boolean value is:", "bool_value"),
        T.PARAMETER_INTEGER: ("Integer value is:", "integer_value"),
        T.PARAMETER_DOUBLE: ("Double value is:", "double_value"),
        T.PARAMETER_STRING: ("String value is:", "string_value"),
        T.PARAMETER_BYTE_ARRAY: ("Byte values are:", "byte_array_value"),
        T.PARAMETER_BOOL_ARRAY: ("Boolean values are:", "bool_array_value"),
        T.PARAMETER_INTEGER_ARRAY: ("Integer values are:", "integer_array_value"),
        T.PARAMETER_DOUBLE_ARRAY: ("Double values are:", "double_array_value"),
        T.PARAMETER_STRING_ARRAY: ("String values are:", "string_array_value"),
    }
    if value.type not in labels:
        return "Parameter not set.", None
    label, field = labels[value.type]
    return label, getattr(value, field)


def describe_type(kind: int) -> str:
    from rcl_interfaces.msg import ParameterType

    names = {getattr(ParameterType, n): n for n in dir(ParameterType) if n.startswith("PARAM")}
    return names.get(kind, str(kind)).removeprefix("PARAMETER_").lower()


def get(node, executor, args) -> int:
    from rcl_interfaces.srv import GetParameters

    request = GetParameters.Request(names=[args.parameter_name])
    response = service(node, executor, args, "get_parameters", GetParameters, request)
    if not response.values:
        target = node_name(args.node_name)
        raise CliError(
            f"Parameter not set: {target} has no parameter {args.parameter_name!r} "
            f"(ros2 param list {target})"
        )
    label, value = describe(response.values[0])
    if value is None:
        print(label)
    else:
        print(value if args.hide_type else f"{label} {value}")
    return 0


def parameter_value(text: str, current_type: int):
    """`text` as ros2param reads a value: YAML, its Python type choosing the ParameterValue's."""
    from rcl_interfaces.msg import ParameterType, ParameterValue

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        data = text
    value = ParameterValue()
    scalar = {
        bool: ("PARAMETER_BOOL", "bool_value"),
        int: ("PARAMETER_INTEGER", "integer_value"),
        float: ("PARAMETER_DOUBLE", "double_value"),
    }
    if type(data) in scalar:
        kind, field = scalar[type(data)]
        value.type = getattr(ParameterType, kind)
        setattr(value, field, data)
    elif isinstance(data, list) and not data and current_type in ARRAY_TYPES:
        value.type = current_type  # []: empty, of the parameter's own array type
    elif (
        isinstance(data, list)
        and data
        and len({type(v) for v in data}) == 1
        and (type(data[0]) in ARRAY_OF)
    ):
        kind, field = ARRAY_OF[type(data[0])]
        value.type = getattr(ParameterType, kind)
        setattr(value, field, data)
    else:
        value.type = ParameterType.PARAMETER_STRING
        value.string_value = text
    return value


def put(node, executor, args) -> int:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import GetParameterTypes, SetParameters

    types = service(
        node,
        executor,
        args,
        "get_parameter_types",
        GetParameterTypes,
        GetParameterTypes.Request(names=[args.parameter_name]),
    )
    current = types.types[0] if types.types else 0
    value = parameter_value(args.value, current)
    request = SetParameters.Request(parameters=[Parameter(name=args.parameter_name, value=value)])
    response = service(node, executor, args, "set_parameters", SetParameters, request)
    result = response.results[0]
    reason = f": {result.reason}" if result.reason else ""
    if not result.successful and args.parameter_name not in reason:  # rclpy's type mismatch
        reason += f" (parameter {args.parameter_name!r}, now {describe_type(current)})"
    if result.successful:
        print(f"Set parameter successful{reason}")
        return 0
    print(f"Setting parameter failed{reason}", file=sys.stderr)
    return 1

"""`ros2 node list`: every node's fully qualified name, one per line, sorted, as ros2node's.

Hidden nodes (a name starting with `_`, like this command's own) only with `-a`.
"""

import argparse

from .graph import cli_node, is_hidden, settle


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 node",
        description="Various node related sub-commands (dart_teleop's stand-in for ros2node)",
    )
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)
    listing = verbs.add_parser("list", help="Output a list of available nodes")
    listing.add_argument(
        "-a", "--all", action="store_true", help="Display all nodes even hidden ones"
    )
    listing.add_argument(
        "-c",
        "--count-nodes",
        action="store_true",
        help="Only display the number of nodes discovered",
    )
    return parser


def full_name(name: str, namespace: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    with cli_node() as (node, executor):
        settle(node, executor)
        names = sorted(
            full_name(name, namespace)
            for name, namespace in node.get_node_names_and_namespaces()
            if args.all or not is_hidden(full_name(name, namespace))
        )
        if args.count_nodes:
            print(len(names))
        else:
            for name in names:
                print(name)
    return 0

"""ros2cli's inspection commands for the pip-only ROS 2, which has no ros2cli.

`launch_scripts/ros2` (the minimal `ros2`, installed only where no real one is on PATH) handles
`ros2 run` itself and hands every other command here, so `ros2 run` never pays for importing
this package. Each command is a module of its own with a `main(argv) -> int`, imported only
when asked for:

    ros2 topic list [-t] | echo | hz | info     topic.py (echo's YAML: yaml_format.py)
    ros2 node list                              node.py
    ros2 param list | get | set                 param.py
    ros2 service list [-t] | call               service.py
    ros2 bag info | play                        bag.py (play runs dart_teleop's replay)

What they print follows ros2cli's (and rosbag2's) output formats, so instructions and scripts
written for a full ROS 2 Jazzy work here too. Commands and verbs ros2cli has and this does not
(`ros2 launch`, `ros2 doctor`, `ros2 topic pub`, ...) exit 2 saying what to install instead;
`ros2 bag record` points at the project's recorder. The rclpy plumbing the commands share (a
hidden node on the caller's domain, waiting for discovery, message types) is in graph.py.
"""

import importlib
import os
import sys


class CliError(Exception):
    """A command's failure: its message goes to stderr, exit code 1 (ros2cli's way)."""


# command -> (module, what ros2cli's help calls it, the verbs implemented here)
COMMANDS = {
    "topic": ("topic", "Various topic related sub-commands", ("echo", "hz", "info", "list")),
    "node": ("node", "Various node related sub-commands", ("list",)),
    "param": ("param", "Various param related sub-commands", ("get", "list", "set")),
    "service": ("service", "Various service related sub-commands", ("call", "list")),
    "bag": ("bag", "Various rosbag related sub-commands", ("info", "play")),
}

INSTALL_HINT = (
    "install a full ROS 2 Jazzy (the apt packages ros-jazzy-ros-base or ros-jazzy-desktop, or "
    "a source build) and source its setup.bash to get ros2cli"
)

# Verbs of ros2cli's that have a project-specific replacement here.
INSTEAD = {
    ("bag", "record"): "record with the project's recorder, one bag per episode: "
    "`ros2 run dart_teleop recorder --ros-args -p data_dir:=DIR -p session:=NAME` "
    "(docs/interface.md, 'The recorder')",
}


def unavailable(command: str, verb: str | None = None) -> int:
    """Say that `ros2 COMMAND [VERB]` does not exist here and what to do instead; exit code 2."""
    what = f"ros2 {command}" + (f" {verb}" if verb else "")
    instead = INSTEAD.get((command, verb))
    if instead:
        print(f"{what} is not available in this pip-only ROS 2 set-up: {instead}", file=sys.stderr)
        return 2
    here = ", ".join(f"ros2 {name} {'|'.join(verbs)}" for name, (_, _, verbs) in COMMANDS.items())
    print(
        f"{what} is not available in this pip-only ROS 2 set-up: dart_teleop's minimal ros2 "
        f"implements only ros2 run, {here}. For {what}, {INSTALL_HINT}.",
        file=sys.stderr,
    )
    return 2


def main(argv: list[str]) -> int:
    """Run `ros2 ARGV...` for a command other than `run`; the exit code."""
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        return unavailable(command)
    module_name, _, verbs = COMMANDS[command]
    if rest and not rest[0].startswith("-") and rest[0] not in verbs:
        return unavailable(command, rest[0])
    try:
        module = importlib.import_module(f"{__name__}.{module_name}")
        return module.main(rest) or 0
    except CliError as error:
        print(error, file=sys.stderr)
        return 1
    except BrokenPipeError:  # `ros2 topic echo ... | head`: the reader has gone
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1

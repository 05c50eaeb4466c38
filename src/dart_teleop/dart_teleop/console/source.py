"""The `console` source: labels from the operator console in a browser (dart/console/cmd).

    ros2 run dart_teleop console                                  # the page, on 127.0.0.1
    ros2 run dart_teleop teleop --ros-args -p source:=console

The console node (dart_teleop.console.node) turns the page's keys (real key-down and key-up)
and gamepad into a command and publishes it on every change and at 20 Hz while non-zero. Each
non-zero message is held for `console_timeout` seconds; an all-zero one stops at once (key-up,
tab blur, a closed page or a silent one: the console node sends that zero). A console node
that dies or loses its connection sends nothing more, so the hold runs out and the robot stops
within `console_timeout`; what it sends after such a silence moves nothing until it has sent a
zero (HumanSource.LATCH). Episode keys from the page travel on dart/operator/key, which the
teleop reads whatever its source.

This module must not import the web stack: the teleop process loads it.
"""

from geometry_msgs.msg import TwistStamped

from dart_interface import names, qos
from dart_interface.human import HumanSource
from dart_interface.messages import twist_to_action
from dart_interface.params import ParamSpec
from dart_teleop.keymap import KEY_HELP as KEYBOARD_HELP

__all__ = ["ConsoleSource"]


class ConsoleSource(HumanSource):
    """dart/console/cmd -> held commands; see the module doc."""

    LATCH = True  # the console sends its releases: a hold running out is a console gone quiet

    PARAMS = (
        ParamSpec("console_timeout", 0.5, "console: seconds each console command is held "
                  "(the console repeats it at 20 Hz while non-zero)", low=0.05, high=10.0,
                  read_only=True),
    )  # fmt: skip
    KEY_HELP = (
        "In the console page (ros2 run dart_teleop console; open the URL it logs):\n"
        f"{KEYBOARD_HELP}\n"
        "Gamepad (standard layout): hold LB (RB: turbo), left stick vx/vy, right stick wz;\n"
        "A next, B discard, start pause, back quit. Key-up, leaving the tab or closing it stops."
    )

    def __init__(self, node, publish):
        super().__init__(node, publish)
        self.timeout = node.get_parameter("console_timeout").value
        self.messages = 0
        node.create_subscription(TwistStamped, names.CONSOLE_CMD, self._command,
                                 qos.COMMAND_QOS)  # fmt: skip
        self.held.input = "console: waiting for the page"

    def _command(self, msg: TwistStamped) -> None:
        self.messages += 1
        action = twist_to_action(msg.twist)
        if not action.any():
            self.stop("console: released")
            return
        text = ", ".join(f"{n} {v:+.2f}" for n, v in zip(("vx", "vy", "wz"), action, strict=True)
                         if v)  # fmt: skip
        self.set_command(action, hold=self.timeout, input=f"console: {text}")

"""The `joy` source: a gamepad's sensor_msgs/Joy on `joy`, mapped like teleop_twist_joy.

Any joy driver works (joy_linux, joy, or this package's own reader, `ros2 run dart_teleop joy`).
The mapping is teleop_twist_joy's, parameter for parameter, so a ROS user's controller YAML
carries over (one YAML per controller; `layout_path("xbox")` finds the shipped one):

    vx = scale_linear.x * axes[axis_linear.x]       (scale_linear_turbo.x while turbo is held)
    vy = scale_linear.y * axes[axis_linear.y]
    wz = scale_angular.yaw * axes[axis_angular.yaw]

An unmapped (-1) or missing axis gives 0 (teleop_twist_joy's getVal). The robot moves only
while `enable_button` (the deadman) or `enable_turbo_button` is held (teleop_twist_joy: turbo is
an enable button of its own), unless `require_enable_button` is false. The command is then
clipped to the actuator limits (0.2 m/s, 0.2 rad/s) by the base class.

Stops, each a zero label at once on dart/supervisor/cmd_vel (dart_interface.human):
- deadman released: exactly one stop on the release, like teleop_twist_joy;
- Joy messages stop coming: each Joy holds its command for `joy_timeout` seconds (0.5 s
  default: ten periods of a stock driver's 20 Hz autorepeat, joy_linux's and joy's default,
  so a driver that repeats never times out and a dead one stops the robot within 0.5 s);
  Joys after such a silence move nothing until one asks for zero (deadman released or sticks
  centred): a stalled driver's queued Joys, read late, must not start the robot again (a
  driver without autorepeat times out under a stick held still: keep autorepeat on, or
  raise joy_timeout);
- device lost: the reader node publishes one all-zero Joy at once (a released deadman);
- a malformed Joy (a non-finite axis, fewer axes or buttons than the mapping reads): an error
  log naming the field, and zero.

Episode buttons (`button_next`, `button_discard`, `button_pause`, `button_quit`; -1 none) fire
once on the press (the edge from released to pressed), not while held; the first Joy after
start only sets what is held.
"""

import math
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

import numpy as np
from sensor_msgs.msg import Joy

from dart_interface import names
from dart_interface.human import HumanSource
from dart_interface.keys import DESCRIPTIONS, EPISODE_KEYS
from dart_interface.params import ParamSpec

__all__ = ["JoyMapping", "JoySource", "layout_path", "layouts"]


@dataclass(frozen=True)
class JoyMapping:
    """A controller layout: teleop_twist_joy's parameters (dots as underscores) and the episode
    buttons. Indices are into Joy.axes / Joy.buttons; -1 is none. The defaults are the Xbox
    layout of config/joy_xbox.yaml (Linux xpad numbering)."""

    require_enable_button: bool = True  # move only while enable (or turbo) is held
    enable_button: int = 4  # the deadman: LB
    enable_turbo_button: int = 5  # RB: turbo scales (and enables); -1 none
    axis_linear_x: int = 1  # LY: up is +1, forward
    axis_linear_y: int = 0  # LX: left is +1, to the left
    axis_angular_yaw: int = 3  # RX: left is +1, counter-clockwise
    scale_linear_x: float = 0.1  # m/s at full stick
    scale_linear_y: float = 0.1
    scale_angular_yaw: float = 0.1  # rad/s at full stick
    scale_linear_turbo_x: float = 0.2  # turbo: the actuator limit, the paper's 0.2
    scale_linear_turbo_y: float = 0.2
    scale_angular_turbo_yaw: float = 0.2
    button_next: int = 0  # A
    button_discard: int = 1  # B
    button_pause: int = 7  # start
    button_quit: int = 6  # back

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type is bool or f.type == "bool":
                if not isinstance(value, bool | np.bool_):
                    raise ValueError(f"{f.name} must be true or false; got {value!r}")
            elif f.type is int or f.type == "int":
                if isinstance(value, bool) or not isinstance(value, int | np.integer):
                    raise ValueError(f"{f.name} must be an integer index (-1: none); "
                                     f"got {value!r}")  # fmt: skip
                if value < -1:
                    raise ValueError(f"{f.name} must be an index >= 0, or -1 for none; "
                                     f"got {value}")  # fmt: skip
            elif isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f"{f.name} must be a number; got {value!r}")
            elif not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite; got {value!r}")
        if self.require_enable_button and self.enable_button < 0:
            raise ValueError(
                "enable_button must be a button index >= 0 while require_enable_button is "
                f"true; got {self.enable_button}"
            )
        buttons = {k: self.episode_buttons()[k] for k in EPISODE_KEYS}
        used = [b for b in (self.enable_button, self.enable_turbo_button) if b >= 0]
        for key, button in buttons.items():
            if button >= 0 and button in used:
                raise ValueError(f"button_{key} must differ from the enable buttons "
                                 f"{used} (a deadman press would be an episode key); "
                                 f"got {button}")  # fmt: skip

    @classmethod
    def from_params(cls, values: dict) -> "JoyMapping":
        """From teleop_twist_joy's dotted names (`axis_linear.x`); others are ignored."""
        kwargs = {f.name: values[n] for f in fields(cls)
                  if (n := _dotted(f.name)) in values}  # fmt: skip
        return cls(**kwargs)

    def episode_buttons(self) -> dict[str, int]:
        return {key: getattr(self, f"button_{key}") for key in EPISODE_KEYS}

    def action(self, axes, buttons) -> tuple[np.ndarray, str]:
        """[vx, vy, wz] for one Joy state, and why: "turbo", "normal" or "deadman released"."""
        if _get(buttons, self.enable_turbo_button):
            scales = (self.scale_linear_turbo_x, self.scale_linear_turbo_y,
                      self.scale_angular_turbo_yaw)  # fmt: skip
            why = "turbo"
        elif not self.require_enable_button or _get(buttons, self.enable_button):
            scales = (self.scale_linear_x, self.scale_linear_y, self.scale_angular_yaw)
            why = "normal"
        else:
            return np.zeros(3), "deadman released"
        indices = (self.axis_linear_x, self.axis_linear_y, self.axis_angular_yaw)
        return np.array([s * _get(axes, i) for s, i in zip(scales, indices, strict=True)]), why

    def problem(self, axes, buttons) -> str | None:
        """Why a Joy cannot be used (None when it can): the field and what was expected."""
        for i, value in enumerate(axes):
            if not math.isfinite(value):
                return f"axes[{i}] must be finite; got {value}"
            if abs(value) > 1.0 + 1e-6:  # sensor_msgs/Joy: axes are in [-1, 1]
                return f"axes[{i}] must be in [-1, 1]; got {value}"
        for name in ("axis_linear_x", "axis_linear_y", "axis_angular_yaw"):
            index = getattr(self, name)
            if index >= len(axes):
                return (f"axes has {len(axes)} values; {_dotted(name)} = {index} needs at "
                        f"least {index + 1}")  # fmt: skip
        if self.require_enable_button and self.enable_button >= len(buttons):
            return (f"buttons has {len(buttons)} values; enable_button = {self.enable_button} "
                    f"needs at least {self.enable_button + 1}")  # fmt: skip
        return None


def _get(values, index: int) -> float:
    """teleop_twist_joy's getVal: 0 for an unmapped or out-of-range index."""
    return float(values[index]) if 0 <= index < len(values) else 0.0


def _dotted(field_name: str) -> str:
    """The ROS parameter name of a JoyMapping field: axis_linear_x -> axis_linear.x."""
    for prefix in ("scale_linear_turbo_", "scale_angular_turbo_",
                   "axis_linear_", "axis_angular_", "scale_linear_", "scale_angular_"):  # fmt: skip
        if field_name.startswith(prefix):
            return prefix[:-1] + "." + field_name[len(prefix) :]
    return field_name


# --- controller layouts shipped as package data -------------------------------------------


def layouts() -> list[str]:
    """Names of the shipped layouts (config/joy_NAME.yaml)."""
    config = resources.files("dart_teleop") / "config"
    return sorted(p.name[4:-5] for p in config.iterdir()
                  if p.name.startswith("joy_") and p.name.endswith(".yaml"))  # fmt: skip


def layout_path(name: str) -> Path:
    """The params file of layout `name` (`xbox`): pass it as `--ros-args --params-file PATH`."""
    path = resources.files("dart_teleop") / "config" / f"joy_{name}.yaml"
    if not path.is_file():
        raise ValueError(f"joy layout must be one of {layouts()}; got {name!r}")
    return Path(str(path))


# --- the source -----------------------------------------------------------------------------

_DEFAULT = JoyMapping()
_DESCRIBE = {
    "require_enable_button": "move only while enable_button (or the turbo button) is held",
    "enable_button": "the deadman button's index",
    "enable_turbo_button": "the turbo button's index (it enables too); -1 none",
    "axis_linear_x": "axis index of vx (forward); -1 unmapped",
    "axis_linear_y": "axis index of vy (left); -1 unmapped",
    "axis_angular_yaw": "axis index of wz (counter-clockwise); -1 unmapped",
    "scale_linear_x": "m/s of vx at full stick",
    "scale_linear_y": "m/s of vy at full stick",
    "scale_angular_yaw": "rad/s of wz at full stick",
    "scale_linear_turbo_x": "m/s of vx at full stick with turbo",
    "scale_linear_turbo_y": "m/s of vy at full stick with turbo",
    "scale_angular_turbo_yaw": "rad/s of wz at full stick with turbo",
    **{f"button_{k}": f"button index of the episode key '{k}' ({DESCRIPTIONS[k]}); -1 none"
       for k in EPISODE_KEYS},
}  # fmt: skip


def _spec(field_name: str) -> ParamSpec:
    default = getattr(_DEFAULT, field_name)
    low, high = (None, None) if isinstance(default, bool) else (
        (-1, 127) if isinstance(default, int) else (-10.0, 10.0))  # fmt: skip
    return ParamSpec(_dotted(field_name), default, f"joy: {_DESCRIBE[field_name]}", low=low,
                     high=high, read_only=True)  # fmt: skip


class JoySource(HumanSource):
    """sensor_msgs/Joy on `joy` -> held commands and episode keys; see the module doc."""

    LATCH = True  # a driver says its releases: a hold running out is a driver gone quiet

    PARAMS = (
        *(_spec(f.name) for f in fields(JoyMapping)),
        ParamSpec("joy_timeout", 0.5, "joy: seconds a Joy's command holds; zero when no newer "
                  "Joy comes (a stock driver repeats at 20 Hz)", low=0.01, high=10.0,
                  read_only=True),
    )  # fmt: skip
    KEY_HELP = """\
Xbox controller (config/joy_xbox.yaml; other layouts: --params-file):
  hold LB (deadman) and move: left stick up/down forward/back, left/right strafe;
                              right stick left/right turn
  hold RB: turbo (full speed, enables on its own)   release both: stop
  A: next episode   B: discard and re-record   start: pause/resume   back: quit"""

    def __init__(self, node, publish):
        super().__init__(node, publish)
        values = {spec.name: node.get_parameter(spec.name).value for spec in self.PARAMS}
        self.mapping = JoyMapping.from_params(values)
        self.timeout = float(values["joy_timeout"])
        self._buttons = None  # the buttons of the previous Joy: edges fire episode keys
        self._enabled = False  # whether the last usable Joy held an enable button
        self.joys = 0
        node.create_subscription(Joy, names.JOY, self.joy_callback, 10)

    def joy_callback(self, msg: Joy) -> None:
        self.joys += 1
        axes, buttons = list(msg.axes), list(msg.buttons)
        self._episode_buttons(buttons)
        problem = self.mapping.problem(axes, buttons)
        if problem is not None:
            self.node.get_logger().error(f"{names.JOY}: malformed Joy: {problem}; stopped",
                                         throttle_duration_sec=1.0)  # fmt: skip
            self._enabled = False
            self.stop(f"malformed Joy: {problem}", release=False)  # no release: a latch stays
            return
        action, why = self.mapping.action(axes, buttons)
        if why == "deadman released":
            # One stop on the release, not one per Joy (and one that ends a latch left by a
            # timeout that a malformed Joy followed).
            if self._enabled or self.held.latched:
                self.stop("deadman released")
            elif self.held.input == "no input yet":
                self.held.input = "deadman released"
            self._enabled = False
            return
        self._enabled = True
        self.set_command(action, hold=self.timeout, input=f"{why}: [{action[0]:+.3f}, "
                         f"{action[1]:+.3f}, {action[2]:+.3f}]")  # fmt: skip

    def _episode_buttons(self, buttons: list[int]) -> None:
        previous, self._buttons = self._buttons, buttons
        if previous is None:
            return
        for key, index in self.mapping.episode_buttons().items():
            if 0 <= index < len(buttons) and buttons[index] and not _get(previous, index):
                self.episode_key(key)

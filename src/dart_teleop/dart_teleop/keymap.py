"""The key bindings of every keyboard the operator uses (terminal and browser): one table.

teleop_twist_keyboard's layout, so a ROS user's fingers know it:

    u i o        forward-left, forward, forward-right (turning)
    j k l        turn left, stop, turn right
    m , .        backward-right, backward, backward-left
    Shift        holonomic: U I O / J K L / M < > strafe instead of turning
    q/z  w/x  e/c   all speeds / linear only / angular only, up or down by 10%

Episode keys (dart_interface.keys): n next episode, d discard and re-record, p pause/resume,
Ctrl-C (or Ctrl-D) quit. A key is a character as typed (`I` is Shift+i), which is also what a
browser's KeyboardEvent.key gives. Speeds start at, and are capped by, the actuator limits.
"""

from dataclasses import dataclass, field

import numpy as np

from dart_interface.actions import MAX_ANGULAR, MAX_LINEAR

__all__ = ["EPISODE_BINDINGS", "KEY_HELP", "MOVE_BINDINGS", "SPEED_BINDINGS", "Speeds"]

# key -> (x, y, turn) in units of the linear and angular speed (teleop_twist_keyboard's table)
MOVE_BINDINGS = {
    "i": (1, 0, 0), "o": (1, 0, -1), "j": (0, 0, 1), "l": (0, 0, -1),
    "u": (1, 0, 1), ",": (-1, 0, 0), ".": (-1, 0, 1), "m": (-1, 0, -1),
    "O": (1, -1, 0), "I": (1, 0, 0), "J": (0, 1, 0), "L": (0, -1, 0),
    "U": (1, 1, 0), "<": (-1, 0, 0), ">": (-1, -1, 0), "M": (-1, 1, 0),
    "k": (0, 0, 0), "K": (0, 0, 0),
}  # fmt: skip
# key -> (factor on the linear speed, factor on the angular speed)
SPEED_BINDINGS = {
    "q": (1.1, 1.1), "z": (0.9, 0.9), "w": (1.1, 1.0), "x": (0.9, 1.0),
    "e": (1.0, 1.1), "c": (1.0, 0.9),
}  # fmt: skip
EPISODE_BINDINGS = {"n": "next", "d": "discard", "p": "pause", "\x03": "quit", "\x04": "quit"}

KEY_HELP = """\
Moving around:        Holonomic (hold Shift):
   u    i    o           U    I    O
   j    k    l           J    K    L
   m    ,    .           M    <    >
k: stop   q/z: all speeds +-10%   w/x: linear only   e/c: angular only
n: next episode   d: discard and re-record   p: pause/resume   Ctrl-C: quit"""


@dataclass
class Speeds:
    """The current linear and angular speeds, scaled by q/z w/x e/c, capped at the limits."""

    linear: float = MAX_LINEAR
    angular: float = MAX_ANGULAR
    max_linear: float = field(default=MAX_LINEAR, repr=False)
    max_angular: float = field(default=MAX_ANGULAR, repr=False)

    def __post_init__(self):
        self.linear = min(self.linear, self.max_linear)
        self.angular = min(self.angular, self.max_angular)

    def scale(self, key: str) -> bool:
        """Apply a speed key; False when `key` is not one."""
        if key not in SPEED_BINDINGS:
            return False
        lin, ang = SPEED_BINDINGS[key]
        self.linear = min(self.linear * lin, self.max_linear)
        self.angular = min(self.angular * ang, self.max_angular)
        return True

    def action(self, key: str) -> np.ndarray | None:
        """[vx, vy, wz] a movement key asks for at the current speeds; None for other keys."""
        if key not in MOVE_BINDINGS:
            return None
        x, y, turn = MOVE_BINDINGS[key]
        return np.array([x * self.linear, y * self.linear, turn * self.angular], dtype=float)

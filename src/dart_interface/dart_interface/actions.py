"""The action vector `[vx, vy, wz]` in the robot base frame, and its actuator limits."""

import numpy as np

ACTION_NAMES = ("vx", "vy", "wz")
ACTION_DIM = len(ACTION_NAMES)
MAX_LINEAR = 0.2  # m/s on |vx| and |vy|: the HSR's sticks in [-1, 1] times 0.2
MAX_ANGULAR = 0.2  # rad/s on |wz|
BASE_FRAME = "base_footprint"

__all__ = [
    "ACTION_DIM",
    "ACTION_NAMES",
    "BASE_FRAME",
    "MAX_ANGULAR",
    "MAX_LINEAR",
    "limits",
    "twist_to_action",
]


def limits(max_linear: float = MAX_LINEAR, max_angular: float = MAX_ANGULAR) -> np.ndarray:
    """Per-axis limits `[|vx|, |vy|, |wz|]` (a new array each call)."""
    return np.array([max_linear, max_linear, max_angular], dtype=float)


def twist_to_action(twist) -> np.ndarray:
    """[vx, vy, wz] of a Twist (or of any object with its fields, e.g. a rosbags message)."""
    return np.array([twist.linear.x, twist.linear.y, twist.angular.z], dtype=float)

"""Conversions between the contract's messages and arrays: commands and Sigma.

Commands are TwistStamped in the base frame; the action vector is [vx, vy, wz]. Sigma travels
as a Float64MultiArray, 3x3 row-major, layout dims `rows`, `cols`.
"""

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dart_interface.actions import ACTION_DIM, BASE_FRAME, twist_to_action
from dart_interface.sigma import sigma_from_flat

__all__ = [
    "action_to_twist",
    "command_msg",
    "sigma_from_msg",
    "sigma_to_msg",
    "stamp_key",
    "stamp_ns",
    "twist_to_action",
]


def action_to_twist(action, twist: Twist | None = None) -> Twist:
    twist = twist if twist is not None else Twist()
    twist.linear.x, twist.linear.y, twist.angular.z = np.asarray(action, dtype=float).tolist()
    return twist


def command_msg(stamp, action) -> TwistStamped:
    """A label or command: `action` in the base frame, stamped like the observation it answers."""
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = BASE_FRAME
    action_to_twist(action, msg.twist)
    return msg


def stamp_key(header) -> tuple[int, int]:
    """(sec, nanosec) of a header's stamp: the key that pairs a command with its observation."""
    return header.stamp.sec, header.stamp.nanosec


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def sigma_to_msg(sigma) -> Float64MultiArray:
    sigma = np.asarray(sigma, dtype=float)
    msg = Float64MultiArray()
    rows, cols = sigma.shape
    msg.layout.dim = [
        MultiArrayDimension(label="rows", size=rows, stride=rows * cols),
        MultiArrayDimension(label="cols", size=cols, stride=cols),
    ]
    msg.data = sigma.ravel().tolist()
    return msg


def sigma_from_msg(msg) -> np.ndarray:
    """Sigma from a dart/sigma message; ValueError names what does not fit the contract."""
    sizes = [d.size for d in msg.layout.dim]
    if sizes and sizes != [ACTION_DIM, ACTION_DIM]:
        raise ValueError(
            f"layout.dim sizes must be [{ACTION_DIM}, {ACTION_DIM}] (rows, cols); got {sizes}"
        )
    if msg.layout.data_offset != 0:
        raise ValueError(f"layout.data_offset must be 0; got {msg.layout.data_offset}")
    return sigma_from_flat(np.asarray(msg.data, dtype=float))

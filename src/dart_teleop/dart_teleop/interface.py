"""The ROS interface contract v1 (docs/interface.md) in code: names, QoS and conversions.

Names are relative so that `--ros-args -r __ns:=/robot2` moves a whole graph; only /clock is
absolute. Commands are TwistStamped in the base frame; the action vector is [vx, vy, wz].
"""

import numpy as np
from geometry_msgs.msg import Twist
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dart_teleop.covariance import ACTION_DIM, sigma_from_flat

SUPERVISOR_CMD = "dart/supervisor/cmd_vel"  # the clean label
EXECUTED_CMD = "hsr/cmd_vel"  # the command the robot executes
ROBOT_CMD = "dart/robot/cmd_vel"  # the learned policy's command
SIGMA = "dart/sigma"
RECORDER_STATUS = "dart/recorder/status"  # latched: publishers matched per recorded topic

# Commands: reliable; the depth only absorbs bursts (lockstep never queues more than one).
COMMAND_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
# Sigma is latched: a node that starts late still gets the one in force.
SIGMA_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def twist_to_action(twist: Twist) -> np.ndarray:
    return np.array([twist.linear.x, twist.linear.y, twist.angular.z])


def action_to_twist(action, twist: Twist | None = None) -> Twist:
    twist = twist if twist is not None else Twist()
    twist.linear.x, twist.linear.y, twist.angular.z = np.asarray(action, dtype=float).tolist()
    return twist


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


def sigma_from_msg(msg: Float64MultiArray) -> np.ndarray:
    """Sigma from a /dart/sigma message; ValueError names what does not fit the contract."""
    sizes = [d.size for d in msg.layout.dim]
    if sizes and sizes != [ACTION_DIM, ACTION_DIM]:
        raise ValueError(
            f"layout.dim sizes must be [{ACTION_DIM}, {ACTION_DIM}] (rows, cols); got {sizes}"
        )
    if msg.layout.data_offset != 0:
        raise ValueError(f"layout.data_offset must be 0; got {msg.layout.data_offset}")
    return sigma_from_flat(np.asarray(msg.data, dtype=float))

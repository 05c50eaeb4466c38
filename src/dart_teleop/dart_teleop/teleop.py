"""The teleop node: the supervisor's clean labels on dart/supervisor/cmd_vel.

The supervisor is chosen by the `source` parameter from SOURCES (one registry):

  algorithmic  hsr_sim's expert, a closed-loop function of the privileged state: each pair of
               hsr/joint_states and hsr/objects with equal stamps gives one label, stamped
               like the observation it answers.

Keyboard and joystick sources join the registry in a later issue.
"""

import sys

import numpy as np
from geometry_msgs.msg import PoseArray, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from dart_teleop import interface
from dart_teleop.interface import action_to_twist
from dart_teleop.node_main import run_node

BASE_JOINTS = ("base_x", "base_y", "base_theta")
PENDING_LIMIT = 50  # unmatched observations kept while waiting for their partner


class AlgorithmicSource:
    """Labels from the expert, computed from joint states and object poses of one stamp."""

    def __init__(self, node: Node, publish):
        from hsr_sim.expert import Expert  # the sim's privileged expert

        self.node, self.publish = node, publish
        self.expert = Expert()
        self.joints, self.objects = {}, {}  # stamp -> message, until its partner arrives
        node.create_subscription(JointState, "hsr/joint_states", self.joints_callback, 10)
        node.create_subscription(PoseArray, "hsr/objects", self.objects_callback, 10)

    def joints_callback(self, msg: JointState) -> None:
        self._pair(msg, self.joints, self.objects)

    def objects_callback(self, msg: PoseArray) -> None:
        self._pair(msg, self.objects, self.joints)

    def _pair(self, msg, mine: dict, theirs: dict) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        partner = theirs.pop(key, None)
        if partner is None:
            mine[key] = msg
            while len(mine) > PENDING_LIMIT:
                mine.pop(next(iter(mine)))
            return
        joints, objects = (msg, partner) if mine is self.joints else (partner, msg)
        try:
            label = self.label(joints, objects)
        except ValueError as err:
            self.node.get_logger().error(f"no label: {err}", throttle_duration_sec=1.0)
            return
        self.publish(msg.header.stamp, label)

    def label(self, joints: JointState, objects: PoseArray) -> np.ndarray:
        missing = [name for name in BASE_JOINTS if name not in joints.name]
        if missing:
            raise ValueError(f"hsr/joint_states lacks joints {missing} (needs {BASE_JOINTS})")
        base = np.array([joints.position[joints.name.index(name)] for name in BASE_JOINTS])
        poses = np.array(
            [
                [
                    p.position.x,
                    p.position.y,
                    p.position.z,
                    p.orientation.w,
                    p.orientation.x,
                    p.orientation.y,
                    p.orientation.z,
                ]
                for p in objects.poses
            ]
        )
        if not (np.isfinite(base).all() and np.isfinite(poses).all()):
            raise ValueError("the observation has non-finite poses")
        try:
            return self.expert.act(base, poses)
        except (ValueError, IndexError) as err:
            raise ValueError(
                f"hsr/objects has {len(objects.poses)} poses; the expert needs the sim's "
                f"object_names order, goal first ({err})"
            ) from err


SOURCES = {"algorithmic": AlgorithmicSource}


class Teleop(Node):
    def __init__(self, **kwargs):
        super().__init__("teleop", **kwargs)
        source = self.declare_parameter(
            "source",
            "algorithmic",
            ParameterDescriptor(
                description="who supervises",
                additional_constraints=f"one of: {', '.join(sorted(SOURCES))}",
                read_only=True,
            ),
        ).value
        if source not in SOURCES:
            raise ValueError(f"source must be one of {sorted(SOURCES)}; got {source!r}")
        self.labels = 0
        self.pub = self.create_publisher(
            TwistStamped, interface.SUPERVISOR_CMD, interface.COMMAND_QOS
        )
        self.source = SOURCES[source](self, self.publish_label)
        self.get_logger().info(f"source={source}")

    def publish_label(self, stamp, action: np.ndarray) -> None:
        msg = TwistStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = "base_footprint"
        action_to_twist(action, msg.twist)
        self.pub.publish(msg)
        self.labels += 1


def main(args=None):
    return run_node(Teleop, "teleop", args)


if __name__ == "__main__":
    sys.exit(main())

"""The algorithmic supervisor as a teleop source: hsr_sim's expert on the sim's privileged state.

Registered as `algorithmic` in the `dart_interface.supervisors` entry-point group (setup.py),
so `ros2 run dart_teleop teleop --ros-args -p source:=algorithmic` loads it without the teleop
importing the simulator. Each pair of hsr/joint_states and hsr/objects with equal stamps gives
one label, stamped like the observation it answers.
"""

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from sensor_msgs.msg import JointState

from dart_interface import names
from dart_interface.messages import stamp_key
from dart_interface.params import ParamSpec
from hsr_sim.expert import GAIN, SPEED, Expert

BASE_JOINTS = ("base_x", "base_y", "base_theta")
PENDING_LIMIT = 50  # unmatched observations kept while waiting for their partner
TOP_SPEED = ParamSpec("top_speed", SPEED, "algorithmic/simulated: the expert hand's top speed, "
                      "m/s (the sweep runs at 3/4 of it); the default is the actuator limit",
                      low=0.01, high=10.0, read_only=True)  # fmt: skip


class ExpertSource:
    """Labels from the expert, computed from joint states and object poses of one stamp."""

    PARAMS = (TOP_SPEED,)

    def __init__(self, node: Node, publish, gain: float = GAIN):
        self.node, self.publish = node, publish
        self.expert = Expert(top_speed=node.get_parameter(TOP_SPEED.name).value, gain=gain)
        self.joints, self.objects = {}, {}  # stamp -> message, until its partner arrives
        node.create_subscription(JointState, names.JOINT_STATES, self.joints_callback, 10)
        node.create_subscription(PoseArray, names.OBJECTS, self.objects_callback, 10)

    def joints_callback(self, msg: JointState) -> None:
        self._pair(msg, self.joints, self.objects)

    def objects_callback(self, msg: PoseArray) -> None:
        self._pair(msg, self.objects, self.joints)

    def _pair(self, msg, mine: dict, theirs: dict) -> None:
        key = stamp_key(msg.header)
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
                [p.position.x, p.position.y, p.position.z,
                 p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z]
                for p in objects.poses
            ]
        )  # fmt: skip
        if not (np.isfinite(base).all() and np.isfinite(poses).all()):
            raise ValueError("the observation has non-finite poses")
        try:
            return self.expert.act(base, poses)
        except (ValueError, IndexError) as err:
            raise ValueError(
                f"hsr/objects has {len(objects.poses)} poses; the expert needs the sim's "
                f"object_names order, goal first ({err})"
            ) from err

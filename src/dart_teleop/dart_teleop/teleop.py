"""The teleop node: the supervisor's clean labels on dart/supervisor/cmd_vel.

The supervisor is chosen by the `source` parameter from one registry, the entry-point group
`dart_interface.supervisors` (see dart_interface.supervisors): hsr_sim registers its
algorithmic expert as `algorithmic`; another package registers its own the same way. Only the
chosen source is imported: the teleop itself depends on no simulator.

  pub  dart/supervisor/cmd_vel (TwistStamped)  the clean label, stamped like its observation
"""

import sys

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node

from dart_interface import names, qos
from dart_interface.messages import command_msg
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.supervisors import SupervisorError, load_supervisor

PARAMS = (
    ParamSpec("source", "algorithmic", "who supervises: a registered supervisor source "
              "(dart_interface.supervisors entry points)", read_only=True),
)  # fmt: skip


class Teleop(Node):
    def __init__(self, **kwargs):
        super().__init__("teleop", **kwargs)
        source = declare_parameters(self, PARAMS)["source"]
        try:
            factory = load_supervisor(source)
        except SupervisorError as err:
            raise ValueError(str(err)) from err
        self.labels = 0
        self.pub = self.create_publisher(TwistStamped, names.SUPERVISOR_CMD, qos.COMMAND_QOS)
        self.source = factory(self, self.publish_label)
        self.get_logger().info(f"source={source}")

    def publish_label(self, stamp, action: np.ndarray) -> None:
        self.pub.publish(command_msg(stamp, action))
        self.labels += 1


def main(args=None):
    return run_node(Teleop, "teleop", args, params=PARAMS, doc=__doc__)


if __name__ == "__main__":
    sys.exit(main())

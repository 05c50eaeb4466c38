"""The baseline hop for benchmarks: subscribe to `in`, republish the same message on `out`."""

import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from dart_interface.qos import COMMAND_QOS


class Relay(Node):
    def __init__(self):
        super().__init__("relay")
        self.pub = self.create_publisher(TwistStamped, "out", COMMAND_QOS)
        self.create_subscription(TwistStamped, "in", self.pub.publish, COMMAND_QOS)


def main():
    rclpy.init()
    node = Relay()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

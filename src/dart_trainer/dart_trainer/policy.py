"""The policy node: the learned CNN drives from the head image.

  sub  hsr/head_camera/image_raw (rgb8)
  pub  `output` (TwistStamped), stamped like the image it answers:
       dart/robot/cmd_vel (DAgger: the injector mixes it with the supervisor) or
       hsr/cmd_vel (evaluation: the policy drives the sim alone)

Setting `checkpoint` at run time loads the new one (after a retrain), and with
`follow_trainer` so does every checkpoint the trainer announces; a checkpoint that does not
fit (missing, another image size) is refused and the current one stays in force.
"""

import numpy as np
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import String

from dart_teleop import interface
from dart_teleop.interface import action_to_twist
from dart_teleop.node_main import run_node
from dart_trainer.checkpoint import CheckpointError, load_checkpoint
from dart_trainer.trainer import CHECKPOINT_TOPIC
from dart_trainer.training import predict

OUTPUTS = (interface.ROBOT_CMD, interface.EXECUTED_CMD)
IMAGE_QOS = 10


class Policy(Node):
    def __init__(self, **kwargs):
        super().__init__("policy", **kwargs)
        path = self.declare_parameter(
            "checkpoint", "", ParameterDescriptor(description="checkpoint directory")
        ).value
        output = self.declare_parameter(
            "output",
            interface.ROBOT_CMD,
            ParameterDescriptor(
                description="where commands go",
                additional_constraints=f"one of: {', '.join(OUTPUTS)}",
                read_only=True,
            ),
        ).value
        if output not in OUTPUTS:
            raise ValueError(f"output must be one of {list(OUTPUTS)}; got {output!r}")
        follow = self.declare_parameter(
            "follow_trainer",
            False,
            ParameterDescriptor(
                description=f"load every checkpoint announced on {CHECKPOINT_TOPIC} (DAgger)",
                read_only=True,
            ),
        ).value
        self.checkpoint = self._load(path)  # ValueError: refuse to start without a policy
        self.add_on_set_parameters_callback(self.checkpoint_callback)
        self.answered = 0
        self.pub = self.create_publisher(TwistStamped, output, interface.COMMAND_QOS)
        self.create_subscription(Image, "hsr/head_camera/image_raw", self.image_callback, IMAGE_QOS)
        if follow:
            self.create_subscription(
                String, CHECKPOINT_TOPIC, self.trainer_callback, interface.SIGMA_QOS
            )
        self.get_logger().info(f"policy {path} -> {self.pub.topic_name}")

    def trainer_callback(self, msg: String) -> None:
        """A retrained checkpoint: loaded through the same check as a parameter change."""
        if msg.data == self.get_parameter("checkpoint").value:
            return
        result = self.set_parameters([Parameter("checkpoint", value=msg.data)])[0]
        if not result.successful:
            self.get_logger().error(f"kept the current policy: {result.reason}")

    def _load(self, path: str):
        if not path:
            raise ValueError("checkpoint: a checkpoint directory is required")
        try:
            return load_checkpoint(path)
        except CheckpointError as err:
            raise ValueError(f"checkpoint: {err}") from err

    def checkpoint_callback(self, params) -> SetParametersResult:
        for param in params:
            if param.name == "checkpoint":
                try:
                    loaded = self._load(param.value)
                except ValueError as err:
                    return SetParametersResult(successful=False, reason=str(err))
                if loaded.config.image_size != self.checkpoint.config.image_size:
                    return SetParametersResult(
                        successful=False,
                        reason=f"checkpoint: image size {loaded.config.image_size} differs from "
                        f"the current {self.checkpoint.config.image_size}",
                    )
                self.checkpoint = loaded
                self.get_logger().info(f"loaded {param.value}")
        return SetParametersResult(successful=True)

    def image_callback(self, msg: Image) -> None:
        expected = tuple(self.checkpoint.config.image_size)
        if msg.encoding != "rgb8" or (msg.height, msg.width) != expected:
            self.get_logger().error(
                f"image {msg.width}x{msg.height} {msg.encoding}: the policy needs rgb8 "
                f"{expected[1]}x{expected[0]}; not answered",
                throttle_duration_sec=1.0,
            )
            return
        image = np.frombuffer(msg.data, np.uint8).reshape(1, msg.height, msg.width, 3)
        action = predict(self.checkpoint.model, image)[0]
        out = TwistStamped()
        out.header = msg.header
        out.header.frame_id = "base_footprint"
        action_to_twist(action, out.twist)
        self.pub.publish(out)
        self.answered += 1


def main(args=None):
    return run_node(Policy, "policy", args)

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
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import String

from dart_interface import names, qos
from dart_interface.messages import command_msg
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_trainer.checkpoint import CheckpointError, load_checkpoint
from dart_trainer.training import predict

OUTPUTS = (names.ROBOT_CMD, names.EXECUTED_CMD)
IMAGE_QOS = 10  # keep-last 10, reliable: as the sim's camera
PARAMS = (
    ParamSpec("checkpoint", "", "checkpoint directory; setting it at run time loads the new one"),
    ParamSpec("output", names.ROBOT_CMD, "where commands go", choices=OUTPUTS, read_only=True),
    ParamSpec("follow_trainer", False, f"load every checkpoint announced on "
              f"{names.TRAINER_CHECKPOINT} (DAgger)", read_only=True),
)  # fmt: skip


class Policy(Node):
    def __init__(self, **kwargs):
        super().__init__("policy", **kwargs)
        p = declare_parameters(self, PARAMS)
        self.checkpoint = self._load(p["checkpoint"])  # ValueError: no start without a policy
        self.add_on_set_parameters_callback(self.checkpoint_callback)
        self.answered = 0
        self.pub = self.create_publisher(TwistStamped, p["output"], qos.COMMAND_QOS)
        self.create_subscription(Image, names.IMAGE, self.image_callback, IMAGE_QOS)
        if p["follow_trainer"]:
            self.create_subscription(
                String, names.TRAINER_CHECKPOINT, self.trainer_callback, qos.LATCHED_QOS
            )
        self.get_logger().info(f"policy {p['checkpoint']} -> {self.pub.topic_name}")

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
        self.pub.publish(command_msg(msg.header.stamp, action))
        self.answered += 1


def main(args=None):
    return run_node(Policy, "policy", args, params=PARAMS, doc=__doc__)

"""The policy node: the learned CNN drives from the head image.

  sub  hsr/head_camera/image_raw (rgb8)
  sub  hsr/joint_states (only for a checkpoint whose policy has pose_input): base_x, base_y,
       base_theta of the image's stamp
  pub  `output` (TwistStamped), stamped like the image it answers:
       dart/robot/cmd_vel (DAgger: the injector mixes it with the supervisor) or
       hsr/cmd_vel (evaluation: the policy drives the sim alone)

Setting `checkpoint` at run time loads the new one (after a retrain), and with
`follow_trainer` so does every checkpoint the trainer announces; a checkpoint that does not
fit (missing, another image size) is refused and the current one stays in force.

A pose-input policy answers an image once the joint state of the same stamp is there (the sim
publishes both with the observation's stamp, the image first). An image waits at most
`pose_wait` seconds (wall clock) for it, then goes unanswered with a throttled warning; a
joint state without the base joints is ignored, with a warning. `PosePairer` is the ROS-free
matching.

Start-up (as the injector): with wait_for_subscribers:=N the first commands are held (the
newest per stamp) until `output` has matched N subscriptions on the policy's own side (in
evaluation the sim and the recorder; in DAgger the injector and the recorder), so the first
commands are not lost to a writer that has not matched its readers yet; after MATCH_TIMEOUT a
warning names the count and they go out anyway. It holds once, at start-up.
"""

import time
from collections import OrderedDict

import numpy as np
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String

from dart_interface import names, qos
from dart_interface.messages import command_msg, stamp_key
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_trainer.checkpoint import CheckpointError, load_checkpoint
from dart_trainer.training import predict

OUTPUTS = (names.ROBOT_CMD, names.EXECUTED_CMD)
IMAGE_QOS = 10  # keep-last 10, reliable: as the sim's camera
JOINT_QOS = 10  # as the sim publishes them
BASE_JOINTS = ("base_x", "base_y", "base_theta")
KEEP = 32  # images waiting for their pose, and poses waiting for their image, at most
MATCH_TIMEOUT = 10.0  # s of wall time the first commands wait for wait_for_subscribers
HOLD_PERIOD = 0.02  # s between checks of the match count while holding
HELD_LIMIT = 200  # commands held at most at start-up (the oldest go first)
PARAMS = (
    ParamSpec("checkpoint", "", "checkpoint directory; setting it at run time loads the new one"),
    ParamSpec("output", names.ROBOT_CMD, "where commands go", choices=OUTPUTS, read_only=True),
    ParamSpec("follow_trainer", False, f"load every checkpoint announced on "
              f"{names.TRAINER_CHECKPOINT} (DAgger)", read_only=True),
    ParamSpec("pose_wait", 0.5, f"seconds an image waits for the {names.JOINT_STATES} of its "
              "stamp (pose-input policies)", low=0.001, high=60.0, read_only=True),
    ParamSpec("wait_for_subscribers", 0, "hold the first commands (at most 10 s) until `output` "
              "has matched this many subscriptions on the policy's side (the sim and the "
              "recorder, or the injector and the recorder)", low=0, high=1000, read_only=True),
)  # fmt: skip


class PosePairer:
    """Pairs items (images) with poses by stamp, whichever comes first; bounded.

    add_image / add_pose return (item, pose) once both of a stamp are there, else None and
    keep the one given (at most `keep` of each; the oldest goes first). expire(now) drops and
    returns the stamps of items that waited longer than `wait` seconds."""

    def __init__(self, wait: float, keep: int = KEEP):
        self.wait, self.keep = wait, keep
        self.items: OrderedDict = OrderedDict()  # stamp -> (item, arrival time)
        self.poses: OrderedDict = OrderedDict()  # stamp -> pose

    def add_image(self, stamp, item, now: float):
        if stamp in self.poses:
            return item, self.poses.pop(stamp)
        self.items[stamp] = (item, now)
        while len(self.items) > self.keep:
            self.items.popitem(last=False)
        return None

    def add_pose(self, stamp, pose):
        if stamp in self.items:
            return self.items.pop(stamp)[0], pose
        self.poses[stamp] = pose
        while len(self.poses) > self.keep:
            self.poses.popitem(last=False)
        return None

    def expire(self, now: float) -> list:
        late = [stamp for stamp, (_, since) in self.items.items() if now - since > self.wait]
        for stamp in late:
            del self.items[stamp]
        return late


def base_pose(msg) -> np.ndarray | None:
    """[base_x, base_y, base_theta] of a JointState by name; None when one is missing or not
    finite."""
    positions = dict(zip(msg.name, msg.position, strict=False))
    if not all(name in positions for name in BASE_JOINTS):
        return None
    pose = np.array([positions[name] for name in BASE_JOINTS], dtype=np.float64)
    return pose if np.all(np.isfinite(pose)) else None


class Policy(Node):
    def __init__(self, **kwargs):
        super().__init__("policy", **kwargs)
        p = declare_parameters(self, PARAMS)
        self.checkpoint = self._load(p["checkpoint"])  # ValueError: no start without a policy
        self.add_on_set_parameters_callback(self.checkpoint_callback)
        self.answered = 0
        self.pairer = PosePairer(p["pose_wait"])
        self.joints_sub = None
        self.pub = self.create_publisher(TwistStamped, p["output"], qos.COMMAND_QOS)
        self._wanted = p["wait_for_subscribers"]
        self._held = {}  # stamp -> command, until wait_for_subscribers are matched
        self._held_since = None  # wall time of the first held command
        self._hold_timer = None
        if self._wanted > 0:
            self._hold_timer = self.create_timer(
                HOLD_PERIOD, self._release, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        self.create_subscription(Image, names.IMAGE, self.image_callback, IMAGE_QOS)
        self._subscribe_poses()
        # On the steady clock: in lockstep, sim time stands still while an image waits.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(0.05, p["pose_wait"] / 2), self.expire_callback, clock=steady)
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
                self._subscribe_poses()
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
        data, step = np.frombuffer(msg.data, np.uint8), msg.step
        if step < 3 * msg.width or data.size < step * msg.height:
            self.get_logger().error(
                f"image {msg.width}x{msg.height}: step {step} and {data.size} bytes do not hold "
                f"it (step >= {3 * msg.width}, step x height bytes); not answered",
                throttle_duration_sec=1.0,
            )
            return
        rows = data[: step * msg.height].reshape(msg.height, step)[:, : 3 * msg.width]
        image = rows.reshape(1, msg.height, msg.width, 3)  # a padded step is sliced off
        if not self.checkpoint.config.pose_input:
            self._answer(msg.header.stamp, image, None)
            return
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if pair := self.pairer.add_image(stamp, (msg.header.stamp, image), time.monotonic()):
            self._answer(*pair[0], pair[1])

    def joints_callback(self, msg: JointState) -> None:
        pose = base_pose(msg)
        if pose is None:
            self.get_logger().warning(
                f"{names.JOINT_STATES} without finite {', '.join(BASE_JOINTS)} (names "
                f"{list(msg.name)}): ignored",
                throttle_duration_sec=5.0,
            )
            return
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if pair := self.pairer.add_pose(stamp, pose):
            self._answer(*pair[0], pair[1])

    def expire_callback(self) -> None:
        if late := self.pairer.expire(time.monotonic()):
            sec, nanosec = late[-1]
            self.get_logger().warning(
                f"{len(late)} image(s) got no {names.JOINT_STATES} of their stamp within "
                f"{self.pairer.wait} s (latest {sec}.{nanosec:09d}): not answered",
                throttle_duration_sec=5.0,
            )

    def _subscribe_poses(self) -> None:
        if self.checkpoint.config.pose_input and self.joints_sub is None:
            self.joints_sub = self.create_subscription(
                JointState, names.JOINT_STATES, self.joints_callback, JOINT_QOS
            )

    def _answer(self, stamp, image: np.ndarray, pose: np.ndarray | None) -> None:
        if self.checkpoint.config.pose_input and pose is None:
            return  # a pose-input policy loaded while this image waited for nothing
        poses = None if pose is None else pose[None]
        action = predict(self.checkpoint.model, image, poses=poses)[0]
        msg = command_msg(stamp, action)
        self.answered += 1
        if self._hold_timer is None:
            self.pub.publish(msg)
            return
        self._held[stamp_key(msg.header)] = msg  # a resent image: the newest answer
        self._held_since = self._held_since or time.monotonic()
        while len(self._held) > HELD_LIMIT:
            self._held.pop(next(iter(self._held)))
        self._release()

    def _release(self) -> None:
        """End the start-up hold once wait_for_subscribers are matched (or MATCH_TIMEOUT has
        passed since the first held command); publish what it held, in order."""
        if self._hold_timer is None:
            return
        matched = self.pub.get_subscription_count()
        waited = time.monotonic() - self._held_since if self._held_since else 0.0
        if matched < self._wanted and waited <= MATCH_TIMEOUT:
            return
        topic = self.pub.topic_name
        if matched < self._wanted:
            self.get_logger().warning(
                f"only {matched} of wait_for_subscribers={self._wanted} subscriptions on "
                f"{topic} matched after {MATCH_TIMEOUT:g} s; publishing anyway "
                f"({len(self._held)} held commands go out now)"
            )
        else:
            self.get_logger().info(f"{topic}: wait_for_subscribers={self._wanted} matched; "
                                   f"{len(self._held)} held commands go out")  # fmt: skip
        self.destroy_timer(self._hold_timer)
        self._hold_timer = None
        held, self._held = list(self._held.values()), {}
        for msg in held:
            self.pub.publish(msg)


def main(args=None):
    return run_node(Policy, "policy", args, params=PARAMS, doc=__doc__)

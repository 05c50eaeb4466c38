"""Watch a running sim over DDS: episodes, images, clock, labels and commands by stamp."""

import time

import numpy as np
import rclpy
from dart_launch import spin_until
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger

DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def key(header):
    return header.stamp.sec, header.stamp.nanosec


class SimProbe:
    LABEL_TYPE = TwistStamped

    def __init__(self, context):
        self.node = rclpy.create_node("sim_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.episodes = []  # every /hsr/episode status as a dict
        self.images = {}  # stamp -> (height, width, encoding, bytes)
        self.clock = []  # nanoseconds
        self.labels, self.commands, self.joints = {}, {}, {}
        self.subscriptions = {}  # topic -> this probe's subscription

        def sub(cls, topic, callback, qos):
            self.subscriptions[topic] = self.node.create_subscription(cls, topic, callback, qos)

        sub(DiagnosticStatus, "hsr/episode", self._episode, LATCHED)
        sub(Image, "hsr/head_camera/image_raw", self._image, DEEP)
        sub(
            Clock,
            "/clock",
            lambda m: self.clock.append(m.clock.sec * 10**9 + m.clock.nanosec),
            DEEP,
        )
        sub(TwistStamped, "dart/supervisor/cmd_vel", lambda m: self._twist(self.labels, m), DEEP)
        sub(TwistStamped, "hsr/cmd_vel", lambda m: self._twist(self.commands, m), DEEP)
        sub(JointState, "hsr/joint_states", self._joints, DEEP)
        self.recorder_matched = {}  # the recorder's dart/recorder/status: topic -> publishers
        self.recorder_message = ""  # and its message: "recording" or why recording stopped
        sub(DiagnosticStatus, "dart/recorder/status", self._recorder_status, LATCHED)
        self.reset_client = self.node.create_client(Trigger, "hsr/reset")
        self._answered = None  # stamp of the observation feed_labels() answered last

    def _recorder_status(self, msg):
        self.recorder_matched.update({kv.key: int(kv.value) for kv in msg.values})
        self.recorder_message = msg.message

    def _episode(self, msg):
        status = {kv.key: kv.value for kv in msg.values}
        status["message"] = msg.message
        self.episodes.append(status)

    def _image(self, msg):
        self.images[key(msg.header)] = (msg.height, msg.width, msg.encoding, bytes(msg.data))

    def _twist(self, store, msg):
        store[key(msg.header)] = np.array(
            [msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z]
        )

    def _joints(self, msg):
        self.joints[key(msg.header)] = dict(zip(msg.name, msg.position, strict=True))

    def spin_until(self, done, timeout: float) -> bool:
        return spin_until(self.executor, done, timeout, period=0.02)

    def hears(self, *topics) -> bool:
        """Whether this probe's subscriptions are matched with a publisher on each topic:
        until then (DDS discovery; under load, seconds) their messages do not reach it."""
        return all(self.subscriptions[t].get_publisher_count() >= 1 for t in topics)

    def drive_recording(self, timeout: float = 30.0):
        """Once sim and recorder are up and the recorder hears the sim: a label publisher to
        answer the sim's observations with (feed_labels), the teleop's stand-in."""
        if not self.spin_until(lambda: self.node.count_subscribers("hsr/episode") >= 2, timeout):
            raise TimeoutError("the sim and the recorder do not both listen to hsr/episode")
        drive = self.node.create_publisher(self.LABEL_TYPE, "dart/supervisor/cmd_vel", 10)
        self.wait_recorder(timeout=timeout)
        return drive

    def wait_recorder(self, topics=("/hsr/head_camera/image_raw", "/hsr/episode"), timeout=30.0):
        """Until the recorder is matched with a publisher on each topic (or TimeoutError)."""
        if not self.spin_until(
            lambda: all(self.recorder_matched.get(t, 0) >= 1 for t in topics), timeout
        ):
            raise TimeoutError(f"the recorder hears no publisher on some of {topics}: "
                               f"{self.recorder_matched}")  # fmt: skip

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def reset(self, timeout: float = 30.0) -> str:
        if not self.reset_client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError("no hsr/reset service")
        future = self.reset_client.call_async(Trigger.Request())
        if not self.spin_until(future.done, timeout):
            raise TimeoutError("hsr/reset did not answer")
        return future.result().message

    def wait_episode_done(self, episode: int, timeout: float = 120.0) -> dict:
        def done():
            return any(e["episode"] == str(episode) and e["done"] == "true" for e in self.episodes)

        if not self.spin_until(done, timeout):
            raise TimeoutError(f"episode {episode} did not end in {timeout}s: {self.episodes[-1:]}")
        return next(
            e for e in self.episodes if e["episode"] == str(episode) and e["done"] == "true"
        )

    def call(self, client, request, timeout: float = 10.0):
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f"no answer from {client.srv_name}")
        return future.result()

    def feed_labels(self, publisher, steps: int, timeout: float = 30.0) -> None:
        """Act as the teleop: answer `steps` observations with a small forward label.

        A label lost before the injector matched the publisher is sent again when the sim
        resends its unanswered observation (same stamp).
        """
        if not self.spin_until(lambda: publisher.get_subscription_count() > 0, timeout):
            raise TimeoutError("nobody subscribes to the labels")
        for _ in range(steps):
            deadline = time.monotonic() + timeout
            while not self.spin_until(self._unanswered, 1.5):
                if time.monotonic() > deadline:
                    raise TimeoutError("the sim published no new observation")
                self._answered = None  # answer the latest observation again
            msg = TwistStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = max(self.images)
            msg.twist.linear.x = 0.05
            publisher.publish(msg)
            self._answered = max(self.images)

    def _unanswered(self) -> bool:
        return bool(self.images) and max(self.images) != self._answered

    def destroy(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()

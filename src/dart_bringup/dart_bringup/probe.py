"""Nodes that talk to a running graph over DDS: the one module tests, benchmarks and the
launch scripts share for it.

  GraphProbe     an rclpy node with its own executor: spin until, wait (checking that the
                 graph's processes live), service calls, another node's parameters
  EpisodeProbe   + hsr/episode statuses, the recorder's status, hsr/reset
  SimProbe       + everything a sim publishes, by stamp; answers observations like a teleop
  InjectorProbe  feeds labels to an injector and collects what it executed; sets Sigma

The Driver of launched graphs (collect, the experiment) stands on EpisodeProbe in
dart_bringup.driver.

Labels are stamped with distinct stamps, so each executed command is matched to its label by
stamp, as the contract says.
"""

import contextlib
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from dart_bringup.launch import last_look, spin_until
from dart_interface import names, qos
from dart_interface.messages import action_to_twist, sigma_to_msg, twist_to_action
from dart_interface.status import (
    LOST_ANSWER_GRACE,
    EpisodeStatus,
    RecorderStatus,
    reset_message,
)

# s a fresh client waits after its service is up, before its first call (GraphProbe.ready).
SETTLE = 0.5
# Deep enough that a probe never drops what it counts.
DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
# What the recorder must hear before episodes start: the sim's observations and status, the
# supervisor's labels and the executed commands (the injector's, or the policy's).
RECORDED = (names.IMAGE, names.EPISODE, names.SUPERVISOR_CMD, names.EXECUTED_CMD)


def key(header):
    return header.stamp.sec, header.stamp.nanosec


class GraphProbe:
    """An rclpy node of its own on `context`, spun by its own executor.

    With `graph` (a dart_bringup.launch.Graph), `wait` raises ChildDied as soon as one of
    the graph's processes exits, instead of waiting out its timeout.
    """

    period = 0.01  # s: one spin of the executor while waiting

    def __init__(self, context, name: str, *, graph=None):
        self.graph = graph
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.subscriptions = {}  # topic -> this probe's subscription
        self._parameter_clients = {}  # node name -> GetParameters client
        self._settled = set()  # clients whose first call has waited for discovery (`ready`)

    def subscribe(self, cls, topic: str, callback, profile) -> None:
        self.subscriptions[topic] = self.node.create_subscription(cls, topic, callback, profile)

    def spin_until(self, done, timeout: float) -> bool:
        """Spin until `done()` (True) or `timeout` seconds pass (False)."""
        return spin_until(self.executor, done, timeout, period=self.period)

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def wait(self, done, timeout: float, what: str) -> None:
        """Spin until `done()`; TimeoutError naming `what`, ChildDied when a node exits."""
        deadline = time.monotonic() + timeout
        while not done():
            if self.graph is not None:
                self.graph.check()
            if time.monotonic() > deadline:
                if last_look(self.executor, done):
                    return
                raise TimeoutError(f"timed out after {timeout:.0f}s waiting for {what}")
            self.executor.spin_once(timeout_sec=self.period)

    def ready(self, client, timeout: float = 30.0, settle: bool = False) -> None:
        """Until `client`'s service is up; with `settle`, the first time, SETTLE s more.

        `service_is_ready` means this side has matched the server. The server may not yet
        have matched this client's response reader: Fast DDS then waits 100 ms for it and
        drops the answer ("failed to send response (timeout)"), and the call would wait out
        its timeout (CI, under load). A fresh client lets discovery settle first. Only where
        asked (a call that cannot be sent again, like dart/trainer/train): with the settle on
        every first call, the evaluation's recorder lost an executed command in 1 of 3-5 runs
        under load (tests/test_evaluate.py), 0 of 5 without; why is not known yet.
        """
        self.wait(client.service_is_ready, timeout, f"the {client.srv_name} service")
        if settle and client not in self._settled:
            self.spin_for(SETTLE)
            self._settled.add(client)

    def call(self, client, request, timeout: float = 30.0, settle: bool = False):
        """Call a service (once it is up: see `ready`) and return its response."""
        self.ready(client, timeout, settle)
        future = client.call_async(request)
        self.wait(future.done, timeout, f"an answer from {client.srv_name}")
        return future.result()

    spin_call = call

    def parameter(self, node: str, name: str, timeout: float = 10.0):
        """Parameter `name` of node `node` (e.g. "/injector"), as a Python value."""
        if node not in self._parameter_clients:
            self._parameter_clients[node] = self.node.create_client(
                GetParameters, f"{node}/get_parameters"
            )
        client = self._parameter_clients[node]
        reply = self.call(client, GetParameters.Request(names=[name]), timeout)
        return parameter_value_to_python(reply.values[0])

    def destroy(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


class EpisodeProbe(GraphProbe):
    """A GraphProbe that follows hsr/episode and the recorder's status and resets episodes."""

    def __init__(self, context, name: str, *, graph=None):
        super().__init__(context, name, graph=graph)
        self.statuses = {}  # sim episode -> its latest EpisodeStatus
        self.ends = {}  # sim episode -> its final status, from hsr/episode_end (none missed)
        self.recorder = RecorderStatus()  # the latest dart/recorder/status
        self.subscribe(DiagnosticStatus, names.EPISODE, self._episode, qos.LATCHED_QOS)
        self.subscribe(DiagnosticStatus, names.EPISODE_END, self._end, qos.EVENT_LOG_QOS)
        self.subscribe(DiagnosticStatus, names.RECORDER_STATUS, self._recorder, qos.LATCHED_QOS)
        self.reset_client = self.node.create_client(Trigger, names.RESET)

    def _episode(self, msg) -> None:
        status = EpisodeStatus.from_msg(msg)
        self.statuses[status.episode] = status

    def _end(self, msg) -> None:
        status = EpisodeStatus.from_msg(msg)
        self.ends[status.episode] = status

    def _recorder(self, msg) -> None:
        self.recorder = RecorderStatus.from_msg(msg)

    def wait_recorder(self, topics=(names.IMAGE, names.EPISODE), timeout: float = 30.0) -> None:
        """Until the recorder is matched with a publisher on each of `topics` (or TimeoutError).

        Until then (DDS discovery; under load, seconds) the bag loses what they send.
        """
        wanted = [self.node.resolve_topic_name(t) for t in topics]

        def matched():
            return all(self.recorder.matched.get(t, 0) >= 1 for t in wanted)

        try:
            self.wait(matched, timeout, "the recorder to hear the graph")
        except TimeoutError as err:
            missing = [t for t in wanted if self.recorder.matched.get(t, 0) < 1]
            raise TimeoutError(f"{err}: the recorder has no publisher on {missing}") from None

    def reset(self, timeout: float = 30.0) -> str:
        """Start the sim's next episode; the reset's message (it names the episode and seed).

        Fast DDS can drop the answer even once the service is ready (see `ready`: the sim
        logs "failed to send response (timeout)"; a fresh-clone CI run waited out its 30 s so).
        The reset took place all the same, and the sim announces the episode it started on
        hsr/episode. So an episode newer than every one seen before the call stands for the
        answer if the answer itself has not come LOST_ANSWER_GRACE seconds after it: the
        message is rebuilt from that status (`reset_message`, as the sim writes it). The reset
        is never sent again, which would start a second episode. TimeoutError when neither
        comes within `timeout`."""
        before = max(self.statuses, default=-1)
        self.ready(self.reset_client, timeout)
        future = self.reset_client.call_async(Trigger.Request())

        def started() -> bool:
            return max(self.statuses, default=-1) > before

        self.wait(lambda: future.done() or started(), timeout,
                  f"an answer from {self.reset_client.srv_name}")  # fmt: skip
        with contextlib.suppress(TimeoutError):
            self.wait(future.done, LOST_ANSWER_GRACE, "the answer after the new episode")
        if future.done():
            return future.result().message
        self.reset_client.remove_pending_request(future)
        status = self.statuses[max(self.statuses)]
        self.node.get_logger().warning(f"{self.reset_client.srv_name}: the answer was lost; "
                                       f"the sim announced episode {status.episode}")  # fmt: skip
        return reset_message(status.episode, status.seed)

    def wait_done(self, episode: int, timeout: float = 120.0) -> EpisodeStatus:
        """The final status of the sim's episode `episode`, once it has ended."""

        def done():
            status = self.statuses.get(episode)
            return episode in self.ends or (status is not None and status.done)

        try:
            self.wait(done, timeout, f"episode {episode} to end")
        except TimeoutError as err:
            raise TimeoutError(f"{err}; last status {self.statuses.get(episode)}") from None
        return self.ends.get(episode) or self.statuses[episode]


class SimProbe(EpisodeProbe):
    """Watches a sim (episodes, images, clock, labels and commands by stamp), resets
    episodes and answers observations like a teleop (feed_labels)."""

    LABEL_TYPE = TwistStamped
    period = 0.02

    def __init__(self, context, *, graph=None):
        super().__init__(context, "sim_probe", graph=graph)
        self.episodes = []  # every hsr/episode status as a dict of strings, "message" too
        self.images = {}  # stamp -> (height, width, encoding, bytes)
        self.clock = []  # nanoseconds
        self.labels, self.commands, self.joints = {}, {}, {}
        self.subscribe(Image, names.IMAGE, self._image, DEEP)
        self.subscribe(Clock, names.CLOCK, self._clock, DEEP)
        self.subscribe(TwistStamped, names.SUPERVISOR_CMD, self._label, DEEP)
        self.subscribe(TwistStamped, names.EXECUTED_CMD, self._command, DEEP)
        self.subscribe(JointState, names.JOINT_STATES, self._joints, DEEP)
        self._answered = None  # stamp of the observation feed_labels() answered last

    @property
    def recorder_matched(self) -> dict:
        return self.recorder.matched

    @property
    def recorder_message(self) -> str:
        return self.recorder.message

    def _episode(self, msg):
        super()._episode(msg)
        self.episodes.append({**{kv.key: kv.value for kv in msg.values}, "message": msg.message})

    def _image(self, msg):
        self.images[key(msg.header)] = (msg.height, msg.width, msg.encoding, bytes(msg.data))

    def _clock(self, msg):
        self.clock.append(msg.clock.sec * 10**9 + msg.clock.nanosec)

    def _label(self, msg):
        self.labels[key(msg.header)] = twist_to_action(msg.twist)

    def _command(self, msg):
        self.commands[key(msg.header)] = twist_to_action(msg.twist)

    def _joints(self, msg):
        self.joints[key(msg.header)] = dict(zip(msg.name, msg.position, strict=True))

    def hears(self, *topics) -> bool:
        """Whether this probe's subscriptions are matched with a publisher on each topic:
        until then (DDS discovery; under load, seconds) their messages do not reach it."""
        return all(self.subscriptions[t].get_publisher_count() >= 1 for t in topics)

    def drive_recording(self, timeout: float = 30.0):
        """Once sim and recorder are up and the recorder hears the sim: a label publisher to
        answer the sim's observations with (feed_labels), the teleop's stand-in."""
        self.wait(
            lambda: self.node.count_subscribers(names.EPISODE) >= 2,
            timeout,
            "the sim and the recorder both to listen to hsr/episode",
        )
        drive = self.node.create_publisher(self.LABEL_TYPE, names.SUPERVISOR_CMD, 10)
        self.wait_recorder(timeout=timeout)
        return drive

    def wait_episode_done(self, episode: int, timeout: float = 120.0) -> dict:
        """As wait_done, but the final hsr/episode status as the dict of strings the sim sent
        (waited for too: wait_done may have heard the end on hsr/episode_end first)."""

        def sent():
            wanted = (str(episode), "true")
            return next((e for e in self.episodes if (e["episode"], e["done"]) == wanted), None)

        self.wait_done(episode, timeout)
        self.wait(lambda: sent() is not None, timeout, f"episode {episode}'s last hsr/episode")
        return sent()

    def feed_labels(self, publisher, steps: int, timeout: float = 30.0) -> None:
        """Act as the teleop: answer `steps` new observations with a small forward label.

        A label lost on the way (before the injector matched the publisher, say) is sent again
        every 1.5 s until the sim publishes its next observation; a resend answers the same
        observation and is not counted as a step.
        """
        self.wait(lambda: publisher.get_subscription_count() > 0, timeout, "a label listener")
        for _ in range(steps):
            deadline = time.monotonic() + timeout
            while not self.spin_until(self._unanswered, 1.5):
                if time.monotonic() > deadline:
                    raise TimeoutError("the sim published no new observation")
                if self._answered is not None:  # the answer was lost: send it again
                    self._answer(publisher, self._answered)
            self._answered = max(self.images)
            self._answer(publisher, self._answered)

    def wait_next_observation(self, timeout: float = 30.0) -> None:
        """Until the sim has published the observation that follows the last label answered
        (the step's result), so that it is in flight to the other readers too."""
        self.wait(self._unanswered, timeout, "the observation after the last label")

    @staticmethod
    def _answer(publisher, stamp) -> None:
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        msg.twist.linear.x = 0.05
        publisher.publish(msg)

    def _unanswered(self) -> bool:
        return bool(self.images) and max(self.images) != self._answered


IN_FLIGHT = 20  # labels sent but not yet answered: keeps the injector's queue from overflowing


def stamp_of(index: int, base_sec: int = 1000) -> tuple[int, int]:
    return base_sec + index // 1000, (index % 1000) * 1_000_000


class InjectorProbe(GraphProbe):
    """Feeds labels to an injector, collects what it executed by stamp, sets Sigma."""

    def __init__(self, context, injector_name: str = "/injector"):
        super().__init__(context, "injector_probe")
        self.injector_name = injector_name
        self.labels = self.node.create_publisher(TwistStamped, names.SUPERVISOR_CMD, DEEP)
        self.sigma_pub = self.node.create_publisher(Float64MultiArray, names.SIGMA, qos.LATCHED_QOS)
        self.executed = {}  # stamp -> (action, frame_id)
        self.outstanding = set()  # stamps sent by execute() and not answered yet
        self.subscribe(TwistStamped, names.EXECUTED_CMD, self._executed_callback, DEEP)
        self.params = self.node.create_client(GetParameters, f"{injector_name}/get_parameters")
        self._parameter_clients[injector_name] = self.params
        self.next_index = 0

    def _executed_callback(self, msg: TwistStamped) -> None:
        stamp = key(msg.header)
        self.executed[stamp] = (twist_to_action(msg.twist), msg.header.frame_id)
        self.outstanding.discard(stamp)

    def wait_for_injector(self, timeout: float = 30.0) -> None:
        connected = self.spin_until(
            lambda: (
                self.labels.get_subscription_count() > 0
                and self.node.count_publishers(names.EXECUTED_CMD) > 0
                and self.params.service_is_ready()
            ),
            timeout,
        )
        if not connected:
            raise TimeoutError(f"no injector answered on {names.SUPERVISOR_CMD} in {timeout}s")

    def stamp_of_next(self) -> tuple[int, int]:
        """The stamp the next send() will use."""
        return stamp_of(self.next_index)

    def send(self, label, frame_id: str = "base_footprint") -> tuple[int, int]:
        stamp = self.stamp_of_next()
        self.next_index += 1
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        msg.header.frame_id = frame_id
        action_to_twist(label, msg.twist)
        self.labels.publish(msg)
        return stamp

    def execute(self, labels: np.ndarray, timeout: float = 60.0) -> np.ndarray:
        """Send each label, wait for all executed commands; rows align with `labels`."""
        keys = []
        for label in labels:
            self.spin_until(lambda: len(self.outstanding) < IN_FLIGHT, timeout)
            keys.append(self.send(label))
            self.outstanding.add(keys[-1])
        if not self.spin_until(lambda: not self.outstanding, timeout):
            raise TimeoutError(f"{len(self.outstanding)} of {len(keys)} labels got no command")
        return np.array([self.executed[k][0] for k in keys])

    def publish_sigma(self, sigma=None, msg=None) -> None:
        self.sigma_pub.publish(msg if msg is not None else sigma_to_msg(sigma))

    def get_parameter(self, name: str, node: str | None = None):
        """A parameter of the injector (or of `node`)."""
        return self.parameter(node or self.injector_name, name)

    def wait_for_sigma(self, sigma, timeout: float = 10.0) -> bool:
        """Whether the injector's `sigma` parameter comes to equal `sigma` within `timeout`."""
        target = np.asarray(sigma, dtype=float).ravel()
        return self.spin_until(
            lambda: np.allclose(self.get_parameter("sigma"), target, rtol=0, atol=1e-15),
            timeout,
        )

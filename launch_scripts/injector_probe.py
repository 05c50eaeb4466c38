"""Talk to a running injector over DDS: feed labels, collect what it executed, set Sigma.

Used by `make run`'s demonstration and by the graph tests. Labels are stamped with distinct
stamps, so each executed command is matched to its label by stamp, as the contract says.
"""

import time

import numpy as np
import rclpy
from dart_launch import spin_until
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from dart_teleop import interface
from dart_teleop.interface import action_to_twist, sigma_to_msg, twist_to_action

IN_FLIGHT = 20  # labels sent but not yet answered: keeps the injector's queue from overflowing
PROBE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def stamp_of(index: int, base_sec: int = 1000) -> tuple[int, int]:
    return base_sec + index // 1000, (index % 1000) * 1_000_000


class InjectorProbe:
    def __init__(self, context, injector_name: str = "/injector"):
        self.node = rclpy.create_node("injector_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.labels = self.node.create_publisher(TwistStamped, interface.SUPERVISOR_CMD, PROBE_QOS)
        self.sigma_pub = self.node.create_publisher(
            Float64MultiArray, interface.SIGMA, interface.SIGMA_QOS
        )
        self.executed = {}  # stamp -> (action, frame_id)
        self.outstanding = set()  # stamps sent by execute() and not answered yet
        self.node.create_subscription(
            TwistStamped, interface.EXECUTED_CMD, self._executed_callback, PROBE_QOS
        )
        self.params = self.node.create_client(GetParameters, f"{injector_name}/get_parameters")
        self.next_index = 0

    def _executed_callback(self, msg: TwistStamped) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self.executed[key] = (twist_to_action(msg.twist), msg.header.frame_id)
        self.outstanding.discard(key)

    def spin_until(self, done, timeout: float) -> bool:
        return spin_until(self.executor, done, timeout)

    def wait_for_injector(self, timeout: float = 30.0) -> None:
        connected = self.spin_until(
            lambda: (
                self.labels.get_subscription_count() > 0
                and self.node.count_publishers(interface.EXECUTED_CMD) > 0
                and self.params.service_is_ready()
            ),
            timeout,
        )
        if not connected:
            raise TimeoutError(f"no injector answered on {interface.SUPERVISOR_CMD} in {timeout}s")

    def stamp_of_next(self) -> tuple[int, int]:
        """The stamp the next send() will use."""
        return stamp_of(self.next_index)

    def send(self, label, frame_id: str = "base_footprint") -> tuple[int, int]:
        key = self.stamp_of_next()
        self.next_index += 1
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = key
        msg.header.frame_id = frame_id
        action_to_twist(label, msg.twist)
        self.labels.publish(msg)
        return key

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

    def spin_call(self, client, request, timeout: float = 30.0):
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f"no answer from {client.srv_name}")
        return future.result()

    def get_parameter(self, name: str):
        future = self.params.call_async(GetParameters.Request(names=[name]))
        if not self.spin_until(future.done, 10.0):
            raise TimeoutError(f"no answer from the injector's get_parameters for {name}")
        value = future.result().values[0]
        return rclpy.parameter.parameter_value_to_python(value)

    def wait_for_sigma(self, sigma, timeout: float = 10.0) -> bool:
        target = np.asarray(sigma, dtype=float).ravel()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if np.allclose(self.get_parameter("sigma"), target, rtol=0, atol=1e-15):
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return False

    def destroy(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()

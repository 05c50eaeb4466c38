"""HumanSource's expiry check on a real rclpy executor: a timer set to the held command's end
sends the zero label without waiting for an observation, and no timer runs while nothing can
run out (before, a 100 Hz poll cost an idle teleop 17% of a core)."""

import math

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo

from dart_interface.human import HumanSource


class KeyNode(Node):
    def __init__(self, context):
        super().__init__("human_source_test", context=context)
        self.keys = []

    def request_episode_key(self, key, origin=""):
        self.keys.append(key)


@pytest.fixture
def source(ros_context):
    node = KeyNode(ros_context)
    sent = []
    source = HumanSource(node, lambda stamp, action: sent.append(action.tolist()))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    info = CameraInfo()
    info.header.stamp.sec = 1
    source._observation_callback(info)  # an observation: labels go out from here on
    source.sent_labels, source.executor = sent, executor
    yield source
    executor.remove_node(node)
    node.destroy_node()


def spin_until(source, done, limit=200):
    for _ in range(limit):
        if done():
            return True
        source.executor.spin_once(timeout_sec=0.05)
    return done()


def test_a_hold_running_out_sends_zero_at_once_and_disarms(source):
    assert not source.expiry_armed  # nothing held: no timer
    assert source.sent_labels == [[0.0, 0.0, 0.0]]
    source.set_command([0.1, 0.0, 0.0], hold=0.3, input="test")
    assert spin_until(source, lambda: source.sent_labels[-1] == [0.1, 0.0, 0.0])
    assert source.expiry_armed
    # no new observation comes: the zero label is the expiry timer's
    assert spin_until(source, lambda: source.sent_labels[-1] == [0.0, 0.0, 0.0])
    assert "timed out, stopped" in source.input
    assert not source.expiry_armed
    # a hold refreshed before it runs out moves the check to the new end
    source.set_command([0.05, 0.0, 0.0], hold=0.3)
    spin_until(source, lambda: source.sent_labels[-1] == [0.05, 0.0, 0.0])
    source.set_command([0.05, 0.0, 0.0], hold=60.0)
    source.executor.spin_once(timeout_sec=0.05)
    assert source.expiry_armed and 50 < source.held.time_left() <= 60
    assert not spin_until(source, lambda: source.sent_labels[-1] == [0.0, 0.0, 0.0], limit=12)
    # held until the next command (no hold), or stopped: nothing to check
    source.set_command([0.05, 0.0, 0.0], hold=math.inf)
    source.executor.spin_once(timeout_sec=0.05)
    assert not source.expiry_armed
    source.stop("released")
    assert spin_until(source, lambda: source.sent_labels[-1] == [0.0, 0.0, 0.0])
    assert not source.expiry_armed and np.isinf(source.held.time_left())


def test_the_console_source_after_a_silence_moves_only_after_a_zero(ros_context):
    """The console's commands stop coming (its process starved), the hold runs out: zero. Its
    queue, read late, still holds the key: no motion until the console sends a zero."""
    from geometry_msgs.msg import TwistStamped
    from rclpy.parameter import Parameter

    from dart_teleop.console.source import ConsoleSource

    node = KeyNode(ros_context)
    node.declare_parameter("console_timeout", 0.3)
    node.set_parameters([Parameter("console_timeout", value=0.3)])
    sent = []
    source = ConsoleSource(node, lambda stamp, action: sent.append(action.tolist()))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        info = CameraInfo()
        info.header.stamp.sec = 1
        source._observation_callback(info)

        def console(vx):
            msg = TwistStamped()
            msg.twist.linear.x = vx
            source._command(msg)

        def settle(done, limit=100):
            for _ in range(limit):
                if done():
                    return True
                executor.spin_once(timeout_sec=0.02)
            return done()

        console(0.2)
        assert settle(lambda: sent[-1] == [0.2, 0.0, 0.0])
        assert settle(lambda: sent[-1] == [0.0, 0.0, 0.0])  # silent for 0.3 s
        assert source.input == "console: vx +0.20: timed out, stopped; moves again after a release"
        count = len(sent)
        for _ in range(3):  # the late queue: the key still held
            console(0.2)
            executor.spin_once(timeout_sec=0.02)
        info.header.stamp.sec = 2
        source._observation_callback(info)  # a new frame's label: still zero
        assert sent[count:] == [[0.0, 0.0, 0.0]], sent[count:]
        assert source.input.endswith("moves again after a release")
        console(0.0)  # the release
        assert source.input == "console: released"
        console(0.2)  # a new press
        assert settle(lambda: sent[-1] == [0.2, 0.0, 0.0])
        source.stop("end")
    finally:
        executor.remove_node(node)
        node.destroy_node()

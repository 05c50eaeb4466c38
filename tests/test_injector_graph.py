"""The injector as a separate `ros2 run` process, over real DDS on a domain of its own."""

import os
import re
import signal
import subprocess

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from stats import Z, assert_covariance, covariance_within
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dart_bringup.launch import NodeProcess, ros_args
from dart_bringup.probe import InjectorProbe
from dart_interface.messages import action_to_twist, sigma_to_msg
from dart_interface.names import ROBOT_CMD
from dart_interface.qos import COMMAND_QOS

pytestmark = pytest.mark.graph

SIGMA_1 = np.array([[4e-4, 1e-4, 0.0], [1e-4, 2e-4, 0.0], [0.0, 0.0, 9e-4]])
SIGMA_2 = np.array([[1e-4, 0.0, -5e-5], [0.0, 6e-4, 0.0], [-5e-5, 0.0, 2e-4]])
N = 3000


@pytest.fixture
def probe(ros_context):
    probe = InjectorProbe(ros_context)
    yield probe
    probe.destroy()


def labels(rng, n=N):
    return rng.uniform(-0.08, 0.08, size=(n, 3))


def bad_sigma_messages():
    nan = sigma_to_msg(np.where(np.eye(3) > 0, np.nan, 0.0))
    small = sigma_to_msg(np.eye(2) * 1e-4)
    asymmetric = sigma_to_msg(np.array([[1e-4, 5e-5, 0], [0, 1e-4, 0], [0, 0, 1e-4]]))
    negative = sigma_to_msg(np.diag([1e-4, -1e-4, 1e-4]))
    unlabelled_short = Float64MultiArray(data=[1e-4, 0.0, 0.0, 1e-4])
    lying_layout = Float64MultiArray(data=SIGMA_1.ravel().tolist())
    lying_layout.layout.dim = [MultiArrayDimension(label="rows", size=9, stride=9)]
    return {
        "Sigma must be finite": nan,
        r"layout.dim sizes must be \[3, 3\] \(rows, cols\); got \[2, 2\]": small,
        "Sigma must be symmetric": asymmetric,
        "Sigma must be positive semi-definite": negative,
        "sigma must have 9 values": unlabelled_short,
        r"got \[9\]": lying_layout,
    }


def test_executed_minus_label_follows_sigma_and_bad_input_changes_nothing(domain, probe, tmp_path):
    rng = np.random.default_rng(1)
    params = {"mode": "gaussian", "sigma": SIGMA_1.ravel(), "seed": 3}
    with NodeProcess("dart_teleop", "injector", params, domain=domain, log_dir=tmp_path) as node:
        probe.wait_for_injector()

        # 1. Sigma from the command line; stamps and frame ids carried over one for one.
        lab = labels(rng)
        executed = probe.execute(lab)
        assert_covariance(executed - lab, SIGMA_1)
        assert len(probe.executed) == N
        assert {frame for _, frame in probe.executed.values()} == {"base_footprint"}

        # 2. A new Sigma on /dart/sigma takes over.
        probe.publish_sigma(SIGMA_2)
        assert probe.wait_for_sigma(SIGMA_2)
        lab = labels(rng)
        executed = probe.execute(lab)
        assert_covariance(executed - lab, SIGMA_2)
        assert not covariance_within(executed - lab, SIGMA_1)

        # 3. Bad Sigmas are refused, each with its reason; the node lives, SIGMA_2 stays.
        for reason, msg in bad_sigma_messages().items():
            refusals = node.log().count("refused Sigma")
            probe.publish_sigma(msg=msg)
            assert probe.spin_until(lambda r=refusals: node.log().count("refused Sigma") > r, 10)
            last = node.log().strip().splitlines()[-1]
            assert re.search(reason, last), last
            assert node.alive()
        assert probe.wait_for_sigma(SIGMA_2, timeout=1.0)
        lab = labels(rng)
        executed = probe.execute(lab)
        assert_covariance(executed - lab, SIGMA_2)

        # 4. A non-finite label is not executed, counted in the log; the next one is.
        key = probe.send([np.nan, 0.0, 0.0])
        assert node.wait_for_log("is not finite ([nan, 0.0, 0.0]): not executed (1 rejected")
        probe.execute(labels(rng, 5))
        assert key not in probe.executed
        assert len(probe.executed) == 3 * N + 5
    assert node.returncode == 0, node.log()


def test_dagger_executes_supervisor_or_robot_paired_by_stamp(domain, probe, tmp_path):
    params = {"mode": "dagger", "beta": 0.5, "seed": 4, "robot_timeout": 0.3}
    with NodeProcess("dart_teleop", "injector", params, domain=domain, log_dir=tmp_path) as node:
        robot_pub = probe.node.create_publisher(TwistStamped, ROBOT_CMD, COMMAND_QOS)
        probe.wait_for_injector()
        assert probe.spin_until(lambda: robot_pub.get_subscription_count() > 0, 10)
        rng = np.random.default_rng(2)
        n = 600
        sent = {}
        for i in range(n):
            label, robot = rng.uniform(-0.1, 0.1, size=(2, 3))
            robot_msg = TwistStamped()
            action_to_twist(robot, robot_msg.twist)
            if i % 2:  # the robot's command arrives before the label half of the time
                key = probe.stamp_of_next()
                robot_msg.header.stamp.sec, robot_msg.header.stamp.nanosec = key
                robot_pub.publish(robot_msg)
                probe.send(label)
            else:
                key = probe.send(label)
                robot_msg.header.stamp.sec, robot_msg.header.stamp.nanosec = key
                robot_pub.publish(robot_msg)
            sent[key] = (label, robot)
            probe.spin_until(lambda: len(sent) - len(probe.executed) < 10, 10)
        assert probe.spin_until(lambda: len(probe.executed) == n, 20)
        supervisor = 0
        for key, (label, robot) in sent.items():
            executed = probe.executed[key][0]
            is_label, is_robot = np.allclose(executed, label), np.allclose(executed, robot)
            assert is_label != is_robot, (executed, label, robot)
            supervisor += is_label
        assert abs(supervisor / n - 0.5) <= Z * np.sqrt(0.25 / n)

        # No robot command at all: after robot_timeout the supervisor is executed.
        lonely = np.array([0.05, -0.05, 0.01])
        key = probe.send(lonely)
        assert probe.spin_until(lambda: key in probe.executed, 5)
        np.testing.assert_allclose(probe.executed[key][0], lonely)
        assert "no robot command for the label" in node.log()
    assert node.returncode == 0, node.log()


def test_dagger_uses_a_robot_command_that_came_while_the_injector_ran_late(domain, probe, tmp_path):
    """beta 0: the robot's command is executed. The injector has taken in a label and is then
    stopped (SIGSTOP: starved of CPU) past robot_timeout while the robot's command for it
    comes. When it runs again its timeout check (a timer: rclpy runs them before
    subscriptions) finds the time up first; the robot's command is still used (Deadline).
    Before, the supervisor's label was executed and the robot's command thrown away."""
    params = {"mode": "dagger", "beta": 0.0, "robot_timeout": 1.0}
    with NodeProcess("dart_teleop", "injector", params, domain=domain, log_dir=tmp_path) as node:
        robot_pub = probe.node.create_publisher(TwistStamped, ROBOT_CMD, COMMAND_QOS)
        probe.wait_for_injector()
        assert probe.spin_until(lambda: robot_pub.get_subscription_count() > 0, 10)
        label, robot = np.array([0.05, 0.0, 0.0]), np.array([-0.04, 0.02, 0.1])

        def send_robot(key):
            robot_msg = TwistStamped()
            action_to_twist(robot, robot_msg.twist)
            robot_msg.header.stamp.sec, robot_msg.header.stamp.nanosec = key
            robot_pub.publish(robot_msg)

        # First a label answered at once, until the injector has matched the robot's writer
        # (its side of discovery; a command sent before is never delivered).
        for _ in range(20):
            key = probe.send(label)
            send_robot(key)
            assert probe.spin_until(lambda k=key: k in probe.executed, 5)
            if np.allclose(probe.executed[key][0], robot):
                break
        assert np.allclose(probe.executed[key][0], robot), node.log()
        timeouts = node.log().count("no robot command for the label")
        key = probe.send(label)
        probe.spin_for(0.5)  # the injector takes the label in and waits for the robot
        os.killpg(node.pid, signal.SIGSTOP)
        try:
            send_robot(key)
            probe.spin_for(1.5)  # past robot_timeout
        finally:
            os.killpg(node.pid, signal.SIGCONT)
        assert probe.spin_until(lambda: key in probe.executed, 5)
        np.testing.assert_allclose(probe.executed[key][0], robot)
        assert node.log().count("no robot command for the label") == timeouts
    assert node.returncode == 0, node.log()


def test_invalid_start_up_parameters_exit_with_the_reason(domain):
    asymmetric = [1e-4, 1e-3, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4]
    for params, reason in (
        ({"sigma": asymmetric}, "Sigma must be symmetric"),
        ({"mode": "gauss"}, "mode must be one of"),
        ({"beta": 2.0}, "beta"),
    ):
        run = subprocess.run(
            ["ros2", "run", "dart_teleop", "injector", *ros_args(params)],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert run.returncode == 2, run.stderr
        assert "invalid start-up parameters" in run.stderr and reason in run.stderr, run.stderr


def test_the_first_commands_wait_for_their_listeners_and_a_miscount_times_out(
    domain, probe, tmp_path
):
    """wait_for_subscribers: held until hsr/cmd_vel has that many matches on the injector's
    own side, then sent in order; a count never reached gives up after MATCH_TIMEOUT."""
    sent = np.array([[0.01 * i, 0.0, 0.0] for i in range(1, 6)])
    params = {"mode": "none", "wait_for_subscribers": 2}
    (tmp_path / "a").mkdir()
    with NodeProcess("dart_teleop", "injector", params, domain=domain,
                     log_dir=tmp_path / "a") as node:  # fmt: skip
        probe.wait_for_injector()
        assert node.wait_for_log("hsr/cmd_vel: 1 matched subscriptions (was 0)"), node.log()
        stamps = [probe.send(label) for label in sent]
        probe.spin_for(1.5)
        assert probe.executed == {}, "held while only the probe listens"
        second = []
        probe.node.create_subscription(TwistStamped, "hsr/cmd_vel", second.append, 100)
        assert probe.spin_until(lambda: len(probe.executed) == 5, 30), node.log()
        assert list(probe.executed) == stamps  # in the order the labels came
        np.testing.assert_allclose([probe.executed[s][0] for s in stamps], sent)
        assert "wait_for_subscribers=2 matched; 5 held commands go out" in node.log()
        later = labels(np.random.default_rng(5), 20)
        np.testing.assert_allclose(probe.execute(later), later)  # straight through from now
    assert node.returncode == 0, node.log()

    probe.executed.clear()
    params["wait_for_subscribers"] = 3  # one more than there will ever be
    with NodeProcess("dart_teleop", "injector", params, domain=domain,
                     log_dir=tmp_path) as node:  # fmt: skip
        probe.wait_for_injector()
        stamps = [probe.send(label) for label in sent[:3]]
        assert probe.spin_until(lambda: len(probe.executed) == 3, 40), node.log()
        assert list(probe.executed) == stamps
        assert ("only 2 of wait_for_subscribers=3 subscriptions on hsr/cmd_vel matched after "
                "10 s; executing anyway (3 held commands go out now)") in node.log()  # fmt: skip
        assert node.alive()
    assert node.returncode == 0, node.log()

"""The sim node's parameters and command handling, in-process with real rclpy; and its
lockstep camera against a starved reader in a process of its own, over real DDS."""

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, ReliabilityPolicy
from starved import end_reader
from std_srvs.srv import Trigger

from dart_bringup.launch import NodeProcess, ros_args
from dart_bringup.probe import SimProbe
from dart_interface import names
from hsr_sim.sim_node import Sim


@pytest.fixture
def sim(ros_context):
    node = Sim(
        context=ros_context,
        parameter_overrides=[
            Parameter("seed", value=40),
            Parameter("image_width", value=64),
            Parameter("image_height", value=48),
        ],
    )
    yield node
    node.env.close()
    node.destroy_node()


def command(sim, action, stamp=None):
    msg = TwistStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp or sim.stamp
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = action
    return msg


def test_lockstep_steps_only_on_the_command_of_the_current_observation(sim):
    assert sim.observation.step == 0 and sim.episode == 0 and sim.seed == 40
    first = sim.stamp
    sim.command_callback(command(sim, [0.1, 0.0, 0.0], stamp=(first[0] + 7, 0)))  # not ours
    assert sim.observation.step == 0 and sim.ignored_commands == 1
    sim.command_callback(command(sim, [float("nan"), 0.0, 0.0]))  # not finite: ignored
    assert sim.observation.step == 0
    sim.command_callback(command(sim, [0.1, 0.0, 0.0]))
    assert sim.observation.step == 1 and sim.stamp > first
    # The stamp is the sim time of the observation: one control period (0.1 s) later.
    assert (sim.stamp[0] * 10**9 + sim.stamp[1]) - (first[0] * 10**9 + first[1]) == 10**8
    sim.command_callback(command(sim, [0.1, 0.0, 0.0], stamp=first))  # an old answer again
    assert sim.observation.step == 1 and sim.ignored_commands == 2


def test_real_time_ignores_a_command_stamped_watchdog_timeout_before_the_observation(
    ros_context,
):
    sim = Sim(context=ros_context, parameter_overrides=[
        Parameter("seed", value=40), Parameter("lockstep", value=False),
        Parameter("image_width", value=32), Parameter("image_height", value=32)])  # fmt: skip
    try:
        sim.step(np.zeros(3))
        first = sim.stamp  # 0.1 s (the first observation is stamped 0: unstamped)
        for _ in range(6):  # 0.6 s of sim time on
            sim.step(np.zeros(3))
        sim.command_callback(command(sim, [0.1, 0.0, 0.0], stamp=first))  # a backlog's: stale
        assert not sim.command.any() and sim.ignored_commands == 1
        sim.command_callback(command(sim, [0.1, 0.0, 0.0]))  # the latest observation's
        assert sim.command.tolist() == [0.1, 0.0, 0.0]
        sim.command_callback(command(sim, [0.0, 0.2, 0.0], stamp=(0, 0)))  # unstamped: taken
        assert sim.command.tolist() == [0.0, 0.2, 0.0] and sim.ignored_commands == 1
        sim.set_parameters([Parameter("watchdog_timeout", value=1.0)])
        sim.command_callback(command(sim, [0.1, 0.0, 0.0], stamp=first))  # 0.6 s: within 1.0
        assert sim.command.tolist() == [0.1, 0.0, 0.0] and sim.ignored_commands == 1
    finally:
        sim.env.close()
        sim.destroy_node()


def test_lockstep_labels_steps_once_command_and_label_of_the_observation_came(ros_context):
    """An evaluation's sim (lockstep_labels) waits for the labeller too, in either order; an
    old label does not count, and the watchdog names what is missing."""
    node = Sim(context=ros_context, parameter_overrides=[
        Parameter("seed", value=40), Parameter("image_width", value=32),
        Parameter("image_height", value=32), Parameter("lockstep_labels", value=True),
        Parameter("watchdog_timeout", value=0.01)])  # fmt: skip
    try:
        first = node.stamp
        node.command_callback(command(node, [0.1, 0.0, 0.0]))  # the command first: held
        assert node.observation.step == 0
        node.waiting_since -= 1.0  # as if the label were late by a second
        node.resend_callback()
        assert node.watchdog_tripped
        message = node._episode_status().message
        assert message == (
            "no label on /dart/supervisor/cmd_vel for 0.01 s: the base stays "
            "stopped (lockstep steps only on a command and its label)"
        ), message
        node.label_callback(command(node, [0.0, 0.0, 0.0], stamp=(first[0] + 7, 0)))  # not ours
        assert node.observation.step == 0
        node.label_callback(command(node, [0.0, 0.0, 0.0]))  # the label: the held one steps
        assert node.observation.step == 1 and not node.watchdog_tripped
        node.label_callback(command(node, [0.0, 0.0, 0.0], stamp=first))  # an old label
        assert node.observation.step == 1 and not node.labelled
        node.label_callback(command(node, [0.0, 0.0, 0.0]))  # the label first, then
        assert node.observation.step == 1
        node.command_callback(command(node, [0.1, 0.0, 0.0]))
        assert node.observation.step == 2
        node.waiting_since -= 1.0
        node.resend_callback()  # nothing came for step 2
        message = node._episode_status().message
        assert message.startswith("no command on /hsr/cmd_vel and no label on "
                                  "/dart/supervisor/cmd_vel for 0.01 s"), message  # fmt: skip
    finally:
        node.env.close()
        node.destroy_node()


def test_without_lockstep_labels_the_sim_does_not_listen_to_labels(sim):
    topics = {t for t, _ in sim.get_subscriber_names_and_types_by_node("sim", "/")}
    assert "/dart/supervisor/cmd_vel" not in topics and "/hsr/cmd_vel" in topics
    sim.command_callback(command(sim, [0.1, 0.0, 0.0]))
    assert sim.observation.step == 1


def test_reset_counts_seeds_up_and_time_never_goes_back(sim):
    sim.command_callback(command(sim, [0.0, 0.0, 0.0]))
    before = sim.stamp
    reply = sim.reset_callback(Trigger.Request(), Trigger.Response())
    assert reply.success and reply.message == "episode 1 seed 41"
    assert sim.observation.step == 0 and sim.stamp > before
    assert sim.set_parameters([Parameter("seed", value=7)])[0].successful
    assert sim.reset_callback(Trigger.Request(), Trigger.Response()).message == "episode 2 seed 7"


def test_horizon_change_applies_and_ends_the_episode(sim):
    assert sim.set_parameters([Parameter("horizon", value=2)])[0].successful
    for _ in range(2):
        sim.command_callback(command(sim, [0.0, 0.0, 0.0]))
    assert not sim.running
    status = {kv.key: kv.value for kv in sim._episode_status().values}
    assert status["done"] == "true" and status["step"] == "2" and status["success"] == "false"
    assert sim._episode_status().message == "horizon reached"


@pytest.mark.parametrize(("name", "value"), [("image_width", 32), ("lockstep", False)])
def test_structural_parameters_are_refused_while_running(sim, name, value):
    result = sim.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert f"read-only parameter: {name}" in result.reason


def test_camera_info_matches_the_image(sim):
    info = sim._camera_info
    assert (info.width, info.height) == (64, 48)
    assert sim.observation.image.shape == (48, 64, 3)
    fx, cx, fy, cy = info.k[0], info.k[2], info.k[4], info.k[5]
    assert fx == fy > 0 and (cx, cy) == (31.5, 23.5)


@pytest.mark.parametrize(
    ("params", "reason"),
    [
        ({"image_width": 0}, r"image_width out of range"),
        ({"control_rate_hz": -1.0}, r"control_rate_hz out of range"),
    ],
)
def test_bad_start_up_parameters_exit_with_the_reason(domain, params, reason):
    run = subprocess.run(
        ["ros2", "run", "hsr_sim", "sim", *ros_args(params)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2, run.stderr
    assert re.search(reason, run.stderr) and "invalid start-up parameters" in run.stderr


def test_lockstep_observations_are_kept_for_100_steps_real_time_for_the_last_10(sim, ros_context):
    # A writer keeps its last `depth` samples for a NACK (issue 12); never keep-all, which a
    # dead reader blocks until the sim's publish fails (qos.py).
    for pub in (sim.image_pub, sim.info_pub, sim.joints_pub, sim.objects_pub):
        profile = pub.qos_profile
        assert (profile.history, profile.depth) == (HistoryPolicy.KEEP_LAST, 100), pub.topic_name
        assert profile.reliability == ReliabilityPolicy.RELIABLE, pub.topic_name
    real_time = Sim(context=ros_context, parameter_overrides=[Parameter("lockstep", value=False)])
    try:
        profile = real_time.image_pub.qos_profile
        assert (profile.history, profile.depth) == (HistoryPolicy.KEEP_LAST, 10)
    finally:
        real_time.env.close()
        real_time.destroy_node()


# A reader in a process of its own, which the test starves (SIGSTOP) while the sim runs on.
READER = """
import signal, sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Image
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("starved_reader")
out = open(sys.argv[1], "a", buffering=1)
deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
node.create_subscription(Image, "hsr/head_camera/image_raw",
    lambda m: out.write(f"{m.header.stamp.sec} {m.header.stamp.nanosec}\\n"), deep)
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


# A reader of hsr/episode_end (and of the latched hsr/episode, for comparison) in a process
# of its own, which the test starves.
END_READER = """
import signal, sys, rclpy
from rclpy.signals import SignalHandlerOptions
from diagnostic_msgs.msg import DiagnosticStatus
from dart_interface import names, qos
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("starved_end_reader")
out = open(sys.argv[1], "a", buffering=1)
def log(topic):
    def write(m):
        v = {kv.key: kv.value for kv in m.values}
        out.write(f"{topic} {v['episode']} {v['done']} {v['success']}\\n")
    return write
node.create_subscription(DiagnosticStatus, names.EPISODE_END, log("end"), qos.EVENT_LOG_QOS)
node.create_subscription(DiagnosticStatus, names.EPISODE, log("status"), qos.LATCHED_QOS)
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


@pytest.mark.graph
def test_a_starved_reader_gets_every_episode_end(domain, ros_context, tmp_path):
    """Four episodes end while a reader is stopped (SIGSTOP: starved of CPU). On
    hsr/episode_end it still gets each one's final status. On the latched hsr/episode (a
    writer of depth 1) it got the newest status only, so a counter of ends there missed
    them (the trainer's train_after, the session's --episodes)."""
    lines = tmp_path / "ends.txt"

    def heard(topic):
        text = lines.read_text() if lines.exists() else ""
        return [tuple(line.split()[1:]) for line in text.splitlines() if line.split()[0] == topic]

    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    reader = subprocess.Popen([sys.executable, "-c", END_READER, str(lines)], env=env)
    params = {"lockstep": True, "horizon": 3, "autostart": False}
    try:
        with NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path):
            probe = SimProbe(ros_context)
            try:
                drive = probe.node.create_publisher(TwistStamped, names.EXECUTED_CMD, 10)
                probe.wait(lambda: probe.node.count_subscribers(names.EPISODE_END) >= 2, 30,
                           "the reader and the probe to listen to hsr/episode_end")  # fmt: skip
                probe.spin_for(1.0)  # their matching follows discovery within moments
                answered = set()
                reader.send_signal(signal.SIGSTOP)
                for episode in range(4):
                    probe.reset()
                    while episode not in probe.ends:
                        answer_clock(probe, drive, answered, steps=1)
                probe.reset()  # episode 4 begins: the newest status is no end
                probe.spin_for(0.5)
                reader.send_signal(signal.SIGCONT)

                expected = [(str(e), "true", str(probe.ends[e].success).lower())
                            for e in range(4)]  # fmt: skip
                probe.spin_until(lambda: heard("end") == expected, 10)
            finally:
                probe.destroy()
    finally:
        end_reader(reader)
    assert heard("end") == expected  # (on hsr/episode, measured: none of the 4 ends came)


def answer_clock(probe, publisher, answered: set, steps: int, timeout: float = 60.0) -> None:
    """Answer `steps` new observations, each by the sim time /clock gives (the stamp of the
    observation the sim waits on), and answer again every 1.5 s until the next one comes.

    Not by the images, as the teleop does: while the reader is stopped its shared-memory
    buffers stay pinned, Fast DDS loses images to every reader of the sim, the probe too, and
    a reliable reader delivers none past a lost one until the writer's repair comes (seconds
    or, while the buffers stay pinned, until the reader runs). The small clock samples pass."""
    start, last, deadline = len(answered), 0.0, time.monotonic() + timeout
    while len(answered) < start + steps:
        if time.monotonic() > deadline:
            raise TimeoutError(f"the sim stepped {len(answered) - start} of {steps} times")
        probe.spin_for(0.01)
        if not probe.clock:
            continue
        stamp = divmod(probe.clock[-1], 10**9)
        if stamp not in answered or time.monotonic() - last > 1.5:
            answered.add(stamp)
            last = time.monotonic()
            msg = TwistStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
            msg.twist.linear.x = 0.05
            publisher.publish(msg)


@pytest.mark.graph
def test_a_starved_reader_gets_every_lockstep_image(domain, ros_context, tmp_path):
    """The lockstep sim runs 15 steps ahead of a reader it cannot reach (stopped), 4 times
    over; every image it published still reaches that reader (a keep-last 10 writer lost 4)."""
    stamps = tmp_path / "stamps.txt"
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    reader = subprocess.Popen([sys.executable, "-c", READER, str(stamps)], env=env)
    params = {"lockstep": True, "horizon": 500, "wait_for_subscribers": 2}
    try:
        with NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path):
            probe = SimProbe(ros_context)
            try:
                drive = probe.node.create_publisher(TwistStamped, names.EXECUTED_CMD, 10)
                probe.wait(lambda: probe.images, 60, "the first observation")
                answered = set()
                for _ in range(4):  # 4 x 15 steps, the reader stopped while the sim runs 15 ahead
                    reader.send_signal(signal.SIGSTOP)
                    answer_clock(probe, drive, answered, steps=15)
                    reader.send_signal(signal.SIGCONT)
                    probe.spin_for(0.15)
                probe.spin_until(lambda: len(probe.images) >= 61, 30)
                sent = set(probe.images)

                def received():
                    lines = stamps.read_text().split("\n") if stamps.exists() else []
                    return {tuple(map(int, line.split())) for line in lines if line}

                # A sample lost in transport comes again on the writer's next heartbeat.
                probe.spin_until(lambda: sent <= received(), 10)
            finally:
                probe.destroy()
    finally:
        end_reader(reader)
    assert len(sent) == 61  # the first observation and 60 steps
    assert sorted(sent - received()) == []

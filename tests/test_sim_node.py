"""The sim node's parameters and command handling, in-process with real rclpy."""

import re
import subprocess

import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from dart_bringup.launch import ros_args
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

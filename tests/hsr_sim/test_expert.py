"""The algorithmic supervisor: succeeds under noise, recovers, is a function of the state."""

import numpy as np
import pytest

from hsr_sim import blind
from hsr_sim import model as world
from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert, rollout


@pytest.fixture(scope="module")
def env():
    with HsrClutterEnv() as environment:
        yield environment


@pytest.mark.parametrize("seed", range(5))
def test_expert_succeeds_with_low_noise(env, seed):
    _, info = rollout(env, Expert(), seed, noise_std=0.02)
    assert info["success"], info


def test_expert_recovers_from_a_perturbation(env):
    expert, kick = Expert(), np.random.default_rng(0)
    observation = env.reset(11)
    for step in range(env.horizon):
        if 10 <= step < 20:  # a second of strong random pushes mid-episode
            action = kick.uniform(-0.2, 0.2, 3)
        else:
            action = expert.act(observation.base_pose, observation.object_poses)
        observation, info = env.step(action)
        if info["done"]:
            break
    assert info["success"] and info["step"] > 20, info


def test_commands_stay_within_the_limits(env):
    expert, rng = Expert(), np.random.default_rng(1)
    observation = env.reset(5)
    for _ in range(20):
        base = observation.base_pose + rng.normal(0.0, [0.1, 0.1, 0.2])
        command = expert.act(base, observation.object_poses)
        assert command.shape == (3,)
        assert np.all(np.abs(command) <= expert.limits + 1e-12)


def test_expert_is_a_function_of_the_state(env):
    expert = Expert()
    first = env.reset(6)
    before = expert.act(first.base_pose, first.object_poses)
    other = env.reset(7)
    expert.act(other.base_pose, other.object_poses)
    assert np.array_equal(expert.act(first.base_pose, first.object_poses), before)
    assert np.any(before != 0.0)


def test_bad_state_shapes_raise_value_error(env):
    observation = env.reset(0)
    with pytest.raises(ValueError, match=r"base_pose must have shape \(3,\)"):
        Expert().act(observation.base_pose[:2], observation.object_poses)
    with pytest.raises(ValueError, match=r"object_poses must have shape \(6, 7\)"):
        Expert().act(observation.base_pose, observation.object_poses[:3])


def _lone_goal_poses(goal_xy):
    """The goal upright on the shelf at `goal_xy`, every obstacle on the floor far away."""
    rows = []
    for i, spec in enumerate(world.OBJECTS):
        if i == 0:
            rows.append([*goal_xy, world.SHELF_Z + spec.size[2] / 2, 1.0, 0.0, 0.0, 0.0])
        else:
            rows.append([3.0 + 0.4 * i, 3.0, spec.size[2] / 2, 1.0, 0.0, 0.0, 0.0])
    return np.array(rows)


def test_expert_backs_out_of_the_wrong_bay_before_crossing_the_divider():
    poses = _lone_goal_poses((1.0, 0.3))  # left bay
    hand_deep_right = np.array([0.95, -0.3])
    command = Expert().act([*(hand_deep_right - world.GRIPPER_OFFSET), 0.0], poses)
    assert command[0] < -0.1 and abs(command[1]) < 1e-9  # straight back first
    hand_in_front = np.array([0.70, -0.3])  # in front of the divider's end
    command = Expert().act([*(hand_in_front - world.GRIPPER_OFFSET), 0.0], poses)
    assert command[1] > 0.1  # now sideways, toward the goal's bay


def test_searching_the_wrong_bay_blind_never_succeeds(env):
    """A blind search of the left bay (sidestep, then creep in zigzagging) fails wherever the
    goal stands in the right one: the divider keeps the hand out and blocks the corridor."""
    right_bay = [seed for seed in range(500, 520) if env.reset(seed).object_poses[0, 1] < 0]
    assert len(right_bay) >= 4
    search_left = blind.bay(+1)  # the blind baselines' own policy
    for seed in right_bay[:4]:
        env.reset(seed)
        for t in range(env.horizon):
            _, info = env.step(search_left(t))
            assert not info["success"], f"seed {seed}, step {t}"
            if info["done"]:
                break


def test_a_slower_expert_leaves_the_limits_room_and_still_succeeds(env):
    """top_speed 0.14 (0.7 of the limit): the labels leave the limits room for noise; at the
    default (the limit) a large share of them sit on it, where the clip cuts noise off."""

    def episode(expert):
        observation, labels = env.reset(3), []
        while True:
            labels.append(expert.act(observation.base_pose, observation.object_poses))
            observation, info = env.step(labels[-1])
            if info["done"]:
                return info, np.abs(np.array(labels)[:, :2])

    info, slow = episode(Expert(limits=env.action_limits, top_speed=0.14))
    assert info["success"], info
    # Only while turning toward the shelf does the base outrun the hand (the arm's lever).
    on_limit = np.mean(slow.max(axis=1) >= 0.2 - 1e-9)
    assert on_limit < 0.1 and 0.13 < np.percentile(slow[:, 0], 95) <= 0.14 + 1e-9
    info, fast = episode(Expert(limits=env.action_limits))
    assert info["success"] and np.mean(fast.max(axis=1) >= 0.2 - 1e-9) > 3 * on_limit + 0.1


@pytest.mark.parametrize("bad", [0.0, -0.1, 11.0, True])
def test_a_bad_top_speed_or_gain_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"top_speed must be in \(0, 10\] m/s; got"):
        Expert(top_speed=bad)
    with pytest.raises(ValueError, match=r"gain must be in \(0, 10\] 1/s; got"):
        Expert(gain=bad)

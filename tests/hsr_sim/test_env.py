"""The stepping loop: determinism, observations, action validation, episode ends."""

import itertools

import numpy as np
import pytest

from hsr_sim.env import HsrClutterEnv, Observation

INFO_KEYS = {"goal_visible", "path_clear", "success", "goal_pixels", "step", "done"}


@pytest.fixture(scope="module")
def env():
    with HsrClutterEnv() as environment:
        yield environment


def run(env, seed, actions):
    observations, infos = [env.reset(seed)], []
    for action in actions:
        observation, info = env.step(action)
        observations.append(observation)
        infos.append(info)
    return observations, infos


def test_equal_seeds_and_actions_give_bitwise_equal_episodes(env):
    actions = np.random.default_rng(7).uniform(-0.2, 0.2, size=(12, 3))
    first, first_infos = run(env, 3, actions)
    with HsrClutterEnv() as other:  # a fresh instance, too
        second, second_infos = run(other, 3, actions)
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a.image, b.image)
        assert np.array_equal(a.base_pose, b.base_pose)
        assert np.array_equal(a.object_poses, b.object_poses)
        assert np.array_equal(a.joint_positions, b.joint_positions)
        assert (a.step, a.time) == (b.step, b.time)
    assert first_infos == second_infos


def test_different_seeds_give_different_layouts(env):
    goals = np.array([env.reset(seed).object_poses[0, :2] for seed in range(6)])
    assert len({tuple(goal) for goal in goals}) == 6


def test_observation_holds_image_poses_and_joints(env):
    observation = env.reset(0)
    assert isinstance(observation, Observation)
    assert observation.image.shape == (128, 128, 3) and observation.image.dtype == np.uint8
    assert observation.base_pose.shape == (3,)
    assert observation.object_poses.shape == (len(env.object_names), 7)
    assert env.object_names[0] == "mustard_bottle"
    assert observation.joint_names[:3] == ("base_x", "base_y", "base_theta")
    joints = dict(zip(observation.joint_names, observation.joint_positions, strict=True))
    assert joints["arm_lift_joint"] == pytest.approx(0.23)
    assert joints["arm_flex_joint"] == pytest.approx(-1.57)
    assert joints["head_tilt_joint"] == pytest.approx(-0.4)
    assert np.array_equal(observation.joint_positions[:3], observation.base_pose)
    assert (observation.step, observation.time) == (0, 0.0)
    np.testing.assert_allclose(np.linalg.norm(observation.object_poses[:, 3:], axis=1), 1.0)
    np.testing.assert_array_equal(env.action_limits, [0.2, 0.2, 0.2])


def test_observation_arrays_are_read_only(env):
    observation = env.reset(0)
    with pytest.raises(ValueError, match="read-only"):
        observation.image[0, 0, 0] = 1
    with pytest.raises(ValueError, match="read-only"):
        observation.base_pose[0] = 1.0


def test_images_change_as_the_robot_moves(env):
    observation = env.reset(1)
    images = [observation.image]
    for _ in range(3):
        observation, info = env.step([0.2, 0.0, 0.1])
        images.append(observation.image)
    assert all(not np.array_equal(a, b) for a, b in itertools.pairwise(images))
    assert observation.step == info["step"] == 3
    assert observation.time == pytest.approx(3 / env.control_rate_hz)


def test_image_size_is_a_parameter():
    with HsrClutterEnv(image_width=96, image_height=64) as env:
        assert env.reset(0).image.shape == (64, 96, 3)
        assert env.render_segmentation().shape == (64, 96)


def test_info_reports_the_success_breakdown(env):
    env.reset(2)
    _, info = env.step([0.0, 0.0, 0.0])
    assert set(info) == INFO_KEYS
    assert all(isinstance(info[key], bool) for key in ("goal_visible", "path_clear", "success"))
    assert isinstance(info["goal_pixels"], int)
    assert info == env.info


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ([0.1, 0.2], r"action must have shape \(3,\) \[vx, vy, wz\], got \(2,\)"),
        (np.zeros((3, 1)), r"action must have shape \(3,\) \[vx, vy, wz\], got \(3, 1\)"),
        ([np.nan, 0.0, 0.0], r"action must be finite"),
        ([0.0, np.inf, 0.0], r"action must be finite"),
    ],
)
def test_invalid_actions_raise_value_error(env, action, message):
    env.reset(0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_actions_are_clipped_to_the_limits(env):
    env.reset(4)
    clipped, _ = env.step([5.0, -5.0, 5.0])
    env.reset(4)
    at_limit, _ = env.step([0.2, -0.2, 0.2])
    assert np.array_equal(clipped.base_pose, at_limit.base_pose)


def test_episode_ends_at_the_horizon_and_then_refuses_steps():
    with HsrClutterEnv(horizon=3) as env:
        with pytest.raises(RuntimeError, match="reset"):
            env.step([0.0, 0.0, 0.0])
        env.reset(0)
        dones = [env.step([0.0, 0.0, 0.0])[1]["done"] for _ in range(3)]
        assert dones == [False, False, True]
        with pytest.raises(RuntimeError, match="done"):
            env.step([0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs",
    [{"image_width": 0}, {"horizon": 2.5}, {"physics_substeps": -1}, {"control_rate_hz": 0.0}],
)
def test_bad_settings_raise_value_error(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        HsrClutterEnv(**kwargs)

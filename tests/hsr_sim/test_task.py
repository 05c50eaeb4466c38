"""The success detector on hand-built scenes, and the seeded placement."""

import numpy as np
import pytest

from hsr_sim import geometry, task
from hsr_sim import model as world
from hsr_sim.env import HsrClutterEnv

BAY = 0.3  # m: hand-built scenes stand in the bay left of the divider, robot facing it
GRIPPER = np.array([0.70, BAY])
GOAL_XY = (1.0, BAY)


@pytest.fixture(scope="module")
def env():
    with HsrClutterEnv() as environment:
        yield environment


def poses(**placements):
    """(N, 7) object poses: `name=(x, y, yaw)` upright on the shelf, the others on the floor."""
    rows = []
    for i, spec in enumerate(world.OBJECTS):
        x, y, yaw = placements.get(spec.name, (3.0 + 0.4 * i, 3.0, 0.0))
        z = spec.size[2] / 2 + (world.SHELF_Z if spec.name in placements else 0.0)
        rows.append([x, y, z, *geometry.yaw_quat(yaw)])
    return np.array(rows)


def build_scene(env, **placements):
    """Robot facing the bay at y = BAY; the named objects on the shelf, at rest."""
    physics = env.physics
    physics.reset()
    physics.set_base_pose([0.0, BAY, 0.0])
    for name, pose in zip(world.OBJECT_NAMES, poses(**placements), strict=True):
        physics.set_object_pose(name, pose[:3], pose[3:])
    physics.forward()
    return env.task.evaluate(physics, env.camera.goal_pixels(), env.image_size)


# ---- path_clear on footprints, no rendering ----


def test_lone_goal_has_a_clear_path():
    assert task.path_clear(GRIPPER, poses(mustard_bottle=(*GOAL_XY, 0.0)))


def test_obstacle_in_the_corridor_blocks_the_path():
    assert not task.path_clear(
        GRIPPER, poses(mustard_bottle=(*GOAL_XY, 0.0), cracker_box=(0.85, BAY + 0.02, 0.0))
    )


def test_obstacle_beside_the_corridor_does_not_block():
    assert task.path_clear(
        GRIPPER, poses(mustard_bottle=(*GOAL_XY, 0.0), cracker_box=(0.85, BAY + 0.2, 0.0))
    )


def test_a_turned_box_blocks_with_its_corner():
    # Facing the robot, the box's near edge is 5.1 cm from the corridor's centre line (its
    # half width is 5 cm); turned by 0.5 rad a corner reaches 4.6 cm.
    straight = poses(mustard_bottle=(*GOAL_XY, 0.0), cracker_box=(0.85, BAY + 0.13, 0.0))
    turned = poses(mustard_bottle=(*GOAL_XY, 0.0), cracker_box=(0.85, BAY + 0.13, 0.5))
    assert task.path_clear(GRIPPER, straight)
    assert not task.path_clear(GRIPPER, turned)


def test_a_toppled_bottle_blocks_with_its_length():
    standing = poses(mustard_bottle=(*GOAL_XY, 0.0), bleach_cleanser=(0.85, BAY + 0.15, 0.0))
    assert task.path_clear(GRIPPER, standing)
    toppled = standing.copy()
    toppled[2, 2] = world.SHELF_Z + 0.049  # lying on its wide side, its length along y
    toppled[2, 3:] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]
    assert not task.path_clear(GRIPPER, toppled)


def test_the_divider_blocks_a_path_from_the_other_bay():
    lone = poses(mustard_bottle=(*GOAL_XY, 0.0))
    assert not task.path_clear(np.array([0.95, -BAY]), lone)  # deep in the other bay
    assert task.path_clear(np.array([0.70, 0.0]), lone)  # in front of the divider's end


def test_bays_lie_either_side_of_the_divider():
    board = world.WALL / 2
    assert task.bay_interval(0.3) == (board, world.SHELF_WIDTH / 2)
    assert task.bay_interval(-0.3) == (-world.SHELF_WIDTH / 2, -board)


def test_obstacles_off_the_shelf_do_not_count():
    fallen = poses(mustard_bottle=(*GOAL_XY, 0.0))
    fallen[1, :3] = [0.85, BAY, 0.1]  # below the shelf board, under the corridor
    assert task.path_clear(GRIPPER, fallen)


def test_a_goal_off_the_shelf_has_no_path():
    off = poses()
    off[0, :3] = [0.6, 0.0, 0.1]
    assert not task.path_clear(GRIPPER, off)


# ---- both terms on rendered scenes ----


def test_clear_scene_is_a_success(env):
    terms = build_scene(env, mustard_bottle=(*GOAL_XY, 0.0), sugar_box=(0.9, BAY - 0.2, 0.0))
    assert terms.goal_visible and terms.path_clear and terms.success


def test_goal_hidden_behind_a_box_is_not_identifiable(env):
    terms = build_scene(env, mustard_bottle=(*GOAL_XY, 0.0), cracker_box=(0.94, BAY, 0.0))
    assert env.camera.goal_pixels() == 0
    assert not terms.goal_visible and not terms.success


def test_short_obstacle_in_the_corridor_leaves_the_goal_visible_but_blocks(env):
    terms = build_scene(
        env, mustard_bottle=(1.0, BAY + 0.05, 0.0), tomato_soup_can=(0.85, BAY + 0.06, 0.0)
    )
    assert env.camera.goal_pixels() >= task.min_goal_pixels(*env.image_size)
    assert terms.goal_visible and not terms.path_clear and not terms.success


def test_segmentation_shows_the_goal_where_it_stands(env):
    build_scene(env, mustard_bottle=(*GOAL_XY, 0.0))
    goal_geom = env.physics.model.geom("mustard_bottle").id
    segmentation = env.render_segmentation()
    rows, cols = np.nonzero(segmentation == goal_geom)
    assert rows.size > 0
    assert abs(cols.mean() - segmentation.shape[1] / 2) < 10  # straight ahead of the camera


def test_threshold_scales_with_the_image_area():
    assert task.min_goal_pixels(128, 128) == task.MIN_GOAL_PIXELS
    assert task.min_goal_pixels(256, 256) == 4 * task.MIN_GOAL_PIXELS
    assert task.min_goal_pixels(64, 64) == int(np.ceil(task.MIN_GOAL_PIXELS / 4))


# ---- placement ----


def test_every_layout_starts_with_the_goal_hidden(env):
    for seed in range(40):
        env.reset(seed)
        assert not env.info["goal_visible"], f"seed {seed}"
        assert not env.info["success"], f"seed {seed}"


def test_layouts_spread_the_goal_across_the_shelf(env):
    goals = np.array([env.reset(seed).object_poses[0, :2] for seed in range(40)])
    assert np.ptp(goals[:, 1]) > 0.35  # across the shelf
    assert np.ptp(goals[:, 0]) > 0.08  # and in depth
    left = np.sum(goals[:, 1] > 0)
    assert 10 <= left <= 30  # in either bay, about as often
    assert np.all(np.abs(goals[:, 1]) >= task.GOAL_BAY_Y_RANGE[0])


def test_no_object_starts_on_the_divider(env):
    for seed in range(40):
        observation = env.reset(seed)
        for name, pose in zip(world.OBJECT_NAMES, observation.object_poses, strict=True):
            footprint = task.object_footprint(name, pose)
            assert not geometry.overlaps(footprint, task.DIVIDER), f"seed {seed}: {name}"


def test_layouts_start_upright_on_the_shelf_and_at_rest(env):
    for seed in range(10):
        start = env.reset(seed).object_poses
        assert all(task.on_shelf(pose) for pose in start)
        observation, _ = env.step([0.0, 0.0, 0.0])
        np.testing.assert_allclose(observation.object_poses[:, :3], start[:, :3], atol=2e-3)

"""The physics wrapper: base-frame velocity semantics and pushing by contact."""

import numpy as np
import pytest

from hsr_sim import model as world
from hsr_sim.physics import HsrPhysics

TIMESTEP = 0.005
ONE_SECOND = 200  # physics steps


@pytest.fixture
def physics():
    physics = HsrPhysics(image_width=64, image_height=64, timestep=TIMESTEP)
    for i, spec in enumerate(world.OBJECTS):  # every object on the floor, far away
        physics.set_object_pose(spec.name, [3.0 + 0.4 * i, 3.0, spec.size[2] / 2], [1, 0, 0, 0])
    physics.forward()
    return physics


def drive(physics, start, command):
    """Base pose after one second of `command` (base frame) from `start`, away from the shelf."""
    physics.set_base_pose(start)
    physics.step(command, ONE_SECOND)
    return physics.base_pose()


@pytest.mark.parametrize("theta", [0.0, np.pi / 2, -2.0, np.pi])
def test_forward_command_moves_along_the_heading(physics, theta):
    end = drive(physics, [-1.0, 0.0, theta], [0.1, 0.0, 0.0])
    np.testing.assert_allclose(
        end[:2], [-1.0 + 0.1 * np.cos(theta), 0.1 * np.sin(theta)], atol=0.01
    )
    assert end[2] == pytest.approx(theta, abs=1e-3)


@pytest.mark.parametrize("theta", [0.0, np.pi / 2, 2.5])
def test_sideways_command_moves_to_the_left_of_the_heading(physics, theta):
    end = drive(physics, [-1.0, 0.0, theta], [0.0, 0.1, 0.0])
    np.testing.assert_allclose(
        end[:2], [-1.0 - 0.1 * np.sin(theta), 0.1 * np.cos(theta)], atol=0.01
    )


def test_turn_command_turns_in_place(physics):
    end = drive(physics, [-1.0, 0.0, 0.3], [0.0, 0.0, 0.2])
    np.testing.assert_allclose(end, [-1.0, 0.0, 0.5], atol=0.01)


def test_forward_while_turning_follows_the_turning_heading(physics):
    end = drive(physics, [-1.0, 0.0, 0.0], [0.2, 0.0, 0.2])
    # An arc of radius 1 m swept through 0.2 rad, up to the actuators' lag.
    expected = [-1.0 + np.sin(0.2), 1.0 - np.cos(0.2), 0.2]
    np.testing.assert_allclose(end, expected, atol=0.01)


def test_the_hand_pushes_an_object_through_contact(physics):
    gripper = world.GRIPPER_OFFSET
    box = world.OBJECTS[world.OBJECT_NAMES.index("cracker_box")]
    start = [world.SHELF_X0 + 0.1, gripper[1], world.SHELF_Z + box.size[2] / 2]
    physics.set_object_pose(box.name, start, [1, 0, 0, 0])
    # Fingertips 5 cm in front of the box; drive 0.15 m forward in 1.5 s.
    physics.set_base_pose([start[0] - box.size[0] / 2 - 0.05 - gripper[0], 0.0, 0.0])
    physics.forward()
    untouched = physics.object_poses()[0].copy()
    physics.step([0.1, 0.0, 0.0], 3 * ONE_SECOND // 2)
    moved = physics.object_poses()[world.OBJECT_NAMES.index(box.name)]
    assert 0.05 < moved[0] - start[0] < 0.15  # pushed about 0.1 m, by the hand
    assert abs(moved[1] - start[1]) < 0.03
    np.testing.assert_allclose(
        physics.object_poses()[0], untouched, atol=1e-3
    )  # the far goal rests
    assert physics.gripper_position()[0] == pytest.approx(moved[0] - box.size[0] / 2, abs=0.01)

"""The grasping-in-clutter task: seeded layouts and the paper's two success terms.

Success (DART, Sec. 5.2 and appendix): the goal is *identifiable* in the head camera, here at
least `MIN_GOAL_PIXELS` goal pixels in a segmentation render, and the *path is clear*: no
obstacle footprint overlaps the corridor, as wide as the gripper, from the fingertips to the
goal on the shelf plane. The task samples and scores; it never steps physics or renders.

Layouts: the goal stands anywhere in the back of either bay beside the divider; one or two
tall obstacles stand on the line of sight from the head camera to the goal, just in front of
it, so that the goal starts hidden; the other obstacles stand anywhere else on the shelf.
"""

from dataclasses import dataclass

import numpy as np

from hsr_sim import geometry
from hsr_sim import model as world
from hsr_sim.physics import HsrPhysics

CORRIDOR_WIDTH = 2 * world.HAND_HALF_WIDTH  # m, the gripper's width
MIN_GOAL_PIXELS = 100  # goal pixels needed in a 128 x 128 image (scaled with the image area)
_REFERENCE_AREA = 128 * 128

GOAL_X_RANGE = (world.SHELF_X0 + 0.20, world.SHELF_X0 + world.SHELF_DEPTH - 0.07)
GOAL_BAY_Y_RANGE = (0.25, 0.36)  # m from the divider's centre, in either bay
START_RANGES = ((-0.05, 0.0), (-0.06, 0.06), (-0.1, 0.1))  # base x, y (m), theta (rad)
OCCLUDERS = ("cracker_box", "bleach_cleanser")  # tall enough to hide the goal
OCCLUDER_GAP = (0.02, 0.04)  # m between a hiding obstacle and what it stands in front of
PLACEMENT_GAP = 0.015  # m kept free around every object when it is placed
GOAL_GAP = 0.06  # m kept free around the goal by the obstacles that do not hide it
PLACEMENT_ATTEMPTS = 100  # poses drawn per obstacle before the layout is given up
HIDER_ATTEMPTS = 10  # poses drawn per hider before it is left out (it then stands anywhere)
_SPECS = dict(zip(world.OBJECT_NAMES, world.OBJECTS, strict=True))


def min_goal_pixels(image_height: int, image_width: int) -> int:
    """The identifiability threshold at an image size: MIN_GOAL_PIXELS per 128 x 128."""
    return int(np.ceil(MIN_GOAL_PIXELS * image_height * image_width / _REFERENCE_AREA))


def on_shelf(pose) -> bool:
    """True while an object's centre is over the shelf board, above it."""
    x, y, z = pose[:3]
    inside_x = world.SHELF_X0 <= x <= world.SHELF_X0 + world.SHELF_DEPTH
    return inside_x and abs(y) <= world.SHELF_WIDTH / 2 and z > world.SHELF_Z


def object_footprint(name: str, pose) -> geometry.Polygon:
    """The shelf area the object covers at `pose` (x y z qw qx qy qz)."""
    return geometry.footprint(pose, _SPECS[name].half_extents)


DIVIDER = geometry.rectangle(  # the divider board's footprint on the shelf plane
    (world.SHELF_X0 + world.DIVIDER_FRONT, 0.0),
    (world.SHELF_X0 + world.SHELF_DEPTH, 0.0),
    world.WALL,
)


def bay_interval(goal_y: float) -> tuple[float, float]:
    """The (low, high) y between the walls of the bay the goal stands in (back of the shelf)."""
    half_w, board = world.SHELF_WIDTH / 2, world.WALL / 2
    return (board, half_w) if goal_y >= 0 else (-half_w, -board)


def corridor(gripper_xy, goal_xy) -> geometry.Polygon:
    """The region the gripper sweeps on its way to the goal."""
    return geometry.rectangle(gripper_xy, goal_xy, CORRIDOR_WIDTH)


def path_clear(gripper_xy, object_poses) -> bool:
    """No obstacle on the shelf, nor the divider, overlaps the corridor from gripper to goal.

    `object_poses` is (N, 7), goal first, in the order of `world.OBJECT_NAMES`. A goal that
    left the shelf has no path to it.
    """
    goal = object_poses[0]
    if not on_shelf(goal):
        return False
    lane = corridor(gripper_xy, goal[:2])
    if geometry.overlaps(lane, DIVIDER):
        return False
    return not any(
        on_shelf(pose) and geometry.overlaps(lane, object_footprint(name, pose))
        for name, pose in zip(world.OBJECT_NAMES[1:], object_poses[1:], strict=True)
    )


@dataclass(frozen=True)
class SuccessTerms:
    """The paper's success and its breakdown."""

    goal_visible: bool  # identifiable: at least the threshold of goal pixels
    path_clear: bool  # no obstacle in the corridor from the gripper to the goal

    @property
    def success(self) -> bool:
        return self.goal_visible and self.path_clear


class ClutterTask:
    """Samples episodes from its own seeded generator and scores states."""

    def __init__(self):
        self.random = np.random.default_rng(0)

    def seed(self, seed: int) -> None:
        """Restart the task's generator: the episodes that follow depend on `seed` alone."""
        self.random = np.random.default_rng(seed)

    def initialize_episode(self, physics: HsrPhysics) -> None:
        """Put the robot at a sampled start pose and the objects in a sampled layout, at rest."""
        physics.reset()
        physics.set_base_pose([self.random.uniform(lo, hi) for lo, hi in START_RANGES])
        physics.forward()
        for name, pose in self._sample_layout(physics.camera_position()[:2]).items():
            physics.set_object_pose(name, pose[:3], pose[3:])
        physics.forward()

    def evaluate(self, physics: HsrPhysics, goal_pixels: int, image_size) -> SuccessTerms:
        """The success terms given the goal's pixel count in a (height, width) segmentation."""
        return SuccessTerms(
            goal_visible=goal_pixels >= min_goal_pixels(*image_size),
            path_clear=path_clear(physics.gripper_position()[:2], physics.object_poses()),
        )

    # ---- layout sampling ----

    def _sample_layout(self, camera_xy: np.ndarray) -> dict[str, np.ndarray]:
        rng = self.random
        goal = world.GOAL.name
        bay = rng.choice([-1.0, 1.0])
        goal_xy = np.array([rng.uniform(*GOAL_X_RANGE), bay * rng.uniform(*GOAL_BAY_Y_RANGE)])
        layout = {goal: self._pose(goal, goal_xy, rng.uniform(-np.pi, np.pi))}
        # One or two hiders on the line of sight, each just in front of the previous one.
        sight = (goal_xy - camera_xy) / np.linalg.norm(goal_xy - camera_xy)
        hidden = goal
        for name in rng.permutation(OCCLUDERS)[: rng.integers(1, 3)].tolist():
            for _ in range(HIDER_ATTEMPTS):
                pose = self._in_front(
                    name, object_footprint(hidden, layout[hidden]), camera_xy, sight
                )
                if _fits(name, pose, layout):
                    layout[name], hidden = pose, name
                    break
        for spec in world.OBSTACLES:
            if spec.name in layout:
                continue
            for _ in range(PLACEMENT_ATTEMPTS):
                pose = self._anywhere(spec.name)
                if _fits(spec.name, pose, layout) and not geometry.overlaps(
                    geometry.footprint(pose, _SPECS[spec.name].half_extents + GOAL_GAP),
                    object_footprint(goal, layout[goal]),
                ):
                    layout[spec.name] = pose
                    break
            else:
                raise RuntimeError(f"found no free spot on the shelf for {spec.name}")
        return layout

    def _pose(self, name: str, xy, yaw: float) -> np.ndarray:
        """Standing upright on the shelf board."""
        z = world.SHELF_Z + _SPECS[name].half_extents[2]
        return np.concatenate([xy, [z], geometry.yaw_quat(yaw)])

    def _in_front(self, name, hidden: geometry.Polygon, camera_xy, sight) -> np.ndarray:
        """On the line of sight just in front of the `hidden` region, wide face to the camera."""
        rng = self.random
        near_face = -hidden.extent(-sight) - camera_xy @ sight  # distance along the sight line
        along = near_face - rng.uniform(*OCCLUDER_GAP) - _SPECS[name].half_extents[0]
        lateral = rng.uniform(-0.02, 0.02)
        xy = camera_xy + sight * along + np.array([-sight[1], sight[0]]) * lateral
        yaw = np.arctan2(sight[1], sight[0]) + rng.uniform(-0.2, 0.2)
        return self._pose(name, xy, yaw)

    def _anywhere(self, name: str) -> np.ndarray:
        rng = self.random
        xy = [
            rng.uniform(world.SHELF_X0, world.SHELF_X0 + world.SHELF_DEPTH),
            rng.uniform(-world.SHELF_WIDTH / 2, world.SHELF_WIDTH / 2),
        ]
        return self._pose(name, xy, rng.uniform(-np.pi, np.pi))


def _fits(name: str, pose, layout) -> bool:
    """Inside the shelf, PLACEMENT_GAP clear of the divider and of every object placed."""
    grown = geometry.footprint(pose, _SPECS[name].half_extents + PLACEMENT_GAP)
    x, y = grown.points[:, 0], grown.points[:, 1]
    half_w = world.SHELF_WIDTH / 2
    inside = (
        x.min() >= world.SHELF_X0
        and x.max() <= world.SHELF_X0 + world.SHELF_DEPTH
        and y.min() >= -half_w
        and y.max() <= half_w
    )
    return (
        inside
        and not geometry.overlaps(grown, DIVIDER)
        and not any(
            geometry.overlaps(grown, object_footprint(other, p)) for other, p in layout.items()
        )
    )

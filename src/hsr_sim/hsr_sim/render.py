"""Offscreen rendering from the head camera: RGB images and geom segmentation."""

import mujoco
import numpy as np

from hsr_sim import model as world
from hsr_sim.physics import HsrPhysics

CAMERA = "head_camera"
_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)  # a plain int: comparing arrays to the enum is slow


class HeadCamera:
    """One offscreen renderer sized to the image (the model's offscreen buffer is that size)."""

    def __init__(self, physics: HsrPhysics, *, width: int, height: int):
        self.width, self.height = width, height
        self._physics = physics
        self._renderer = mujoco.Renderer(physics.model, height=height, width=width)
        goal_body = physics.model.body(world.GOAL.name).id
        # Lookup table over geom ids (+1, so that the background's -1 lands on index 0).
        self._is_goal = np.zeros(physics.model.ngeom + 1, dtype=bool)
        self._is_goal[1:] = physics.model.geom_bodyid == goal_body

    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8 image of the current state."""
        self._renderer.update_scene(self._physics.data, camera=CAMERA)
        return self._renderer.render()

    def segmentation(self) -> np.ndarray:
        """(H, W) int32 geom id seen at each pixel, -1 where no geom is."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._renderer.update_scene(self._physics.data, camera=CAMERA)
            ids, types = np.moveaxis(self._renderer.render(), -1, 0)
        finally:
            self._renderer.disable_segmentation_rendering()
        return np.where(types == _GEOM, ids, -1)

    def goal_pixels(self) -> int:
        """Number of pixels where the goal object is seen."""
        return int(np.count_nonzero(self._is_goal[self.segmentation() + 1]))

    def close(self) -> None:
        self._renderer.close()

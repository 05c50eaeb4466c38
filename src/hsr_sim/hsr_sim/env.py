"""The stepping loop: actions in, physics stepped, the head camera rendered, the task scored."""

from dataclasses import dataclass

import numpy as np

from dart_interface.actions import limits
from hsr_sim.physics import HsrPhysics
from hsr_sim.render import HeadCamera
from hsr_sim.task import ClutterTask

ACTION_LIMITS = limits()  # |vx|, |vy| (m/s), |wz| (rad/s): the contract's actuator limits
MAX_SEED = 2**31 - 1  # the sim node's seed range
MAX_LAYOUT_DRAWS = 20  # layouts drawn per reset before giving up on a hidden goal


@dataclass(frozen=True)
class Observation:
    """What the robot and the privileged supervisor see after a reset or a step."""

    image: np.ndarray  # (H, W, 3) uint8 RGB from the head camera
    base_pose: np.ndarray  # [x, y, theta] in the world frame
    object_poses: np.ndarray  # (N, 7) x y z qw qx qy qz, goal first, order of object_names
    joint_names: tuple[str, ...]
    joint_positions: np.ndarray  # in the order of joint_names
    step: int  # control steps since the reset
    time: float  # simulated seconds since the reset

    def __post_init__(self):
        for array in (self.image, self.base_pose, self.object_poses, self.joint_positions):
            array.flags.writeable = False


class HsrClutterEnv:
    """HSR grasping in clutter: `reset(seed)`, then `step([vx, vy, wz])` in the base frame.

    Each step holds the (clipped) base velocity for one control period of `physics_substeps`
    physics steps, then renders the head camera and scores success. An episode is done on
    success or after `horizon` steps; stepping a done episode raises RuntimeError.
    """

    def __init__(
        self,
        *,
        image_width: int = 128,
        image_height: int = 128,
        horizon: int = 150,
        physics_substeps: int = 20,
        control_rate_hz: float = 10.0,
    ):
        for name, value in (
            ("image_width", image_width),
            ("image_height", image_height),
            ("horizon", horizon),
            ("physics_substeps", physics_substeps),
        ):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not control_rate_hz > 0:
            raise ValueError(f"control_rate_hz must be positive, got {control_rate_hz!r}")
        self.horizon = horizon
        self.physics_substeps = physics_substeps
        self.control_rate_hz = float(control_rate_hz)
        self.image_size = (image_height, image_width)  # (height, width), as everywhere
        self.action_limits = ACTION_LIMITS.copy()
        self.physics = HsrPhysics(
            image_width=image_width,
            image_height=image_height,
            timestep=1.0 / (control_rate_hz * physics_substeps),
        )
        self.object_names = self.physics.object_names
        self.task = ClutterTask()
        self.camera = HeadCamera(self.physics, width=image_width, height=image_height)
        self._step = 0
        self._done = True
        self._info: dict = {}

    def reset(self, seed: int) -> Observation:
        """Start an episode from the layout of `seed` (the goal starts unidentifiable).

        ValueError for a seed that is not an integer in [0, MAX_SEED]."""
        if (
            isinstance(seed, bool)
            or not isinstance(seed, int | np.integer)
            or not (0 <= seed <= MAX_SEED)
        ):
            raise ValueError(f"seed must be an integer in [0, {MAX_SEED}]; got {seed!r}")
        self.task.seed(seed)
        for _ in range(MAX_LAYOUT_DRAWS):
            self.task.initialize_episode(self.physics)
            goal_pixels = self.camera.goal_pixels()
            if not self.task.evaluate(self.physics, goal_pixels, self.image_size).goal_visible:
                break
        else:
            raise RuntimeError(f"seed {seed}: no layout hid the goal in {MAX_LAYOUT_DRAWS} draws")
        self._step = 0
        self._done = False
        self._info = self._score(goal_pixels)
        return self._observe()

    def step(self, action) -> tuple[Observation, dict]:
        """Execute [vx, vy, wz] (base frame, clipped to action_limits) for one control period."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (3,):
            raise ValueError(f"action must have shape (3,) [vx, vy, wz], got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action.tolist()}")
        if self._done:
            raise RuntimeError("the episode is done (or was never started): call reset(seed)")
        self.physics.step(
            np.clip(action, -self.action_limits, self.action_limits), self.physics_substeps
        )
        self._step += 1
        self._info = self._score(self.camera.goal_pixels())
        self._done = self._info["done"]
        return self._observe(), dict(self._info)

    @property
    def info(self) -> dict:
        """The latest success breakdown (after reset, or the last step)."""
        return dict(self._info)

    def render_segmentation(self) -> np.ndarray:
        """(H, W) geom ids seen by the head camera, -1 for background."""
        return self.camera.segmentation()

    def close(self) -> None:
        self.camera.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _score(self, goal_pixels: int) -> dict:
        terms = self.task.evaluate(self.physics, goal_pixels, self.image_size)
        return {
            "goal_visible": terms.goal_visible,
            "path_clear": terms.path_clear,
            "success": terms.success,
            "goal_pixels": goal_pixels,
            "step": self._step,
            "done": terms.success or self._step >= self.horizon,
        }

    def _observe(self) -> Observation:
        return Observation(
            image=self.camera.rgb(),
            base_pose=self.physics.base_pose(),
            object_poses=self.physics.object_poses(),
            joint_names=self.physics.joint_names,
            joint_positions=self.physics.joint_positions(),
            step=self._step,
            time=self.physics.time,
        )

"""A thin wrapper around MjModel/MjData with named accessors; it knows nothing of the task."""

import mujoco
import numpy as np

from hsr_sim import model as world


class HsrPhysics:
    """The simulated world: robot base state, object poses, the base velocity drive."""

    def __init__(self, *, image_width: int, image_height: int, timestep: float):
        self.model = world.build_model(
            image_width=image_width, image_height=image_height, timestep=timestep
        )
        self.data = mujoco.MjData(self.model)
        self.object_names = world.OBJECT_NAMES
        self._base_qpos = np.array(
            [self.model.joint(name).qposadr[0] for name in world.BASE_JOINTS], dtype=np.intp
        )
        self._base_qvel = np.array(
            [self.model.joint(name).dofadr[0] for name in world.BASE_JOINTS], dtype=np.intp
        )
        self._object_qpos = [self.model.joint(name).qposadr[0] for name in self.object_names]
        self._object_qvel = [self.model.joint(name).dofadr[0] for name in self.object_names]
        self._gripper = self.model.site("gripper").id
        self._camera = self.model.camera("head_camera").id
        self.joint_names = (*world.BASE_JOINTS, *world.HELD_JOINTS)
        self._held_positions = np.array(list(world.HELD_JOINTS.values()), dtype=np.float64)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self) -> None:
        """Back to the model's initial state (objects parked, robot at the origin, at rest)."""
        mujoco.mj_resetData(self.model, self.data)

    def forward(self) -> None:
        """Recompute positions and contacts after poses were set by hand."""
        mujoco.mj_forward(self.model, self.data)

    def base_pose(self) -> np.ndarray:
        """[x, y, theta] of the base in the world frame."""
        return self.data.qpos[self._base_qpos].copy()

    def set_base_pose(self, pose) -> None:
        self.data.qpos[self._base_qpos] = pose
        self.data.qvel[self._base_qvel] = 0.0

    def joint_positions(self) -> np.ndarray:
        """Positions in the order of `joint_names`: the base joints, then the held ones."""
        return np.concatenate([self.base_pose(), self._held_positions])

    def object_poses(self) -> np.ndarray:
        """(N, 7) rows x y z qw qx qy qz, in the order of `object_names` (goal first)."""
        return np.stack([self.data.qpos[adr : adr + 7] for adr in self._object_qpos])

    def set_object_pose(self, name: str, position, quaternion) -> None:
        """Place an object at rest; `quaternion` is w x y z."""
        index = self.object_names.index(name)
        adr, dof = self._object_qpos[index], self._object_qvel[index]
        self.data.qpos[adr : adr + 3] = position
        self.data.qpos[adr + 3 : adr + 7] = np.asarray(quaternion) / np.linalg.norm(quaternion)
        self.data.qvel[dof : dof + 6] = 0.0

    def gripper_position(self) -> np.ndarray:
        """World position of the fingertip centre (valid after forward or step)."""
        return self.data.site_xpos[self._gripper].copy()

    def camera_position(self) -> np.ndarray:
        """World position of the head camera (valid after forward or step)."""
        return self.data.cam_xpos[self._camera].copy()

    def step(self, base_velocity, substeps: int) -> None:
        """Advance `substeps` physics steps driving the base at [vx, vy, wz] in its own frame.

        The velocity actuators act on world-frame slide joints, so the command is rotated by
        the current heading before every physics step.
        """
        vx, vy, wz = base_velocity
        ctrl = self.data.ctrl
        for _ in range(substeps):
            theta = self.data.qpos[self._base_qpos[2]]
            cos, sin = np.cos(theta), np.sin(theta)
            ctrl[0] = cos * vx - sin * vy
            ctrl[1] = sin * vx + cos * vy
            ctrl[2] = wz
            mujoco.mj_step(self.model, self.data)

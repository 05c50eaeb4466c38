"""MuJoCo simulated Toyota HSR grasping in clutter.

The ROS-free core: `model` (the MJCF world), `physics` (named accessors), `task` (seeded
layouts, success terms), `render` (head camera), `env` (the stepping loop), `expert` (the
algorithmic supervisor), `snapshot` (a PNG of a seed's start and end).
"""

import os

# Headless by default: MuJoCo picks its OpenGL backend when it is first imported.
if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl"

from hsr_sim.env import ACTION_LIMITS, HsrClutterEnv, Observation
from hsr_sim.expert import Expert, rollout
from hsr_sim.model import OBJECT_NAMES
from hsr_sim.task import MIN_GOAL_PIXELS

__all__ = [
    "ACTION_LIMITS",
    "MIN_GOAL_PIXELS",
    "OBJECT_NAMES",
    "Expert",
    "HsrClutterEnv",
    "Observation",
    "rollout",
]

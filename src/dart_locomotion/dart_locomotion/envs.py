"""The locomotion environments, one registry: short name -> Gymnasium id and ARS defaults.

The ARS defaults are those of Mania et al. (2018), Table 9, for ARS V2-t with linear policies:
directions N, top b, step size, exploration noise, and the alive bonus removed during training
(Hopper, Walker2d, Humanoid), which the evaluation returns never remove.
"""

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

__all__ = ["ENVS", "EnvSpec", "action_limits", "env_spec", "make_env"]


@dataclass(frozen=True)
class EnvSpec:
    """One environment and how its supervisor is trained."""

    name: str  # the short name used on the command line: hopper, halfcheetah, ...
    gym_id: str  # Gymnasium's id, MuJoCo v5
    n_directions: int  # ARS N: random directions per update
    n_top: int  # ARS b: best directions used in the update
    step_size: float  # ARS alpha
    noise_std: float  # ARS nu: standard deviation of the parameter perturbations
    alive_bonus: float  # per-step bonus subtracted from ARS's training returns (0: none)
    target_return: float  # about what a good supervisor reaches over 1,000 steps


ENVS: dict[str, EnvSpec] = {}


def _register(spec: EnvSpec) -> None:
    if spec.name in ENVS:
        raise ValueError(f"environment {spec.name!r} is registered twice")
    ENVS[spec.name] = spec


_register(EnvSpec("hopper", "Hopper-v5", 8, 4, 0.01, 0.025, 1.0, 3000.0))
_register(EnvSpec("halfcheetah", "HalfCheetah-v5", 32, 4, 0.02, 0.03, 0.0, 4000.0))
_register(EnvSpec("walker2d", "Walker2d-v5", 40, 30, 0.03, 0.025, 1.0, 4000.0))
_register(EnvSpec("humanoid", "Humanoid-v5", 230, 230, 0.02, 0.0075, 5.0, 5000.0))


def env_spec(name: str) -> EnvSpec:
    try:
        return ENVS[name]
    except KeyError as err:
        raise ValueError(f"unknown environment {name!r}; known: {sorted(ENVS)}") from err


def make_env(name: str, *, horizon: int = 1000) -> gym.Env:
    """The Gymnasium environment of a short name, cut at `horizon` steps."""
    if horizon <= 0:
        raise ValueError(f"horizon must be a positive number of steps; got {horizon}")
    return gym.make(env_spec(name).gym_id, max_episode_steps=horizon)


def action_limits(env: gym.Env) -> np.ndarray:
    """Symmetric per-axis limits |u_i| <= limit_i of a Box action space."""
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    if not np.allclose(low, -high):
        raise ValueError(f"action space must be symmetric; got low={low}, high={high}")
    return high

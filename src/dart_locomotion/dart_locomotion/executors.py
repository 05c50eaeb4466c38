"""What is executed instead of the clean label: the project's noise models, any action size.

The same `dart_teleop.noise` models the ROS graph's injector runs (one implementation): its
action dimension is the number of limits, so Hopper's 3, HalfCheetah's 6 and Humanoid's 17
action axes all go through it.
"""

import numpy as np

from dart_teleop.noise import NoiseConfig, make_noise_model

__all__ = ["MODES", "make_executor"]

MODES = ("none", "gaussian", "isotropic", "dagger")


def make_executor(mode: str, *, limits, sigma=None, beta: float = 1.0):
    """The noise model `model(label, rng, robot=None) -> executed` for an action space; `sigma`
    defaults to zeros."""
    if mode not in MODES:
        raise ValueError(f"executor mode must be one of {MODES}; got {mode!r}")
    limits = np.asarray(limits, dtype=float)
    return make_noise_model(NoiseConfig(mode=mode, sigma=sigma, beta=beta, limits=limits))

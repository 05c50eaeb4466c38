"""Noise models for the supervisor's commands, behind one registry (paper Sec. 4, appendix).

A model maps the supervisor's clean label (and, for DAgger, the robot's own command) to the
command that is executed, clipped to the actuator limits. Models are stateless: randomness
comes from the caller's seeded `numpy.random.Generator`, so equal seeds give equal commands.
Labels may be one action of shape (d,) or a batch of shape (N, d), where d is the number of
actuator limits: 3 on the HSR ([vx, vy, wz]), any size for other tasks (the locomotion
experiment runs the same models on 3- to 17-dimensional actions).

Modes:
  none            the label itself.
  gaussian        N(label, Sigma), sampled through a Cholesky factor of Sigma.
  isotropic       N(label, tr(Sigma)/d I): the same total noise as gaussian without its shape.
  epsilon_greedy  with probability epsilon, a uniformly drawn action of the discrete set
                  other than the label (the paper's eps/(K-1)); else the label.
  dagger          the label with probability beta, else the robot's command.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import product

import numpy as np

from dart_interface.actions import ACTION_DIM
from dart_interface.actions import limits as contract_limits
from dart_interface.sigma import cholesky_factor, validate_sigma

__all__ = [
    "NOISE_MODES",
    "NoiseConfig",
    "NoiseModel",
    "clip_action",
    "grid_actions",
    "make_noise_model",
]


def clip_action(action: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Clip each component to [-limit, +limit] (the actuator limits)."""
    return np.clip(action, -limits, limits)


def grid_actions(limits: np.ndarray) -> np.ndarray:
    """The discrete action set {-limit, 0, +limit} per axis: 3**d actions (27 for the HSR)."""
    signs = product((-1.0, 0.0, 1.0), repeat=len(limits))
    return np.array([np.array(s) * limits for s in signs])


@dataclass(frozen=True)
class NoiseConfig:
    """What a noise model needs; validated on construction."""

    mode: str = "none"
    # Covariance of executed - label over the action axes, [vx, vy, wz] on the HSR (gaussian;
    # isotropic uses its trace); None: zeros.
    sigma: np.ndarray | None = None
    # epsilon_greedy: probability of executing a random other action of `actions`.
    epsilon: float = 0.0
    # dagger: probability of executing the supervisor rather than the robot.
    beta: float = 1.0
    # Symmetric actuator limits |u_i| <= limits_i, one per action axis: their number is the
    # action dimension (the HSR's m/s, m/s, rad/s by default; any size, e.g. a locomotion task).
    limits: np.ndarray = field(default_factory=contract_limits)
    # epsilon_greedy: the discrete action set, shape (K, d); None means grid_actions(limits).
    actions: np.ndarray | None = None

    @property
    def dim(self) -> int:
        return len(self.limits)

    def __post_init__(self):
        if self.mode not in NOISE_MODES:
            raise ValueError(f"mode must be one of {sorted(NOISE_MODES)}; got {self.mode!r}")
        limits = np.asarray(self.limits, dtype=float)
        if limits.ndim != 1 or not len(limits) or not np.all(np.isfinite(limits) & (limits > 0)):
            raise ValueError(
                f"limits must be positive finite numbers, one per action axis "
                f"({ACTION_DIM} on the HSR); got {self.limits!r}"
            )
        object.__setattr__(self, "limits", limits)
        dim = len(limits)
        sigma = np.zeros((dim, dim)) if self.sigma is None else self.sigma
        object.__setattr__(self, "sigma", validate_sigma(sigma, dim=dim))
        for name in ("epsilon", "beta"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1]; got {value!r}")
        if self.actions is not None:
            actions = np.asarray(self.actions, dtype=float)
            if actions.ndim != 2 or actions.shape[1] != dim or len(actions) < 2:
                raise ValueError(f"actions must have shape (K>=2, {dim}); got {actions.shape}")
            object.__setattr__(self, "actions", actions)


class NoiseModel:
    """Base of the models: `model(label, rng, robot=None)` gives the clipped executed command."""

    needs_robot = False  # True when the robot's own command is required (dagger)

    def __init__(self, config: NoiseConfig):
        self.config = config

    def __call__(self, label, rng: np.random.Generator, robot=None) -> np.ndarray:
        label = np.asarray(label, dtype=float)
        dim = self.config.dim
        if label.shape[-1:] != (dim,):
            raise ValueError(f"label must have shape ({dim},) or (N, {dim}); got {label.shape}")
        return clip_action(self.perturb(label, rng, robot), self.config.limits)

    def perturb(self, label: np.ndarray, rng: np.random.Generator, robot) -> np.ndarray:
        raise NotImplementedError


NOISE_MODES: dict[str, Callable[[NoiseConfig], NoiseModel]] = {}


def register(name: str):
    """Class decorator adding a model to NOISE_MODES; a name is registered once."""

    def decorate(cls):
        if name in NOISE_MODES:
            raise ValueError(f"noise mode {name!r} is registered twice")
        NOISE_MODES[name] = cls
        return cls

    return decorate


def make_noise_model(config: NoiseConfig) -> NoiseModel:
    return NOISE_MODES[config.mode](config)


@register("none")
class NoNoise(NoiseModel):
    def perturb(self, label, rng, robot):
        return label


@register("gaussian")
class Gaussian(NoiseModel):
    def __init__(self, config: NoiseConfig):
        super().__init__(config)
        self.factor = cholesky_factor(self.covariance)

    @property
    def covariance(self) -> np.ndarray:
        return self.config.sigma

    def perturb(self, label, rng, robot):
        return label + rng.standard_normal(label.shape) @ self.factor.T


@register("isotropic")
class Isotropic(Gaussian):
    @property
    def covariance(self) -> np.ndarray:
        dim = self.config.dim
        return np.trace(self.config.sigma) / dim * np.eye(dim)


@register("epsilon_greedy")
class EpsilonGreedy(NoiseModel):
    def __init__(self, config: NoiseConfig):
        super().__init__(config)
        self.actions = config.actions if config.actions is not None else grid_actions(config.limits)

    def perturb(self, label, rng, robot):
        labels = np.atleast_2d(label)
        n, k = len(labels), len(self.actions)
        # Index of the label in the action set, or k when it is not one of them.
        match = np.all(np.isclose(labels[:, None, :], self.actions[None]), axis=-1)
        own = np.where(match.any(axis=1), match.argmax(axis=1), k)
        draw = rng.integers(0, np.where(own < k, k - 1, k))  # skip the label's own action
        draw = draw + (draw >= own)
        random_action = rng.random(n) < self.config.epsilon
        out = np.where(random_action[:, None], self.actions[draw], labels)
        return out.reshape(label.shape)


@register("dagger")
class DAgger(NoiseModel):
    needs_robot = True

    def perturb(self, label, rng, robot):
        if robot is None:
            raise ValueError("dagger mode needs the robot's command for each label")
        robot = np.broadcast_to(np.asarray(robot, dtype=float), label.shape)
        supervisor = rng.random(label.shape[:-1]) < self.config.beta
        return np.where(supervisor[..., None], label, robot)

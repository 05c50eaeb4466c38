"""Noise models for the supervisor's commands, behind one registry (paper Sec. 4, appendix).

A model maps the supervisor's clean label (and, for DAgger, the robot's own command) to the
command that is executed, clipped to the actuator limits. Models are stateless: randomness
comes from the caller's seeded `numpy.random.Generator`, so equal seeds give equal commands.
Labels may be one action of shape (3,) or a batch of shape (N, 3).

Modes:
  none            the label itself.
  gaussian        N(label, Sigma), sampled through a Cholesky factor of Sigma.
  isotropic       N(label, tr(Sigma)/3 I): the same total noise as gaussian without its shape.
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
    """The discrete action set {-limit, 0, +limit} per axis: 3**3 = 27 actions."""
    return np.array([np.array(signs) * limits for signs in product((-1.0, 0.0, 1.0), repeat=3)])


@dataclass(frozen=True)
class NoiseConfig:
    """What a noise model needs; validated on construction."""

    mode: str = "none"
    # Covariance of executed - label over [vx, vy, wz] (gaussian; isotropic uses its trace).
    sigma: np.ndarray = field(default_factory=lambda: np.zeros((ACTION_DIM, ACTION_DIM)))
    # epsilon_greedy: probability of executing a random other action of `actions`.
    epsilon: float = 0.0
    # dagger: probability of executing the supervisor rather than the robot.
    beta: float = 1.0
    # Symmetric actuator limits |u_i| <= limits_i, in m/s, m/s, rad/s.
    limits: np.ndarray = field(default_factory=contract_limits)
    # epsilon_greedy: the discrete action set, shape (K, 3); None means grid_actions(limits).
    actions: np.ndarray | None = None

    def __post_init__(self):
        if self.mode not in NOISE_MODES:
            raise ValueError(f"mode must be one of {sorted(NOISE_MODES)}; got {self.mode!r}")
        object.__setattr__(self, "sigma", validate_sigma(self.sigma))
        limits = np.asarray(self.limits, dtype=float)
        if limits.shape != (ACTION_DIM,) or not np.all(np.isfinite(limits) & (limits > 0)):
            raise ValueError(f"limits must be 3 positive finite numbers; got {self.limits!r}")
        object.__setattr__(self, "limits", limits)
        for name in ("epsilon", "beta"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1]; got {value!r}")
        if self.actions is not None:
            actions = np.asarray(self.actions, dtype=float)
            if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or len(actions) < 2:
                raise ValueError(f"actions must have shape (K>=2, 3); got {actions.shape}")
            object.__setattr__(self, "actions", actions)


class NoiseModel:
    """Base of the models: `model(label, rng, robot=None)` gives the clipped executed command."""

    needs_robot = False  # True when the robot's own command is required (dagger)

    def __init__(self, config: NoiseConfig):
        self.config = config

    def __call__(self, label, rng: np.random.Generator, robot=None) -> np.ndarray:
        label = np.asarray(label, dtype=float)
        if label.shape[-1:] != (ACTION_DIM,):
            raise ValueError(f"label must have shape (3,) or (N, 3); got {label.shape}")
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
        return np.trace(self.config.sigma) / ACTION_DIM * np.eye(ACTION_DIM)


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

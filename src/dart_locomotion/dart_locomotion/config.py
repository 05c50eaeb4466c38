"""Typed configuration of the locomotion protocol: validated, unknown keys rejected.

Methods are the paper's five (METHOD_NAMES) and the appendix's random-covariance supervisors,
named `random_<trace>` (e.g. `random_0.5`): a Wishart-random Sigma scaled to that trace, the
simulated error tr(Sigma) of the appendix.
"""

import math
import re
from dataclasses import asdict, dataclass, field, fields

from dart_locomotion.envs import env_spec
from dart_locomotion.learner import FitConfig

__all__ = ["METHOD_NAMES", "ProtocolConfig", "random_method", "random_trace"]

# The paper's five methods (Sec. 5.1), in the order of its figure.
METHOD_NAMES = ("bc", "dagger", "dagger_b", "isotropic", "dart")
_RANDOM = re.compile(r"random_(\d+(?:\.\d*)?(?:e-?\d+)?)")


def random_method(trace: float) -> str:
    """The method name of a random-covariance supervisor of simulated error `trace`."""
    if not (isinstance(trace, int | float) and math.isfinite(trace) and trace > 0):
        raise ValueError(f"random covariance trace must be a finite number > 0; got {trace!r}")
    return f"random_{trace:g}"


def random_trace(name: str) -> float | None:
    """The trace of a `random_<trace>` method name; None for any other name."""
    match = _RANDOM.fullmatch(name)
    return float(match.group(1)) if match and float(match.group(1)) > 0 else None


@dataclass(frozen=True)
class ProtocolConfig:
    """One environment, one seed, the chosen methods (paper Sec. 5.1 and appendix)."""

    env: str = "hopper"  # short name (envs.ENVS)
    seed: int = 0  # seeds demonstrations, noise, fits and evaluations
    methods: tuple[str, ...] = METHOD_NAMES  # which of METHOD_NAMES to run
    iterations: int = 20  # K: one demonstration per iteration
    eval_iterations: tuple[int, ...] = (5, 10, 15, 20)  # evaluate the learner after these
    update_iterations: tuple[int, ...] = (2, 8)  # DAgger-B retrains, DART re-estimates Sigma
    pairs_per_demo: int = 50  # state-action pairs sub-sampled from each demonstration
    horizon: int = 1000  # T: steps per demonstration and per evaluation episode
    beta: float = 0.5  # DAgger, DAgger-B: probability of executing the supervisor
    alpha_multiple: float = 1.0  # DART: alpha = multiple * T tr(Sigma_hat); 1 = no extra knowledge
    isotropic_variance: float = 1.0  # Isotropic-Gaussian: Sigma = this * I at every k > 1
    eval_episodes: int = 5  # evaluation episodes of the learner per evaluation iteration
    supervisor: str = ""  # a supervisor .npz; empty: the committed one of `env`
    fit: FitConfig = field(default_factory=FitConfig)  # the learner's fit

    def __post_init__(self):
        env_spec(self.env)
        object.__setattr__(self, "methods", tuple(self.methods))
        object.__setattr__(self, "eval_iterations", tuple(sorted(set(self.eval_iterations))))
        object.__setattr__(self, "update_iterations", tuple(sorted(set(self.update_iterations))))
        if isinstance(self.fit, dict):
            object.__setattr__(self, "fit", _from_dict(FitConfig, self.fit))
        unknown = [m for m in self.methods if m not in METHOD_NAMES and random_trace(m) is None]
        if unknown or not self.methods or len(set(self.methods)) != len(self.methods):
            raise ValueError(
                f"methods must be distinct names of {METHOD_NAMES} or random_<trace> (trace > "
                f"0); got {self.methods}"
            )
        for name in ("iterations", "pairs_per_demo", "horizon", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)}")
        for name in ("eval_iterations", "update_iterations"):
            values = getattr(self, name)
            if any(not 1 <= k <= self.iterations for k in values):
                raise ValueError(f"{name} must lie in 1..{self.iterations}; got {values}")
        if not self.eval_iterations:
            raise ValueError("eval_iterations must name at least one iteration")
        if 1 in self.update_iterations:
            raise ValueError("update_iterations start at 2: iteration 1 has no earlier data")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta must be a probability; got {self.beta}")
        if self.alpha_multiple < 0 or self.isotropic_variance < 0:
            raise ValueError("alpha_multiple and isotropic_variance must be >= 0")

    @classmethod
    def quick(cls, **overrides) -> "ProtocolConfig":
        """A size for tests: seconds per method on one core."""
        values = dict(
            iterations=3,
            eval_iterations=(3,),
            update_iterations=(2,),
            horizon=200,
            eval_episodes=1,
            fit=FitConfig(steps=150),
        )
        values.update(overrides)
        return cls.from_dict(values)

    @classmethod
    def from_dict(cls, values: dict) -> "ProtocolConfig":
        return _from_dict(cls, values)

    def to_dict(self) -> dict:
        return asdict(self)


def _from_dict(cls, values: dict):
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {unknown}; known: {sorted(known)}")
    return cls(**values)

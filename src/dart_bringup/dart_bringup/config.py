"""The protocol's configuration: profiles (how big a run is) and methods (what the injector
executes), typed and validated, loaded from the YAML files shipped in `dart_bringup/config/`.

    profile = load_profile("quick")                        # config/profiles.yaml
    profile = load_profile("quick", override="my.yaml")    # some of Profile's fields on top
    METHODS["dart3"].label                                 # "DART (alpha=3)"
    METHODS["dart0p5"].alpha                               # 0.5: any alpha, for a sweep
    start_seeds(seed, "eval", 8)                           # the sim seeds of a phase

One seed scheme serves the graph experiment and the in-process screen: experiment seed s
starts its phases at 10000 s + {initial 0, more 1000, val 8000, eval 900000}, so the clean
demonstrations, the methods' demonstrations, the validation demonstrations (early stopping
only, never trained on) and the evaluation never share a start. Bad input raises ConfigError
naming the field (and the file) and the expected value.
"""

import math
import re
from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from importlib.resources import files
from pathlib import Path

import numpy as np
import yaml

__all__ = [
    "CONFIG_DIR",
    "METHODS",
    "ConfigError",
    "Method",
    "MethodRegistry",
    "Profile",
    "alpha_method_id",
    "load_profile",
    "load_profiles",
    "seeds_of",
    "start_seeds",
]

# The shipped YAML, beside this module: found through the installed package (a symlink
# install points back at the source tree), so `ros2 run` and a source checkout agree.
CONFIG_DIR = Path(str(files("dart_bringup") / "config"))
SEED_STRIDE = 10_000  # start seeds of experiment seed s lie in [10000 s, ...)
PHASES = {"initial": 0, "more": 1000, "val": 8000, "eval": 900_000}  # first seed of a phase
MAX_SEED = 89  # above it, seed s + 90's demonstrations would reuse seed s's evaluation starts
MODES = ("none", "gaussian", "isotropic", "dagger")  # injector modes the protocol uses
RETRAIN = ("every", "rounds")
# DART at any relative alpha, by id, for a sweep: dart<integer part>[p<decimals>] (dart0p5).
ALPHA_ID = re.compile(r"dart(\d+)(?:p(\d+))?")
ALPHA_RANGE = (1e-4, 1000.0)  # what an id's 4 decimals can name, up to 1000 Sigma_hat_1


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the field and what it expects."""


def seeds_of(seed: int, phase: str) -> int:
    """First start seed of `phase` (initial, more, val, eval) of experiment seed `seed`."""
    if phase not in PHASES:
        raise ConfigError(f"phase must be one of {list(PHASES)}; got {phase!r}")
    return SEED_STRIDE * seed + PHASES[phase]


def start_seeds(seed: int, phase: str, count: int) -> list[int]:
    """The `count` consecutive sim seeds of a phase."""
    return list(range(seeds_of(seed, phase), seeds_of(seed, phase) + count))


def _int(where: str, value, low: int, high: int | None = None) -> int:
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
    if not ok or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ConfigError(f"{where} must be an integer {bound}; got {value!r}")
    return value


def _known(kind: str, cls, data, source: str, partial: bool = False) -> dict:
    """`data` as keyword arguments of `cls`: a mapping of `cls`'s field names only, with
    every field that has no default unless `partial`."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a {kind} is a mapping of fields; got {data!r}")
    names = [f.name for f in fields(cls)]
    if unknown := sorted(set(data) - set(names)):
        raise ConfigError(f"{source}: unknown {kind} field(s) {unknown}; known: {names}")
    required = [
        f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING
    ]
    if not partial and (missing := [n for n in required if n not in data]):
        raise ConfigError(f"{source}: missing {kind} field(s) {missing}")
    return data


def _build(kind: str, cls, data, source: str):
    """`cls(**data)`; ConfigError naming `source` and the field."""
    data = _known(kind, cls, data, source)
    try:
        return cls(**data)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None


SUPERVISORS = ("algorithmic", "simulated")  # teleop sources that need no person
EVALUATIONS = ("inprocess", "graph")


def supervisor_param_names(source: str) -> tuple[str, ...]:
    """The parameters the teleop source `source` declares (its class's PARAMS)."""
    from dart_interface.supervisors import load_supervisor

    return tuple(spec.name for spec in getattr(load_supervisor(source), "PARAMS", ()))


@dataclass(frozen=True)
class Profile:
    """How big a protocol run is."""

    demos_initial: int  # N0: demonstrations without noise, shared by the methods
    demos_more: int  # N1: more demonstrations with each method's noise
    evaluations: int  # M: start seeds of the evaluation, disjoint from every training start
    seeds: tuple  # experiment seeds, each a full repetition (0..89)
    epochs: int  # most training epochs of each fit
    horizon: int = 120  # steps (12 s): the expert takes 43 on average, p95 57 (hsr_sim_report)
    # Extra clean demonstrations per seed, shared by every method and never trained on: every
    # fit stops early on them. 0: no early stopping (every epoch, the last one kept).
    demos_val: int = 0
    # Where the final policies are evaluated: "inprocess" (dart_bringup.evaluate: the graph's
    # world and policy code in one process, the same outcomes) or "graph" (through the nodes).
    evaluation: str = "graph"
    # The learner (dart_trainer.offline.learner_config): conv layers from scratch (""), from
    # the pretrained trunk ("default": built once, ~3 min on one core, by experiment/screen
    # (dart_bringup.pretrain.ensure_trunk) or `ros2 run dart_bringup pretrain`, then cached; or
    # a trunk cache key), and whether the head also sees the base pose. Shared by every method.
    trunk: str = ""
    pose_input: bool = False
    methods: tuple = ("bc", "dart3", "dart6", "isotropic", "dagger", "dagger_b")  # METHODS ids
    # Who demonstrates: the sim's expert, or the simulated human (hsr_sim.human; the paper's
    # supervisors were people), with `supervisor_params`: the source's own parameters
    # (top_speed for both; reaction_delay, update_rate, imprecision for the simulated one).
    supervisor: str = "algorithmic"
    supervisor_params: dict = field(default_factory=dict)

    def __post_init__(self):
        # 2 at least: the first fit holds one out to estimate Sigma_hat on.
        _int("demos_initial", self.demos_initial, 2, PHASES["more"])
        _int("demos_more", self.demos_more, 1, PHASES["val"] - PHASES["more"])
        _int("demos_val", self.demos_val, 0, SEED_STRIDE - PHASES["val"])
        _int("evaluations", self.evaluations, 1, SEED_STRIDE)
        _int("epochs", self.epochs, 1)
        _int("horizon", self.horizon, 1, 100_000)  # the sim's own bound
        for name in ("seeds", "methods"):
            value = getattr(self, name)
            if isinstance(value, str) or not isinstance(value, list | tuple) or not value:
                raise ConfigError(f"{name} must be a non-empty list; got {value!r}")
            if len(set(value)) != len(value):
                raise ConfigError(f"{name} must not repeat an entry; got {list(value)}")
            object.__setattr__(self, name, tuple(value))
        for seed in self.seeds:
            _int("seeds entry", seed, 0, MAX_SEED)
        if self.evaluation not in EVALUATIONS:
            raise ConfigError(f"evaluation must be one of {list(EVALUATIONS)}; got "
                              f"{self.evaluation!r}")  # fmt: skip
        if not isinstance(self.trunk, str) or not re.fullmatch(r"|default|[0-9a-f]{16}",
                                                               self.trunk):  # fmt: skip
            raise ConfigError(f"trunk must be '' (none), 'default' or a trunk's 16-hex cache "
                              f"key; got {self.trunk!r}")  # fmt: skip
        if not isinstance(self.pose_input, bool):
            raise ConfigError(f"pose_input must be true or false; got {self.pose_input!r}")
        if self.supervisor not in SUPERVISORS:
            raise ConfigError(f"supervisor must be one of {list(SUPERVISORS)} (the experiment "
                              f"runs in lockstep, without a person); got "
                              f"{self.supervisor!r}")  # fmt: skip
        if not isinstance(self.supervisor_params, dict) or not all(
            isinstance(k, str) for k in self.supervisor_params
        ):
            raise ConfigError(f"supervisor_params must be a mapping of parameter names to "
                              f"values; got {self.supervisor_params!r}")  # fmt: skip
        if unknown := sorted(set(self.supervisor_params) - set(supervisor_param_names(
                self.supervisor))):  # fmt: skip
            raise ConfigError(f"supervisor_params {unknown} are not parameters of the "
                              f"{self.supervisor} supervisor; it takes "
                              f"{list(supervisor_param_names(self.supervisor))}")  # fmt: skip
        for method in self.methods:
            if not isinstance(method, str):
                raise ConfigError(f"methods entries are method ids; got {method!r}")

    @classmethod
    def from_dict(cls, data, source: str = "profile") -> "Profile":
        return _build("profile", cls, data, source)

    def override(self, data, source: str = "override") -> "Profile":
        """This profile with the fields of `data` (a partial Profile mapping) replaced."""
        data = _known("profile", type(self), data, source, partial=True)
        try:
            return replace(self, **data)
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class Method:
    """One method of the comparison: what the injector executes instead of the clean label."""

    id: str  # short name: sessions (dart3_s0), --methods, results' method_id
    label: str  # display name: the report's rows, results' method
    mode: str  # the injector's mode: none, gaussian, isotropic or dagger
    alpha: float | None = None  # gaussian, isotropic: Sigma = alpha Sigma_hat_1 (relative)
    beta: float = 0.5  # dagger: probability of executing the supervisor, else the policy
    retrain: str | None = None  # dagger: "every" demonstration, or "rounds" (round 1 only)

    def __post_init__(self):
        where = f"method {self.id!r}"
        if not isinstance(self.id, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", self.id):
            raise ConfigError(f"id must be lowercase letters, digits and _; got {self.id!r}")
        if not isinstance(self.label, str) or not self.label.strip():
            raise ConfigError(f"{where}: label must be a non-empty string; got {self.label!r}")
        if self.mode not in MODES:
            raise ConfigError(f"{where}: mode must be one of {list(MODES)}; got {self.mode!r}")
        noisy = self.mode in ("gaussian", "isotropic")
        if noisy and not (isinstance(self.alpha, int | float) and self.alpha > 0):
            raise ConfigError(f"{where}: alpha must be a number > 0 for mode {self.mode}; "
                              f"got {self.alpha!r}")  # fmt: skip
        if not noisy and self.alpha is not None:
            raise ConfigError(f"{where}: alpha applies to gaussian and isotropic only; "
                              f"got {self.alpha!r} for mode {self.mode}")  # fmt: skip
        if not (isinstance(self.beta, int | float) and 0.0 <= self.beta <= 1.0):
            raise ConfigError(f"{where}: beta must be a number in [0, 1]; got {self.beta!r}")
        if self.mode == "dagger" and self.retrain not in RETRAIN:
            raise ConfigError(f"{where}: retrain must be one of {list(RETRAIN)} for mode "
                              f"dagger; got {self.retrain!r}")  # fmt: skip
        if self.mode != "dagger" and self.retrain is not None:
            raise ConfigError(f"{where}: retrain applies to mode dagger only; got "
                              f"{self.retrain!r}")  # fmt: skip

    @classmethod
    def from_dict(cls, data, source: str = "method") -> "Method":
        return _build("method", cls, data, source)

    def sigma(self, sigma_hat) -> list[float]:
        """The 9 row-major entries of this method's Sigma given Sigma_hat_1 (zero: no noise)."""
        if self.alpha is None:
            return [0.0] * 9
        return (self.alpha * np.asarray(sigma_hat, dtype=float)).ravel().tolist()

    def intended(self, sigma_hat) -> np.ndarray:
        """The 3x3 covariance this method's noise model means to add (before the clip): its
        Sigma, or for isotropic tr(Sigma)/3 I (dart_teleop.noise)."""
        sigma = np.reshape(self.sigma(sigma_hat), (3, 3))
        return np.trace(sigma) / 3 * np.eye(3) if self.mode == "isotropic" else sigma

    @property
    def needs_policy(self) -> bool:
        """Whether collection runs the learned policy in the loop (DAgger, DAgger-B)."""
        return self.mode == "dagger"


def alpha_method_id(alpha) -> str:
    """The id of DART at relative alpha `alpha` (dart3, dart0p5): METHODS resolves it to that
    method, the registered one where there is one (dart3, dart6)."""
    low, high = ALPHA_RANGE
    ok = isinstance(alpha, int | float) and not isinstance(alpha, bool) and math.isfinite(alpha)
    if not ok or not low <= alpha <= high or abs(round(alpha, 4) - alpha) > 1e-12:
        raise ConfigError(f"alpha must be a number in [{low:g}, {high:g}] with at most 4 "
                          f"decimals; got {alpha!r}")  # fmt: skip
    return "dart" + f"{alpha:.4f}".rstrip("0").rstrip(".").replace(".", "p")


def _alpha_method(method_id: str) -> Method | None:
    """DART at the alpha an id like dart0p5 names; None if it names none (or not canonically:
    dart3p0 is dart3)."""
    match = ALPHA_ID.fullmatch(method_id)
    if not match:
        return None
    alpha = float(f"{match[1]}.{match[2] or 0}")
    try:
        canonical = alpha_method_id(alpha)
    except ConfigError:
        return None
    if canonical != method_id:
        return None
    text = canonical[4:].replace("p", ".")
    return Method(id=method_id, label=f"DART (alpha={text})", mode="gaussian", alpha=alpha)


@dataclass
class MethodRegistry:
    """Methods by id, in registration order; an id or a label is registered once."""

    _methods: dict = field(default_factory=dict)

    def register(self, method: Method) -> Method:
        if method.id in self._methods:
            raise ConfigError(f"method {method.id!r} is registered twice")
        if any(m.label == method.label for m in self._methods.values()):
            raise ConfigError(f"method label {method.label!r} is registered twice")
        self._methods[method.id] = method
        return method

    def __getitem__(self, method_id: str) -> Method:
        """The registered method, else DART at the alpha the id names (dart0p5)."""
        if method_id in self._methods:
            return self._methods[method_id]
        if isinstance(method_id, str) and (method := _alpha_method(method_id)):
            return method
        raise ConfigError(f"unknown method {method_id!r}; known: {list(self._methods)}, or "
                          f"dart<alpha> for DART at any alpha (dart0p5: 0.5)")  # fmt: skip

    def __contains__(self, method_id) -> bool:
        return method_id in self._methods

    def __iter__(self):
        return iter(self._methods.values())

    def __len__(self) -> int:
        return len(self._methods)

    def ids(self) -> list[str]:
        return list(self._methods)

    def select(self, ids) -> list[Method]:
        """The methods of `ids`, in that order; ConfigError naming `methods` for an unknown."""
        try:
            return [self[i] for i in ids]
        except ConfigError as err:
            raise ConfigError(f"methods: {err}") from None

    @classmethod
    def from_yaml(cls, path) -> "MethodRegistry":
        data = _read_yaml(path)
        if not isinstance(data, list):
            raise ConfigError(f"{path}: a list of methods is expected; got {type(data).__name__}")
        registry = cls()
        for i, entry in enumerate(data):
            method = Method.from_dict(entry, source=f"{path}: method {i}")
            try:
                registry.register(method)
            except ConfigError as err:
                raise ConfigError(f"{path}: {err}") from None
        return registry


def _read_yaml(path):
    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None


def load_profiles(path=CONFIG_DIR / "profiles.yaml") -> dict[str, Profile]:
    """Every profile of a profiles file (a mapping of name -> all of Profile's fields)."""
    data = _read_yaml(path)
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{path}: a mapping of profile names to profiles is expected")
    return {name: Profile.from_dict(v, source=f"{path}: profile {name!r}") for name, v in
            data.items()}  # fmt: skip


def load_profile(name: str, override=None, *, path=CONFIG_DIR / "profiles.yaml") -> Profile:
    """Profile `name` of the shipped profiles, with the fields of YAML file `override` on it."""
    profiles = load_profiles(path)
    if name not in profiles:
        raise ConfigError(f"profile must be one of {sorted(profiles)}; got {name!r}")
    profile = profiles[name]
    if override is not None:
        profile = profile.override(_read_yaml(override) or {}, source=str(override))
    return profile


METHODS = MethodRegistry.from_yaml(CONFIG_DIR / "methods.yaml")

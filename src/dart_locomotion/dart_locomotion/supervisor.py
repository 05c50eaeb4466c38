"""The supervisors: linear (ARS) or tanh-MLP (PPO) policies over normalised observations,
stored as .npz + .json.

A supervisor file pair `<env>.npz` (the arrays: weights, obs_mean, obs_std, limits for a
linear policy; w0, b0, w1, b1, ... plus obs_mean, obs_std, obs_clip, limits for an MLP) and
`<env>.json` (return, steps, seed, the exact command that trained it, ...) lives in
`supervisors/` of this package. `load_supervisor("hopper")` reads the committed one.
"""

import json
import math
from pathlib import Path

import numpy as np

__all__ = [
    "SUPERVISOR_DIR",
    "BestPolicy",
    "LinearPolicy",
    "MLPPolicy",
    "load_supervisor",
    "save_supervisor",
]

SUPERVISOR_DIR = Path(__file__).resolve().parent / "supervisors"


class LinearPolicy:
    """u = clip(W (x - mean) / std, -limits, limits), for one state (d,) or a batch (N, d)."""

    def __init__(self, *, weights, obs_mean, obs_std, limits):
        self.weights = np.asarray(weights, dtype=float)
        self.obs_mean = np.asarray(obs_mean, dtype=float)
        self.obs_std = np.asarray(obs_std, dtype=float)
        self.limits = np.asarray(limits, dtype=float)
        act_dim, obs_dim = self.weights.shape
        if self.obs_mean.shape != (obs_dim,) or self.obs_std.shape != (obs_dim,):
            raise ValueError(f"observation statistics must have shape ({obs_dim},)")
        if self.limits.shape != (act_dim,):
            raise ValueError(f"limits must have shape ({act_dim},); got {self.limits.shape}")

    def __call__(self, obs) -> np.ndarray:
        z = (np.asarray(obs, dtype=float) - self.obs_mean) / self.obs_std
        return np.clip(z @ self.weights.T, -self.limits, self.limits)

    def arrays(self) -> dict:
        """What save_supervisor writes."""
        return {"weights": self.weights, "obs_mean": self.obs_mean, "obs_std": self.obs_std,
                "limits": self.limits}  # fmt: skip


class MLPPolicy:
    """u = clip(W_L h_L + b_L, -limits, limits), h_{i+1} = tanh(W_i h_i + b_i), from
    h_0 = clip((x - mean) / std, -obs_clip, obs_clip), for (d,) or (N, d): the deterministic
    mean of a Gaussian MLP policy (PPO's, as the paper's TRPO supervisors were run), and the
    protocol's fitted learner (learner.fit_policy; no obs_clip). With `squash`, u = limits *
    tanh(W_L h_L + b_L) instead (PPO's SquashedMeanPolicy)."""

    def __init__(self, *, layers, obs_mean, obs_std, limits, obs_clip=math.inf, squash=False):
        self.layers = [(np.asarray(w, dtype=float), np.asarray(b, dtype=float))
                       for w, b in layers]  # fmt: skip
        self.obs_mean = np.asarray(obs_mean, dtype=float)
        self.obs_std = np.asarray(obs_std, dtype=float)
        self.obs_clip = float(obs_clip)
        self.squash = bool(squash)
        self.limits = np.asarray(limits, dtype=float)
        if not self.layers:
            raise ValueError("an MLP policy needs at least one layer")
        width = self.layers[0][0].shape[1]
        if self.obs_mean.shape != (width,) or self.obs_std.shape != (width,):
            raise ValueError(f"observation statistics must have shape ({width},)")
        for i, (w, b) in enumerate(self.layers):
            if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
                raise ValueError(f"layer {i}: weights (out, {width}) and bias (out,) needed; "
                                 f"got {w.shape} and {b.shape}")  # fmt: skip
            width = w.shape[0]
        if self.limits.shape != (width,):
            raise ValueError(f"limits must have shape ({width},); got {self.limits.shape}")

    def __call__(self, obs) -> np.ndarray:
        h = (np.asarray(obs, dtype=float) - self.obs_mean) / self.obs_std
        if math.isfinite(self.obs_clip):
            h = np.clip(h, -self.obs_clip, self.obs_clip)
        for w, b in self.layers[:-1]:
            h = np.tanh(h @ w.T + b)
        w, b = self.layers[-1]
        if self.squash:
            return self.limits * np.tanh(h @ w.T + b)
        return np.clip(h @ w.T + b, -self.limits, self.limits)

    def arrays(self) -> dict:
        """What save_supervisor writes."""
        out = {"obs_mean": self.obs_mean, "obs_std": self.obs_std,
               "obs_clip": np.float64(self.obs_clip), "limits": self.limits,
               "squash": np.bool_(self.squash)}  # fmt: skip
        for i, (w, b) in enumerate(self.layers):
            out[f"w{i}"], out[f"b{i}"] = w, b
        return out


def save_supervisor(policy: LinearPolicy | MLPPolicy, path: Path, metadata: dict) -> None:
    """Write `path` (.npz) and its metadata beside it (.json); refuses to overwrite."""
    path = Path(path)
    meta_path = path.with_suffix(".json")
    for p in (path, meta_path):
        if p.exists():
            raise FileExistsError(f"{p} exists; remove it first to replace the supervisor")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **policy.arrays())
    meta_path.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")


def load_supervisor(name_or_path: str | Path) -> tuple[LinearPolicy | MLPPolicy, dict]:
    """(policy, metadata) of a committed supervisor by env name, or of an .npz path."""
    path = Path(name_or_path)
    if path.suffix != ".npz":
        path = SUPERVISOR_DIR / f"{name_or_path}.npz"
    if not path.exists():
        raise FileNotFoundError(f"no supervisor at {path}; train one with train_supervisor")
    with np.load(path) as data:
        policy = _from_arrays(data)
    meta_path = path.with_suffix(".json")
    metadata = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    return policy, metadata


def _from_arrays(data) -> LinearPolicy | MLPPolicy:
    """The policy of an .npz written from its `arrays()`."""
    if "w0" in data:
        n = sum(1 for k in data.files if k.startswith("w"))
        return MLPPolicy(
            layers=[(data[f"w{i}"], data[f"b{i}"]) for i in range(n)],
            obs_mean=data["obs_mean"],
            obs_std=data["obs_std"],
            obs_clip=float(data["obs_clip"]),
            limits=data["limits"],
            squash=bool(data["squash"]) if "squash" in data.files else False,
        )
    return LinearPolicy(
        weights=data["weights"],
        obs_mean=data["obs_mean"],
        obs_std=data["obs_std"],
        limits=data["limits"],
    )


class BestPolicy:
    """The best-evaluated policy of a training run so far: `offer` it every evaluation.

    A training return is noisy from one evaluation to the next (PPO's with its constant
    learning rate swings by thousands), so `train_supervisor --keep best` writes this one
    rather than the last. It is kept beside a checkpoint as `<checkpoint>.best.npz`, so that
    a resumed run still knows it."""

    def __init__(self):
        self.value, self.steps, self.policy = -math.inf, None, None

    def offer(self, value: float, steps: int, policy) -> bool:
        """Keep `policy` when `value` is the best so far (a NaN never is); True if kept."""
        if not value > self.value:
            return False
        self.value, self.steps, self.policy = float(value), int(steps), policy
        return True

    @staticmethod
    def path(checkpoint: Path) -> Path:
        return Path(str(checkpoint) + ".best.npz")

    def save(self, checkpoint: Path) -> None:
        if self.policy is None:
            return
        path = self.path(checkpoint)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, best_return=self.value, best_steps=self.steps, **self.policy.arrays())
        tmp.replace(path)

    @classmethod
    def load(cls, checkpoint: Path) -> "BestPolicy":
        """The one kept beside `checkpoint`; none kept (an older run's) when there is no file."""
        best, path = cls(), cls.path(checkpoint)
        if path.exists():
            with np.load(path) as data:
                best.offer(float(data["best_return"]), int(data["best_steps"]), _from_arrays(data))
        return best

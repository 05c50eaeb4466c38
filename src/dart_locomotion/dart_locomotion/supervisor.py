"""The supervisors: linear policies over normalised observations, stored as .npz + .json.

A supervisor file pair `<env>.npz` (weights, obs_mean, obs_std, limits) and `<env>.json`
(return, steps, seed, the exact command that trained it, ...) lives in `supervisors/` of this
package. `load_supervisor("hopper")` reads the committed one.
"""

import json
from pathlib import Path

import numpy as np

__all__ = ["SUPERVISOR_DIR", "LinearPolicy", "load_supervisor", "save_supervisor"]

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


def save_supervisor(policy: LinearPolicy, path: Path, metadata: dict) -> None:
    """Write `path` (.npz) and its metadata beside it (.json); refuses to overwrite."""
    path = Path(path)
    meta_path = path.with_suffix(".json")
    for p in (path, meta_path):
        if p.exists():
            raise FileExistsError(f"{p} exists; remove it first to replace the supervisor")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        weights=policy.weights,
        obs_mean=policy.obs_mean,
        obs_std=policy.obs_std,
        limits=policy.limits,
    )
    meta_path.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")


def load_supervisor(name_or_path: str | Path) -> tuple[LinearPolicy, dict]:
    """(policy, metadata) of a committed supervisor by env name, or of an .npz path."""
    path = Path(name_or_path)
    if path.suffix != ".npz":
        path = SUPERVISOR_DIR / f"{name_or_path}.npz"
    if not path.exists():
        raise FileNotFoundError(f"no supervisor at {path}; train one with train_supervisor")
    with np.load(path) as data:
        policy = LinearPolicy(
            weights=data["weights"],
            obs_mean=data["obs_mean"],
            obs_std=data["obs_std"],
            limits=data["limits"],
        )
    meta_path = path.with_suffix(".json")
    metadata = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    return policy, metadata

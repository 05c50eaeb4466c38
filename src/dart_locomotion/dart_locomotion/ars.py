"""Augmented Random Search V2-t with linear policies (Mania, Guy and Recht, 2018), one core.

V2-t: observations are normalised by a running mean and standard deviation of every state
visited during training; each update perturbs the weights along N random directions, both
ways, keeps the b directions with the best max(r+, r-), and steps along them scaled by the
standard deviation of those 2b returns. The policy is `u = clip(M (x - mu) / sd)`.

Training is resumable: `ARSTrainer.save_checkpoint` writes the weights, the observation
statistics, the generator's state and the counters; `ARSTrainer.from_checkpoint` restores
them, so a run cut into pieces follows the same course as one run.
"""

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from dart_locomotion.envs import action_limits, env_spec, make_env
from dart_locomotion.supervisor import BestPolicy, LinearPolicy

__all__ = ["ARSConfig", "ARSTrainer", "RunningStat", "mean_return", "rollout_return"]


@dataclass(frozen=True)
class ARSConfig:
    """One ARS run; fields left None take the environment's defaults (envs.ENVS)."""

    env: str = "hopper"  # short name of the environment (envs.ENVS)
    seed: int = 0  # seeds the directions and the environment resets
    max_steps: int = 2_000_000  # training budget in environment steps (evaluations excluded)
    horizon: int = 1000  # steps per episode
    n_directions: int | None = None  # N
    n_top: int | None = None  # b <= N
    step_size: float | None = None  # alpha
    noise_std: float | None = None  # nu
    alive_bonus: float | None = None  # subtracted per step from training returns
    eval_every: int = 10  # evaluate the unperturbed policy every this many updates
    eval_episodes: int = 5  # episodes per evaluation

    def __post_init__(self):
        spec = env_spec(self.env)
        for name in ("n_directions", "n_top", "step_size", "noise_std", "alive_bonus"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, getattr(spec, name))
        for name in ("max_steps", "horizon", "n_directions", "n_top", "eval_every"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive; got {getattr(self, name)}")
        if self.n_top > self.n_directions:
            raise ValueError(f"n_top ({self.n_top}) must be <= n_directions ({self.n_directions})")
        if self.step_size <= 0 or self.noise_std <= 0:
            raise ValueError("step_size and noise_std must be positive")
        if self.eval_episodes < 1:
            raise ValueError(f"eval_episodes must be >= 1; got {self.eval_episodes}")

    @classmethod
    def from_dict(cls, values: dict) -> "ARSConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown ARS config keys {unknown}; known: {sorted(known)}")
        return cls(**values)


class RunningStat:
    """Mean and variance of a stream of vectors (Chan et al.'s parallel update)."""

    def __init__(self, dim: int):
        self.count = 0
        self.mean = np.zeros(dim)
        self.m2 = np.zeros(dim)

    def update(self, batch: np.ndarray) -> None:
        batch = np.atleast_2d(batch)
        n = len(batch)
        if n == 0:
            return
        mean, m2 = batch.mean(axis=0), ((batch - batch.mean(axis=0)) ** 2).sum(axis=0)
        total = self.count + n
        delta = mean - self.mean
        self.mean = self.mean + delta * n / total
        self.m2 = self.m2 + m2 + delta**2 * self.count * n / total
        self.count = total

    @property
    def std(self) -> np.ndarray:
        """Standard deviation; 1 where there is no spread yet (as ARS's reference code)."""
        if self.count < 2:
            return np.ones_like(self.mean)
        std = np.sqrt(self.m2 / (self.count - 1))
        return np.where(std < 1e-8, 1.0, std)


def rollout_return(env, policy, *, seed: int, record=None) -> tuple[float, int]:
    """(return, steps) of one episode of `policy(obs) -> action`; `record(obs)` sees each state."""
    obs, _ = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        if record is not None:
            record(obs)
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        steps += 1
        done = terminated or truncated
    return total, steps


def mean_return(env, policy, *, episodes: int, seed: int) -> float:
    """Mean return of `policy` over the episodes seeded seed, seed + 1, ... (a trainer's
    evaluation: no training steps counted)."""
    return float(np.mean([rollout_return(env, policy, seed=seed + i)[0] for i in range(episodes)]))


class ARSTrainer:
    """An ARS run over one environment; `train()` runs to the budget, checkpointing on the way."""

    def __init__(self, config: ARSConfig):
        self.config = config
        self.env = make_env(config.env, horizon=config.horizon)
        self.limits = action_limits(self.env)
        obs_dim = self.env.observation_space.shape[0]
        self.weights = np.zeros((len(self.limits), obs_dim))
        self.stat = RunningStat(obs_dim)
        self.rng = np.random.default_rng(config.seed)
        self.steps = 0
        self.updates = 0
        self.seconds = 0.0  # training wall time over all pieces of the run
        self.history: list[dict] = []  # evaluations: updates, steps, return
        self.best = BestPolicy()  # the best-evaluated policy so far (train_supervisor --keep)

    # -- the policy ---------------------------------------------------------------------
    def policy(self, weights: np.ndarray | None = None) -> LinearPolicy:
        return LinearPolicy(
            weights=self.weights if weights is None else weights,
            obs_mean=self.stat.mean.copy(),
            obs_std=self.stat.std.copy(),
            limits=self.limits,
        )

    def _episode_seed(self) -> int:
        return int(self.rng.integers(2**31))

    def evaluate(self, episodes: int | None = None, *, seed: int = 10_000) -> float:
        """Mean return of the current policy over fixed seeds (no training steps counted)."""
        n = self.config.eval_episodes if episodes is None else episodes
        return mean_return(self.env, self.policy(), episodes=n, seed=seed)

    # -- one update ---------------------------------------------------------------------
    def update(self) -> None:
        cfg = self.config
        deltas = self.rng.standard_normal((cfg.n_directions, *self.weights.shape))
        frozen = self.policy()  # statistics are frozen during one update (V2)
        visited: list[np.ndarray] = []
        returns = np.zeros((cfg.n_directions, 2))
        for k, delta in enumerate(deltas):
            for j, sign in enumerate((1.0, -1.0)):
                frozen.weights = self.weights + sign * cfg.noise_std * delta
                total, steps = rollout_return(
                    self.env, frozen, seed=self._episode_seed(), record=visited.append
                )
                returns[k, j] = total - cfg.alive_bonus * steps
                self.steps += steps
        top = np.argsort(returns.max(axis=1))[::-1][: cfg.n_top]
        spread = returns[top].std()
        if spread > 0:
            step = np.tensordot(returns[top, 0] - returns[top, 1], deltas[top], axes=1)
            self.weights = self.weights + cfg.step_size / (cfg.n_top * spread) * step
        self.stat.update(np.asarray(visited))
        self.updates += 1

    def train(
        self, *, checkpoint: Path | None = None, log=print, time_limit: float | None = None
    ) -> float:
        """Update until the step budget (or `time_limit` seconds of this piece); last return."""
        start = time.perf_counter()
        last = self.history[-1]["return"] if self.history else float("nan")
        while self.steps < self.config.max_steps:
            t0 = time.perf_counter()
            self.update()
            self.seconds += time.perf_counter() - t0
            if self.updates % self.config.eval_every == 0:
                last = self.evaluate()
                self.history.append(
                    {
                        "updates": self.updates,
                        "steps": self.steps,
                        "return": last,
                        "seconds": round(self.seconds, 2),
                    }
                )
                self.best.offer(last, self.steps, self.policy(self.weights.copy()))
                log(
                    f"ars {self.config.env}: update {self.updates} steps {self.steps} "
                    f"return {last:.1f} ({self.seconds:.0f} s)"
                )
                if checkpoint is not None:
                    self.save_checkpoint(checkpoint)
            if time_limit is not None and time.perf_counter() - start > time_limit:
                break
        if checkpoint is not None:
            self.save_checkpoint(checkpoint)
        return last

    # -- checkpoints --------------------------------------------------------------------
    def save_checkpoint(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {
            "config": asdict(self.config),
            "steps": self.steps,
            "updates": self.updates,
            "seconds": self.seconds,
            "history": self.history,
            "rng": self.rng.bit_generator.state,
            "stat_count": self.stat.count,
        }
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp, weights=self.weights, mean=self.stat.mean, m2=self.stat.m2, state=json.dumps(state)
        )
        tmp.replace(path)
        self.best.save(path)

    @classmethod
    def from_checkpoint(cls, path: Path, *, max_steps: int | None = None) -> "ARSTrainer":
        """Resume a run; `max_steps` may extend its budget."""
        with np.load(Path(path)) as data:
            state = json.loads(str(data["state"]))
            config = dict(state["config"])
            if max_steps is not None:
                config["max_steps"] = max_steps
            trainer = cls(ARSConfig.from_dict(config))
            trainer.weights = data["weights"].copy()
            trainer.stat.mean, trainer.stat.m2 = data["mean"].copy(), data["m2"].copy()
        trainer.stat.count = state["stat_count"]
        trainer.steps, trainer.updates = state["steps"], state["updates"]
        trainer.seconds, trainer.history = state["seconds"], state["history"]
        trainer.rng.bit_generator.state = state["rng"]
        trainer.best = BestPolicy.load(path)
        return trainer

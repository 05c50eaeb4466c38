"""PPO supervisors: stable-baselines3's PPO at its defaults, exported as an MLPPolicy.

The paper's supervisors were TRPO policies, 2 x 64 tanh MLPs, run as the deterministic mean
of the Gaussian policy. stable-baselines3's PPO with `MlpPolicy` and its default settings
trains exactly that network (separate 2 x 64 tanh actor and critic, a linear mean head);
observations and rewards are normalised by VecNormalize (its defaults: clip 10, epsilon
1e-8). `PPOTrainer.policy()` copies the actor and the observation statistics of the moment
into a numpy MLPPolicy, which is what the protocol runs, so the supervisor file needs neither
torch nor stable-baselines3 to be used. `squash=True` trains the same network with its mean
put through tanh into the limits (`sb3_policies.SquashedMeanPolicy`): a smooth supervisor
instead of a bang-bang one. `exploration_std` holds the Gaussian's standard deviation at that
value on every action dimension instead of learning it (PPO's learned std shrinks, so its
supervisor never acts under noise of the size DART injects; one trained under a fixed std
has to recover from it).

Checkpoints: `<path>` (the model, a .zip), `<path>.vecnorm.pkl` (the statistics) and
`<path>.json` (steps, seconds, evaluations). A resumed run goes on from them; unlike ARS it
does not follow the course of an uncut run exactly (the environment restarts its episode).
"""

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dart_locomotion.ars import mean_return
from dart_locomotion.envs import action_limits, env_spec, make_env
from dart_locomotion.supervisor import BestPolicy, MLPPolicy

__all__ = ["PPOConfig", "PPOTrainer", "mlp_from_sb3"]


@dataclass(frozen=True)
class PPOConfig:
    """One PPO run (stable-baselines3's default PPO settings otherwise)."""

    env: str = "hopper"
    seed: int = 0
    max_steps: int = 1_000_000  # environment steps of training (evaluations excluded)
    horizon: int = 1000
    eval_every: int = 10  # evaluate after this many PPO rollouts (of n_steps each)
    eval_episodes: int = 5
    n_steps: int = 2048  # PPO's rollout length (its default)
    squash: bool = False  # the Gaussian's mean as limits * tanh(.) (SquashedMeanPolicy)
    # The Gaussian's std, held fixed on every action dimension; None: learned (sb3's default)
    exploration_std: float | None = None

    def __post_init__(self):
        env_spec(self.env)
        for name in ("max_steps", "horizon", "eval_every", "eval_episodes", "n_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive; got {getattr(self, name)}")
        std = self.exploration_std
        if std is not None and (
            isinstance(std, bool) or not isinstance(std, int | float) or not 0 < std < math.inf
        ):
            raise ValueError(f"exploration_std must be a positive number or None; got {std!r}")


def mlp_from_sb3(model, venv, limits) -> MLPPolicy:
    """The deterministic actor of an sb3 PPO `model` with VecNormalize `venv`'s statistics."""
    import torch

    from dart_locomotion.sb3_policies import SquashedMeanPolicy

    policy = model.policy
    net = list(policy.mlp_extractor.policy_net)
    kinds = [type(m) for m in net]
    if kinds != [torch.nn.Linear, torch.nn.Tanh] * (len(net) // 2):
        raise ValueError(f"expected Linear/Tanh pairs in the actor; got {net}")
    linears = net[::2]
    layers = [
        (m.weight.detach().cpu().double().numpy(), m.bias.detach().cpu().double().numpy())
        for m in [*linears, policy.action_net]
    ]
    rms = venv.obs_rms
    return MLPPolicy(
        layers=layers,
        obs_mean=rms.mean.copy(),
        obs_std=np.sqrt(rms.var + venv.epsilon),
        obs_clip=venv.clip_obs,
        limits=limits,
        squash=isinstance(policy, SquashedMeanPolicy),
    )


class PPOTrainer:
    """A PPO run over one environment; `train()` runs to the budget, checkpointing on the way."""

    def __init__(self, config: PPOConfig, *, _model=None, _venv=None):
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        self.config = config
        self.env = make_env(config.env, horizon=config.horizon)  # evaluations
        self.limits = action_limits(self.env)
        if _model is None:
            venv = DummyVecEnv([lambda: make_env(config.env, horizon=config.horizon)])
            self.venv = VecNormalize(venv, gamma=0.99)
            policy_class = "MlpPolicy"
            if config.squash:
                from dart_locomotion.sb3_policies import SquashedMeanPolicy

                policy_class = SquashedMeanPolicy
            kwargs = {}
            if config.exploration_std is not None:
                kwargs["policy_kwargs"] = {"log_std_init": math.log(config.exploration_std)}
            self.model = PPO(policy_class, self.venv, n_steps=config.n_steps, seed=config.seed,
                             device="cpu", verbose=0, **kwargs)  # fmt: skip
        else:
            self.model, self.venv = _model, _venv
        if config.exploration_std is not None:
            # No gradient, so the optimiser never moves it (a loaded model's too).
            self.model.policy.log_std.requires_grad_(False)
        self.seconds = 0.0
        self.history: list[dict] = []
        self.best = BestPolicy()

    @property
    def steps(self) -> int:
        return int(self.model.num_timesteps)

    @property
    def updates(self) -> int:
        """PPO rollouts (each followed by its optimisation epochs) so far."""
        return self.steps // self.config.n_steps

    def policy(self) -> MLPPolicy:
        return mlp_from_sb3(self.model, self.venv, self.limits)

    def evaluate(self, episodes: int | None = None, *, seed: int = 10_000, policy=None) -> float:
        """Mean return of the exported policy (`policy`, exported already, or exported now)
        over fixed seeds (no training steps counted)."""
        n = self.config.eval_episodes if episodes is None else episodes
        policy = self.policy() if policy is None else policy
        return mean_return(self.env, policy, episodes=n, seed=seed)

    def train(
        self, *, checkpoint: Path | None = None, log=print, time_limit: float | None = None
    ) -> float:
        """Train until the step budget (or `time_limit` seconds of this piece); last return."""
        cfg, start, last = self.config, time.perf_counter(), float("nan")
        chunk = cfg.eval_every * cfg.n_steps
        while self.steps < cfg.max_steps:
            began = time.perf_counter()
            self.model.learn(min(chunk, cfg.max_steps - self.steps), reset_num_timesteps=False)
            self.seconds += time.perf_counter() - began
            policy = self.policy()  # exported once: evaluated, then offered
            last = self.evaluate(policy=policy)
            self.history.append(
                {"steps": self.steps, "return": last, "seconds": round(self.seconds, 2)}
            )
            self.best.offer(last, self.steps, policy)
            log(f"ppo {cfg.env}: steps {self.steps} return {last:.1f} ({self.seconds:.0f} s)")
            if checkpoint is not None:
                self.save_checkpoint(checkpoint)
            if time_limit is not None and time.perf_counter() - start > time_limit:
                break
        return last

    # -- checkpoints --------------------------------------------------------------------
    def save_checkpoint(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.model.save(path)
        self.venv.save(str(path) + ".vecnorm.pkl")
        state = {"config": asdict(self.config), "seconds": self.seconds, "history": self.history}
        Path(str(path) + ".json").write_text(json.dumps(state, indent=1) + "\n")
        self.best.save(path)

    @classmethod
    def from_checkpoint(cls, path: Path, *, max_steps: int | None = None) -> "PPOTrainer":
        """Resume a run; `max_steps` may extend its budget."""
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        path = Path(path)
        state = json.loads(Path(str(path) + ".json").read_text())
        config = dict(state["config"])
        if max_steps is not None:
            config["max_steps"] = max_steps
        config = PPOConfig(**config)
        venv = DummyVecEnv([lambda: make_env(config.env, horizon=config.horizon)])
        venv = VecNormalize.load(str(path) + ".vecnorm.pkl", venv)
        model = PPO.load(path, env=venv, device="cpu")
        trainer = cls(config, _model=model, _venv=venv)
        trainer.seconds, trainer.history = state["seconds"], state["history"]
        trainer.best = BestPolicy.load(path)
        return trainer

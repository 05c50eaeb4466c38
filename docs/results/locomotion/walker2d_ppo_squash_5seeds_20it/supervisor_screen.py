"""Which Walker2d PPO supervisor can a 2 x 64 learner imitate? The clipped one (mean through
the environment's clip: docs/results/locomotion/walker2d_ppo_5seeds_20it/supervisor/) against
the squashed one (mean through tanh, the committed supervisor since then).

For each: its return over 10 episodes (seeds 20000..), 20 clean demonstrations with 50 pairs
sub-sampled from each (as the protocol), the share of those labels within 0.05 of a limit, one
fit as the protocol's (2,000 Adam steps), its loss on the training pairs and on the held-out
states, and its reward over 5 evaluation episodes.

    source launch_scripts/env.sh
    python docs/results/locomotion/walker2d_ppo_squash_5seeds_20it/supervisor_screen.py
"""

import numpy as np
import torch

from dart_locomotion.envs import action_limits, make_env
from dart_locomotion.executors import make_executor
from dart_locomotion.learner import FitConfig, fit_policy
from dart_locomotion.protocol import collect, evaluate
from dart_locomotion.supervisor import load_supervisor

SUPERVISORS = {
    "clipped (before)": "docs/results/locomotion/walker2d_ppo_5seeds_20it/supervisor/walker2d.npz",
    "squashed (committed)": "walker2d",
}


def loss(policy, states, labels) -> float:
    return float(np.mean(np.sum((policy(states) - labels) ** 2, axis=1)))


def main() -> None:
    torch.set_num_threads(1)
    env = make_env("walker2d")
    limits = action_limits(env)
    for name, which in SUPERVISORS.items():
        supervisor, _ = load_supervisor(which)
        own = evaluate(env, supervisor, seed=20_000, episodes=10)
        rng = np.random.default_rng(0)
        clean = make_executor("none", limits=limits)
        demos = [collect(env, supervisor, clean, rng, seed=5000 + k) for k in range(20)]
        picks = [rng.choice(len(d.states), size=min(50, len(d.states)), replace=False)
                 for d in demos]  # fmt: skip
        rest = [
            np.setdiff1d(np.arange(len(d.states)), p) for d, p in zip(demos, picks, strict=True)
        ]
        x = np.concatenate([d.states[p] for d, p in zip(demos, picks, strict=True)])
        y = np.concatenate([d.labels[p] for d, p in zip(demos, picks, strict=True)])
        x_out = np.concatenate([d.states[r] for d, r in zip(demos, rest, strict=True)])
        y_out = np.concatenate([d.labels[r] for d, r in zip(demos, rest, strict=True)])
        policy, _ = fit_policy(x, y, limits, FitConfig(), seed=0)
        reward = np.round(evaluate(env, policy, seed=0, episodes=5))
        length = np.mean([len(d.states) for d in demos])
        print(f"{name}: return {np.mean(own):.0f} (lowest {np.min(own):.0f}); demonstration "
              f"length {length:.0f}; labels near a limit {np.mean(np.abs(y) >= 0.95):.2f}; "
              f"learner loss train {loss(policy, x, y):.3f}, held-out "
              f"{loss(policy, x_out, y_out):.3f}; learner reward {reward}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()

"""Does a regularised learner generalise better on Walker2d with the PPO supervisor?

Clean supervisor demonstrations (5 and 20), 50 pairs sub-sampled from each (as the protocol),
fitted with full-batch Adam (2,000 steps, the protocol's; and fewer) and AdamW weight decay;
loss on the training pairs and on the held-out states (those not sub-sampled; the held-out
loss is the trace DART's Sigma_hat would get there), and the reward over 5 episodes.

    source launch_scripts/env.sh
    python docs/results/locomotion/walker2d_ppo_5seeds_20it/regularisation_screen.py walker2d

Run 2026-12-17 09:01-09:06 UTC, one core, nothing else heavy running; the output is
regularisation_screen.txt beside this file.
"""

import sys

import numpy as np
import torch

from dart_locomotion.envs import action_limits, make_env
from dart_locomotion.executors import make_executor
from dart_locomotion.learner import FitConfig, fit_policy
from dart_locomotion.protocol import collect, evaluate
from dart_locomotion.supervisor import load_supervisor


def loss(policy, states, labels) -> float:
    return float(np.mean(np.sum((policy(states) - labels) ** 2, axis=1)))


def main() -> None:
    torch.set_num_threads(1)
    env_name = sys.argv[1] if len(sys.argv) > 1 else "walker2d"
    env = make_env(env_name)
    supervisor, _ = load_supervisor(env_name)
    limits = action_limits(env)
    rng = np.random.default_rng(0)
    clean = make_executor("none", limits=limits)
    demos = [collect(env, supervisor, clean, rng, seed=5000 + k) for k in range(20)]
    picks = [rng.choice(len(d.states), size=min(50, len(d.states)), replace=False) for d in demos]
    grid = [(2000, 0.0), (1000, 0.0), (500, 0.0), (2000, 0.3), (2000, 1.0), (2000, 3.0),
            (2000, 10.0), (2000, 30.0)]  # fmt: skip
    for n in (5, 20):
        ds, ps = demos[:n], picks[:n]
        rest = [np.setdiff1d(np.arange(len(d.states)), p) for d, p in zip(ds, ps, strict=True)]
        x = np.concatenate([d.states[p] for d, p in zip(ds, ps, strict=True)])
        y = np.concatenate([d.labels[p] for d, p in zip(ds, ps, strict=True)])
        x_out = np.concatenate([d.states[r] for d, r in zip(ds, rest, strict=True)])
        y_out = np.concatenate([d.labels[r] for d, r in zip(ds, rest, strict=True)])
        print(f"{env_name}: {n} demonstrations, {len(x)} pairs, {len(x_out)} held out", flush=True)
        for steps, wd in grid:
            policy, cpu = fit_policy(x, y, limits, FitConfig(steps=steps, weight_decay=wd), seed=0)
            reward = evaluate(env, policy, seed=0, episodes=5)
            print(f"  steps {steps:5d} wd {wd:5.1f}: train {loss(policy, x, y):.3f} held-out "
                  f"{loss(policy, x_out, y_out):.3f} reward {np.mean(reward):7.0f} "
                  f"{np.round(reward).astype(int)} cpu {cpu:.0f} s", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()

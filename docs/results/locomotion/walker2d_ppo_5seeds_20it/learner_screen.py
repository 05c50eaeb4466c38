"""Is the learner or the data the limit on Walker2d with the PPO supervisor?

20 clean supervisor demonstrations, 50 pairs sub-sampled from each (as the protocol), fitted
with 2,000 (the protocol's) and 10,000 full-batch Adam steps; the loss on the training pairs
and on the held-out states (those not sub-sampled), and the reward over 3 episodes.

    source launch_scripts/env.sh
    python docs/results/locomotion/walker2d_ppo_5seeds_20it/learner_screen.py
"""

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
    env = make_env("walker2d")
    supervisor, _ = load_supervisor("walker2d")
    limits = action_limits(env)
    rng = np.random.default_rng(0)
    clean = make_executor("none", limits=limits)
    demos = [collect(env, supervisor, clean, rng, seed=5000 + k) for k in range(20)]
    picks = [rng.choice(len(d.states), size=min(50, len(d.states)), replace=False) for d in demos]
    rest = [np.setdiff1d(np.arange(len(d.states)), p) for d, p in zip(demos, picks, strict=True)]
    x = np.concatenate([d.states[p] for d, p in zip(demos, picks, strict=True)])
    y = np.concatenate([d.labels[p] for d, p in zip(demos, picks, strict=True)])
    x_out = np.concatenate([d.states[r] for d, r in zip(demos, rest, strict=True)])
    y_out = np.concatenate([d.labels[r] for d, r in zip(demos, rest, strict=True)])
    saturated = np.mean(np.abs(y) >= 0.999)
    print(f"pairs {len(x)} held out {len(x_out)} label |u|>=1 share {saturated:.3f}")
    for steps in (2000, 10000):
        policy, cpu = fit_policy(x, y, limits, FitConfig(steps=steps), seed=0)
        reward = np.round(evaluate(env, policy, seed=0, episodes=3))
        held_out = loss(policy, x_out, y_out)
        print(f"steps {steps}: train loss {loss(policy, x, y):.3f}, held-out loss "
              f"{held_out:.3f}, reward {reward}, cpu {cpu:.0f} s", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()

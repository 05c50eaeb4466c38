"""Supervisors' return under white Gaussian noise on their actions (clipped to the limits, as
the protocol's executors clip): does a supervisor recover from noise of the size DART injects?

    cd docs/results/locomotion && python noise_robustness.py > noise_robustness.txt

Each row: the mean return and episode length over EPISODES episodes (env seeds 30000.., never
the evaluations' or the supervisor's own), at each noise standard deviation (the same on every
joint; one noise stream per episode, seeded by its index).
"""

import sys
from pathlib import Path

import numpy as np

from dart_locomotion.envs import action_limits, make_env
from dart_locomotion.supervisor import load_supervisor

HERE = Path(__file__).parent
EPISODES = 6
STDS = (0.0, 0.1, 0.2, 0.3, 0.4)
SUPERVISORS = (  # label, env, supervisor (a committed name or a file)
    ("hopper PPO squashed, learned std", "hopper",
     HERE / "hopper_ppo_squash_5seeds_20it/supervisor/hopper.npz"),
    ("hopper PPO squashed, std fixed 0.3", "hopper",
     HERE / "hopper_ppo_robust_5seeds_20it/supervisor/hopper.npz"),
    ("walker2d PPO squashed, learned std (default)", "walker2d", "walker2d"),
    ("walker2d PPO squashed, std fixed 0.3", "walker2d",
     HERE / "walker2d_ppo_robust_5seeds_20it/supervisor/walker2d.npz"),
    ("hopper ARS linear (default)", "hopper", "hopper"),
    ("halfcheetah ARS linear (default)", "halfcheetah", "halfcheetah"),
    ("halfcheetah PPO squashed, learned std", "halfcheetah",
     HERE / "halfcheetah_ppo_squash_5seeds_20it/supervisor/halfcheetah.npz"),
    ("halfcheetah PPO squashed, std fixed 0.3", "halfcheetah",
     HERE / "halfcheetah_ppo_robust_5seeds_20it/supervisor/halfcheetah.npz"),
)  # fmt: skip


def under_noise(policy, env, std: float) -> tuple[float, float]:
    limits = action_limits(env)
    returns, lengths = [], []
    for episode in range(EPISODES):
        rng = np.random.default_rng(episode)
        obs, _ = env.reset(seed=30_000 + episode)
        total, steps, done = 0.0, 0, False
        while not done:
            action = np.clip(policy(obs) + rng.normal(0.0, std, limits.shape), -limits, limits)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, steps, done = total + reward, steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
    return float(np.mean(returns)), float(np.mean(lengths))


def main() -> int:
    print(f"mean return (mean episode length) over {EPISODES} episodes, noise std per joint")
    print("| supervisor | " + " | ".join(f"std {s:g}" for s in STDS) + " |")
    print("|---|" + "---|" * len(STDS))
    for label, name, source in SUPERVISORS:
        if isinstance(source, Path) and not source.exists():
            print(f"| {label} | not trained here ({source.relative_to(HERE)}) |")
            continue
        policy, _ = load_supervisor(source)
        env = make_env(name)
        cells = [under_noise(policy, env, std) for std in STDS]
        print(f"| {label} | " + " | ".join(f"{r:,.0f} ({n:.0f})" for r, n in cells) + " |",
              flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How far a policy gets without looking: open-loop command sequences next to the expert.

Each blind policy ignores the image and the state: it plays a fixed sequence of base
velocities, either the expert's recorded commands of another layout (a demonstration
replayed, as a policy that memorised one would) or a hand-made sweep (drive in, sweep,
zigzag, search one bay beside the divider or both in turn). Their success on the same start
seeds as the expert says how much of the task's success needs perception at all; a learned
policy is only evidence of imitation where it beats the best of them.

    MUJOCO_GL=egl PYTHONPATH=src/hsr_sim .venv/bin/python benchmarks/blind_baselines.py \\
        --seeds 40 --first-seed 500
"""

import argparse
import time

import numpy as np

from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert

FORWARD, LATERAL = 0.2, 0.2  # m/s: the action limits


def zigzag(period: int, forward: float):
    """Creep in at `forward` while sweeping full speed left and right, `period` steps a side."""
    return lambda t: np.array([forward, LATERAL * (1 if (t // period) % 2 == 0 else -1), 0.0])


def drive_then_sweep(side: int, steps_in: int = 40):
    return lambda t: np.array([FORWARD, 0.0, 0.0] if t < steps_in else [0.0, side * LATERAL, 0.0])


def bay(side: int, shift: int = 12, period: int = 10, forward: float = 0.05):
    """Sidestep `shift` steps toward one bay (+1: y > 0), then creep in zigzagging there."""

    def act(t):
        if t < shift:
            return np.array([0.0, side * LATERAL, 0.0])
        t -= shift
        side_now = 1 if ((t + period // 2) // period) % 2 == 0 else -1
        return np.array([forward, LATERAL * side_now, 0.0])

    return act


def both_bays(first: int = 50, forward: float = 0.08):
    """Search the left bay for `first` steps, back out, sidestep, search the right bay."""
    left, right = bay(+1, forward=forward), bay(-1, shift=30, forward=forward)
    back = 15  # steps backing out at full speed

    def act(t):
        if t < first:
            return left(t)
        if t < first + back:
            return np.array([-FORWARD, 0.0, 0.0])
        return right(t - first - back)

    return act


BLIND = {
    "stand still": lambda t: np.zeros(3),
    "drive in": lambda t: np.array([FORWARD, 0.0, 0.0]),
    "drive in, sweep left": drive_then_sweep(+1),
    "drive in, sweep right": drive_then_sweep(-1),
    **{f"zigzag {p} steps, in at 0.1": zigzag(p, 0.1) for p in (8, 15, 25)},
    "zigzag 15 steps, in at 0.05": zigzag(15, 0.05),
    "left bay, zigzag": bay(+1),
    "right bay, zigzag": bay(-1),
    "both bays in turn": both_bays(),
}


def demonstration(env: HsrClutterEnv, expert: Expert, seed: int) -> np.ndarray:
    """The expert's commands over one episode from `seed`, (T, 3)."""
    observation, commands = env.reset(seed), []
    while True:
        commands.append(expert.act(observation.base_pose, observation.object_poses))
        observation, info = env.step(commands[-1])
        if info["done"]:
            return np.array(commands)


def replay(commands: np.ndarray):
    """Play `commands` open loop, then stand still: act(observation, t), observation unused."""
    return lambda observation, t: commands[t] if t < len(commands) else np.zeros(3)


def run(env: HsrClutterEnv, act, seeds) -> tuple[int, float]:
    """(successes, mean steps of the successful episodes) of `act(observation, t)`."""
    successes, steps = 0, []
    for seed in seeds:
        observation, t = env.reset(seed), 0
        while True:
            observation, info = env.step(act(observation, t))
            t += 1
            if info["done"]:
                successes += info["success"]
                steps += [t] if info["success"] else []
                break
    return successes, float(np.mean(steps)) if steps else float("nan")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=40)
    parser.add_argument("--first-seed", type=int, default=500)
    parser.add_argument("--horizon", type=int, default=150)
    parser.add_argument("--demos", type=int, default=10, help="demonstrations to replay")
    args = parser.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    with HsrClutterEnv(horizon=args.horizon) as env:
        expert = Expert(limits=env.action_limits)
        policies = {
            "expert (privileged state)": lambda o, t: expert.act(o.base_pose, o.object_poses)
        }
        policies |= {name: (lambda o, t, f=f: f(t)) for name, f in BLIND.items()}
        print(f"{len(seeds)} seeds from {args.first_seed}, horizon {args.horizon}")
        replayed = [
            run(env, replay(demonstration(env, expert, k)), seeds)[0] for k in range(args.demos)
        ]
        print(
            f"expert demonstrations of seeds 0-{args.demos - 1} replayed: successes "
            f"{replayed} of {len(seeds)}, mean {np.mean(replayed) / len(seeds):.0%}"
        )
        print(f"{'policy':<30} {'success':>12} {'steps':>6} {'s':>5}")
        best = 0
        for name, act in policies.items():
            start = time.perf_counter()
            successes, steps = run(env, act, seeds)
            if name in BLIND:
                best = max(best, successes)
            print(
                f"{name:<30} {successes:>4}/{len(seeds)} {successes / len(seeds):>5.0%} "
                f"{steps:6.1f} {time.perf_counter() - start:5.0f}"
            )
    print(f"best blind policy: {best}/{len(seeds)} ({best / len(seeds):.0%})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

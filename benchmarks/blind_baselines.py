"""How far a policy gets without looking: open-loop command sequences next to the expert.

Each blind policy (hsr_sim.blind) ignores the image and the state: it plays a fixed sequence
of base velocities, either the expert's recorded commands of another layout (a demonstration
replayed, as a policy that memorised one would) or a hand-made sweep (drive in, sweep,
zigzag, search one bay beside the divider or both in turn). Their success on the same start
seeds as the expert says how much of the task's success needs perception at all; a learned
policy is only evidence of imitation where it beats the best of them.

A study, no target: `--json PATH` writes the best blind policy's success rate against the
expert's as an informational row for benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/blind_baselines.py \\
        --seeds 40 --first-seed 500
"""

import argparse
import time

import numpy as np
from bench_result import add_json_argument, finish, row

from hsr_sim.blind import BLIND, replay
from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert


def demonstration(env: HsrClutterEnv, expert: Expert, seed: int) -> np.ndarray:
    """The expert's commands over one episode from `seed`, (T, 3)."""
    observation, commands = env.reset(seed), []
    while True:
        commands.append(expert.act(observation.base_pose, observation.object_poses))
        observation, info = env.step(commands[-1])
        if info["done"]:
            return np.array(commands)


def open_loop(act):
    """`act(t)` of a blind policy as `act(observation, t)`, the observation unused."""
    return lambda observation, t: act(t)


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
    add_json_argument(parser)
    args = parser.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    with HsrClutterEnv(horizon=args.horizon) as env:
        expert = Expert(limits=env.action_limits)
        policies = {
            "expert (privileged state)": lambda o, t: expert.act(o.base_pose, o.object_poses)
        }
        policies |= {name: open_loop(f) for name, f in BLIND.items()}
        print(f"{len(seeds)} seeds from {args.first_seed}, horizon {args.horizon}")
        replayed = [
            run(env, open_loop(replay(demonstration(env, expert, k))), seeds)[0]
            for k in range(args.demos)
        ]
        print(
            f"expert demonstrations of seeds 0-{args.demos - 1} replayed: successes "
            f"{replayed} of {len(seeds)}, mean {np.mean(replayed) / len(seeds):.0%}"
        )
        print(f"{'policy':<30} {'success':>12} {'steps':>6} {'s':>5}")
        best = expert_successes = 0
        for name, act in policies.items():
            start = time.perf_counter()
            successes, steps = run(env, act, seeds)
            if name in BLIND:
                best = max(best, successes)
            else:
                expert_successes = successes
            print(
                f"{name:<30} {successes:>4}/{len(seeds)} {successes / len(seeds):>5.0%} "
                f"{steps:6.1f} {time.perf_counter() - start:5.0f}"
            )
    print(f"best blind policy: {best}/{len(seeds)} ({best / len(seeds):.0%})")
    figure = f"best blind policy success, {len(seeds)} seeds (vs the expert)"
    return finish(args, [row(figure, best / len(seeds), expert_successes / len(seeds),
                             unit="success rate")])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())

"""Success of the algorithmic expert over seeds, with Gaussian noise on the executed action.

executed = clip(label + N(0, s^2 I)) for each noise level s; the label stays the expert's.
A study, no target: `--json PATH` writes each level's success rate (against the first level's)
as informational rows for benchmarks/run_all.py (bench_result.py).

    MUJOCO_GL=egl PYTHONPATH=src/hsr_sim .venv/bin/python benchmarks/expert_success.py \\
        --seeds 100 --noise 0 0.02 0.05 0.1 0.15 0.2 --jobs 2
"""

import argparse
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from bench_result import add_json_argument, finish, row

from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert, rollout


def evaluate(noise_std: float, seeds: list[int]) -> list[dict]:
    """Final info of one expert episode per seed."""
    with HsrClutterEnv() as env:
        expert = Expert(limits=env.action_limits)
        return [rollout(env, expert, seed, noise_std=noise_std)[1] for seed in seeds]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=100, help="number of seeds (default 100)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument(
        "--noise",
        type=float,
        nargs="+",
        default=[0.0, 0.02, 0.05, 0.1, 0.15, 0.2],
        help="noise standard deviations s (m/s and rad/s)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.jobs < 1:
        parser.error("--seeds and --jobs must be positive")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    chunks = [seeds[i :: args.jobs] for i in range(args.jobs)]
    rows = []
    print(f"{'noise s':>8} {'success':>8} {'visible':>8} {'clear':>8} {'steps':>6} {'p95':>5}")
    context = multiprocessing.get_context("spawn")  # one fresh GL context per worker
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=context) as pool:
        for noise_std in args.noise:
            start = time.perf_counter()
            infos = [
                i for part in pool.map(evaluate, [noise_std] * len(chunks), chunks) for i in part
            ]
            rate = {
                key: np.mean([info[key] for info in infos])
                for key in ("success", "goal_visible", "path_clear")
            }
            steps = [info["step"] for info in infos if info["success"]]
            mean_steps = np.mean(steps) if steps else float("nan")
            p95 = np.percentile(steps, 95) if steps else float("nan")
            print(
                f"{noise_std:8.3f} {rate['success']:8.1%} {rate['goal_visible']:8.1%}"
                f" {rate['path_clear']:8.1%} {mean_steps:6.1f} {p95:5.0f}"
                f"   ({len(infos)} seeds, {time.perf_counter() - start:.0f} s)",
                flush=True,
            )
            baseline = rows[0]["measured"] if rows else None
            rows.append(row(f"expert success, noise s={noise_std:g}, {len(infos)} seeds "
                            f"(vs s={args.noise[0]:g})", rate["success"], baseline,
                            unit="success rate"))  # fmt: skip
    return finish(args, rows)


if __name__ == "__main__":
    raise SystemExit(main())

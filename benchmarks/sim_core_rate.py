"""Rates of the simulation core: bare physics, renders, env.step, expert, reset.

No target: context for sim_rate.py (where the core loop's time goes). `--json PATH` writes
them as informational rows for benchmarks/run_all.py (bench_result.py).

MUJOCO_GL=egl PYTHONPATH=src/hsr_sim .venv/bin/python benchmarks/sim_core_rate.py
"""

import argparse
import time

import numpy as np
from bench_result import add_json_argument, finish, row

from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert


def rate(function, repeats: int) -> float:
    """Calls per second of `function`."""
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return repeats / (time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--width", type=int, default=128)
    parser.add_argument("--height", type=int, default=128)
    parser.add_argument("--steps", type=int, default=300, help="control steps per measurement")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    with HsrClutterEnv(image_width=args.width, image_height=args.height) as env:
        expert = Expert(limits=env.action_limits)
        observation = env.reset(0)
        label = expert.act(observation.base_pose, observation.object_poses)
        substeps = env.physics_substeps
        rows = {
            "physics only (control steps/s)": rate(
                lambda: env.physics.step(label, substeps), args.steps
            ),
            "RGB render (frames/s)": rate(env.camera.rgb, args.steps),
            "segmentation render (frames/s)": rate(env.camera.goal_pixels, args.steps),
            "expert.act (calls/s)": rate(
                lambda: expert.act(observation.base_pose, observation.object_poses), args.steps
            ),
            "reset (episodes/s)": rate(lambda: env.reset(1), 20),
        }
        # The stepping loop as a collector drives it: expert label in, env.step out.
        steps, start = 0, time.perf_counter()
        for seed in range(100):
            observation = env.reset(seed)
            while steps < args.steps:
                label = expert.act(observation.base_pose, observation.object_poses)
                observation, info = env.step(label)
                steps += 1
                if info["done"]:
                    break
            if steps >= args.steps:
                break
        loop = steps / (time.perf_counter() - start)
        step_only = rate(
            lambda: env.step(np.zeros(3)) if not env.info["done"] else env.reset(0), args.steps
        )
    rows["env.step: physics + RGB + segmentation (steps/s)"] = step_only
    rows["expert + env.step loop, resets included (steps/s)"] = loop
    print(f"image {args.width}x{args.height}, {substeps} physics substeps per control step")
    for name, value in rows.items():
        print(f"{name:55s} {value:8.1f}")
    size = f"{args.width}x{args.height}"
    rows = [row(f"sim core: {name.split(' (')[0]}, {size}", value, unit=name.split(" (")[1][:-1])
            for name, value in rows.items()]  # fmt: skip
    return finish(args, rows)


if __name__ == "__main__":
    raise SystemExit(main())

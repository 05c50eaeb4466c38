"""Steps/s of sb3-contrib's ARS against this package's plain ARS loop, same budget, one core.

Both: Hopper-v5, linear policy, V2-t settings N=8, b=4, step 0.01, noise 0.025, alive bonus
removed; sb3-contrib's observation normalisation through VecNormalize (as rl-zoo does for ARS).
Run:  OMP_NUM_THREADS=1 nice -n 19 python docs/results/locomotion/ars_speed.py [STEPS]
"""

import json
import sys
import time

import torch

torch.set_num_threads(1)

import gymnasium as gym  # noqa: E402
from sb3_contrib import ARS  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from dart_locomotion.ars import ARSConfig, ARSTrainer  # noqa: E402


def plain(steps: int) -> dict:
    trainer = ARSTrainer(ARSConfig(env="hopper", max_steps=steps, eval_every=10**9))
    t0 = time.perf_counter()
    trainer.train(log=lambda _: None)
    seconds = time.perf_counter() - t0
    return {
        "steps": trainer.steps,
        "seconds": seconds,
        "steps_per_s": trainer.steps / seconds,
        "return": trainer.evaluate(5),
    }


def sb3(steps: int) -> dict:
    env = VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5")]), norm_reward=False)
    model = ARS(
        "LinearPolicy",
        env,
        n_delta=8,
        n_top=4,
        learning_rate=0.01,
        delta_std=0.025,
        alive_bonus_offset=-1.0,
        seed=0,
        device="cpu",
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - t0
    return {
        "steps": int(model.num_timesteps),
        "seconds": seconds,
        "steps_per_s": model.num_timesteps / seconds,
    }


if __name__ == "__main__":
    budget = int(sys.argv[1]) if len(sys.argv) > 1 else 50_000
    result = {}
    for name, run in (("plain", plain), ("sb3_contrib", sb3), ("plain_again", plain)):
        result[name] = run(budget)
        print(name, json.dumps(result[name]), flush=True)
    print(json.dumps(result, indent=2))

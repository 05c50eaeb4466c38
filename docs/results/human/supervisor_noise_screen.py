"""Screen: does more injected noise hurt a slower supervisor more than a fast one?

One process, no ROS: the HSR world, the expert seen through hsr_sim.human.PersonModel, the
injector's own Gaussian noise model, 10 Hz, horizon 300 (the session's default). It measures
the demonstrations themselves (success and length of the supervisor's executed episodes),
not a learned policy. Noise levels: none, and diagonal Sigmas with the standard deviations of
3 and 6 x Sigma_hat_1 of the HSR study (about 0.18 and 0.25 m/s on vx; the same on vy and wz).

    python docs/results/human/supervisor_noise_screen.py --seeds 30
"""

import argparse
import time

import numpy as np

from dart_interface.actions import limits
from dart_teleop.noise import NoiseConfig, make_noise_model
from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert
from hsr_sim.human import PersonModel

SUPERVISORS = {  # reaction delay s, update rate Hz, imprecision
    "fast (0.1 s, 5 Hz, 5%)": (0.1, 5.0, 0.05),
    "person (0.25 s, 2 Hz, 10%)": (0.25, 2.0, 0.1),
}
NOISE = {"none": 0.0, "alpha 3": 0.18**2, "alpha 6": 2 * 0.18**2}


def run(person_figures, variance, seeds, horizon):
    env = HsrClutterEnv(image_width=16, image_height=16, horizon=horizon)
    model = make_noise_model(NoiseConfig(mode="gaussian", sigma=np.eye(3) * variance,
                                         limits=limits()))  # fmt: skip
    wins, steps = 0, []
    for seed in seeds:
        obs, expert = env.reset(seed), Expert()
        person = PersonModel(*person_figures, seed=seed)
        rng = np.random.default_rng(seed + 77)
        while True:
            command = person.observe(obs.time, expert.act(obs.base_pose, obs.object_poses))
            if variance and command.any():  # the injector leaves a zero label alone
                command = model(command, rng)
            obs, info = env.step(command)
            if info["done"]:
                break
        wins += info["success"]
        steps.append(info["step"])
    return wins, float(np.mean(steps))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=30)
    p.add_argument("--horizon", type=int, default=300)
    args = p.parse_args()
    seeds = range(args.seeds)
    print(f"| supervisor | noise | success of {args.seeds} | mean steps |\n|---|---|---|---|")
    for name, figures in SUPERVISORS.items():
        for label, variance in NOISE.items():
            start = time.monotonic()
            wins, steps = run(figures, variance, seeds, args.horizon)
            took = time.monotonic() - start
            print(f"| {name} | {label} | {wins} | {steps:.0f} |  <!-- {took:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()

"""CPU seconds of one protocol fit (2 x 64 MLP, 2,000 full-batch Adam steps) on Humanoid-sized
data (376 inputs, 17 outputs) at several sizes, to size the Humanoid protocol's DAgger.

    source launch_scripts/env.sh
    python docs/results/locomotion/humanoid_fit_cost.py   # output: humanoid_fit_cost.txt
"""

import numpy as np
import torch

from dart_locomotion.learner import FitConfig, fit_policy

torch.set_num_threads(1)
rng = np.random.default_rng(0)
limits = np.full(17, 0.4)
for n in (500, 2500, 5000, 10000):
    x, y = rng.normal(size=(n, 376)), rng.uniform(-0.4, 0.4, size=(n, 17))
    _, cpu = fit_policy(x, y, limits, FitConfig(), seed=0)
    print(f"pairs {n:6d}: {cpu:6.1f} CPU s per fit", flush=True)

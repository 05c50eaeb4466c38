"""Screen learner settings on one fixed data set: 40 clean demos (top speed 0.12), 5 val."""

import json
import sys
import time
from pathlib import Path

import numpy as np

from dart_bringup.config import load_profile, seeds_of, start_seeds
from dart_bringup.evaluate import evaluate_model
from dart_bringup.pretrain import ensure_trunk
from dart_bringup.screen import collect
from dart_bringup.supervisor import Supervisor
from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.offline import learner_config
from dart_trainer.training import TrainConfig, fit
from hsr_sim.env import HsrClutterEnv

prof = load_profile("paper")
trunk = ensure_trunk("default")
data_seed = int(sys.argv[1])
variants = {
    "base": {},
    "freeze": {"freeze_trunk": True},
    "nostop15": {"patience": None, "epochs": 15},
    "pose": {"pose": True},
    "lr3e-4": {"learning_rate": 3e-4},
}
out = {}
with HsrClutterEnv(horizon=150) as env:

    def sup(ph):
        return Supervisor(prof, env.action_limits, seeds_of(data_seed, ph))

    clean = make_noise_model(NoiseConfig(mode="none"))
    rng = np.random.default_rng(0)
    d = collect(env, sup("initial"), start_seeds(data_seed, "initial", 40), clean, rng)
    dv = collect(env, sup("val"), start_seeds(data_seed, "val", 5), clean, rng)
    evals = start_seeds(data_seed, "eval", 50)
    for fit_seed in (0, 1):
        for name, v in variants.items():
            v = dict(v)
            pose = v.pop("pose", False)
            cfg = TrainConfig(
                **{"epochs": 30, "seed": fit_seed, "progress": False, "val_fraction": 0.0, **v}
            )
            t = time.process_time()
            m, rep = fit(
                d.images,
                d.labels,
                d.episodes,
                cfg,
                learner_config(trunk, pose, d.images),
                poses=d.poses,
                val=(dv.images, dv.labels, dv.poses),
            )
            cpu = time.process_time() - t
            e = evaluate_model(m, evals, env=env, expert=sup("eval").expert)
            out[f"{name}/fit{fit_seed}"] = dict(
                success=e.successes,
                best=rep.best_epoch + 1,
                run=rep.epochs_run,
                val=rep.best_val_loss,
                robot=e.robot_loss,
                cpu=cpu,
            )
            print(name, fit_seed, out[f"{name}/fit{fit_seed}"], flush=True)
Path(f"docs/results/hsr_power/learner-screen-data{data_seed}.json").write_text(
    json.dumps(out, indent=1)
)

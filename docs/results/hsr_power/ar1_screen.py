"""Screen: DART alpha=3 with noise temporally correlated like the learner's own errors
(AR(1), rho_hat from the held-out demonstrations, stationary covariance alpha Sigma_hat).
Same seeds, starts, round-1 fit and Sigma_hat as the hsr_power screens; compare with their
BC and DART (white) per seed."""

import json
import sys
from pathlib import Path

import numpy as np

from dart_bringup.config import load_profile, seeds_of, start_seeds
from dart_bringup.evaluate import evaluate_model
from dart_bringup.pretrain import ensure_trunk
from dart_bringup.screen import collect, fit_demos
from dart_bringup.supervisor import Supervisor, labelling_expert
from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.dart_math import estimate_sigma, realised_covariance
from dart_trainer.offline import learner_config
from dart_trainer.training import TrainConfig, fit, predict, split_episodes
from hsr_sim.env import HsrClutterEnv

cfg_path, seed, rho_override = (
    sys.argv[1],
    int(sys.argv[2]),
    (float(sys.argv[3]) if len(sys.argv) > 3 else None),
)
profile = load_profile("paper", cfg_path)
trunk = ensure_trunk(profile.trunk)
config = TrainConfig(epochs=profile.epochs, seed=seed, progress=False, patience=5, val_fraction=0.0)


class AR1:
    def __init__(self, sigma, rho, limits):
        self.L = np.linalg.cholesky(sigma + 1e-12 * np.eye(3))
        self.rho = rho
        self.limits = limits
        self.e = None

    def reset(self):
        self.e = None

    def __call__(self, label, rng, robot=None):
        z = self.L @ rng.standard_normal(3)
        self.e = z if self.e is None else self.rho * self.e + np.sqrt(1 - self.rho**2) * z
        return np.clip(label + self.e, -self.limits, self.limits)


class Resetting:
    def __init__(self, sup, noise):
        self.sup, self.noise = sup, noise

    def reset(self):
        self.sup.reset()
        self.noise.reset()

    def __call__(self, o):
        return self.sup(o)


with HsrClutterEnv(horizon=profile.horizon) as env:

    def sup(ph):
        return Supervisor(profile, env.action_limits, seeds_of(seed, ph))

    clean = make_noise_model(NoiseConfig(mode="none"))
    rng = np.random.default_rng(seed)
    d0 = collect(
        env, sup("initial"), start_seeds(seed, "initial", profile.demos_initial), clean, rng
    )
    dv = collect(env, sup("val"), start_seeds(seed, "val", profile.demos_val), clean, rng)
    val = (dv.images, dv.labels, dv.poses)
    fit_ids, heldout = split_episodes(np.unique(d0.episodes), 0.2, seed + 1)
    mask = np.isin(d0.episodes, fit_ids)
    model, _ = fit(
        d0.images[mask],
        d0.labels[mask],
        d0.episodes[mask],
        config,
        learner_config(trunk, profile.pose_input, d0.images[mask]),
        poses=d0.poses[mask],
        val=val,
    )
    pairs = [
        (predict(model, d0.images[r], poses=d0.poses[r]), d0.labels[r])
        for r in (d0.episodes == k for k in heldout)
    ]
    sigma_hat = estimate_sigma(pairs)
    errs = [predicted - label for predicted, label in pairs]
    num = sum((e[1:] * e[:-1]).sum(0) for e in errs)
    den = sum((e[:-1] ** 2).sum(0) for e in errs)
    rho_axes = num / den
    rho = float(np.clip(np.mean(rho_axes), 0, 0.99)) if rho_override is None else rho_override
    print(
        f"[seed {seed}] Sigma_hat std {np.sqrt(np.diag(sigma_hat)).round(3).tolist()} "
        f"rho per axis {rho_axes.round(2).tolist()} -> {rho:.2f}",
        flush=True,
    )
    noise = AR1(3 * sigma_hat, rho, env.action_limits)
    d1 = collect(
        env,
        Resetting(sup("more"), noise),
        start_seeds(seed, "more", profile.demos_more),
        noise,
        np.random.default_rng([seed, 7]),
    )
    model, report = fit_demos(d0, d1, profile, config, trunk, val)
    ev = evaluate_model(
        model,
        start_seeds(seed, "eval", profile.evaluations),
        env=env,
        expert=labelling_expert(profile, env.action_limits),
    )
    frac = np.trace(realised_covariance(d1.labels, d1.executed)) / np.trace(3 * sigma_hat)
    out = dict(
        seed=seed,
        rho=rho,
        rho_axes=rho_axes.tolist(),
        successes=ev.successes,
        evaluations=profile.evaluations,
        supervisor_successes=d1.successes,
        robot_loss=ev.robot_loss,
        best_epoch=report.best_epoch,
        realised_fraction=float(frac),
        eval_starts=ev.starts,
        sigma_hat=sigma_hat.tolist(),
    )
    print(
        f"[seed {seed}] DART AR(1) rho {rho:.2f}: {ev.successes}/{profile.evaluations}, "
        f"supervisor {d1.successes}/{profile.demos_more}, robot {ev.robot_loss:.4f}, "
        f"best epoch {report.best_epoch + 1}, realised {frac:.0%}",
        flush=True,
    )
    name = cfg_path.rsplit("/", 1)[-1].removesuffix(".yaml")
    Path(f"docs/results/hsr_power/{name}_ar1-{seed}.json").write_text(json.dumps(out, indent=1))

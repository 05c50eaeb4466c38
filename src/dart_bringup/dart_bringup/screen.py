"""Screen sim and learner settings for the BC-vs-DART protocol in one process, without ROS.

The same cores as the experiment (the env, the expert, the injector's noise models, the
trainer, the DART estimate), the same profiles, methods and start seeds
(dart_bringup.config), in a plain loop: N0 clean demonstrations, a fit on ~80% of them,
Sigma_hat_1 on the rest, N1 more with each method's noise, a fit on all, evaluation from
held-out start seeds. About 2 minutes per seed at the paper's size, against ~15 through the
graph: use it to choose settings, then confirm with `experiment --profile paper`. DAgger
needs the policy in the loop and stays with the experiment.

    ros2 run dart_bringup screen --seeds 0 1 2 --methods bc dart3 dart6 --horizon 120
"""

import argparse
import json
import time

import numpy as np

from dart_bringup.config import METHODS, ConfigError, Method, load_profile, start_seeds
from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.dart_math import estimate_sigma
from dart_trainer.stats import wilson_interval
from dart_trainer.training import TrainConfig, fit, predict, split_episodes
from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert

IN_PROCESS = [m.id for m in METHODS if not m.needs_policy]


def collect(env, expert, seeds, noise, rng):
    """Images, clean labels, episode index and supervisor successes of noisy demos."""
    images, labels, episodes, successes = [], [], [], 0
    for k, seed in enumerate(seeds):
        observation = env.reset(seed)
        while True:
            label = expert.act(observation.base_pose, observation.object_poses)
            images.append(observation.image.copy())
            labels.append(label)
            episodes.append(k)
            observation, info = env.step(noise(label, rng))
            if info["done"]:
                successes += info["success"]
                break
    return np.stack(images), np.array(labels), np.array(episodes), successes


def evaluate(env, expert, model, seeds) -> tuple[int, float]:
    """(successes, mean squared error against the expert on the policy's own states)."""
    successes, errors = 0, []
    for seed in seeds:
        observation = env.reset(seed)
        while True:
            action = predict(model, observation.image[None])[0]
            errors.append(action - expert.act(observation.base_pose, observation.object_poses))
            observation, info = env.step(action)
            if info["done"]:
                successes += info["success"]
                break
    return successes, float(np.mean(np.square(errors)))


def noise_for(method: Method, sigma_hat: np.ndarray):
    """The noise model of `method` given Sigma_hat_1, as the injector would build it."""
    sigma = np.reshape(method.sigma(sigma_hat), (3, 3))
    return make_noise_model(NoiseConfig(mode=method.mode, sigma=sigma))


def screen_methods(ids) -> list[Method]:
    """The registered methods of `ids` that run in one process; ConfigError otherwise."""
    methods = METHODS.select(ids)
    if needs := [m.id for m in methods if m.needs_policy]:
        raise ConfigError(f"methods {needs} need the policy in the loop: run them with "
                          f"experiment; here: {IN_PROCESS}")  # fmt: skip
    return methods


def screen_seed(args, profile, methods: list[Method], seed: int) -> dict:
    """One experiment seed of the protocol: Sigma_hat_1 and each method's numbers."""
    starts = {
        "initial": start_seeds(seed, "initial", profile.demos_initial),
        "more": start_seeds(seed, "more", profile.demos_more),
        "eval": start_seeds(seed, "eval", profile.evaluations),
    }
    config = TrainConfig(
        epochs=profile.epochs,
        seed=seed,
        progress=False,
        patience=args.patience or None,
        val_fraction=args.val_fraction,
        augment_shift=args.augment_shift,
    )
    with HsrClutterEnv(
        image_width=args.image_size,
        image_height=args.image_size,
        horizon=profile.horizon,
        control_rate_hz=args.rate,
        physics_substeps=max(1, round(200 / args.rate)),  # the physics step stays 5 ms
    ) as env:
        expert = Expert(limits=env.action_limits)
        clean = make_noise_model(NoiseConfig(mode="none"))
        i0, l0, e0, _ = collect(env, expert, starts["initial"], clean, np.random.default_rng(seed))
        fit_ids, heldout = split_episodes(np.unique(e0), 0.2, seed + 1)
        mask = np.isin(e0, fit_ids)
        model, _ = fit(i0[mask], l0[mask], e0[mask], config)
        sigma_hat = estimate_sigma([(predict(model, i0[e0 == k]), l0[e0 == k]) for k in heldout])
        out = {"seed": seed, "sigma_hat_std": np.sqrt(np.diag(sigma_hat)).tolist(), "methods": {}}
        print(f"[seed {seed}] Sigma_hat_1 std {np.sqrt(np.diag(sigma_hat)).round(3).tolist()}")
        for method in methods:
            i1, l1, e1, supervised = collect(
                env,
                expert,
                starts["more"],
                noise_for(method, sigma_hat),
                np.random.default_rng([seed, 7]),
            )
            model, report = fit(
                np.concatenate([i0, i1]),
                np.concatenate([l0, l1]),
                np.concatenate([e0, e1 + profile.demos_initial]),
                config,
            )
            successes, robot_loss = evaluate(env, expert, model, starts["eval"])
            # As the experiment: the validation loss, or the training loss without validation.
            sup_loss = report.best_val_loss
            sup_loss = report.train_loss[report.best_epoch] if sup_loss is None else sup_loss
            out["methods"][method.id] = {
                "successes": successes,
                "supervisor_successes": supervised,
                "supervisor_loss": sup_loss,
                "robot_loss": robot_loss,
                "best_epoch": report.best_epoch,
                "epochs_run": report.epochs_run,
            }
            print(f"[seed {seed}] {method.label}: {successes}/{profile.evaluations}, "
                  f"supervisor {supervised}/{profile.demos_more}, loss sup. {sup_loss:.4f} / "
                  f"robot {robot_loss:.4f}, best epoch {report.best_epoch + 1} of "
                  f"{report.epochs_run}", flush=True)  # fmt: skip
    return out


# Flags that override a profile field, for quick screens without a YAML file.
OVERRIDES = {
    "seeds": "seeds",
    "n0": "demos_initial",
    "n1": "demos_more",
    "evaluations": "evaluations",
    "epochs": "epochs",
    "horizon": "horizon",
}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="screen", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add = p.add_argument
    add("--profile", default="paper", help="the profile the sizes come from (default paper)")
    add("--config", metavar="YAML", help="a YAML of profile fields laid over --profile")
    add("--seeds", type=int, nargs="+", help="experiment seeds (default: the profile's)")
    add("--methods", nargs="+", default=["bc", "dart3", "dart6"],
        help=f"method ids, of {IN_PROCESS} (default bc dart3 dart6)")  # fmt: skip
    add("--n0", type=int, help="clean demonstrations (default: the profile's demos_initial)")
    add("--n1", type=int, help="more, with the method's noise (default: demos_more)")
    add("--evaluations", type=int, help="evaluation starts (default: the profile's)")
    add("--epochs", type=int, help="most training epochs (default: the profile's)")
    add("--horizon", type=int, help="steps per episode (default: the profile's)")
    add("--patience", type=int, default=5, help="early stopping, epochs; 0: none")
    add("--val-fraction", type=float, default=0.2,
        help="validation episodes; 0: keep the last epoch")  # fmt: skip
    add("--augment-shift", type=int, default=0, help="random shift, pixels")
    add("--rate", type=float, default=10.0, help="control rate, Hz")
    add("--image-size", type=int, default=128, help="camera image height and width, pixels")
    add("--out", help="write the results as JSON here")
    return p


def main(argv=None) -> int:
    parser_ = parser()
    args = parser_.parse_args(argv)
    overrides = {f: getattr(args, a) for a, f in OVERRIDES.items() if getattr(args, a) is not None}
    try:  # refuse a bad setting before any episode is run
        profile = load_profile(args.profile, args.config).override(overrides, source="flags")
        methods = screen_methods(args.methods)
        if profile.supervisor != "algorithmic":
            raise ConfigError(f"supervisor {profile.supervisor!r}: the screen runs the "
                              "algorithmic expert only; run the graph experiment")  # fmt: skip
    except ConfigError as err:
        parser_.error(str(err))
    start = time.monotonic()
    runs = [screen_seed(args, profile, methods, seed) for seed in profile.seeds]
    print(f"\n{vars(args)}\n{profile}\n{'method':<16} {'success':>10} {'95% interval':>14}")
    for method in methods:
        k = sum(r["methods"][method.id]["successes"] for r in runs)
        n = profile.evaluations * len(runs)
        low, high = wilson_interval(k, n)
        print(f"{method.label:<16} {k:>4}/{n:<4} {k / n:4.0%}  [{low:.0%}, {high:.0%}]")
    print(f"{time.monotonic() - start:.0f} s")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"args": vars(args), "profile": profile.to_dict(), "runs": runs}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

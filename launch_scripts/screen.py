"""Screen sim and learner settings for the BC-vs-DART protocol in one process, without ROS.

The same cores as `experiment.py` (the env, the expert, the injector's noise models, the
trainer, the DART estimate) in a plain loop: N0 clean demonstrations, a fit on ~80% of them,
Sigma_hat_1 on the rest, N1 more with each method's noise, a fit on all, evaluation from
held-out start seeds. About 2 minutes per seed at the paper's size, against ~15 through the
graph: use it to choose settings, then confirm with `experiment.py --profile paper`.
DAgger needs the policy in the loop and stays with experiment.py.

    python launch_scripts/screen.py --seeds 0 1 2 --methods bc dart3 dart6 --horizon 120
"""

import argparse
import json
import time

import numpy as np

from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.dart_math import estimate_sigma, relative_alpha, scale_sigma
from dart_trainer.stats import wilson_interval
from dart_trainer.training import TrainConfig, fit, predict, split_episodes
from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import Expert

SEED_BLOCKS = {"initial": 0, "more": 100, "eval": 500}  # disjoint start seeds, as experiment.py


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


def noise_for(method: str, sigma_hat: np.ndarray, horizon: float):
    """bc; dartK: relative alpha K (K Sigma_hat_1); isoS: isotropic, std S per axis."""
    if method == "bc":
        return make_noise_model(NoiseConfig(mode="none"))
    kind, number = next(((k, method[len(k) :]) for k in ("dart", "iso") if method.startswith(k)),
                        (None, ""))  # fmt: skip
    try:
        value = float(number)
    except ValueError:
        value = -1.0
    if kind is None or not value >= 0:
        raise ValueError(f"method must be bc, dart<multiple> or iso<std>; got {method!r}")
    if kind == "dart":
        sigma = scale_sigma(sigma_hat, relative_alpha(value, sigma_hat, horizon), horizon)
    else:
        sigma = value**2 * np.eye(3)
    return make_noise_model(NoiseConfig(mode="gaussian", sigma=sigma))


def screen_seed(args, seed: int) -> dict:
    starts = {k: [1000 * seed + v + i for i in range(n)] for k, v, n in (
        ("initial", SEED_BLOCKS["initial"], args.n0),
        ("more", SEED_BLOCKS["more"], args.n1),
        ("eval", SEED_BLOCKS["eval"], args.evaluations),
    )}  # fmt: skip
    config = TrainConfig(
        epochs=args.epochs,
        seed=seed,
        progress=False,
        patience=args.patience or None,
        val_fraction=args.val_fraction,
        augment_shift=args.augment_shift,
    )
    with HsrClutterEnv(
        image_width=args.image_size,
        image_height=args.image_size,
        horizon=args.horizon,
        control_rate_hz=args.rate,
        physics_substeps=max(1, round(200 / args.rate)),  # the physics step stays 5 ms
    ) as env:
        expert = Expert(limits=env.action_limits)
        clean = make_noise_model(NoiseConfig(mode="none"))
        i0, l0, e0, _ = collect(env, expert, starts["initial"], clean, np.random.default_rng(seed))
        fit_ids, heldout = split_episodes(np.unique(e0), 0.2, seed + 1)
        mask = np.isin(e0, fit_ids)
        model, _ = fit(i0[mask], l0[mask], e0[mask], config)
        pairs = [(predict(model, i0[e0 == k]), l0[e0 == k]) for k in heldout]
        sigma_hat = estimate_sigma(pairs)
        horizon = float(np.mean([len(p) for p, _ in pairs]))
        out = {"seed": seed, "sigma_hat_std": np.sqrt(np.diag(sigma_hat)).tolist(), "methods": {}}
        print(f"[seed {seed}] Sigma_hat_1 std {np.sqrt(np.diag(sigma_hat)).round(3).tolist()}")
        for method in args.methods:
            noise = noise_for(method, sigma_hat, horizon)
            i1, l1, e1, supervised = collect(
                env, expert, starts["more"], noise, np.random.default_rng([seed, 7])
            )
            model, report = fit(
                np.concatenate([i0, i1]),
                np.concatenate([l0, l1]),
                np.concatenate([e0, e1 + args.n0]),
                config,
            )
            successes, robot_loss = evaluate(env, expert, model, starts["eval"])
            # As experiment.py: the validation loss, or the training loss without validation.
            sup_loss = report.best_val_loss
            sup_loss = report.train_loss[report.best_epoch] if sup_loss is None else sup_loss
            out["methods"][method] = {
                "successes": successes,
                "supervisor_successes": supervised,
                "supervisor_loss": sup_loss,
                "robot_loss": robot_loss,
                "best_epoch": report.best_epoch,
                "epochs_run": report.epochs_run,
            }
            print(f"[seed {seed}] {method}: {successes}/{args.evaluations}, supervisor "
                  f"{supervised}/{args.n1}, loss sup. {sup_loss:.4f} / robot "
                  f"{robot_loss:.4f}, best epoch {report.best_epoch + 1} of {report.epochs_run}",
                  flush=True)  # fmt: skip
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--methods", nargs="+", default=["bc", "dart3", "dart6"])
    parser.add_argument("--n0", type=int, default=10, help="clean demonstrations")
    parser.add_argument("--n1", type=int, default=30, help="more, with the method's noise")
    parser.add_argument("--evaluations", type=int, default=20)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--patience", type=int, default=5, help="early stopping; 0: none")
    parser.add_argument(
        "--val-fraction",
        type=float,
        default=0.2,
        help="validation episodes; 0: keep the last epoch",
    )
    parser.add_argument("--augment-shift", type=int, default=0, help="random shift, pixels")
    parser.add_argument("--horizon", type=int, default=120)
    parser.add_argument("--rate", type=float, default=10.0, help="control rate, Hz")
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--out", help="write the results as JSON here")
    args = parser.parse_args(argv)
    for method in args.methods:  # refuse a bad name before any episode is run
        try:
            noise_for(method, np.eye(3), 1.0)
        except ValueError as err:
            parser.error(str(err))
    start = time.monotonic()
    runs = [screen_seed(args, seed) for seed in args.seeds]
    print(f"\n{vars(args)}\n{'method':<8} {'success':>10} {'95% interval':>14}")
    for method in args.methods:
        k = sum(r["methods"][method]["successes"] for r in runs)
        n = args.evaluations * len(runs)
        low, high = wilson_interval(k, n)
        print(f"{method:<8} {k:>4}/{n:<4} {k / n:4.0%}  [{low:.0%}, {high:.0%}]")
    print(f"{time.monotonic() - start:.0f} s")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"args": vars(args), "runs": runs}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

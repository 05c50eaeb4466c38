"""Screen sim and learner settings for the BC-vs-DART protocol in one process, without ROS.

The same cores as the experiment (the env, the expert, the injector's noise models, the
trainer, the DART estimate), the same profiles, methods and start seeds
(dart_bringup.config), in a plain loop: N0 clean demonstrations and `demos_val` for early
stopping, a fit on ~80% of the N0, Sigma_hat_1 on the rest, N1 more with each method's noise,
a fit on all N0 + N1, evaluation from held-out start seeds. The supervisor is the profile's:
the expert, or the simulated human watching it (`supervisor: simulated`, PersonModel with the
graph's seeding). Each method reports the noise its demonstrations realised after the clip
beside the one it intended. About 2 minutes per seed at the paper's size, against ~15 through the
graph: use it to choose settings, then confirm with `experiment --profile paper`. DAgger and
DAgger-B (beta=0.5) run the policy in the loop as the injector's dagger mode does; DAgger refits
on everything so far after every demonstration (from scratch, as the trainer node does),
DAgger-B keeps the round-1 policy. Every method reports its fits' CPU seconds.

    ros2 run dart_bringup screen --seeds 0 1 2 --methods bc dart3 dart6 --horizon 120
"""

import argparse
import json
import time
from dataclasses import dataclass

import numpy as np

from dart_bringup.config import (
    METHODS,
    ConfigError,
    Method,
    load_profile,
    seeds_of,
    start_seeds,
)
from dart_bringup.evaluate import evaluate_model
from dart_bringup.pretrain import ensure_trunk
from dart_bringup.supervisor import SCREEN_PARAMS, Supervisor, labelling_expert
from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.dart_math import estimate_sigma, realised_covariance
from dart_trainer.offline import learner_config
from dart_trainer.stats import wilson_interval
from dart_trainer.training import TrainConfig, fit, predict, split_episodes
from hsr_sim.env import HsrClutterEnv

IN_PROCESS = [m.id for m in METHODS]


@dataclass
class Demos:
    """Demonstrations as the recorder would keep them: per frame the image, the clean label,
    the executed command, the episode index and the base pose; and the supervisor's
    successes."""

    images: np.ndarray
    labels: np.ndarray
    executed: np.ndarray
    episodes: np.ndarray
    poses: np.ndarray
    successes: int
    collect_cpu_s: float = 0.0  # CPU seconds collecting them (after_episode's excluded)


def fit_demos(first: Demos, more: Demos, profile, config, trunk: str, val):
    """fit() on every demonstration so far: the N0 ones and a method's, numbered on after them."""
    images = np.concatenate([first.images, more.images])
    return fit(
        images,
        np.concatenate([first.labels, more.labels]),
        np.concatenate([first.episodes, more.episodes + profile.demos_initial]),
        config,
        learner_config(trunk, profile.pose_input, images),
        poses=np.concatenate([first.poses, more.poses]),
        val=val,
    )


def collect(env, supervisor, seeds, noise, rng, *, policy=None, after_episode=None) -> Demos:
    """Demonstrations from `seeds`, executing `noise(label, rng, robot)` instead of each label,
    `robot` being `policy(observation)` (DAgger's robot command; None without a policy).
    `after_episode(demos_so_far)` runs after each demonstration (DAgger's retrain)."""
    images, labels, executed, episodes, poses, successes = [], [], [], [], [], 0
    start, elsewhere = time.process_time(), 0.0

    def demos() -> Demos:
        return Demos(np.stack(images), np.array(labels), np.array(executed), np.array(episodes),
                     np.array(poses), successes,
                     time.process_time() - start - elsewhere)  # fmt: skip

    for k, seed in enumerate(seeds):
        observation = env.reset(seed)
        supervisor.reset()
        while True:
            label = supervisor(observation)
            images.append(observation.image.copy())
            labels.append(label)
            episodes.append(k)
            poses.append(observation.base_pose.copy())
            robot = None if policy is None else policy(observation)
            executed.append(noise(label, rng, robot))
            observation, info = env.step(executed[-1])
            if info["done"]:
                successes += info["success"]
                break
        if after_episode is not None and k + 1 < len(seeds):
            before = time.process_time()
            after_episode(demos())
            elsewhere += time.process_time() - before
    return demos()


def noise_for(method: Method, sigma_hat: np.ndarray):
    """The noise model of `method` given Sigma_hat_1, as the injector would build it."""
    sigma = np.reshape(method.sigma(sigma_hat), (3, 3))
    return make_noise_model(NoiseConfig(mode=method.mode, sigma=sigma, beta=method.beta))


class PolicyInTheLoop:
    """DAgger's robot: called on an observation, the current policy's command, starting from
    the round-1 policy; `refit(demos_so_far)` replaces it by a fit on everything so far
    (DAgger after every demonstration; DAgger-B never refits)."""

    def __init__(self, round1, fit_on):
        self.model, self.fit_on, self.refits = round1, fit_on, 0

    def __call__(self, observation) -> np.ndarray:
        return predict(self.model, observation.image[None],
                       poses=observation.base_pose[None])[0]  # fmt: skip

    def refit(self, so_far: Demos) -> None:
        self.model, self.refits = self.fit_on(so_far)[0], self.refits + 1


def screen_methods(ids) -> list[Method]:
    """The methods of `ids` (registered, or dart<alpha>); ConfigError for an unknown one."""
    return METHODS.select(ids)


def screen_seed(args, profile, methods: list[Method], seed: int, trunk: str | None = None) -> dict:
    """One experiment seed of the protocol: Sigma_hat_1 and each method's numbers. `trunk`:
    the learner's trunk key as ensure_trunk resolved it (None: the profile's trunk, loaded)."""
    trunk = profile.trunk if trunk is None else trunk
    starts = {
        "initial": start_seeds(seed, "initial", profile.demos_initial),
        "more": start_seeds(seed, "more", profile.demos_more),
        "val": start_seeds(seed, "val", profile.demos_val),
        "eval": start_seeds(seed, "eval", profile.evaluations),
    }
    config = TrainConfig(
        epochs=profile.epochs,
        seed=seed,
        progress=False,
        patience=args.patience or None,
        val_fraction=0.0,  # early stopping on the validation demonstrations (demos_val) only
        augment_shift=args.augment_shift,
    )
    with HsrClutterEnv(
        image_width=args.image_size,
        image_height=args.image_size,
        horizon=profile.horizon,
        control_rate_hz=args.rate,
        physics_substeps=max(1, round(200 / args.rate)),  # the physics step stays 5 ms
    ) as env:

        def supervisor(phase):
            return Supervisor(profile, env.action_limits, seeds_of(seed, phase))

        clean = make_noise_model(NoiseConfig(mode="none"))
        rng = np.random.default_rng(seed)
        d0 = collect(env, supervisor("initial"), starts["initial"], clean, rng)
        val = None
        if profile.demos_val:  # early stopping only, as the experiment's val session
            dv = collect(env, supervisor("val"), starts["val"], clean, rng)
            val = (dv.images, dv.labels, dv.poses)
        fit_ids, heldout = split_episodes(np.unique(d0.episodes), 0.2, seed + 1)
        mask = np.isin(d0.episodes, fit_ids)
        learner = learner_config(trunk, profile.pose_input, d0.images[mask])
        cpu = time.process_time()
        model, _ = fit(d0.images[mask], d0.labels[mask], d0.episodes[mask], config, learner,
                       poses=d0.poses[mask], val=val)  # fmt: skip
        round1_cpu_s = time.process_time() - cpu
        round1 = model
        sigma_hat = estimate_sigma([
            (predict(model, d0.images[rows], poses=d0.poses[rows]), d0.labels[rows])
            for rows in (d0.episodes == k for k in heldout)
        ])  # fmt: skip
        out = {"seed": seed, "sigma_hat": sigma_hat.tolist(), "round1_cpu_s": round1_cpu_s,
               "methods": {}}  # fmt: skip

        def fit_on(more: Demos):
            return fit_demos(d0, more, profile, config, trunk, val)

        print(f"[seed {seed}] Sigma_hat_1 std {np.sqrt(np.diag(sigma_hat)).round(3).tolist()}")
        for method in methods:
            cpu, policy = time.process_time(), None
            if method.needs_policy:  # the robot's command: the current policy's
                policy = PolicyInTheLoop(round1, fit_on)
            refit = policy.refit if policy is not None and method.retrain == "every" else None
            d1 = collect(
                env,
                supervisor("more"),
                starts["more"],
                noise_for(method, sigma_hat),
                np.random.default_rng([seed, 7]),
                policy=policy,
                after_episode=refit,
            )
            model, report = fit_on(d1)
            # Fits only (round 1 shared, not counted): collection and evaluation excluded.
            fit_cpu_s = time.process_time() - cpu - d1.collect_cpu_s
            labeller = labelling_expert(profile, env.action_limits)
            evaluation = evaluate_model(model, starts["eval"], env=env, expert=labeller)
            successes, robot_loss = evaluation.successes, evaluation.robot_loss
            # As the experiment: the validation loss, or the training loss without validation.
            sup_loss = report.best_val_loss
            sup_loss = report.train_loss[report.best_epoch] if sup_loss is None else sup_loss
            intended = method.intended(sigma_hat)
            noise = realised_covariance(d1.labels, d1.executed)
            fraction = np.trace(noise) / np.trace(intended) if np.trace(intended) > 0 else None
            supervised = d1.successes
            out["methods"][method.id] = {
                "successes": successes,
                "fit_cpu_s": fit_cpu_s,
                "fits": 1 + (policy.refits if policy is not None else 0),
                "supervisor_successes": supervised,
                "supervisor_loss": sup_loss,
                "robot_loss": robot_loss,
                "best_epoch": report.best_epoch,
                "epochs_run": report.epochs_run,
                "sigma": np.reshape(method.sigma(sigma_hat), (3, 3)).tolist(),
                "sigma_intended": intended.tolist(),
                "sigma_realised": noise.tolist(),
                "realised_fraction": fraction,
                "eval_starts": evaluation.starts,
            }
            realised_text = "" if fraction is None else f", noise realised {fraction:.0%}"
            print(f"[seed {seed}] {method.label}: {successes}/{profile.evaluations}, "
                  f"supervisor {supervised}/{profile.demos_more}, loss sup. {sup_loss:.4f} / "
                  f"robot {robot_loss:.4f}, best epoch {report.best_epoch + 1} of "
                  f"{report.epochs_run}{realised_text}, fits {fit_cpu_s:.0f} CPU s",
                  flush=True)  # fmt: skip
    return out


# Flags that override a profile field, for quick screens without a YAML file.
OVERRIDES = {
    "seeds": "seeds",
    "n0": "demos_initial",
    "n1": "demos_more",
    "evaluations": "evaluations",
    "epochs": "epochs",
    "horizon": "horizon",
    "val": "demos_val",
    "trunk": "trunk",
    "pose_input": "pose_input",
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
        help=f"method ids, of {IN_PROCESS} or dart<alpha> (DART at that alpha: dart0p5) "
        "(default bc dart3 dart6)")  # fmt: skip
    add("--n0", type=int, help="clean demonstrations (default: the profile's demos_initial)")
    add("--n1", type=int, help="more, with the method's noise (default: demos_more)")
    add("--evaluations", type=int, help="evaluation starts (default: the profile's)")
    add("--epochs", type=int, help="most training epochs (default: the profile's)")
    add("--horizon", type=int, help="steps per episode (default: the profile's)")
    add("--patience", type=int, default=5, help="early stopping, epochs; 0: none")
    add("--val", type=int, help="validation demonstrations, early stopping only (default: "
        "the profile's demos_val; 0: none, every epoch)")  # fmt: skip
    add("--trunk", help="'default' or a cache key: the conv layers from a pretrained trunk "
        "(default: the profile's trunk)")  # fmt: skip
    add("--pose-input", action="store_const", const=True, help="the head sees the base pose")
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
        if unknown := sorted(set(profile.supervisor_params) - set(SCREEN_PARAMS)):
            raise ConfigError(f"supervisor_params {unknown}: the screen's supervisors take "
                              f"{list(SCREEN_PARAMS)}")  # fmt: skip
    except ConfigError as err:
        parser_.error(str(err))
    start = time.monotonic()
    try:  # once, before any episode: the default trunk is built here if it is missing
        trunk = ensure_trunk(profile.trunk)
    except ValueError as err:
        parser_.error(str(err))
    runs = [screen_seed(args, profile, methods, seed, trunk) for seed in profile.seeds]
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

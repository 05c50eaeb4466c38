"""The paper's grasping-in-clutter protocol (Sec. 5.2), end to end in simulation: `make run`.

For each seed: N0 demonstrations without noise (shared by all methods, as in the paper) and
`demos_val` more for early stopping only (never trained on); a fit on ~80% of the N0 and
Sigma_hat on the held-out rest; then per method N1 more demonstrations through the same graph,
differing only in the injector's mode, a fit on all N0 + N1, and an evaluation where the
policy alone drives the sim from start seeds disjoint from every training seed. Each method's
row reports the covariance its demonstrations realised (executed - label, after the clip)
beside the one it intended. The methods (config/methods.yaml): BC (no noise), DART alpha=3 and
alpha=6 (relative: 3 and 6 times Sigma_hat_1), isotropic (DART alpha=3's trace, no shape), DAgger
(beta=0.5, retrained by the trainer node after every demonstration) and DAgger-B (beta=0.5,
the round-1 policy throughout).

    ros2 run dart_bringup experiment --profile quick       # make run: minutes
    ros2 run dart_bringup experiment --profile paper       # 10 + 30 demos, 20 starts, 3 seeds
    ros2 run dart_bringup experiment --profile quick --config my.yaml   # some fields changed
    ros2 run dart_bringup experiment --profile paper --ray   # each (seed, method) a Ray task
    ros2 run dart_bringup experiment --profile paper --ray --methods bc --alphas 1 3 6 10

Writes runs/<timestamp>/ (relative to the working directory): results.json, report.md and
its plots (see report.py), data/ (every session), ckpt/ (every fit) and logs/ (every node).
"""

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dart_bringup.config import (
    METHODS,
    ConfigError,
    Method,
    Profile,
    alpha_method_id,
    load_profile,
    seeds_of,
)
from dart_bringup.driver import Driver, run_graph
from dart_bringup.evaluate import evaluate_checkpoint
from dart_bringup.graphs import (
    STOP_FIRST,
    SessionSpec,
    collection_graph,
    dagger_nodes,
    evaluation_graph,
    image_listeners,
    label_listeners,
    recorded_topics,
)
from dart_bringup.launch import free_domain
from dart_bringup.pretrain import ensure_trunk
from dart_bringup.report import write_report
from dart_bringup.supervisor import labelling_expert, top_speed
from dart_interface.manifest import read_manifest
from dart_trainer.dart_math import realised_covariance
from dart_trainer.dataset import load_session
from dart_trainer.offline import RoundResult, train_round
from dart_trainer.training import TrainConfig

ZERO_SIGMA = [0.0] * 9
EPISODE_TIMEOUT = 600.0  # s: one episode of the slowest phase on a loaded machine


@dataclass(frozen=True)
class SeedPhase:
    """A seed's shared phase, as its methods' units need it."""

    seed: int
    demos: int  # clean demonstrations (the validation ones are not trained on)
    collect_wall_s: float  # the clean and validation phases
    round1: RoundResult  # the first fit: its checkpoint and Sigma_hat_1


def set_threads(threads: int | None) -> None:
    """Compute threads of this process's torch and of every node it starts from now on (the
    trainer's fits, the policy's inference); None leaves torch's default. The results depend
    on it (floating-point sums in another order): the same count, the same numbers."""
    if threads is None:
        return
    import torch

    torch.set_num_threads(threads)
    os.environ["OMP_NUM_THREADS"] = str(threads)


class Experiment:
    """Runs the protocol's phases through the graph and collects one results row per method
    and seed in `results`."""

    def __init__(self, profile: Profile, out: Path, log=print):
        self.profile, self.out, self.log = profile, Path(out), log
        self.methods = METHODS.select(profile.methods)
        self.results = []
        # The profile's trunk as a cache key, built here if it is the missing default: every
        # fit of the run, the trainer node's included, then only loads it.
        self.trunk = ensure_trunk(profile.trunk)

    def session(self, name: str) -> SessionSpec:
        return SessionSpec(self.out / "data", name)

    def supervisor(self, seed: int) -> dict:
        """The collection graphs' teleop source and its parameters: the simulated human never
        presses next itself here (the driver resets), and its imprecision is seeded."""
        p = self.profile
        if p.supervisor != "simulated":
            return {"source": p.supervisor, "source_params": dict(p.supervisor_params)}
        params = {"human_seed": seed, **p.supervisor_params, "next_delay": -1.0}
        return {"source": p.supervisor, "source_params": params}

    def run_phase(self, session: SessionSpec, specs, episodes: int, after_episode=None):
        """Run `episodes` episodes through the graph `specs`: (the manifest, wall seconds).

        `after_episode(driver, k)` runs after each episode, before the next reset.
        """
        start = time.monotonic()
        injector = [spec.params for spec in specs if spec.executable == "injector"]
        with (
            free_domain() as domain,
            run_graph(
                specs,
                domain=domain,
                log_dir=self.out / "logs" / session.name,
                stop_first=STOP_FIRST,
            ) as driver,
        ):
            # The injector's Sigma, latched (every bag records it); none in evaluation.
            driver.publish_sigma(injector[0]["sigma"] if injector else ZERO_SIGMA)
            driver.wait_ready(
                image_listeners(specs),
                recorded_topics(specs),
                trainer=any(spec.executable == "trainer" for spec in specs),
                label_listeners=label_listeners(specs),
            )
            for k in range(episodes):
                driver.run_episode(k, EPISODE_TIMEOUT)
                if after_episode is not None:
                    after_episode(driver, k)
            driver.wait_closed(session.dir, episodes)
        return read_manifest(session.dir), time.monotonic() - start

    def fit(self, sessions, out: Path, heldout: float, seed: int, **kwargs) -> RoundResult:
        """A round on `sessions`, stopping early on the seed's validation demonstrations (none:
        every epoch, on every fitted episode)."""
        config = TrainConfig(epochs=self.profile.epochs, seed=seed, progress=False,
                             val_fraction=0.0)  # fmt: skip
        return train_round(
            [s.dir for s in sessions], out, heldout_fraction=heldout, train_config=config,
            val_sessions=self.val_sessions(seed), trunk=self.trunk,
            pose_input=self.profile.pose_input, **kwargs,
        )  # fmt: skip

    def val_sessions(self, seed: int) -> list[Path]:
        return [self.session(f"val_s{seed}").dir] if self.profile.demos_val else []

    def collect_clean(self, name: str, seed: int, phase: str, episodes: int):
        """`episodes` demonstrations without noise from the phase's starts: (manifest, s)."""
        session = self.session(name)
        specs = collection_graph(
            session,
            seed=seeds_of(seed, phase),
            horizon=self.profile.horizon,
            injector={"mode": "none", "sigma": ZERO_SIGMA},
            **self.supervisor(seeds_of(seed, phase)),
        )
        return self.run_phase(session, specs, episodes)

    def evaluate(self, method: Method, checkpoint: str, seed: int) -> dict:
        """The policy alone from the seed's evaluation starts: in one process (the same world
        and policy code, the same outcomes: tests/test_evaluate.py) or through the graph."""
        if self.profile.evaluation == "graph":
            return self.evaluate_graph(method, checkpoint, seed)
        start = time.monotonic()
        first = seeds_of(seed, "eval")
        result = evaluate_checkpoint(
            checkpoint,
            range(first, first + self.profile.evaluations),
            horizon=self.profile.horizon,
            expert=labelling_expert(self.profile),  # the robot loss's labels
        )
        return {
            "successes": result.successes,
            "trials": result.trials,
            "robot_loss": result.robot_loss,
            "wall_s": time.monotonic() - start,
            "eval_starts": result.starts,
        }

    def evaluate_graph(self, method: Method, checkpoint: str, seed: int) -> dict:
        session = self.session(f"eval_{method.id}_s{seed}")
        specs = evaluation_graph(
            session,
            seed=seeds_of(seed, "eval"),
            horizon=self.profile.horizon,
            checkpoint=checkpoint,
            labeller={"top_speed": top_speed(self.profile)},
        )
        manifest, wall_s = self.run_phase(session, specs, self.profile.evaluations)
        # The robot's own distribution: the expert's labels on the states the policy visits.
        data = load_session(session.dir)
        if not len(data):
            raise RuntimeError(f"{session.name}: no (image, label, command) to score the policy "
                               f"on: {data.report.summary()}")  # fmt: skip
        if data.report.total["nonfinite"]:
            self.log(f"{session.name}: pairs with NaN left out of the loss: "
                     f"{data.report.summary()}")  # fmt: skip
        return {
            "successes": sum(e.success for e in manifest.episodes),
            "trials": len(manifest.episodes),
            "robot_loss": float(np.mean((data.executed - data.labels) ** 2)),  # as the fit's MSE
            "wall_s": wall_s,
            "eval_starts": [
                {"seed": e.seed, "success": e.success, "steps": e.steps} for e in manifest.episodes
            ],
        }

    def run_seed(self, seed: int) -> None:
        """The seed's shared phase, then each method's unit, one after another."""
        shared = self.run_shared(seed)
        for method in self.methods:
            self.results.append(self.run_unit(method, shared))

    def run_shared(self, seed: int) -> "SeedPhase":
        """What every method of a seed shares: its clean and validation demonstrations, and
        the first fit (Sigma_hat_1) on the clean ones."""
        p = self.profile
        initial = self.session(f"initial_s{seed}")
        self.log(f"[seed {seed}] {p.demos_initial} demonstrations without noise")
        m0, wall0 = self.collect_clean(initial.name, seed, "initial", p.demos_initial)
        if p.demos_val:
            self.log(f"[seed {seed}] {p.demos_val} validation demonstrations (early stopping)")
            wall0 += self.collect_clean(f"val_s{seed}", seed, "val", p.demos_val)[1]
        round1 = self.fit([initial], self.out / "ckpt" / f"round1_s{seed}", 0.2, seed)
        self.log(f"[seed {seed}] Sigma_hat_1 diag "
                 f"{np.diag(np.asarray(round1.sigma_hat)).round(6).tolist()}")  # fmt: skip
        return SeedPhase(seed, len(m0.episodes), wall0, round1)

    def run_unit(self, method: Method, shared: "SeedPhase") -> dict:
        """One (seed, method) unit after the seed's shared phase: the method's results row."""
        seed = shared.seed
        self.log(f"[seed {seed}] {method.label}: {self.profile.demos_more} more demonstrations "
                 f"({method.mode})")  # fmt: skip
        row = self.run_method(method, seed, self.session(f"initial_s{seed}"), shared.round1)
        row["demos"] += shared.demos
        row["collect_wall_s"] += shared.collect_wall_s
        # What every method's row shares: the clean phases and the first fit.
        row["shared_collect_wall_s"] = shared.collect_wall_s
        row["shared_train_wall_s"] = shared.round1.train_wall_s
        self.log(f"[seed {seed}] {method.label}: {row['successes']}/{row['trials']} "
                 f"successes on held-out starts")  # fmt: skip
        return row

    def run_method(self, method: Method, seed: int, initial: SessionSpec, round1) -> dict:
        """One method's demonstrations, final fit and evaluation: its results row, counting
        only its own demonstrations and their collection time."""
        session = self.session(f"{method.id}_s{seed}")
        sigma = method.sigma(round1.sigma_hat)
        train_wall = [round1.train_wall_s]
        extra, after = [], None
        if method.retrain == "every":  # DAgger: the trainer node refits after each demo
            trainer = {
                "sessions": [str(initial.dir), str(session.dir)],
                "out_dir": str(self.out / "ckpt" / f"{session.name}_trainer"),
                "heldout_fraction": 0.0,
                "val_fraction": 0.0,  # as every fit of the protocol: validation demos only
                "trunk": self.trunk,
                "pose_input": self.profile.pose_input,
                "epochs": self.profile.epochs,
                "seed": seed,  # rounds only on dart/trainer/train (no train_after)
            }
            if self.val_sessions(seed):
                trainer["val_sessions"] = [str(v) for v in self.val_sessions(seed)]
            extra = dagger_nodes(round1.checkpoint, trainer)
            after = self._retrain_after(session, train_wall)
        elif method.needs_policy:  # DAgger-B: the round-1 policy throughout
            extra = dagger_nodes(round1.checkpoint)
        injector = {"mode": method.mode, "sigma": sigma, "beta": method.beta}
        specs = collection_graph(
            session, seed=seeds_of(seed, "more"), horizon=self.profile.horizon,
            injector=injector, extra=extra, **self.supervisor(seeds_of(seed, "more")),
        )  # fmt: skip
        m1, wall1 = self.run_phase(session, specs, self.profile.demos_more, after)
        final = self.fit(
            [initial, session],
            self.out / "ckpt" / f"{session.name}_final",
            0.0,
            seed,
            sigma_history=[np.reshape(sigma, (3, 3))],
        )
        train_wall.append(final.train_wall_s)
        recorded = load_session(session.dir)
        realised = realised_covariance(recorded.labels, recorded.executed)
        return {
            "method": method.label,
            "method_id": method.id,
            "seed": seed,
            "supervisor": self.profile.supervisor,
            "demos": len(m1.episodes),
            **self.evaluate(method, final.checkpoint, seed),
            "supervisor_success": sum(e.success for e in m1.episodes),
            "supervisor_episodes": len(m1.episodes),
            # The validation loss, or without validation (the final fit) the training loss.
            "supervisor_loss": final.train_loss if final.val_loss is None else final.val_loss,
            "train_wall_s": sum(train_wall),
            "retrains": len(train_wall),
            "collect_wall_s": wall1,
            "sigma_hat": round1.sigma_hat,
            "sigma": sigma,
            "sigma_intended": method.intended(round1.sigma_hat).ravel().tolist(),
            "sigma_realised": realised.ravel().tolist(),
            "realised_fraction": (
                float(np.trace(realised) / np.trace(np.reshape(sigma, (3, 3))))
                if np.trace(np.reshape(sigma, (3, 3))) > 0
                else None
            ),
            "trained_on": len(final.trained_on),
            "validated_on": len(final.validated_on),
        }

    @staticmethod
    def _retrain_after(session: SessionSpec, train_wall: list):
        """After DAgger demonstration k: once the recorder closed it, a trainer round on
        everything so far, and the policy on its checkpoint before the next reset."""

        def after(driver: Driver, k: int) -> None:
            driver.wait_closed(session.dir, k + 1, timeout=30)
            checkpoint = driver.retrain()
            round_json = json.loads((Path(checkpoint) / "round.json").read_text())
            train_wall.append(round_json["train_wall_s"])

        return after


def results_json(name: str, profile: Profile, results: list) -> dict:
    return {"profile": name, **profile.to_dict(), "results": results}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="experiment", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--profile", default="quick",
                        help="a profile of dart_bringup/config/profiles.yaml: paper, quick or "
                        "debug (default: quick)")  # fmt: skip
    parser.add_argument("--config", type=Path, metavar="YAML",
                        help="a YAML file of Profile fields laid over --profile (e.g. "
                        "'epochs: 5' or 'methods: [bc, dart3]')")  # fmt: skip
    parser.add_argument("--seeds", type=int, nargs="+", help="override the profile's seeds")
    parser.add_argument("--methods", nargs="+", metavar="ID",
                        help="override the profile's methods: ids of config/methods.yaml, or "
                        "dart<alpha> (dart0p5: DART at alpha 0.5)")  # fmt: skip
    parser.add_argument("--alphas", type=float, nargs="+", metavar="ALPHA",
                        help="DART at each relative alpha (Sigma = ALPHA Sigma_hat_1), after the "
                        "methods: an alpha sweep")  # fmt: skip
    parser.add_argument("--threads", type=int, metavar="N",
                        help="compute threads of the fits and of every node (default: torch's "
                        "own; under --ray 1, a Ray CPU each). The same N gives the same "
                        "numbers, sequential or on Ray")  # fmt: skip
    parser.add_argument("--ray", nargs="?", const="", metavar="ADDRESS",
                        help="run every (seed, method) unit as a Ray task (dart_bringup.sweep): "
                        "on the cluster at ADDRESS, or without one on a local Ray with "
                        "--workers CPUs")  # fmt: skip
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="CPUs of the local Ray of --ray (default: every core)",
    )
    parser.add_argument("--out", type=Path, help="output directory (default: runs/<timestamp>)")
    args = parser.parse_args(argv)
    for name in ("threads", "workers"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            parser.error(f"--{name} must be an integer >= 1; got {getattr(args, name)}")
    if args.workers is not None and args.ray != "":
        parser.error("--workers sizes the local Ray: it needs --ray without an address")
    try:
        profile = load_profile(args.profile, args.config)
        if args.seeds:
            profile = profile.override({"seeds": args.seeds}, source="--seeds")
        methods = list(args.methods or profile.methods)
        try:
            methods += [alpha_method_id(alpha) for alpha in args.alphas or ()]
        except ConfigError as err:
            raise ConfigError(f"--alphas: {err}") from None
        profile = profile.override({"methods": methods}, source="--methods/--alphas")
        METHODS.select(profile.methods)
    except ConfigError as err:
        parser.error(str(err))
    name = args.profile + (f" + {args.config.name}" if args.config else "")
    out = args.out or Path("runs") / time.strftime("%Y%m%d_%H%M%S")
    if out.exists():
        print(f"experiment: {out} exists already; pass another --out", file=sys.stderr)
        return 2
    started = time.monotonic()
    try:  # resolves the profile's trunk first: a trunk key not in the cache stops here
        experiment = Experiment(profile, out)
    except ValueError as err:
        parser.error(str(err))
    out.mkdir(parents=True)
    sweep = {}
    if args.ray is None:
        set_threads(args.threads)
        for seed in profile.seeds:
            experiment.run_seed(seed)
        results = experiment.results
    else:
        from dart_bringup.sweep import RayUnavailable, run_on_ray

        try:
            sweep = run_on_ray(
                profile, out.resolve(), address=args.ray or None, workers=args.workers,
                threads=args.threads or 1,
            )  # fmt: skip
        except RayUnavailable as err:
            out.rmdir()  # nothing ran
            print(f"experiment: {err}", file=sys.stderr)
            return 2
        results = sweep.pop("results")
    failed = sweep.get("failed", [])
    # On Ray: which units failed, and where and when each task ran (its "schedule").
    data = {**results_json(name, profile, results), **sweep}
    (out / "results.json").write_text(json.dumps(data, indent=2))
    if results:
        report = write_report(out, name, profile, results, wall_s=time.monotonic() - started)
        print(f"\n{report.read_text()}\nreport: {report}")
    for unit in failed:
        print(f"experiment: unit {unit['method']}_s{unit['seed']} failed: {unit['error']}",
              file=sys.stderr)  # fmt: skip
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""The paper's grasping-in-clutter protocol (Sec. 5.2), end to end in simulation: `make run`.

For each seed: N0 demonstrations without noise (shared by all methods, as in the paper), a fit
on ~80% of them and Sigma_hat on the held-out rest; then per method N1 more demonstrations
through the same graph, differing only in the injector's mode, a fit on all N0 + N1, and an
evaluation where the policy alone drives the sim from start seeds disjoint from every
training seed. Methods: BC (no noise), DART alpha=3 and alpha=6 (relative: 3 and 6 times
Sigma_hat_1), isotropic (DART alpha=3's trace, no shape), DAgger (beta=0.5, retrain after
every demonstration) and DAgger-B (beta=0.5, the round-1 policy throughout).

    python launch_scripts/experiment.py --profile quick     # make run: minutes
    python launch_scripts/experiment.py --profile paper     # 10 + 30 demos, 20 starts, 3 seeds

Writes runs/<timestamp>/report.md and its plots (see report.py).
"""

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import rclpy
from collect import RECORDED, Driver
from dart_launch import Graph, NodeSpec, free_domain
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from report import write_report

from dart_teleop.interface import ROBOT_CMD
from dart_trainer.dataset import load_session
from dart_trainer.offline import train_round
from dart_trainer.training import TrainConfig

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Profile:
    demos_initial: int  # N0: without noise, shared by the methods
    demos_more: int  # N1: with each method's noise
    evaluations: int  # M: start seeds of the evaluation, disjoint from training
    seeds: tuple  # experiment seeds (each a full repetition)
    epochs: int
    horizon: int = 120  # steps (12 s): the expert takes 43 on average, p95 57 (hsr_sim_report)


PROFILES = {
    "paper": Profile(10, 30, 20, (0, 1, 2), 30),
    "quick": Profile(4, 8, 8, (0,), 12),
    "debug": Profile(3, 2, 2, (0,), 1, horizon=40),  # the test suite's: seconds per phase
}
METHODS = {  # name: (injector mode, alpha multiple or None, DAgger retraining)
    "BC": ("none", None, None),
    "DART (alpha=3)": ("gaussian", 3.0, None),
    "DART (alpha=6)": ("gaussian", 6.0, None),
    "Isotropic": ("isotropic", 3.0, None),
    "DAgger": ("dagger", None, "every"),
    "DAgger-B": ("dagger", None, "rounds"),
}
ZERO_SIGMA = [0.0] * 9


def seeds_of(seed: int, phase: str) -> int:
    """First start seed of a phase: demos, methods and evaluation never share a start."""
    base = {"initial": 0, "more": 1000, "eval": 900_000}[phase]
    return 10_000 * seed + base


class Experiment:
    def __init__(self, profile: Profile, out: Path, log=print):
        self.profile, self.out, self.log = profile, out, log
        self.results = []

    def graph(self, session: str, sim_seed: int, injector: dict, extra=()) -> list[NodeSpec]:
        return [
            NodeSpec(
                "dart_teleop", "recorder", {"data_dir": str(self.out / "data"), "session": session}
            ),
            NodeSpec(
                "hsr_sim",
                "sim",
                {
                    "seed": sim_seed,
                    "autostart": False,
                    "lockstep": True,
                    "horizon": self.profile.horizon,
                },
            ),
            *(
                [NodeSpec("dart_teleop", "injector", {"seed": sim_seed, **injector})]
                if injector is not None
                else []
            ),
            NodeSpec("dart_teleop", "teleop", {"source": "algorithmic"}),
            *extra,
        ]

    def run_phase(self, session: str, specs: list, episodes: int, after_episode=None) -> dict:
        # Everyone who answers an image must listen before the first reset: the recorder,
        # and the policy when there is one.
        images = 1 + sum(spec.executable == "policy" for spec in specs)
        dagger = any(
            s.executable == "policy" and s.params.get("output") == ROBOT_CMD for s in specs
        )
        recorded = RECORDED + ((ROBOT_CMD,) if dagger else ())  # DAgger: the policy's too
        injector = [spec.params for spec in specs if spec.executable == "injector"]
        sigma = injector[0]["sigma"] if injector else ZERO_SIGMA  # no noise in evaluation
        """Run `episodes` episodes through the graph; the session's manifest and wall time."""
        start = time.monotonic()
        with free_domain() as domain:
            graph = Graph(specs, domain=domain, log_dir=self.out / "logs" / session)
            context = rclpy.Context()
            rclpy.init(
                context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
            )
            try:
                driver = Driver(context, graph)
                driver.publish_sigma(sigma)  # the injector's, latched: every bag records it
                driver.wait_ready(image_subscribers=images, recorded=recorded)
                for k in range(episodes):
                    driver.run_episode(k, timeout=600)
                    if after_episode is not None:
                        after_episode(driver, k)
                driver.wait_closed(self.out / "data" / session, episodes)
            finally:
                context.try_shutdown()
                graph.stop(first=("teleop", "policy", "injector", "sim"))
        manifest = json.loads((self.out / "data" / session / "manifest.json").read_text())
        manifest["wall_s"] = time.monotonic() - start
        return manifest

    def fit(self, sessions, out: Path, heldout: float, seed: int, **kwargs):
        config = TrainConfig(epochs=self.profile.epochs, seed=seed, progress=False)
        return train_round(
            [self.out / "data" / s for s in sessions],
            out,
            heldout_fraction=heldout,
            train_config=config,
            **kwargs,
        )

    def evaluate(self, name: str, checkpoint: str, seed: int) -> dict:
        policy = NodeSpec(
            "dart_trainer", "policy", {"checkpoint": checkpoint, "output": "hsr/cmd_vel"}
        )
        session = f"eval_{name}_s{seed}"
        manifest = self.run_phase(
            session,
            self.graph(session, seeds_of(seed, "eval"), None, [policy]),
            self.profile.evaluations,
        )
        # The robot's own distribution: the expert's labels on the states the policy visits.
        data = load_session(self.out / "data" / session)
        if not len(data):
            raise RuntimeError(f"{session}: no (image, label, command) to score the policy on: "
                               f"{data.report.summary()}")  # fmt: skip
        if data.report.total["nonfinite"]:
            self.log(f"{session}: pairs with NaN left out of the loss: {data.report.summary()}")
        robot_loss = float(np.mean((data.executed - data.labels) ** 2))  # as the fit's MSE
        successes = sum(e["success"] for e in manifest["episodes"])
        return {
            "successes": successes,
            "trials": len(manifest["episodes"]),
            "robot_loss": robot_loss,
            "wall_s": manifest["wall_s"],
        }

    def run_seed(self, seed: int) -> None:
        p = self.profile
        initial = f"initial_s{seed}"
        self.log(f"[seed {seed}] {p.demos_initial} demonstrations without noise")
        m0 = self.run_phase(
            initial,
            self.graph(initial, seeds_of(seed, "initial"), {"mode": "none", "sigma": ZERO_SIGMA}),
            p.demos_initial,
        )
        t0 = time.monotonic()
        round1 = self.fit([initial], self.out / "ckpt" / f"round1_s{seed}", 0.2, seed)
        round1_wall = time.monotonic() - t0
        sigma_hat = np.asarray(round1.sigma_hat)
        self.log(f"[seed {seed}] Sigma_hat_1 diag {np.diag(sigma_hat).round(6).tolist()}")
        for name, (mode, multiple, dagger) in METHODS.items():
            self.log(f"[seed {seed}] {name}: {p.demos_more} more demonstrations ({mode})")
            sigma = ZERO_SIGMA if multiple is None else (multiple * sigma_hat).ravel().tolist()
            injector = {"mode": mode, "sigma": sigma, "beta": 0.5}
            session = f"{_slug(name)}_s{seed}"
            extra, after, train_wall = [], None, [round1_wall]
            if dagger:
                extra = [
                    NodeSpec(
                        "dart_trainer",
                        "policy",
                        {"checkpoint": round1.checkpoint, "output": ROBOT_CMD},
                    )
                ]
            if dagger == "every":
                after = self._dagger_retrain(name, seed, [initial, session], train_wall)
            m1 = self.run_phase(
                session,
                self.graph(session, seeds_of(seed, "more"), injector, extra),
                p.demos_more,
                after,
            )
            t0 = time.monotonic()
            final = self.fit(
                [initial, session],
                self.out / "ckpt" / f"{session}_final",
                0.0,
                seed,
                sigma_history=[np.reshape(sigma, (3, 3))],
            )
            train_wall.append(time.monotonic() - t0)
            evaluation = self.evaluate(_slug(name), final.checkpoint, seed)
            demos = m0["episodes"] + m1["episodes"]
            self.results.append(
                {
                    "method": name,
                    "seed": seed,
                    "demos": len(demos),
                    **evaluation,
                    "supervisor_success": sum(e["success"] for e in m1["episodes"]),
                    "supervisor_episodes": len(m1["episodes"]),
                    "supervisor_loss": final.val_loss
                    if final.val_loss is not None
                    else final.train_loss,
                    "train_wall_s": sum(train_wall),
                    "retrains": len(train_wall),
                    "collect_wall_s": m0["wall_s"] + m1["wall_s"],
                    "sigma_hat": round1.sigma_hat,
                    "sigma": sigma,
                }
            )
            self.log(
                f"[seed {seed}] {name}: {evaluation['successes']}/{evaluation['trials']} "
                f"successes on held-out starts"
            )

    def _dagger_retrain(self, name: str, seed: int, sessions: list, train_wall: list):
        """After each DAgger demonstration: refit on everything so far, reload the policy."""
        manifest = self.out / "data" / sessions[-1] / "manifest.json"

        def closed(k: int) -> bool:
            episodes = json.loads(manifest.read_text())["episodes"]
            return any(e["episode"] == k and e["status"] == "complete" for e in episodes)

        def after(driver: Driver, k: int) -> None:
            driver.wait(lambda: closed(k), 30, f"the recorder to close episode {k}")
            t0 = time.monotonic()
            out = self.out / "ckpt" / f"{_slug(name)}_s{seed}_after{k:02d}"
            result = self.fit(sessions, out, 0.0, seed)
            train_wall.append(time.monotonic() - t0)
            client = driver.node.create_client(SetParameters, "policy/set_parameters")
            driver.wait(client.service_is_ready, 30, "the policy's parameters")
            param = Parameter("checkpoint", value=result.checkpoint).to_parameter_msg()
            future = client.call_async(SetParameters.Request(parameters=[param]))
            driver.wait(future.done, 60, "the policy to load the retrained checkpoint")
            driver.node.destroy_client(client)

        return after


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_").replace("__", "_")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    parser.add_argument("--seeds", type=int, nargs="+", help="override the profile's seeds")
    parser.add_argument("--out", type=Path, help="default: runs/<timestamp>")
    args = parser.parse_args(argv)
    profile = PROFILES[args.profile]
    if args.seeds:
        profile = replace(profile, seeds=tuple(args.seeds))
    out = args.out or ROOT / "runs" / time.strftime("%Y%m%d_%H%M%S")
    if out.exists():
        print(f"experiment: {out} exists already", file=sys.stderr)
        return 2
    out.mkdir(parents=True)
    started = time.monotonic()
    experiment = Experiment(profile, out)
    for seed in profile.seeds:
        experiment.run_seed(seed)
    (out / "results.json").write_text(
        json.dumps(
            {"profile": args.profile, **asdict(profile), "results": experiment.results}, indent=2
        )
    )
    report = write_report(
        out, args.profile, profile, experiment.results, wall_s=time.monotonic() - started
    )
    print(f"\n{report.read_text()}\nreport: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

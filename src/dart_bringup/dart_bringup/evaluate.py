"""Evaluate a checkpoint in one process: the policy drives the sim from held-out starts.

    ros2 run dart_bringup evaluate CHECKPOINT --starts 100 --seed 0 [--horizon 120]
        [--top-speed 0.2] [--json OUT.json] [--snapshot FAIL.png]

The same world and the same policy code as the graph's evaluation (`hsr_sim sim` in lockstep
with `dart_trainer policy` on `hsr/cmd_vel`): an `HsrClutterEnv` built with the sim node's
own defaults (10 Hz, 20 physics substeps, the checkpoint's image size), start seeds counted up
from the experiment seed's evaluation phase (dart_bringup.config), one `predict` per frame on
the frame's uint8 image, as the policy node does. On the same checkpoint and starts it gives
the graph's per-start outcomes (tests/test_evaluate.py runs both); it takes a fraction of the
time (benchmarks/evaluation_paths.py), so the experiment's evaluation runs here
(`evaluation: inprocess` in a profile; `graph` runs it through the nodes).

It prints success with its Wilson 95% interval, every start's outcome (seed, success, steps,
goal visible, path clear) and, with --snapshot, saves the last camera frame of the first
failure. The robot loss is the mean squared error of the policy's commands against the
expert's labels (at --top-speed, as the supervisor ran it) on the states the policy visits,
the final one included (the graph's policy answers it and the recorder keeps the pair: the
experiment's `robot_loss`).
"""

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from dart_bringup.config import MAX_SEED, seeds_of
from dart_trainer.checkpoint import CheckpointError, load_checkpoint
from dart_trainer.stats import wilson_interval
from dart_trainer.training import predict
from hsr_sim.env import HsrClutterEnv
from hsr_sim.expert import SPEED, Expert

__all__ = ["Evaluation", "evaluate_checkpoint", "evaluate_model", "evaluation_env"]

# The sim node's defaults (hsr_sim.sim_node PARAMS), which the graph's evaluation runs with.
CONTROL_RATE_HZ = 10.0
PHYSICS_SUBSTEPS = 20


@dataclass
class Evaluation:
    """Outcomes of one policy on a list of starts."""

    starts: list = field(default_factory=list)  # per start: seed, success, steps, terms
    robot_loss: float = float("nan")  # MSE against the expert on the visited states
    last_failure: np.ndarray | None = None  # the final frame of the first failure
    commands: list = field(default_factory=list)  # per start: (T + 1, 3) the policy's commands

    @property
    def successes(self) -> int:
        return sum(s["success"] for s in self.starts)

    @property
    def trials(self) -> int:
        return len(self.starts)

    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.trials)

    def to_dict(self) -> dict:
        low, high = self.interval()
        out = {k: v for k, v in asdict(self).items() if k not in ("last_failure", "commands")}
        return {**out, "successes": self.successes, "trials": self.trials, "low": low,
                "high": high}  # fmt: skip


def evaluation_env(*, horizon: int, image_size) -> HsrClutterEnv:
    """The world of the graph's evaluation: the sim node's defaults, the given image size."""
    height, width = image_size
    return HsrClutterEnv(
        image_width=width,
        image_height=height,
        horizon=horizon,
        physics_substeps=PHYSICS_SUBSTEPS,
        control_rate_hz=CONTROL_RATE_HZ,
    )


def evaluate_model(model, seeds, *, env: HsrClutterEnv, expert: Expert | None = None) -> Evaluation:
    """Run `model` (a PolicyNet) in `env` from each start seed; `expert` (the supervisor's:
    dart_bringup.supervisor; default: the expert at its defaults) labels the states visited."""
    result, errors = Evaluation(), []
    expert = Expert(limits=env.action_limits) if expert is None else expert
    for seed in seeds:
        observation, info = env.reset(int(seed)), {"done": False}
        result.commands.append([])
        while True:
            pose = observation.base_pose[None]  # used by a pose_input policy only
            action = predict(model, observation.image[None], poses=pose)[0]
            result.commands[-1].append(action)
            label = expert.act(observation.base_pose, observation.object_poses)
            errors.append(np.asarray(action, dtype=float) - label)
            if info["done"]:  # the final state is answered (and scored) but not executed
                break
            observation, info = env.step(action)
        result.starts.append(
            {
                "seed": int(seed),
                "success": bool(info["success"]),
                "steps": int(info["step"]),
                "goal_visible": bool(info["goal_visible"]),
                "path_clear": bool(info["path_clear"]),
            }
        )
        if not info["success"] and result.last_failure is None:
            result.last_failure = observation.image.copy()
    result.robot_loss = float(np.mean(np.square(errors))) if errors else float("nan")
    return result


def evaluate_checkpoint(checkpoint, seeds, *, horizon: int, expert: Expert | None = None):
    """Load `checkpoint` (a directory) and evaluate it from each start seed: an Evaluation."""
    loaded = load_checkpoint(checkpoint)
    with evaluation_env(horizon=horizon, image_size=loaded.config.image_size) as env:
        return evaluate_model(loaded.model, seeds, env=env, expert=expert)


def _report(evaluation: Evaluation) -> str:
    low, high = evaluation.interval()
    k, n = evaluation.successes, evaluation.trials
    lines = [f"success {k}/{n} ({k / n:.0%}), 95% Wilson interval [{low:.0%}, {high:.0%}]; "
             f"robot loss {evaluation.robot_loss:.5f}", "",
             "seed      success  steps  goal visible  path clear"]  # fmt: skip
    for s in evaluation.starts:
        lines.append(f"{s['seed']:<9} {s['success']!s:<8} {s['steps']:>5}  "
                     f"{s['goal_visible']!s:<12}  {s['path_clear']}")  # fmt: skip
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="evaluate", description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    parser.add_argument("checkpoint", type=Path, help="a checkpoint directory (train, trainer)")
    parser.add_argument("--starts", type=int, default=20, help="evaluation starts (default 20)")
    parser.add_argument("--seed", type=int, default=0,
                        help=f"experiment seed 0..{MAX_SEED}: its evaluation starts "
                        "(disjoint from every training start)")  # fmt: skip
    parser.add_argument("--first-start", type=int, help="the first sim seed instead of --seed's")
    parser.add_argument("--horizon", type=int, default=120, help="steps per episode (120)")
    parser.add_argument(
        "--top-speed",
        type=float,
        default=SPEED,
        help=f"the labelling expert's top speed, m/s ({SPEED}): the robot loss's",
    )
    parser.add_argument("--json", type=Path, help="write the outcomes as JSON here")
    parser.add_argument("--snapshot", type=Path, help="save the first failure's last frame (PNG)")
    args = parser.parse_args(argv)
    if args.starts < 1:
        parser.error(f"--starts must be >= 1; got {args.starts}")
    if args.horizon < 1:
        parser.error(f"--horizon must be >= 1; got {args.horizon}")
    if not 0 < args.top_speed <= 10:
        parser.error(f"--top-speed must be a speed in (0, 10] m/s; got {args.top_speed}")
    if not 0 <= args.seed <= MAX_SEED:
        parser.error(f"--seed must be an integer in [0, {MAX_SEED}]; got {args.seed}")
    first = seeds_of(args.seed, "eval") if args.first_start is None else args.first_start
    if first < 0:
        parser.error(f"--first-start must be >= 0; got {first}")
    try:
        evaluation = evaluate_checkpoint(
            args.checkpoint,
            range(first, first + args.starts),
            horizon=args.horizon,
            expert=Expert(top_speed=args.top_speed),
        )
    except CheckpointError as err:
        print(f"evaluate: checkpoint: {err}", file=sys.stderr)
        return 2
    print(_report(evaluation))
    if args.json:
        args.json.write_text(json.dumps(evaluation.to_dict(), indent=1) + "\n")
    if args.snapshot and evaluation.last_failure is not None:
        import matplotlib.pyplot as plt

        plt.imsave(args.snapshot, evaluation.last_failure)
        print(f"snapshot of the first failure: {args.snapshot}")
    elif args.snapshot:
        print("no failure: no snapshot")
    return 0


if __name__ == "__main__":
    sys.exit(main())

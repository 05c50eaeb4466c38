"""`ros2 run dart_locomotion train_supervisor`: train (or resume) a supervisor and save it.

  train_supervisor --env hopper --max-steps 2000000 --checkpoint ckpt/hopper.npz \
      --out src/dart_locomotion/dart_locomotion/supervisors/hopper.npz
  train_supervisor --algo ppo --env walker2d --max-steps 3000000 --checkpoint ckpt/w.zip \
      --eval-every 25 --out src/dart_locomotion/dart_locomotion/supervisors/walker2d.npz

--algo ars (default): a linear policy by ARS V2-t (dart_locomotion.ars); --algo ppo: a 2 x 64
tanh MLP by stable-baselines3's PPO at its defaults (dart_locomotion.ppo), the paper's kind of
supervisor; its --checkpoint must end in .zip and --eval-every counts PPO rollouts of 2,048
steps. --squash (PPO only) puts the Gaussian's mean through tanh into the action limits
(dart_locomotion.sb3_policies): a smooth supervisor rather than a clipped, bang-bang one.
--exploration-std STD (PPO only) holds the Gaussian's std at STD on every joint instead of
learning it, so the supervisor learns to act, and recover, under noise of that size.

A second call with the same --checkpoint resumes the run where it stopped (a larger
--max-steps extends it); --time-limit cuts one call into a piece of that many seconds.
The supervisor is written only when --out is given, with its return over --final-episodes
(seeds 20000.., never the evaluations' 10000..): --keep last (default) writes the policy as
training left it, --keep best the one with the best evaluation so far (kept beside the
checkpoint as <checkpoint>.best.npz; PPO's return swings by thousands between evaluations).
--n-directions, --n-top, --step-size, --noise-std and --alive-bonus override the environment's
ARS settings (envs.ENVS) for a new run; a resumed run keeps its own, and exits 2 when one
given differs from the checkpoint's.
"""

import argparse
import shlex
import sys
from pathlib import Path

from dart_locomotion.ars import ARSConfig, ARSTrainer, mean_return
from dart_locomotion.envs import ENVS
from dart_locomotion.supervisor import save_supervisor


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="train_supervisor", description=__doc__.split("\n")[0])
    parser.add_argument("--algo", choices=("ars", "ppo"), default="ars")
    parser.add_argument("--env", choices=sorted(ENVS), required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=2_000_000)
    parser.add_argument("--checkpoint", type=Path, help="resumable state; resumed if it exists")
    parser.add_argument("--time-limit", type=float, help="seconds for this call, then stop")
    parser.add_argument("--eval-every", type=int, default=10)
    parser.add_argument("--final-episodes", type=int, default=10)
    parser.add_argument("--squash", action="store_true", help="PPO: mean = limits * tanh(.)")
    parser.add_argument(
        "--exploration-std", type=float, help="PPO: the Gaussian's std, fixed; default: learned"
    )
    parser.add_argument("--out", type=Path, help="write the supervisor .npz (+ .json) here")
    parser.add_argument(
        "--keep",
        choices=("last", "best"),
        default="last",
        help="which policy --out writes: the last or the best evaluated",
    )
    for name, kind, what in SETTINGS:
        parser.add_argument(f"--{name.replace('_', '-')}", type=kind, help=f"{what}; default: "
                            "the environment's (envs.ENVS)")  # fmt: skip
    return parser.parse_args(argv)


SETTINGS = (
    ("n_directions", int, "ARS N, random directions per update"),
    ("n_top", int, "ARS b, best directions used"),
    ("step_size", float, "ARS alpha"),
    ("noise_std", float, "ARS nu, exploration noise"),
    ("alive_bonus", float, "subtracted per step from training returns"),
)


ALGORITHMS = {
    "ars": "ARS V2-t, linear policy (dart_locomotion.ars)",
    "ppo": "PPO (stable-baselines3, default settings, VecNormalize), 2 x 64 tanh MLP, its "
    "deterministic mean (dart_locomotion.ppo)",
    "ppo_squash": "PPO (stable-baselines3, default settings, VecNormalize), 2 x 64 tanh MLP, "
    "its mean squashed by tanh into the limits, run deterministically (dart_locomotion.ppo)",
}


def _algorithm(algo: str, config) -> str:
    """What made a run, in words: ALGORITHMS' entry for its --algo ("ppo_squash" for a
    squashed PPO run) and its fixed exploration std if any (a resumed run's own settings,
    whatever this call's flags say)."""
    if algo != "ppo":
        return ALGORITHMS[algo]
    text = ALGORITHMS["ppo_squash" if config.squash else "ppo"]
    if config.exploration_std is not None:
        text += f"; trained with the Gaussian's std fixed at {config.exploration_std:g}"
    return text


def _ppo_trainer(args):
    from dart_locomotion.ppo import PPOConfig, PPOTrainer

    if args.checkpoint is not None and args.checkpoint.exists():
        trainer = PPOTrainer.from_checkpoint(args.checkpoint, max_steps=args.max_steps)
        if trainer.config.env != args.env:
            print(f"train_supervisor: {args.checkpoint} is a run on {trainer.config.env}; "
                  f"given --env {args.env}", file=sys.stderr)  # fmt: skip
            return None
        if args.squash and not trainer.config.squash:
            print(f"train_supervisor: {args.checkpoint} is a run without --squash; a resumed "
                  "run keeps its settings", file=sys.stderr)  # fmt: skip
            return None
        kept = trainer.config.exploration_std
        if args.exploration_std is not None and args.exploration_std != kept:
            print(f"train_supervisor: {args.checkpoint} is a run with exploration_std {kept}; "
                  f"given --exploration-std {args.exploration_std}: a resumed run keeps its "
                  "settings", file=sys.stderr)  # fmt: skip
            return None
        print(f"resumed {args.checkpoint} at {trainer.steps} steps", flush=True)
        return trainer
    try:
        config = PPOConfig(env=args.env, seed=args.seed, max_steps=args.max_steps,
                           eval_every=args.eval_every, squash=args.squash,
                           exploration_std=args.exploration_std)  # fmt: skip
    except ValueError as error:
        print(f"train_supervisor: {error}", file=sys.stderr)
        return None
    return PPOTrainer(config)


def main(argv=None) -> int:
    import torch

    torch.set_num_threads(1)
    args = parse_args(argv)
    given = {n: getattr(args, n) for n, _, _ in SETTINGS if getattr(args, n) is not None}
    if args.algo == "ppo":
        if given:
            flags = ", ".join(f"--{n.replace('_', '-')}" for n in given)
            print(f"train_supervisor: {flags}: ARS settings; --algo ppo takes none",
                  file=sys.stderr)  # fmt: skip
            return 2
        if args.checkpoint is not None and args.checkpoint.suffix != ".zip":
            print(f"train_supervisor: --checkpoint must end in .zip with --algo ppo; got "
                  f"{args.checkpoint}", file=sys.stderr)  # fmt: skip
            return 2
        trainer = _ppo_trainer(args)
        if trainer is None:
            return 2
    elif args.squash or args.exploration_std is not None:
        flag = "--squash" if args.squash else "--exploration-std"
        print(f"train_supervisor: {flag} is a PPO setting; --algo ars takes none",
              file=sys.stderr)  # fmt: skip
        return 2
    elif args.checkpoint is not None and args.checkpoint.exists():
        trainer = ARSTrainer.from_checkpoint(args.checkpoint, max_steps=args.max_steps)
        differ = {n: v for n, v in given.items() if getattr(trainer.config, n) != v}
        if differ or trainer.config.env != args.env:
            kept = {n: getattr(trainer.config, n) for n in ("env", *differ)}
            asked = {"env": args.env, **differ}
            print(f"train_supervisor: {args.checkpoint} is a run with {kept}; given {asked}: a "
                  "resumed run keeps its settings (use another --checkpoint for a new run)",
                  file=sys.stderr)  # fmt: skip
            return 2
        print(f"resumed {args.checkpoint} at {trainer.steps} steps", flush=True)
    else:
        try:
            config = ARSConfig(env=args.env, seed=args.seed, max_steps=args.max_steps,
                               eval_every=args.eval_every, **given)  # fmt: skip
        except ValueError as error:
            print(f"train_supervisor: {error}", file=sys.stderr)
            return 2
        trainer = ARSTrainer(config)
    trainer.train(
        checkpoint=args.checkpoint,
        time_limit=args.time_limit,
        log=lambda line: print(line, flush=True),
    )
    if args.out is not None:
        policy, kept = trainer.policy(), {"keep": "last", "kept_steps": trainer.steps}
        if args.keep == "best":
            if trainer.best.policy is None:
                print("train_supervisor: --keep best: this run has no evaluation on record "
                      "(a checkpoint from before --keep); use --keep last",
                      file=sys.stderr)  # fmt: skip
                return 2
            policy = trainer.best.policy
            kept = {"keep": "best", "kept_steps": trainer.best.steps,
                    "kept_eval_return": trainer.best.value}  # fmt: skip
        final = mean_return(trainer.env, policy, episodes=args.final_episodes, seed=20_000)
        metadata = {
            "env": args.env,
            "gym_id": ENVS[args.env].gym_id,
            "algorithm": _algorithm(args.algo, trainer.config),
            "config": trainer.config.__dict__,
            "return": final,
            "return_episodes": args.final_episodes,
            "return_seeds": f"20000..{20000 + args.final_episodes - 1}",
            "steps": trainer.steps,
            "updates": trainer.updates,
            "train_seconds": round(trainer.seconds, 1),
            "seed": trainer.config.seed,
            "command": "ros2 run dart_locomotion train_supervisor "
            + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)),
            "history": trainer.history,
            **kept,
        }
        save_supervisor(policy, args.out, metadata)
        print(f"supervisor {args.out} ({kept['keep']}, at {kept['kept_steps']} steps): return "
              f"{final:.1f} after {trainer.steps} steps")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

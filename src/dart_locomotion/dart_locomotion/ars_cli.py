"""`ros2 run dart_locomotion train_supervisor`: train (or resume) an ARS supervisor and save it.

  train_supervisor --env hopper --max-steps 2000000 --checkpoint ckpt/hopper.npz \
      --out src/dart_locomotion/dart_locomotion/supervisors/hopper.npz

A second call with the same --checkpoint resumes the run where it stopped (a larger
--max-steps extends it); --time-limit cuts one call into a piece of that many seconds.
The supervisor is written only when --out is given, with its return over --final-episodes.
"""

import argparse
import shlex
import sys
from pathlib import Path

from dart_locomotion.ars import ARSConfig, ARSTrainer
from dart_locomotion.envs import ENVS
from dart_locomotion.supervisor import save_supervisor


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="train_supervisor", description=__doc__.split("\n")[0])
    parser.add_argument("--env", choices=sorted(ENVS), required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=2_000_000)
    parser.add_argument("--checkpoint", type=Path, help="resumable state; resumed if it exists")
    parser.add_argument("--time-limit", type=float, help="seconds for this call, then stop")
    parser.add_argument("--eval-every", type=int, default=10)
    parser.add_argument("--final-episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, help="write the supervisor .npz (+ .json) here")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    import torch

    torch.set_num_threads(1)
    args = parse_args(argv)
    if args.checkpoint is not None and args.checkpoint.exists():
        trainer = ARSTrainer.from_checkpoint(args.checkpoint, max_steps=args.max_steps)
        print(f"resumed {args.checkpoint} at {trainer.steps} steps", flush=True)
    else:
        config = ARSConfig(
            env=args.env, seed=args.seed, max_steps=args.max_steps, eval_every=args.eval_every
        )
        trainer = ARSTrainer(config)
    trainer.train(
        checkpoint=args.checkpoint,
        time_limit=args.time_limit,
        log=lambda line: print(line, flush=True),
    )
    if args.out is not None:
        final = trainer.evaluate(args.final_episodes, seed=20_000)
        metadata = {
            "env": args.env,
            "gym_id": ENVS[args.env].gym_id,
            "algorithm": "ARS V2-t, linear policy (dart_locomotion.ars)",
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
        }
        save_supervisor(trainer.policy(), args.out, metadata)
        print(f"supervisor {args.out}: return {final:.1f} after {trainer.steps} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())

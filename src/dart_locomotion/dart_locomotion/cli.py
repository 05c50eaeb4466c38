"""`ros2 run dart_locomotion locomotion`: the paper's locomotion experiment (Sec. 5.1).

  locomotion --envs hopper halfcheetah --seeds 0 1 2 3 4 --iterations 20 --out DIR

writes DIR/raw/<env>_seed<s>.json (one per environment and seed; an existing one is kept and
reused unless --overwrite), DIR/summary.json (mean and 95% interval over seeds) and
DIR/locomotion.png. Each environment's size defaults to the paper's (its appendix): 20
iterations, evaluations after 5, 10, 15, 20, updates (DAgger-B, DART) before 2 and 8; Humanoid
200 iterations, evaluations after 50, 100, 150, 200, and DAgger-B and DART first refitted
after 50 supervisor demonstrations, then every 25 (before 51, 76, ..., 176). --iterations N
keeps the paper's evaluations and updates up to N, and evaluates after N. --quick is the test
size.
--random-traces adds the appendix's random-covariance supervisors (random_<trace>) to
--methods, e.g. `--methods dart --random-traces 0.005 0.5 5`.
--supervisor PATH runs a supervisor .npz other than the committed one (one environment only).
"""

import argparse
import json
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from dart_locomotion.config import METHOD_NAMES, ProtocolConfig, random_method
from dart_locomotion.envs import ENVS
from dart_locomotion.learner import FitConfig

# The paper's size per environment: (iterations, evaluations after, updates before).
PAPER_SIZE = (20, (5, 10, 15, 20), (2, 8))
PAPER_SIZES = {"humanoid": (200, (50, 100, 150, 200), tuple(range(51, 200, 25)))}


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="locomotion",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n")[1],
    )
    parser.add_argument("--envs", nargs="+", choices=sorted(ENVS), default=["hopper"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--methods", nargs="+", choices=METHOD_NAMES, default=list(METHOD_NAMES))
    parser.add_argument(
        "--random-traces",
        nargs="+",
        type=float,
        default=[],
        metavar="TRACE",
        help="random-covariance supervisors of these simulated errors tr(Sigma) (appendix)",
    )
    parser.add_argument("--iterations", type=int, help="default: the paper's (20; Humanoid 200)")
    parser.add_argument("--eval-iterations", nargs="+", type=int)
    parser.add_argument("--update-iterations", nargs="+", type=int)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=1000)
    parser.add_argument("--fit-steps", type=int, default=FitConfig().steps)
    parser.add_argument(
        "--weight-decay",
        type=float,
        default=FitConfig().weight_decay,
        help="the learner's AdamW decay (0: Adam, the paper's)",
    )
    parser.add_argument("--quick", action="store_true", help="the test size: seconds a method")
    parser.add_argument("--supervisor", type=Path, help="a supervisor .npz; default: the "
                        "committed one of the environment")  # fmt: skip
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--overwrite", action="store_true", help="recompute existing seeds")
    return parser.parse_args(argv)


def make_config(args, env: str, seed: int) -> ProtocolConfig:
    paper_n, paper_evals, paper_updates = PAPER_SIZES.get(env, PAPER_SIZE)
    n = args.iterations or paper_n
    evals = args.eval_iterations or sorted({k for k in paper_evals if k <= n} | {n})
    updates = args.update_iterations or [k for k in paper_updates if k <= n]
    values = dict(
        env=env,
        seed=seed,
        methods=tuple(args.methods) + tuple(random_method(t) for t in args.random_traces),
        iterations=n,
        eval_iterations=tuple(evals),
        update_iterations=tuple(updates),
        supervisor=str(args.supervisor or ""),
    )
    if args.quick:
        return ProtocolConfig.quick(**values)
    config = ProtocolConfig.from_dict(values)
    return replace(
        config,
        eval_episodes=args.eval_episodes,
        horizon=args.horizon,
        fit=FitConfig(steps=args.fit_steps, weight_decay=args.weight_decay),
    )


def main(argv=None) -> int:
    import torch

    from dart_locomotion.protocol import run_protocol
    from dart_locomotion.results import markdown, plot, summarise

    torch.set_num_threads(1)
    args = parse_args(argv)
    if args.supervisor is not None and len(args.envs) != 1:
        print(f"--supervisor is one environment's; got --envs {' '.join(args.envs)}",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.supervisor is not None and not args.supervisor.is_file():
        print(f"--supervisor {args.supervisor}: no such file", file=sys.stderr)
        return 2
    raw = args.out / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    records = []
    for env in args.envs:
        for seed in args.seeds:
            path = raw / f"{env}_seed{seed}.json"
            try:
                config = make_config(args, env, seed)
            except ValueError as error:
                print(f"locomotion: {error}", file=sys.stderr)
                return 2
            if path.exists() and not args.overwrite:
                record = json.loads(path.read_text())
                kept = ProtocolConfig.from_dict(record["config"]).to_dict()  # today's defaults
                if json.loads(json.dumps(kept)) != json.loads(json.dumps(config.to_dict())):
                    print(
                        f"{path} was made with another config; use --overwrite or another --out",
                        file=sys.stderr,
                    )
                    return 2
                print(f"{path}: kept", flush=True)
            else:
                record = run_protocol(config, log=lambda line: print(line, flush=True))
                record["command"] = "ros2 run dart_locomotion locomotion " + shlex.join(
                    sys.argv[1:] if argv is None else argv
                )
                path.write_text(json.dumps(record, indent=1) + "\n")
            records.append(record)
    summary = summarise(records)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (args.out / "summary.md").write_text(markdown(summary))
    plot(summary, args.out / "locomotion.png")
    print(f"wrote {args.out / 'summary.json'} and {args.out / 'locomotion.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

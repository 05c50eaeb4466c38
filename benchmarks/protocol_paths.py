"""The protocol through the graph against the same protocol in one process: wall-time ratio.

Both run one seed of the same profile and methods (BC and DART alpha=3 by default: the
in-process screen cannot run DAgger, which needs the policy in the loop): N0 clean
demonstrations, the validation demonstrations, a fit, Sigma_hat_1, N1 more per method, a
final fit and the evaluation, with the same sizes and epochs.

  graph     `ros2 run dart_bringup experiment` (sim, teleop, injector and recorder as nodes
            over DDS, bags written and read back, fits from the bags); its evaluation as the
            profile says (`inprocess`: dart_bringup.evaluate, the graph's outcomes).
  one       `ros2 run dart_bringup screen`: the same cores in a plain loop, no ROS, no bags.

Prints both wall times, the ratio graph / one and where the graph's time goes (collection,
fits, evaluation: from results.json); target ratio <= 2; exit 1 when missed. Run it alone on
the machine: another heavy job skews both sides differently. `--json PATH` writes the rows for
benchmarks/run_all.py (bench_result.py).

    source launch_scripts/env.sh && python benchmarks/protocol_paths.py [--n0 10 --n1 30 ...]
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_result import add_json_argument, finish, row

TARGET = 2.0


def run(command: list[str], cwd: Path) -> float:
    start = time.monotonic()
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return time.monotonic() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--n0", type=int, default=4)
    parser.add_argument("--n1", type=int, default=8)
    parser.add_argument("--val", type=int, default=2)
    parser.add_argument("--evaluations", type=int, default=8)
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--methods", nargs="+", default=["bc", "dart3"])
    parser.add_argument("--evaluation", choices=["inprocess", "graph"], default="inprocess")
    add_json_argument(parser)
    args = parser.parse_args(argv)
    sizes = {
        "demos_initial": args.n0,
        "demos_more": args.n1,
        "demos_val": args.val,
        "evaluations": args.evaluations,
        "epochs": args.epochs,
        "methods": args.methods,
        "seeds": [0],
        "evaluation": args.evaluation,
    }
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        config = tmp / "sizes.yaml"
        config.write_text(json.dumps(sizes))  # JSON is YAML
        graph_s = run(
            ["ros2", "run", "dart_bringup", "experiment", "--profile", args.profile,
             "--config", str(config), "--out", str(tmp / "graph")], tmp,
        )  # fmt: skip
        one_s = run(
            ["ros2", "run", "dart_bringup", "screen", "--profile", args.profile, "--config",
             str(config), "--methods", *args.methods, "--out", str(tmp / "one.json")], tmp,
        )  # fmt: skip
        results = json.loads((tmp / "graph" / "results.json").read_text())["results"]
    shared_collect, shared_fit = (results[0][k] for k in ("shared_collect_wall_s",
                                                          "shared_train_wall_s"))  # fmt: skip
    collect = shared_collect + sum(r["collect_wall_s"] - shared_collect for r in results)
    fits = shared_fit + sum(r["train_wall_s"] - shared_fit for r in results)
    evals = sum(r["wall_s"] for r in results)
    ratio = graph_s / one_s
    print(f"sizes: {sizes}")
    print(f"graph (experiment): {graph_s:7.1f} s  (collection {collect:.0f} s, fits {fits:.0f} "
          f"s, evaluation {evals:.0f} s, the rest start-up and reading bags)")  # fmt: skip
    print(f"one process (screen): {one_s:5.1f} s")
    print(f"ratio graph / one process: {ratio:.2f} (target <= {TARGET}): "
          f"{'pass' if ratio <= TARGET else 'MISSED'}")  # fmt: skip
    figure = f"protocol wall time through the graph, {'+'.join(args.methods)} (vs one process)"
    return finish(args, [row(figure, graph_s, one_s, unit="s", target=TARGET)])


if __name__ == "__main__":
    sys.exit(main())

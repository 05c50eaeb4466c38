"""DART against BC and DAgger seed by seed on Walker2d (squashed PPO supervisor): every method
of a seed has the same first demonstration and the same evaluation starts, so the difference
per seed is the paired comparison. Mean difference, 95% t-interval, seeds DART won; for the
first 5 seeds and for all 10.

    source launch_scripts/env.sh
    python docs/results/locomotion/walker2d_ppo_squash_10seeds_20it/paired.py
"""

import json
from pathlib import Path

import numpy as np

from dart_locomotion.results import interval

HERE = Path(__file__).resolve().parent
RUNS = [
    HERE.parent / "walker2d_ppo_squash_5seeds_20it",
    HERE.parent / "walker2d_ppo_squash_seeds5to9",
]


def rewards(path: Path, method: str) -> dict[int, float]:
    evaluations = json.loads(path.read_text())["methods"][method]["evaluations"]
    return {e["demonstrations"]: e["reward"] for e in evaluations}


def main() -> None:
    files = [f for run in RUNS for f in sorted((run / "raw").glob("walker2d_seed*.json"))]
    for label, chosen in (("seeds 0-4", files[:5]), ("seeds 0-9", files)):
        print(label)
        for k in (5, 10, 15, 20):
            row = []
            for other in ("bc", "dagger"):
                diff = np.array([rewards(f, "dart")[k] - rewards(f, other)[k] for f in chosen])
                ci = interval(diff)
                row.append(f"DART - {other} {ci['mean']:.0f} +- {ci['high'] - ci['mean']:.0f} "
                           f"(DART higher in {(diff > 0).sum()} of {len(diff)})")  # fmt: skip
            print(f"  after {k}: " + "; ".join(row))


if __name__ == "__main__":
    main()

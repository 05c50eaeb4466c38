"""How long each method's demonstrations last, and what they earn, in iterations 2-7 (before
DART's second update) and 8-20, mean over the seeds' raw records; DART's Sigma trace per update.
Shows whether the supervisor recovers from the noise it is given.

    source launch_scripts/env.sh
    python docs/results/locomotion/hopper_ppo_squash_5seeds_20it/demo_lengths.py [RUN ...]

RUN: folders beside this one's (default: the squashed PPO runs of Hopper and HalfCheetah).
"""

import json
import sys
from pathlib import Path

import numpy as np

RUNS = Path(__file__).resolve().parents[1]


DEFAULT = ("hopper_ppo_squash_5seeds_20it", "halfcheetah_ppo_squash_5seeds_20it")


def main(runs=DEFAULT) -> None:
    for run in runs:
        raw = RUNS / run / "raw"
        records = [json.loads(f.read_text()) for f in sorted(raw.glob("*_seed*.json"))]
        env = records[0]["env"]
        print(f"{env} ({len(records)} seeds): steps and collection reward per demonstration")
        for method in records[0]["methods"]:
            its = [i for r in records for i in r["methods"][method]["iterations"]]
            cells = []
            for low, high in ((2, 7), (8, 20)):
                chosen = [i for i in its if low <= i["iteration"] <= high]
                steps = np.mean([i["steps"] for i in chosen])
                reward = np.mean([i["collection_reward"] for i in chosen])
                cells.append(f"it {low}-{high}: {steps:4.0f} steps, {reward:5.0f}")
            print(f"  {method:>13}  " + "  |  ".join(cells))
        traces = [[np.trace(np.array(u["sigma"])) for u in r["methods"]["dart"]["sigma_updates"]
                   if "sigma" in u] for r in records]  # fmt: skip
        print(f"  DART tr Sigma per update, per seed: {np.round(traces, 3).tolist()}")


if __name__ == "__main__":
    main(sys.argv[1:] or DEFAULT)

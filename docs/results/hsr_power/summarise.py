"""Pool the runs in this folder: per run name (supervisor, size) and method, successes with
Wilson intervals, the supervisor's own demonstrations, the fits' CPU seconds, the noise
realised against the intended, and the paired per-seed differences to BC with a t interval
over seeds (the seeds, not the starts, are the repetitions).

    python docs/results/hsr_power/summarise.py > docs/results/hsr_power/summary.md
"""

import json
import sys
from pathlib import Path

import numpy as np

from dart_locomotion.results import interval
from dart_trainer.stats import wilson_interval

HERE = Path(__file__).resolve().parent


def load() -> dict:
    rows = {}
    for path in sorted(HERE.glob("*_s*.json")):
        if not path.stat().st_size:  # a placeholder: a run that was not made
            continue
        name = path.stem.rsplit("_s", 1)[0]
        data = json.loads(path.read_text())
        n = data["profile"]["evaluations"]
        for run in data["runs"]:
            for method, m in run["methods"].items():
                rows.setdefault((name, method), []).append((run["seed"], m, n))
    return rows


def paired(rows, name, method, base_name, base="bc"):
    """Per-seed success-rate differences method - base (points) and a 95% t interval."""
    ours = {s: m["successes"] / n for s, m, n in rows.get((name, method), [])}
    theirs = {s: m["successes"] / n for s, m, n in rows.get((base_name, base), [])}
    diffs = 100 * np.array([ours[s] - theirs[s] for s in sorted(ours) if s in theirs])
    t = interval(diffs)
    return diffs, None if len(diffs) < 2 else (t["low"], t["high"])


def main() -> int:
    rows = load()
    print("| run | method | seeds | success | 95% interval | per seed | supervisor's demos "
          "| fits, CPU s per seed | loss: supervisor's / own states "
          "| realised / intended noise |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (name, method), runs in rows.items():
        k = sum(m["successes"] for _, m, _ in runs)
        n = sum(n for _, _, n in runs)
        low, high = wilson_interval(k, n)
        fractions = [m["realised_fraction"] for _, m, _ in runs if m.get("realised_fraction")]
        fraction = f"{np.mean(fractions):.0%}" if fractions else "-"
        supervised = sum(m["supervisor_successes"] for _, m, _ in runs)
        cpu = [m["fit_cpu_s"] for _, m, _ in runs if "fit_cpu_s" in m]
        cpu_text = f"{np.mean(cpu):.0f}" if cpu else "-"
        losses = [(m["supervisor_loss"], m["robot_loss"]) for _, m, _ in runs]
        sup_loss, robot_loss = np.mean(losses, axis=0)
        print(f"| {name} | {method} | {', '.join(str(s) for s, _, _ in runs)} | {k}/{n} "
              f"({k / n:.0%}) | [{low:.0%}, {high:.0%}] | "
              f"{', '.join(str(m['successes']) for _, m, _ in runs)} | {supervised} | "
              f"{cpu_text} | {sup_loss:.4f} / {robot_loss:.4f} | {fraction} |")  # fmt: skip
    print()
    for name, method in rows:
        if method == "bc":
            continue
        base_name = name if (name, "bc") in rows else name.replace("_dagger", "")
        diffs, interval = paired(rows, name, method, base_name)
        if not len(diffs):
            continue
        text = (
            "" if interval is None else f"; 95% t interval [{interval[0]:+.1f}, {interval[1]:+.1f}]"
        )
        per_seed = ", ".join(f"{d:+.0f}" for d in diffs)
        print(f"- {name} {method} - {base_name} bc per seed (points): {per_seed}; "
              f"mean {diffs.mean():+.1f}{text}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

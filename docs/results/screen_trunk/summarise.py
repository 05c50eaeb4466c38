"""Pool the screens in this folder: successes per supervisor and method, Wilson intervals,
the per-seed difference DART (alpha=3) - BC, and the noise realised against the intended.

    python docs/results/screen_trunk/summarise.py > docs/results/screen_trunk/summary.md
"""

import json
import sys
from pathlib import Path

import numpy as np

from dart_trainer.stats import wilson_interval

HERE = Path(__file__).resolve().parent


def main() -> int:
    rows = {}
    for path in sorted(HERE.glob("*_s*.json")):
        supervisor = path.stem.rsplit("_s", 1)[0]
        data = json.loads(path.read_text())
        n = data["profile"]["evaluations"]
        for run in data["runs"]:
            for method, m in run["methods"].items():
                rows.setdefault((supervisor, method), []).append((run["seed"], m, n))
    print(
        "| supervisor | method | seeds | success | 95% interval | per seed | realised / intended "
        "noise trace |"
    )
    print("|---|---|---|---|---|---|---|")
    for (supervisor, method), runs in rows.items():
        k = sum(m["successes"] for _, m, _ in runs)
        n = sum(n for _, _, n in runs)
        low, high = wilson_interval(k, n)
        fractions = [m["realised_fraction"] for _, m, _ in runs if m["realised_fraction"]]
        fraction = f"{np.mean(fractions):.0%}" if fractions else "-"
        seeds = ", ".join(str(s) for s, _, _ in runs)
        per_seed = ", ".join(str(m["successes"]) for _, m, _ in runs)
        print(
            f"| {supervisor} | {method} | {seeds} | {k}/{n} ({k / n:.0%}) | [{low:.0%}, "
            f"{high:.0%}] | {per_seed} | {fraction} |"
        )
    print()
    for supervisor in sorted({s for s, _ in rows}):
        bc = {s: m["successes"] / n for s, m, n in rows.get((supervisor, "bc"), [])}
        dart = {s: m["successes"] / n for s, m, n in rows.get((supervisor, "dart3"), [])}
        diffs = [dart[s] - bc[s] for s in sorted(bc) if s in dart]
        if diffs:
            print(
                f"{supervisor}: DART (alpha=3) - BC per seed (points): "
                f"{', '.join(f'{100 * d:+.0f}' for d in diffs)}; mean {100 * np.mean(diffs):+.1f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

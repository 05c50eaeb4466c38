"""The experiment's report: runs/<timestamp>/report.md and its PNG plots.

    ros2 run dart_bringup report runs/a/results.json runs/b/results.json --out runs/ab

Success per method with Wilson 95% intervals (pooled over seeds); supervisor success during
collection; training and collection wall time; the surrogate loss on the supervisor's
distribution beside the loss on the robot's own distribution (the paper's covariate-shift
figure); Sigma's entries per round.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from dart_bringup.config import METHODS
from dart_trainer.stats import wilson_interval

# The paper's success rates (human supervisors, the real HSR), by the methods' labels.
PAPER = {METHODS[m].label: rate for m, rate in (("bc", 0.49), ("dart3", 0.79), ("dart6", 0.72))}


def _pooled(results: list) -> list[dict]:
    rows = []
    for method in dict.fromkeys(r["method"] for r in results):
        mine = [r for r in results if r["method"] == method]
        k, n = sum(r["successes"] for r in mine), sum(r["trials"] for r in mine)
        low, high = wilson_interval(k, n)
        rows.append(
            {
                "method": method,
                "k": k,
                "n": n,
                "rate": k / n,
                "low": low,
                "high": high,
                "demos": mine[0]["demos"],
                "sup_k": sum(r["supervisor_success"] for r in mine),
                "sup_n": sum(r["supervisor_episodes"] for r in mine),
                "train_s": sum(r["train_wall_s"] for r in mine),
                "retrains": sum(r["retrains"] for r in mine),
                "collect_s": sum(r["collect_wall_s"] for r in mine),
                "sup_loss": float(np.mean([r["supervisor_loss"] for r in mine])),
                "robot_loss": float(np.mean([r["robot_loss"] for r in mine])),
                "per_seed": [r["successes"] for r in mine],
            }
        )
    return rows


def _plots(out: Path, rows: list, results: list) -> list[str]:
    names = [r["method"] for r in rows]
    x = np.arange(len(rows))
    files = []

    fig, ax = plt.subplots(figsize=(8, 4))
    rates = np.array([r["rate"] for r in rows])
    errors = np.array([[r["rate"] - r["low"] for r in rows], [r["high"] - r["rate"] for r in rows]])
    ax.bar(x, rates, yerr=errors, capsize=4, color="tab:blue")
    for i, name in enumerate(names):
        if name in PAPER:
            ax.plot(
                i,
                PAPER[name],
                "r_",
                markersize=25,
                mew=2,
                label="paper (human supervisors)" if i == 0 else None,
            )
    ax.set_xticks(x, names, rotation=20)
    ax.set_ylim(0, 1)
    ax.set_ylabel("success on held-out starts")
    ax.set_title("Success per method, Wilson 95% intervals")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=110)
    files.append("success.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(x - 0.2, [r["sup_loss"] for r in rows], 0.4, label="supervisor's distribution")
    ax.bar(x + 0.2, [r["robot_loss"] for r in rows], 0.4, label="robot's own distribution")
    ax.set_xticks(x, names, rotation=20)
    ax.set_ylabel("surrogate loss (MSE to the expert's label)")
    ax.set_title("Covariate shift: loss on the supervisor's vs the robot's distribution")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "covariate_shift.png", dpi=110)
    files.append("covariate_shift.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    labels = ["vx,vx", "vy,vy", "wz,wz", "vx,vy", "vx,wz", "vy,wz"]
    index = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]
    dart = [r for r in results if r["method"].startswith("DART")]
    rounds = [("Sigma_hat_1 (round 1)", np.asarray(dart[0]["sigma_hat"]))] if dart else []
    rounds += [
        (f"{r['method']} (round 2)", np.reshape(r["sigma"], (3, 3)))
        for r in dart
        if r["seed"] == dart[0]["seed"]
    ]
    width = 0.8 / max(1, len(rounds))
    for j, (name, sigma) in enumerate(rounds):
        ax.bar(np.arange(6) + j * width, [sigma[i] for i in index], width, label=name)
    ax.set_xticks(np.arange(6) + 0.4 - width / 2, labels)
    ax.set_ylabel("entry")
    ax.set_title("Sigma's entries per round")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "sigma.png", dpi=110)
    files.append("sigma.png")
    plt.close("all")
    return files


def _noise_table(results: list) -> list[str]:
    """Intended against realised noise per method (mean over seeds): the injector clips to the
    actuator limits, so the realised covariance can fall short of what alpha says."""
    if not all("sigma_realised" in r for r in results):
        return []  # results of an older version: not recorded
    lines = [
        "",
        "Noise in the methods' demonstrations, intended (alpha Sigma_hat_1; isotropic: its trace "
        "spread over the axes) against realised "
        "(executed - label after the clip; DAgger: the robot's deviations), mean over seeds:",
        "",
        "| method | intended std vx, vy, wz | realised std vx, vy, wz | realised / intended "
        "trace |",
        "|---|---|---|---|",
    ]
    for method in dict.fromkeys(r["method"] for r in results):
        mine = [r for r in results if r["method"] == method]
        intended = np.mean(
            [np.reshape(r.get("sigma_intended", r["sigma"]), (3, 3)) for r in mine], axis=0
        )
        realised = np.mean([np.reshape(r["sigma_realised"], (3, 3)) for r in mine], axis=0)
        fractions = [r["realised_fraction"] for r in mine if r["realised_fraction"] is not None]

        def std(m):
            return ", ".join(f"{v:.3f}" for v in np.sqrt(np.diag(m)))

        fraction = f"{np.mean(fractions):.0%}" if fractions else "-"
        lines.append(f"| {method} | {std(intended)} | {std(realised)} | {fraction} |")
    return lines


def _supervisor(profile) -> str:
    params = getattr(profile, "supervisor_params", {})
    text = getattr(profile, "supervisor", "algorithmic")
    return text + (f" ({', '.join(f'{k} {v}' for k, v in params.items())})" if params else "")


def write_report(
    out: Path, profile_name: str, profile, results: list, *, wall_s: float | None
) -> Path:
    rows = _pooled(results)
    plots = _plots(out, rows, results)
    lines = [
        f"# DART vs BC vs DAgger: grasping in clutter in simulation ({profile_name} profile)",
        "",
        f"{profile.demos_initial} demonstrations without noise, then {profile.demos_more} with "
        f"each method's noise; the policy trained on all of them (early stopping on "
        f"{getattr(profile, 'demos_val', 0)} more clean demonstrations, never trained on) is "
        f"evaluated on "
        f"{profile.evaluations} start seeds disjoint from every training seed, for "
        f"{len(profile.seeds)} seed(s) ({', '.join(map(str, profile.seeds))}); "
        f"{profile.epochs} epochs at most; supervisor: "
        f"{_supervisor(profile)}"
        + (f"; total wall time {wall_s / 60:.1f} min on this machine." if wall_s else "."),
        "",
        "| method | demos | success | 95% interval | supervisor success in collection "
        "| training s (fits) | collection s | loss sup. / robot dist. |",
        "|---|---|---|---|---|---|---|---|",
    ]
    seeds = len(profile.seeds) > 1
    if seeds:  # one more column: the successes of each seed's own training run
        lines[-2] += " per seed |"
        lines[-1] += "---|"
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['demos']} | {r['k']}/{r['n']} ({r['rate']:.0%}) | "
            f"[{r['low']:.0%}, {r['high']:.0%}] | {r['sup_k']}/{r['sup_n']} | "
            f"{r['train_s']:.0f} ({r['retrains']}) | {r['collect_s']:.0f} | "
            f"{r['sup_loss']:.4f} / {r['robot_loss']:.4f} |"
            + (f" {', '.join(map(str, r['per_seed']))} |" if seeds else "")
        )
    lines += [
        "",
        "The interval is over the evaluation starts, pooled; it leaves out how much the "
        "policies of different seeds (training runs) differ, which the per-seed column shows."
        if seeds
        else "The interval is over the evaluation starts of one training run.",
        "",
        *_noise_table(results),
        "",
        "The paper (Laskey et al. 2017, Sec. 5.2, human supervisors on the real HSR, 20 "
        "evaluations): BC 49%, DART (alpha=3) 79%, DART (alpha=6) 72%.",
        "",
        *[f"![{p}]({p})" for p in plots],
        "",
    ]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report


def main(argv=None) -> int:
    """Merge the results.json of several runs (e.g. seeds run apart) into one report."""
    import argparse
    import json
    from types import SimpleNamespace

    parser = argparse.ArgumentParser(prog="report", description=main.__doc__)
    parser.add_argument("results", nargs="+", type=Path, help="results.json files")
    parser.add_argument("--out", type=Path, required=True, help="directory for the report")
    args = parser.parse_args(argv)
    runs = [json.loads(p.read_text()) for p in args.results]
    if (
        len({(r["profile"], r["demos_initial"], r["demos_more"], r["evaluations"]) for r in runs})
        > 1
    ):
        parser.error("the runs differ in profile; merge only runs of one profile")
    first = runs[0]
    seeds = tuple(s for r in runs for s in r["seeds"])
    profile = SimpleNamespace(**{**first, "seeds": seeds})
    args.out.mkdir(parents=True, exist_ok=True)
    results = [row for r in runs for row in r["results"]]
    report = write_report(args.out, first["profile"], profile, results, wall_s=None)
    print(report.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

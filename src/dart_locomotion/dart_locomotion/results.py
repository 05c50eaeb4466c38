"""Summaries over seeds (mean and 95% interval) and the figure of the paper's Fig. 3 shape.

Raw results are the per-seed records of `protocol.run_protocol`; `summarise` reduces them per
environment and method, and pairs DART with every other method seed by seed (`paired`); `plot`
draws, per environment, the learned policy's reward per number of demonstrations, the reward of
the executed demonstrations during collection (with the supervisor's own), and the learner's fit
time at each evaluation.
"""

import math

import numpy as np

__all__ = ["interval", "markdown", "paired", "plot", "summarise"]

EARLY = 5  # the last of the "early iterations" whose collection reward the table shows
PAIRED_WITH = "dart"  # the method that `paired` compares every other one with

# Student's t 0.975 quantiles by degrees of freedom (beyond the table: the normal's 1.96).
_T975 = {
    1: 12.706,
    2: 4.303,
    3: 3.182,
    4: 2.776,
    5: 2.571,
    6: 2.447,
    7: 2.365,
    8: 2.306,
    9: 2.262,
    10: 2.228,
    12: 2.179,
    15: 2.131,
    20: 2.086,
    30: 2.042,
    60: 2.000,
}


def interval(values) -> dict:
    """Mean and a 95% t-interval over seeds; the half-width is NaN for one value."""
    values = np.asarray(values, dtype=float)
    n = len(values)
    mean = float(values.mean()) if n else math.nan
    if n < 2:
        return {"n": n, "mean": mean, "low": math.nan, "high": math.nan}
    df = n - 1
    t = next((_T975[k] for k in sorted(_T975, reverse=True) if k <= df), 1.96)
    if df > max(_T975):
        t = 1.96
    half = t * float(values.std(ddof=1)) / math.sqrt(n)
    return {"n": n, "mean": mean, "low": mean - half, "high": mean + half}


def summarise(records: list[dict]) -> dict:
    """{env: {method: {"reward": [...], "collection": [...], "fit_seconds": [...]}}, ...}."""
    out: dict = {}
    for env in sorted({r["env"] for r in records}):
        runs = [r for r in records if r["env"] == env]
        env_out = {
            "seeds": sorted(r["seed"] for r in runs),
            "supervisor": interval([r["supervisor"]["eval_reward"] for r in runs]),
            "methods": {},
        }
        for method in runs[0]["methods"]:
            per = [r["methods"][method] for r in runs if method in r["methods"]]
            evals = [e["iteration"] for e in per[0]["evaluations"]]
            iters = [i["iteration"] for i in per[0]["iterations"]]
            env_out["methods"][method] = {
                "reward": [
                    dict(iteration=k, **interval([p["evaluations"][j]["reward"] for p in per]))
                    for j, k in enumerate(evals)
                ],
                "fit_seconds": [
                    dict(iteration=k, **interval([p["evaluations"][j]["fit_seconds"] for p in per]))
                    for j, k in enumerate(evals)
                ],
                **{
                    key: [
                        dict(iteration=k, **interval([p["evaluations"][j][key] for p in per]))
                        for j, k in enumerate(evals)
                    ]
                    for key in ("robot_loss", "supervisor_loss")
                    if all(key in e for p in per for e in p["evaluations"])
                },
                "collection": [
                    dict(
                        iteration=k,
                        **interval([p["iterations"][j]["collection_reward"] for p in per]),
                    )
                    for j, k in enumerate(iters)
                ],
            }
        if PAIRED_WITH in env_out["methods"]:
            others = [m for m in env_out["methods"] if m != PAIRED_WITH]
            env_out["paired"] = {m: paired(runs, PAIRED_WITH, m) for m in others}
        out[env] = env_out
    return out


def paired(records: list[dict], method: str, other: str) -> list[dict]:
    """`method`'s reward minus `other`'s, seed by seed, at each evaluation: mean, 95%
    t-interval and in how many seeds `method` was higher.

    Within a seed every method starts from the same first demonstration and is evaluated on
    the same starts, so the difference per seed removes what the seed's starts and supervisor
    do to both: the interval of the difference is the paired comparison, narrower than the
    two methods' own intervals side by side when they move together. Seeds that lack either
    method are left out."""
    runs = [r for r in records if method in r["methods"] and other in r["methods"]]
    if not runs:
        return []
    out = []
    for j, e in enumerate(runs[0]["methods"][method]["evaluations"]):
        diff = np.array(
            [
                r["methods"][method]["evaluations"][j]["reward"]
                - r["methods"][other]["evaluations"][j]["reward"]
                for r in runs
            ]
        )
        out.append(dict(iteration=e["iteration"], higher=int((diff > 0).sum()), **interval(diff)))
    return out


def _cell(point: dict, digits: int = 0) -> str:
    if not math.isfinite(point["low"]):
        return f"{point['mean']:.{digits}f}"
    return f"{point['mean']:.{digits}f} ± {point['high'] - point['mean']:.{digits}f}"


def _loss_table(methods: dict, evals: list) -> list[str]:
    """The covariate shift: surrogate loss on the robot's / the supervisor's distribution."""
    rows = [
        "",
        "Surrogate loss of the learner, robot's distribution / supervisor's (noisy) "
        "distribution (mean over seeds):",
        "",
        "| method | " + " | ".join(f"loss @{k}" for k in evals) + " |",
        "|---|" + "---|" * len(evals),
    ]
    for name, m in methods.items():
        if "robot_loss" not in m:
            return []
        cells = [
            f"{r['mean']:.3g} / {s['mean']:.3g}"
            for r, s in zip(m["robot_loss"], m["supervisor_loss"], strict=True)
        ]
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return rows


def markdown(summary: dict) -> str:
    """Per environment: learner reward at each evaluation, collection reward, fit time, and
    the learner's loss on the robot's and on the supervisor's distribution."""
    lines = []
    for env, data in summary.items():
        methods = data["methods"]
        evals = [p["iteration"] for p in next(iter(methods.values()))["reward"]]
        sup = data["supervisor"]
        lines += [
            f"### {env} ({len(data['seeds'])} seeds; mean ± 95% t-interval half-width)",
            "",
            f"Supervisor on the evaluation starts: {_cell(sup)}.",
            "",
            "| method | "
            + " | ".join(f"reward @{k}" for k in evals)
            + " | collection reward (mean of iterations 2..K) | of the supervisor's | "
            + f"iterations 2..{EARLY} | fit CPU s @{evals[-1]} |",
            "|---|" + "---|" * (len(evals) + 4),
        ]
        for name, m in methods.items():
            later = m["collection"][1:] or m["collection"]
            collection = float(np.mean([p["mean"] for p in later]))
            early = [p["mean"] for p in later if p["iteration"] <= EARLY]
            cells = [_cell(p) for p in m["reward"]]
            cells += [f"{collection:.0f}", f"{collection / sup['mean']:.0%}",
                      f"{np.mean(early):.0f}" if early else "-",
                      _cell(m["fit_seconds"][-1], 1)]  # fmt: skip
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines += _loss_table(methods, evals)
        lines += _paired_table(data.get("paired", {}), evals)
        lines.append("")
    return "\n".join(lines)


def _paired_table(pairs: dict, evals: list) -> list[str]:
    if not pairs:
        return []
    rows = [
        "",
        f"{PAIRED_WITH} minus each method, seed by seed (same first demonstration and "
        f"evaluation starts): mean ± 95% t-interval half-width (seeds where {PAIRED_WITH} was "
        "higher):",
        "",
        "| method | " + " | ".join(f"@{k}" for k in evals) + " |",
        "|---|" + "---|" * len(evals),
    ]
    for other, points in pairs.items():
        cells = [f"{_cell(p)} ({p['higher']} of {p['n']})" for p in points]
        rows.append(f"| {PAIRED_WITH} − {other} | " + " | ".join(cells) + " |")
    return rows


def plot(summary: dict, path) -> None:
    """A PNG: one row per environment, three panels (learner, collection, compute)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(summary)
    fig, axes = plt.subplots(len(envs), 3, figsize=(15, 4 * len(envs)), squeeze=False)
    for row, env in zip(axes, envs, strict=True):
        data = summary[env]
        sup = data["supervisor"]["mean"]
        for method, m in data["methods"].items():
            for ax, key in ((row[0], "reward"), (row[1], "collection")):
                xs = [p["iteration"] for p in m[key]]
                mean = np.array([p["mean"] for p in m[key]])
                line = ax.plot(xs, mean, marker="o" if key == "reward" else None, label=method)[0]
                low = np.array([p["low"] for p in m[key]])
                if np.all(np.isfinite(low)):
                    ax.fill_between(
                        xs, low, [p["high"] for p in m[key]], alpha=0.2, color=line.get_color()
                    )
            fits = m["fit_seconds"]
            row[2].errorbar(
                [p["iteration"] for p in fits],
                [p["mean"] for p in fits],
                yerr=_yerr(fits),
                marker="o",
                capsize=3,
                label=method,
            )
        for ax in row[:2]:
            ax.axhline(sup, color="k", linestyle="--", label="supervisor")
        n = len(data["seeds"])
        row[0].set(
            title=f"{env}: learned policy ({n} seeds, 95% CI)",
            xlabel="demonstrations",
            ylabel="reward",
        )
        row[1].set(
            title=f"{env}: reward of executed demonstrations", xlabel="iteration", ylabel="reward"
        )
        row[2].set(
            title=f"{env}: learner fit time",
            xlabel="demonstrations",
            ylabel="CPU seconds (cumulative)",
        )
        for ax in row:
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _yerr(points):
    low = [p["mean"] - p["low"] if math.isfinite(p["low"]) else 0.0 for p in points]
    high = [p["high"] - p["mean"] if math.isfinite(p["high"]) else 0.0 for p in points]
    return [low, high]

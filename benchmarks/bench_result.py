"""The result rows a benchmark prints for `benchmarks/run_all.py`: `--json PATH`, one list.

Each benchmark keeps its own human-readable report and, given `--json PATH`, also writes
its figures as rows, one per target (or per informational number):

    figure    what was measured, one line ("injector hop round trip p50")
    measured  the number itself (float; null when it could not be measured)
    baseline  the same quantity's floor measured in the same run (a relay hop, the bare
              loop), or null where the target is absolute
    ratio     measured / baseline (null without a baseline)
    unit      of measured and baseline ("ms", "steps/s")
    target    the bound (null: an informational row, no verdict)
    op        "<=" or ">=": how the checked value must stand to the target
    on        "ratio" or "measured": the value the target bounds
    pass      true / false; null for an informational row

`finish(args, rows)` writes them and returns the exit code: 1 when any row misses its
target, else 0, so the code and the rows always agree (a crashed node or a lost trial is a
failed row too, via `ok`). Non-finite numbers are written as null
(JSON has no NaN) and a null checked value fails its target.
"""

import argparse
import json
import math
from pathlib import Path

OPS = {"<=": lambda value, target: value <= target, ">=": lambda value, target: value >= target}


def _number(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def row(
    figure: str,
    measured,
    baseline=None,
    *,
    unit: str = "",
    target: float | None = None,
    op: str = "<=",
    on: str = "ratio",
    ok: bool = True,
) -> dict:
    """One result row; `ok` false fails it whatever the number (a lost trial, say)."""
    if op not in OPS or on not in ("ratio", "measured"):
        raise ValueError(f"op must be one of {list(OPS)} and on 'ratio' or 'measured'")
    measured, baseline = _number(measured), _number(baseline)
    ratio = measured / baseline if measured is not None and baseline else None
    if target is None:
        verdict = None
    else:
        value = ratio if on == "ratio" else measured
        verdict = bool(ok and value is not None and OPS[op](value, target))
    return {"figure": figure, "measured": measured, "baseline": baseline, "ratio": ratio,
            "unit": unit, "target": target, "op": op, "on": on, "pass": verdict}  # fmt: skip


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    help = "also write the result rows to PATH (benchmarks/bench_result.py)"
    parser.add_argument("--json", type=Path, metavar="PATH", help=help)


def finish(args: argparse.Namespace, rows: list[dict]) -> int:
    """Write `rows` to args.json when given; 0 when no row misses its target, else 1."""
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if all(r["pass"] is not False for r in rows) else 1

"""Every benchmark with a target, each in its own process, `--repeat` times: one table.

`make bench` (BENCH_ARGS="--quick", "--only sim_rate injector_latency", "--repeat 5") runs
this. Each benchmark in BENCHMARKS is started as `python benchmarks/NAME.py ARGS --json PATH`
in a fresh process group, killed whole at its timeout (the nodes it started through
dart_bringup.launch, in sessions of their own, follow by their PR_SET_PDEATHSIG), and its
rows (bench_result.py: figure, measured, baseline measured in the same run, ratio, target,
pass) are collected. Rounds run every selected benchmark once in turn, `--repeat` rounds, so
each benchmark's repeats meet different moments of the machine's load; the 1-minute load
average is taken before each run.

Per figure the table gives the medians of measured, baseline and ratio over the repeats, the
spread (min / median / max) of the value its target bounds (the ratio, or the measured number
for an absolute target such as a p95 in ms), and pass only when every repeat passed: a figure
within noise of its threshold shows as a spread across it, and fails. A run that crashes, times
out, writes no rows, or exits with a code its rows contradict fails its benchmark. The table
goes to stdout and, with the date, the machine (nproc, CPU model) and the per-run log, to
`--out` (docs/results/bench.md); the exit code is 1 when anything failed, else 0.

Not run here: studies without a target (blind_baselines, expert_success: study numbers, long;
`--studies` or `--only` runs them, as informational rows), and the helpers other benchmarks
start (HELPERS). `--smoke` runs each at its smallest size: for the plumbing, not the numbers,
so it writes no table unless `--out` is given.

    source launch_scripts/env.sh && python benchmarks/run_all.py [--quick] [--only NAME ...]
"""

import argparse
import json
import os
import platform
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = ROOT / "docs" / "results" / "bench.md"


@dataclass(frozen=True)
class Bench:
    """One benchmark script: its full-size and smallest arguments, its limit in seconds."""

    name: str
    args: str = ""  # the full-size run's arguments (shell words)
    smoke: str = ""  # the smallest sizes
    timeout: float = 600.0
    quick: bool = False  # under about a minute: in --quick
    study: bool = False  # no target, long: only with --studies or --only
    script: Path | None = None  # default benchmarks/NAME.py

    @property
    def path(self) -> Path:
        return self.script or HERE / f"{self.name}.py"


BENCHMARKS = (
    Bench("injector_latency", smoke="--samples 30", timeout=300, quick=True),
    Bench("sim_rate", smoke="--seconds 0.3 --windows 2", timeout=300, quick=True),
    Bench("sim_core_rate", smoke="--steps 20", timeout=300, quick=True),
    Bench("bag_write", smoke="--messages 20 --repeats 1", timeout=300, quick=True),
    Bench("recorder_throughput", smoke="--fast-seconds 2 --seconds 3 --rates 100", timeout=600),
    Bench("stopped_reader", smoke="--image 32", timeout=300, quick=True),
    Bench("discovery", smoke="--rounds 1", timeout=600, quick=True),
    Bench("teleop_idle_cpu", smoke="--rounds 1 --warmup 1 --seconds 2", timeout=300, quick=True),
    Bench("trainer_throughput", smoke="--images 200 --repeats 1 --epochs 1", timeout=1200),
    Bench("keyboard_latency", smoke="--trials 2", timeout=600),
    Bench("joy_latency", smoke="--trials 2 --pings 20", timeout=600),
    Bench("console_latency", smoke="--trials 2 --seconds 2", timeout=600),
    Bench(
        "protocol_paths",
        smoke="--n0 2 --n1 1 --val 1 --evaluations 1 --epochs 1 --methods bc",
        timeout=3600,
    ),
    Bench("blind_baselines", smoke="--seeds 2 --demos 1 --horizon 30", timeout=3600, study=True),
    Bench("expert_success", smoke="--seeds 2 --noise 0 0.1", timeout=3600, study=True),
    Bench("close_grace", smoke="--kills 2 --gap-min 1 --gap-max 2", timeout=1800, study=True),
    Bench(
        "soak",
        smoke="--minutes 0.5 --every 2 --warmup 0.1 --out /tmp/dart_soak_smoke",
        timeout=4500,
        study=True,
    ),  # an hour: the soak, only with --studies
)
HELPERS = {
    "bench_result": "the rows' format, imported by every benchmark",
    "run_all": "this runner",
    "raw_counter": "recorder_throughput's bare subscriber",
    "relay_node": "the relay hop of injector_latency, joy_latency and console_latency",
    "image_source": "recorder_throughput's VGA source",
    "console_screenshot": "makes docs/images/console.png; measures nothing",
}


def run_one(bench: Bench, smoke: bool, log_dir: Path, index: int) -> dict:
    """Runs `bench` once in its own process group; the run's record with its rows."""
    stem = f"{bench.name}.{index}"
    json_path, log_path = log_dir / f"{stem}.json", log_dir / f"{stem}.log"
    command = [sys.executable, str(bench.path), *shlex.split(bench.smoke if smoke else bench.args),
               "--json", str(json_path)]  # fmt: skip
    record = {"bench": bench.name, "run": index, "load": os.getloadavg()[0], "log": str(log_path)}
    start = time.monotonic()
    with log_path.open("w") as log:
        process = subprocess.Popen(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                   start_new_session=True)  # fmt: skip
        try:
            rc = process.wait(timeout=bench.timeout)
        except subprocess.TimeoutExpired:
            rc = None
        finally:
            stop_group(process)
    record["wall_s"] = time.monotonic() - start
    record["rc"] = rc
    rows = json.loads(json_path.read_text()) if json_path.exists() else None
    record["rows"] = rows or []
    failed = any(r["pass"] is False for r in record["rows"])
    if rc is None:
        record["status"] = f"timed out after {bench.timeout:g} s"
    elif rc not in (0, 1):
        record["status"] = f"crashed (exit {rc})"
    elif not rows:
        record["status"] = f"no rows (exit {rc})"
    elif rc != int(failed):
        record["status"] = f"exit {rc} but {'a row failed' if failed else 'every row passed'}"
    else:
        record["status"] = "missed" if failed else "ok"
    return record


def stop_group(process: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL, to the group the benchmark leads (it and the nodes it started)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            break
        if gone(process, 10.0):
            break
    process.wait()


def gone(process: subprocess.Popen, seconds: float) -> bool:
    """Whether the process group empties within `seconds` (the leader reaped on the way)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        process.poll()
        try:
            os.killpg(process.pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


def checked(r: dict) -> float | None:
    """The value the row's target bounds; of an informational row, its ratio or measured."""
    if r["target"] is None and r["ratio"] is None:
        return r["measured"]
    return r["ratio"] if r["on"] == "ratio" else r["measured"]


def aggregate(benches: list[Bench], records: list[dict], repeat: int) -> list[dict]:
    """One line per (benchmark, figure) over the repeats; a failed line per broken benchmark."""
    lines = []
    for bench in benches:
        runs = [r for r in records if r["bench"] == bench.name]
        broken = [r for r in runs if r["status"] not in ("ok", "missed")]
        figures = list(dict.fromkeys(row["figure"] for r in runs for row in r["rows"]))
        for figure in figures:
            rows = [row for r in runs for row in r["rows"] if row["figure"] == figure]
            values = [checked(row) for row in rows]
            if all(row["target"] is None for row in rows):
                verdict = None
            else:
                verdict = len(rows) == repeat and all(row["pass"] for row in rows)
            lines.append({"bench": bench.name, "figure": figure, "unit": rows[0]["unit"],
                          "measured": median(row["measured"] for row in rows),
                          "baseline": median(row["baseline"] for row in rows),
                          "ratio": median(row["ratio"] for row in rows),
                          "target": rows[0]["target"], "op": rows[0]["op"], "on": rows[0]["on"],
                          "spread": spread(values), "runs": len(rows),
                          "pass": verdict})  # fmt: skip
        for r in broken:
            lines.append({"bench": bench.name, "figure": f"run {r['run']}: {r['status']}",
                          "unit": "", "measured": None, "baseline": None, "ratio": None,
                          "target": None, "op": "", "on": "", "spread": None, "runs": 1,
                          "pass": False})  # fmt: skip
    return lines


def median(values) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def spread(values) -> tuple | None:
    """(min, median, max) of the numbers; None stands for a run that measured nothing."""
    numbers = [v for v in values if v is not None]
    if not numbers:
        return None
    return min(numbers), statistics.median(numbers), max(numbers), len(values) - len(numbers)


def number(value, unit: str = "") -> str:
    if value is None:
        return "-"
    text = f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    return f"{text} {unit}".strip()


def table(lines: list[dict]) -> str:
    """The markdown table of the aggregated lines."""
    head = ("| benchmark | figure | measured | baseline | ratio | target | min / median / max "
            "| runs | pass |\n|---|---|---|---|---|---|---|---|---|\n")  # fmt: skip
    body = []
    for x in lines:
        unit = x["unit"] if x["on"] == "measured" else ""
        target = "-" if x["target"] is None else f"{x['on']} {x['op']} {number(x['target'], unit)}"
        values = "-"
        if x["spread"] is not None:
            low, mid, high, missing = x["spread"]
            values = " / ".join(number(v) for v in (low, mid, high))
            values += f" ({missing} unmeasured)" if missing else ""
        verdict = {None: "info", True: "pass", False: "**FAIL**"}[x["pass"]]
        body.append(f"| {x['bench']} | {x['figure']} | {number(x['measured'], x['unit'])} | "
                    f"{number(x['baseline'], x['unit'])} | {number(x['ratio'])} | {target} | "
                    f"{values} | {x['runs']} | {verdict} |")  # fmt: skip
    return head + "\n".join(body) + "\n"


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} CPUs (nproc {len(os.sched_getaffinity(0))}), {model}"


def report(args, argv, lines, records, skipped, started: datetime) -> str:
    run_log = "\n".join(
        f"| {r['bench']} | {r['run']} | {r['load']:.2f} | {r['wall_s']:.0f} | {r['rc']} | "
        f"{r['status']} |"
        for r in records
    )
    parts = [
        "# Benchmarks\n",
        f"Written by `python benchmarks/run_all.py {' '.join(argv)}`".rstrip() + f" on "
        f"{started:%Y-%m-%d %H:%M} UTC; {machine()}; {args.repeat} run(s) of each benchmark.",
    ]  # fmt: skip
    if args.smoke:
        parts.append("\n**Smoke run** (`--smoke`): every benchmark at its smallest size to check "
                     "the plumbing; these numbers are not measurements.")  # fmt: skip
    parts += [
        "\nmeasured, baseline, ratio: medians over the runs; min / median / max: of the value "
        "the target bounds; pass: every run passed.\n",
        table(lines),
        "Runs (load: the 1-minute load average just before the run):\n",
        "| benchmark | run | load | wall s | exit | status |\n|---|---|---|---|---|---|",
        run_log,
    ]
    if skipped:
        parts.append("\nNot run: " + "; ".join(f"{name} ({why})" for name, why in skipped) + ".")
    return "\n".join(parts) + "\n"


def main(argv=None, benchmarks=BENCHMARKS) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    names = [b.name for b in benchmarks]
    parser.add_argument("--only", nargs="+", metavar="NAME", help=f"of {', '.join(names)}")
    parser.add_argument("--quick", action="store_true", help="only the fast ones")
    parser.add_argument("--studies", action="store_true", help="also the studies (no target)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each (default 3)")
    parser.add_argument("--smoke", action="store_true", help="smallest sizes: plumbing only")
    parser.add_argument("--out", type=Path, help=f"the table file (default {OUT}; with --smoke, "
                        "none unless given: smoke numbers are not results)")  # fmt: skip
    parser.add_argument("--no-write", action="store_true", help="print the table only")
    parser.add_argument("--log-dir", type=Path, help="each run's log and rows (default: a new "
                        "temporary directory)")  # fmt: skip
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat must be at least 1, got {args.repeat}")
    unknown = sorted(set(args.only or []) - set(names))
    if unknown:
        parser.error(f"--only: unknown benchmark(s) {unknown}; expected some of {names}")
    chosen, skipped = [], []
    for bench in benchmarks:
        if args.only is not None:
            (chosen if bench.name in args.only else skipped).append(bench)
        elif (bench.study and not args.studies) or (args.quick and not bench.quick):
            skipped.append(bench)
        else:
            chosen.append(bench)
    reasons = [(b.name, "a study without a target" if b.study and args.only is None else
                "not in --quick" if args.quick and args.only is None else "not in --only")
               for b in skipped]  # fmt: skip
    started = datetime.now(UTC)
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="dart-bench-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    print(f"{len(chosen)} benchmark(s) x {args.repeat}; logs in {log_dir}", flush=True)
    records = []
    for index in range(args.repeat):
        for bench in chosen:
            record = run_one(bench, args.smoke, log_dir, index)
            records.append(record)
            print(f"[{index + 1}/{args.repeat}] {bench.name}: {record['status']}, "
                  f"{record['wall_s']:.0f} s (load {record['load']:.2f})", flush=True)  # fmt: skip
            if record["status"] not in ("ok", "missed"):
                tail = Path(record["log"]).read_text(errors="replace").splitlines()[-15:]
                print("    " + "\n    ".join(tail), flush=True)
    (log_dir / "runs.json").write_text(json.dumps(records, indent=1) + "\n")
    lines = aggregate(chosen, records, args.repeat)
    text = report(args, argv, lines, records, reasons, started)
    print("\n" + table(lines))
    if args.out is None and not args.smoke:
        args.out = OUT
    if not args.no_write and args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"written to {args.out}")
    failed = [x for x in lines if x["pass"] is False]
    print(f"{len(failed)} failed" if failed else "all targets met", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

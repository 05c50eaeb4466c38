"""A graph's start-up: the project's Fast DDS discovery settings against Fast DDS's own.

The experiment starts a collection graph (recorder, sim, injector, teleop) for every phase and
waits until it is connected (Driver.wait_ready: the driver and the recorder see every topic)
before the first reset. With Fast DDS's discovery defaults (5 announcements 100 ms apart, then
one every 3 s) some of the processes started together miss each other's first announcements
and meet only at the next one, 3 s later; the profile (src/dart_interface/dart_interface/
fastdds.xml) announces 20 times at start and then every second.

Per round, in a fresh process (Fast DDS reads its profile once per process) on a free domain:
start the graph and time until it is connected. Rounds alternate the profile and the same
profile without its discovery settings (the baseline: same transports, same shared-memory
segment). Prints every round, the median and the worst per side; the target bounds the
median: at most 0.6x the baseline's. `--json PATH` writes the rows for benchmarks/run_all.py.

    source launch_scripts/env.sh && python benchmarks/discovery.py [--rounds 6]
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_result import add_json_argument, finish, row

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "src" / "dart_interface" / "dart_interface" / "fastdds.xml"
TARGET = 0.6
DISCOVERY = re.compile(r"\s*<builtin>.*?</builtin>\n", re.DOTALL)


def one_round(out: Path) -> float:
    """Seconds from starting a collection graph until its driver says it is connected."""
    from dart_bringup.driver import run_graph
    from dart_bringup.graphs import (
        SessionSpec,
        collection_graph,
        image_listeners,
        label_listeners,
        recorded_topics,
    )
    from dart_bringup.launch import free_domain

    specs = collection_graph(SessionSpec(out / "data", "round"), seed=0, horizon=20,
                             injector={"mode": "none", "sigma": [0.0] * 9})  # fmt: skip
    with free_domain() as domain:
        start = time.monotonic()
        with run_graph(specs, domain=domain, log_dir=out / "logs") as driver:
            driver.publish_sigma([0.0] * 9)
            driver.wait_ready(image_listeners(specs), recorded_topics(specs),
                              label_listeners=label_listeners(specs))  # fmt: skip
            return time.monotonic() - start


def run_round(profile: Path, tmp: Path, index: int) -> float | None:
    out = tmp / f"round{index}"
    env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)}
    done = subprocess.run([sys.executable, __file__, "--one-round", str(out)], env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    if done.returncode != 0:
        print(f"round {index} failed:\n{done.stderr[-2000:]}", file=sys.stderr)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])["seconds"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=6, help="rounds per side (default 6)")
    parser.add_argument("--one-round", type=Path, metavar="DIR", help=argparse.SUPPRESS)
    add_json_argument(parser)
    args = parser.parse_args(argv)
    if args.one_round:
        print(json.dumps({"seconds": one_round(args.one_round)}))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        baseline = tmp / "fastdds_discovery_defaults.xml"
        baseline.write_text(DISCOVERY.sub("\n", PROFILE.read_text(), count=1))
        assert "<builtin>" not in baseline.read_text() and "<builtin>" in PROFILE.read_text()
        times = {"project": [], "defaults": []}
        for i in range(args.rounds):
            times["project"].append(run_round(PROFILE, tmp, 2 * i))
            times["defaults"].append(run_round(baseline, tmp, 2 * i + 1))
    complete = all(v is not None for vs in times.values() for v in vs)
    summary = {}
    for name, values in times.items():
        seen = [v for v in values if v is not None]
        summary[name] = (statistics.median(seen) if seen else None, max(seen, default=None))
        shown = ", ".join("failed" if v is None else f"{v:.2f}" for v in values)
        print(f"{name:9s} graph connected after (s), per round: {shown}")
    (project, project_worst), (defaults, defaults_worst) = summary["project"], summary["defaults"]
    rows = [
        row("collection graph start-up until connected, median (vs Fast DDS discovery "
            "defaults)", project, defaults, unit="s", target=TARGET, ok=complete),
        row("collection graph start-up until connected, worst round (vs Fast DDS discovery "
            "defaults)", project_worst, defaults_worst, unit="s"),
    ]  # fmt: skip
    code = finish(args, rows)
    print(f"median: project {project} s, defaults {defaults} s; ratio {rows[0]['ratio']} "
          f"(target <= {TARGET}): {'pass' if code == 0 else 'MISSED'}")  # fmt: skip
    return code


if __name__ == "__main__":
    sys.exit(main())

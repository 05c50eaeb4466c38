"""An idle teleop's CPU: a human source (the simulated human) against the algorithmic one.

A human source holds the operator's command and stops it when its hold runs out. That check
was a 100 Hz poll, which kept an idle teleop with the simulated human at 17% of a core; it is
now a timer set to the hold's end (dart_interface.human). Per round, on a free domain with no
sim (nothing to answer: the node idles): start `teleop` with each source, let it settle
`--warmup` s, then read its CPU time (user + system, /proc) over `--seconds`. Prints every
round and the medians; the target bounds the median share of the simulated human against
the algorithmic source's in the same run: at most 2x. `--json PATH` writes the rows for
benchmarks/run_all.py.

    source launch_scripts/env.sh && python benchmarks/teleop_idle_cpu.py [--rounds 3]
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench_result import add_json_argument, finish, row

TARGET = 2.0
HZ = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / HZ  # utime + stime


def idle_share(source: str, warmup: float, seconds: float, log_dir: Path) -> float:
    """The share of one core an idle teleop with `source` uses."""
    from dart_bringup.launch import NodeProcess, free_domain

    with free_domain() as domain:
        node = NodeProcess("dart_teleop", "teleop", {"source": source}, domain=domain,
                           log_dir=log_dir)  # fmt: skip
        try:
            time.sleep(warmup)
            if not node.alive():
                raise RuntimeError(f"teleop source:={source} exited: {node.log()[-2000:]}")
            start, t0 = time.monotonic(), cpu_seconds(node.process.pid)
            time.sleep(seconds)
            used = cpu_seconds(node.process.pid) - t0
            return used / (time.monotonic() - start)
        finally:
            node.stop()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--warmup", type=float, default=4.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    add_json_argument(parser)
    args = parser.parse_args(argv)
    shares = {"simulated": [], "algorithmic": []}
    with tempfile.TemporaryDirectory(prefix="teleop_idle_") as tmp:
        for i in range(args.rounds):
            for source in shares:
                share = idle_share(source, args.warmup, args.seconds, Path(tmp))
                shares[source].append(share)
                print(f"round {i}: teleop source:={source} idle: {100 * share:.1f}% of a core",
                      flush=True)  # fmt: skip
    human, baseline = (statistics.median(shares[s]) for s in ("simulated", "algorithmic"))
    print(f"median: simulated human {100 * human:.1f}%, algorithmic {100 * baseline:.1f}% of a "
          f"core; ratio {human / baseline:.2f} (target <= {TARGET})")  # fmt: skip
    rows = [row("idle teleop CPU, simulated human source (vs the algorithmic source)", 100 * human,
                100 * baseline, unit="% of a core", target=TARGET)]  # fmt: skip
    return finish(args, rows)


if __name__ == "__main__":
    sys.exit(main())

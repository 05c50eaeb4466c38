"""How often a recorder crash needs a repair, and how many land in close_grace (issue 12).

    python benchmarks/close_grace.py --kills 30

One lockstep session (the simulated human, 48x48 images, horizon 60, next 0.3 s after each
end) under the session's restart policy; the recorder is SIGKILLed `--kills` times, each at a
random moment (a uniform gap in [--gap-min, --gap-max] s after its last restart). The session
restarts it with resume:=true, which repairs what the dead one left open. Each kill is placed
on the session's own timeline (its episode-end lines, printed within 0.1 s of the end):

- in a close window: an episode had ended less than close_grace (0.5 s) before the kill, so
  all its data had arrived; a recorder that holds the bag open for the grace needs a repair;
- otherwise the kill fell inside a running episode (a repair nothing avoids) or between two.

Then the manifest: the repaired and incomplete episodes (the repairs made), and how many of
them had ended (their done status in the bag): the repairs an episode closed at its end, as
the router does when nothing more is due, would not have needed. An informational study.
"""

import argparse
import itertools
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from bench_result import add_json_argument, finish, row

CLOSE_GRACE = 0.5  # s, the recorder's default
END = re.compile(r"session: episode (\d+) \(seed \d+\) .* in \d+ steps")
RESTART = re.compile(r"recorder exited with code -9; restarted \((\d+) of \d+\) as pid (\d+)")
PIDS = re.compile(r"node pids: (.*)")


def had_ended(bag: Path) -> bool:
    """Whether a (repaired) episode's bag holds its done status, read back with rosbags."""
    from rosbags.highlevel import AnyReader

    from dart_interface.status import EpisodeStatus
    from dart_teleop.bag import TYPESTORE

    if not (bag / "metadata.yaml").is_file():
        return False  # nothing readable was salvaged: `incomplete`
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        statuses = [c for c in reader.connections if c.topic.endswith("/hsr/episode")]
        for connection, _, raw in reader.messages(connections=statuses):
            if EpisodeStatus.from_msg(reader.deserialize(raw, connection.msgtype)).done:
                return True
    return False


def default_sigint() -> None:
    """SIGINT back to its default in the session (a background job starts with it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--kills", type=int, default=30)
    p.add_argument("--gap-min", type=float, default=2.0)
    p.add_argument("--gap-max", type=float, default=8.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--data-dir", type=Path, default=Path(f"/tmp/dart_close_grace_{os.getpid()}"))
    add_json_argument(p)
    return p.parse_args()


def main() -> int:
    args = parse()
    rng = random.Random(args.seed)
    command = [sys.executable, "-m", "dart_bringup.session", "--source", "simulated",
               "--mode", "bc", "--lockstep", "--no-console", "--data-dir", str(args.data_dir),
               "--session", "cg", "--horizon", "60", "--image", "48x48",
               "-p", "next_delay:=0.3", "--respawn-delay", "0.2",
               "--respawn-max", str(args.kills + 1)]  # fmt: skip
    lines = []  # (monotonic time seen, line)
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, preexec_fn=default_sigint)  # fmt: skip

    def pump():
        for line in process.stdout:
            lines.append((time.monotonic(), line))

    threading.Thread(target=pump, daemon=True).start()

    def wait_for(pattern, after: int, timeout: float = 120.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for index, (_, line) in enumerate(lines[after:], after):
                if m := pattern.search(line):
                    return index, m
            time.sleep(0.02)
        raise TimeoutError(f"no line matching {pattern.pattern}:\n" + "".join(t for _, t in lines))

    kills = []  # monotonic time of each kill
    try:
        index, m = wait_for(PIDS, 0)
        pid = int(dict(item.rsplit(" ", 1) for item in m[1].strip().split(", "))["recorder"])
        for _ in range(args.kills):
            time.sleep(rng.uniform(args.gap_min, args.gap_max))
            kills.append(time.monotonic())
            os.kill(pid, signal.SIGKILL)
            index, m = wait_for(RESTART, index + 1)
            pid = int(m[2])
        time.sleep(args.gap_max)  # an episode or two with the last recorder
    except BaseException:
        print("".join(line for _, line in lines), file=sys.stderr)
        raise
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(120)
        except subprocess.TimeoutExpired:
            process.kill()
    time.sleep(0.3)
    ends = [t for t, line in lines if END.search(line)]
    in_window = sum(any(0 <= kill - end < CLOSE_GRACE for end in ends) for kill in kills)
    lengths = [b - a for a, b in itertools.pairwise(ends)]
    mean_cycle = sum(lengths) / len(lengths) if lengths else float("nan")

    from dart_interface.manifest import read_manifest

    records = read_manifest(args.data_dir / "cg").episodes
    repaired = [r for r in records if r.status in ("repaired", "incomplete")]
    ended = [r for r in repaired if had_ended(args.data_dir / "cg" / r.dir)]
    print(f"close_grace: {len(kills)} recorder SIGKILLs over {len(ends)} episode ends "
          f"(one every {mean_cycle:.2f} s, end to end)")  # fmt: skip
    print(f"close_grace: {in_window} kills ({in_window / len(kills):.0%}) fell within "
          f"{CLOSE_GRACE} s after an episode's end (about close_grace / cycle = "
          f"{CLOSE_GRACE / mean_cycle:.0%}): with the bag held open for close_grace, each "
          "needs a repair of an episode whose data had all come")  # fmt: skip
    print(f"close_grace: the manifest holds {len(repaired)} repaired or incomplete episodes "
          f"of {len(records)}; {len(ended)} of them had ended (their done status is in the "
          f"bag): repairs a bag closed at its end would not need")  # fmt: skip
    rows = [
        row("recorder kills within close_grace of an episode end", in_window / len(kills),
            unit="fraction"),
        row("episodes repaired after the kills, per kill", len(repaired) / len(kills),
            unit="per kill"),
        row("of them ended before the kill (a repair an early close avoids), per kill",
            len(ended) / len(kills), unit="per kill"),
    ]  # fmt: skip
    return finish(args, rows)


if __name__ == "__main__":
    sys.exit(main())

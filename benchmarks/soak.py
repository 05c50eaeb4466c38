"""The soak (issue 12): a long real-time DART session with images and the simulated human.

    python benchmarks/soak.py --minutes 60 --out docs/results/soak

Runs `ros2 run dart_bringup session --source simulated --mode dart3 --no-console` in real time
(10 Hz, 128x128 images, horizon 300, the trainer's round after 10 episodes), samples the
resident memory of every node (and the session's driver) every `--every` seconds, and after
`--minutes` ends it with Ctrl-C (SIGINT), as an operator would. Then it checks every episode:

- drops per topic, counted from the bags with rosbags' reader (a reader we did not write):
  each observation must have its image, camera_info and joint_states, each but the terminal
  one its label and its executed command; plus the recorder's own drop counts (summary);
- integrity: each episode's manifest status, and its bag read back in full.

Targets: zero drops; each node's memory flat within 5% after the warm-up (`--warmup` minutes:
imports, the first episodes, the trainer's round), i.e. (max - min) / median of its samples
after the warm-up. Writes memory.csv, soak.json and memory.png to --out and prints a table.
Exit 1 on a missed target. Not a CI test: it runs for an hour.
"""

import argparse
import csv
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from bench_result import add_json_argument, finish, row

OBSERVATIONS = ("/hsr/head_camera/image_raw", "/hsr/head_camera/camera_info",
                "/hsr/joint_states")  # fmt: skip
ANSWERS = ("/dart/supervisor/cmd_vel", "/hsr/cmd_vel")
NODES = ("recorder", "sim", "injector", "teleop", "trainer")
EPISODE_END = r"session: episode \d+ \(seed \d+\) .* in \d+ steps"


def parent_pids() -> dict[int, int]:
    """pid -> parent pid of every process."""
    found = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            found[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    return found


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def node_memory(session_pid: int) -> dict[str, float]:
    """Resident MB per node: the node's process and its own children, found by command line."""
    parents = parent_pids()
    tree = {session_pid}
    changed = True
    while changed:
        changed = False
        for pid, parent in parents.items():
            if parent in tree and pid not in tree:
                tree.add(pid)
                changed = True
    memory = {"session": rss_mb(session_pid)}
    for pid in tree - {session_pid}:
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        for node in NODES:
            if re.search(rf"(/|\b){node}( |$)", command):
                memory[node] = memory.get(node, 0.0) + rss_mb(pid)
                break
    return memory


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def episode_check(bag_dir: Path) -> dict:
    """Per-topic counts of what an episode's bag lacks, read back in full with rosbags."""
    from dart_teleop.bag import header_stamps

    stamps = {topic: set(found) for topic, found in header_stamps(bag_dir).items()}
    images = stamps.get(OBSERVATIONS[0], set())
    answered = images - {max(images)} if images else set()
    missing = {t: len(images - stamps.get(t, set())) for t in OBSERVATIONS[1:]}
    missing.update({t: len(answered - stamps.get(t, set())) for t in ANSWERS})
    return {"observations": len(images), "missing": missing}


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument("--every", type=float, default=10.0, help="s between memory samples")
    p.add_argument("--warmup", type=float, default=10.0, help="minutes before flatness counts")
    p.add_argument("--out", type=Path, default=Path("docs/results/soak"))
    p.add_argument("--data-dir", type=Path, default=None,
                   help="where the session goes (default a new /tmp/dart_soak_PID)")  # fmt: skip
    add_json_argument(p)
    return p.parse_args()


def main() -> int:
    args = parse()
    args.out.mkdir(parents=True, exist_ok=True)
    data = args.data_dir or Path(f"/tmp/dart_soak_{os.getpid()}")
    command = [sys.executable, "-m", "dart_bringup.session", "--source", "simulated",
               "--mode", "dart3", "--no-console", "--data-dir", str(data), "--session", "soak",
               "--horizon", "300", "--image", "128x128", "--train-after", "10",
               "-p", "next_delay:=1.0"]  # fmt: skip
    print("soak:", " ".join(command), flush=True)
    lines = []
    # SIGINT back to its default in the session: a shell starts a background job (`... &`)
    # with SIGINT ignored, and Python keeps an ignored SIGINT ignored, so the Ctrl-C that
    # ends the soak would be lost.
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, preexec_fn=_default_sigint)  # fmt: skip

    def pump():
        for line in process.stdout:
            lines.append(line)

    threading.Thread(target=pump, daemon=True).start()
    start = time.monotonic()
    samples = []  # (minutes, node, MB)
    while time.monotonic() - start < args.minutes * 60 and process.poll() is None:
        minutes = (time.monotonic() - start) / 60
        for node, mb in node_memory(process.pid).items():
            samples.append((minutes, node, mb))
        time.sleep(args.every)
    ended_early = process.poll() is not None
    # End between two episodes, as an operator would: Ctrl-C just after an episode's end (the
    # simulated human presses next 1 s later), so no episode is cut short by the soak's end.
    ends = len(re.findall(EPISODE_END, "".join(lines)))
    deadline = time.monotonic() + 120
    while len(re.findall(EPISODE_END, "".join(lines))) == ends and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    code = process.wait(300)
    time.sleep(0.5)
    output = "".join(lines)
    (args.out / "session.log").write_text(output)

    from dart_interface.manifest import read_manifest

    records = read_manifest(data / "soak").episodes
    episodes, missing = [], {t: 0 for t in OBSERVATIONS[1:] + ANSWERS}
    for record in records:
        found = {"episode": record.episode, "status": record.status, "steps": record.steps,
                 "unmatched": dict(record.unmatched)}  # fmt: skip
        try:
            found.update(episode_check(data / "soak" / record.dir))
            for topic, n in found["missing"].items():
                missing[topic] += n
        except Exception as err:  # an unreadable bag is a finding, not a crash
            found["error"] = f"{type(err).__name__}: {err}"
        episodes.append(found)
    drops = re.search(r"summary: drops: (.*)", output)
    flat = {}
    for node in sorted({n for _, n, _ in samples}):
        after = [mb for m, n, mb in samples if n == node and m >= args.warmup]
        if after:
            after_sorted = sorted(after)
            median = after_sorted[len(after) // 2]
            flat[node] = {"median_mb": round(median, 1), "min_mb": round(min(after), 1),
                          "max_mb": round(max(after), 1),
                          "spread": round((max(after) - min(after)) / median, 4)}  # fmt: skip
    with open(args.out / "memory.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["minutes", "node", "rss_mb"])
        writer.writerows((round(m, 3), n, round(mb, 2)) for m, n, mb in samples)
    unreadable = [e for e in episodes if "error" in e]
    statuses = {}
    for e in episodes:
        statuses[e["status"]] = statuses.get(e["status"], 0) + 1
    result = {
        "minutes": args.minutes, "session_exit": code, "ended_early": ended_early,
        "episodes": len(episodes), "statuses": statuses, "unreadable": unreadable,
        "observations": sum(e.get("observations", 0) for e in episodes),
        "missing_per_topic": missing,
        "recorder_drops": drops.group(1) if drops else None,
        "memory_after_warmup": flat, "warmup_minutes": args.warmup,
        "successes": len(re.findall(r"\) success in", output)),
        "rounds": re.findall(r"Sigma of round (\d+) published", output),
    }  # fmt: skip
    (args.out / "soak.json").write_text(json.dumps({**result, "per_episode": episodes}, indent=1))
    plot(samples, args.warmup, args.out / "memory.png")
    print(json.dumps(result, indent=1))
    # Lost data: a topic's sample missing from a bag, or what the recorder could not assign
    # (unmatched, late, unassigned). Duplicates (a resent observation) lose nothing.
    kinds = {
        kind.strip(): int(n)
        for n, kind in re.findall(r"(\d+) ([a-z ]+)", drops.group(1) if drops else "")
    }
    lost = {k: n for k, n in kinds.items() if not k.startswith(("duplicate", "not written"))}
    zero_drops = (
        bool(drops) and not any(missing.values()) and not unreadable and not any(lost.values())
    )
    flat_ok = bool(flat) and all(v["spread"] <= 0.05 for v in flat.values())
    print(f"soak: zero drops {'yes' if zero_drops else 'NO'}; memory flat within 5% "
          f"{'yes' if flat_ok else 'NO'} (" + ", ".join(
              f"{n} {v['spread']:.1%}" for n, v in flat.items()) + ")")  # fmt: skip
    ran = code == 0 and not ended_early
    rows = [row("samples lost (every topic, and the recorder's unmatched and late)",
                sum(missing.values()) + sum(lost.values()), unit="samples", target=0,
                on="measured", ok=ran and bool(drops) and not unreadable)]  # fmt: skip
    rows += [row(f"{node} memory spread after the warm-up", v["spread"], unit="fraction",
                 target=0.05, on="measured", ok=ran) for node, v in flat.items()]  # fmt: skip
    return finish(args, rows)


def plot(samples, warmup: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for node in sorted({n for _, n, _ in samples}):
        points = [(m, mb) for m, n, mb in samples if n == node]
        ax.plot([p[0] for p in points], [p[1] for p in points], label=node)
    ax.axvline(warmup, color="grey", linestyle="--", linewidth=0.8)
    ax.text(warmup, ax.get_ylim()[1] * 0.97, " warm-up ends", color="grey", va="top")
    ax.set_xlabel("minutes into the session")
    ax.set_ylabel("resident memory (MB)")
    ax.set_title("Soak: a real-time DART session, simulated human, 128x128 at 10 Hz")
    ax.legend(loc="center right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())

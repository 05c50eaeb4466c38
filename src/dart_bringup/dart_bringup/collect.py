"""A collection session: sim, teleop, injector and recorder; N episodes into rosbag2.

    source launch_scripts/env.sh
    ros2 run dart_bringup collect --episodes 10 --mode gaussian \\
        --sigma 0.0004 0 0 0 0.0004 0 0 0 0.0004 --data-dir data --session demo
    ros2 run dart_bringup collect --episodes 5 --data-dir data --session demo --resume

Starts the graph (graphs.collection_graph) on a free ROS_DOMAIN_ID, drives hsr/reset, prints
progress and a summary that counts both what the sim reported and what the recorder closed.
Node logs go to DATA_DIR/.SESSION.logs/. Ctrl-C, SIGTERM or the death of any node stops
every node cleanly (the recorder last, so it closes its bag with everything the others
sent); exit code 1 when a node died or timed out, 2 on bad arguments.
"""

import argparse
import shlex
import signal
import sys
import time
from pathlib import Path

from dart_bringup.driver import run_graph
from dart_bringup.graphs import (
    STOP_FIRST,
    SessionSpec,
    collection_graph,
    image_listeners,
    label_listeners,
)
from dart_bringup.launch import ChildDied, free_domain
from dart_interface.actions import MAX_ANGULAR, MAX_LINEAR
from dart_interface.manifest import ManifestError, read_manifest
from dart_teleop.noise import NOISE_MODES
from dart_teleop.session import check_data_dir

MODES = [m for m in NOISE_MODES if m != "dagger"]  # dagger needs a policy: the experiment's


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1; got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1; got {value}")
    return value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="collect", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add = p.add_argument
    add("--episodes", type=_at_least_one, default=3, help="episodes to record (>= 1; default 3)")
    add("--source", default="algorithmic",
        help="the teleop's supervisor source, a registered one (dart_interface.supervisors): "
        "algorithmic is the sim's expert (default)")  # fmt: skip
    add("--mode", default="gaussian", choices=MODES, help="the injector's noise mode")
    add("--sigma", nargs=9, type=float, default=[4e-4, 0.0, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0, 4e-4],
        metavar="S", help="Sigma, 9 values row-major over [vx, vy, wz] (gaussian, isotropic); "
        "published latched on dart/sigma")  # fmt: skip
    add("--beta", type=float, default=0.5, help="dagger mixing probability (injector param)")
    add("--epsilon", type=float, default=0.1, help="epsilon_greedy: probability of a random "
        "other action")  # fmt: skip
    add("--max-linear", type=float, default=MAX_LINEAR, help="m/s: the executed command's limit")
    add("--max-angular", type=float, default=MAX_ANGULAR,
        help="rad/s: the executed command's limit")  # fmt: skip
    add(
        "--seed",
        type=int,
        default=0,
        help="first episode's sim seed, then +1 per episode "
        "(with --resume: one past the session's largest recorded seed); the injector's seed",
    )
    add("--horizon", type=_at_least_one, default=150, help="steps before an episode ends (>= 1)")
    add("--data-dir", type=Path, default=Path("data"), help="where sessions go (default data)")
    add(
        "--session",
        default=time.strftime("session_%Y%m%d_%H%M%S"),
        help="session name: bags go to DATA_DIR/SESSION/ (default session_<timestamp>)",
    )
    add(
        "--resume",
        action="store_true",
        help="continue the existing session SESSION: the "
        "recorder repairs what was left open and numbers new episodes after the old ones",
    )
    add("--storage", default="mcap", choices=["mcap", "sqlite3"], help="rosbag2 storage")
    add("--episode-timeout", type=float, default=300.0, help="s: the longest one episode may "
        "take before the session stops")  # fmt: skip
    return p


def resume_point(session_dir: Path, resume: bool, seed: int) -> tuple[int, list[int]]:
    """(first sim seed, episode numbers already in the session); ValueError when the session
    exists without --resume, or --resume finds no session to continue."""
    if not session_dir.exists():
        if resume:
            raise ValueError(f"--resume: there is no session {session_dir} to continue")
        return seed, []
    if not resume:
        raise ValueError(f"{session_dir} exists already; pass --resume to continue it, or "
                         "choose another --session")  # fmt: skip
    try:
        episodes = read_manifest(session_dir).episodes
    except ManifestError as err:
        raise ValueError(f"--resume: {err}") from None
    seeds = [e.seed for e in episodes if e.seed is not None and e.seed >= 0]
    return (max(seeds) + 1 if seeds else seed), [e.episode for e in episodes]


def keep_logs(log_dir: Path) -> Path | None:
    """Move an earlier run's node logs into a folder of their own inside `log_dir` (this
    run's would overwrite them); that folder, or None when there were none."""
    logs = sorted(log_dir.glob("*.log"))
    if not logs:
        return None
    kept = log_dir / time.strftime("before_%Y%m%d_%H%M%S")
    kept.mkdir(exist_ok=True)
    for log in logs:
        log.rename(kept / log.name)
    return kept


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    session = SessionSpec(args.data_dir.resolve(), args.session, args.storage, args.resume)
    log_dir = session.dir.with_name(f".{args.session}.logs")
    try:
        check_data_dir(session.dir.parent)
        first_seed, before = resume_point(session.dir, args.resume, args.seed)
    except ValueError as err:
        print(f"collect: {err}", file=sys.stderr)
        return 2
    kept = keep_logs(log_dir) if args.resume else None
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # unwinds into the cleanup below
    injector = {"mode": args.mode, "sigma": args.sigma, "beta": args.beta,
                "epsilon": args.epsilon, "max_linear": args.max_linear,
                "max_angular": args.max_angular}  # fmt: skip
    specs = collection_graph(
        session, seed=first_seed, horizon=args.horizon, injector=injector, source=args.source
    )
    ended, code, driver = [], 0, None
    with free_domain() as domain:
        print(
            f"collect: {args.episodes} episodes from seed {first_seed} into {session.dir}, "
            f"mode {args.mode}, ROS_DOMAIN_ID={domain}; node logs in {log_dir}/",
            flush=True,
        )
        if kept is not None:
            print(f"collect: the earlier run's node logs moved to {kept}/", flush=True)
        try:
            with run_graph(specs, domain=domain, log_dir=log_dir, stop_first=STOP_FIRST) as driver:
                driver.publish_sigma(args.sigma)
                driver.wait_ready(image_listeners(specs), label_listeners=label_listeners(specs))
                for k in range(args.episodes):
                    ended.append(driver.run_episode(k, args.episode_timeout))
                    last, wins = ended[-1], sum(s.success for s in ended)
                    outcome = "success" if last.success else "failure"
                    print(
                        f"episode {k + 1} of {args.episodes}: seed {last.seed} {outcome} in "
                        f"{last.step} steps; success so far {wins}/{k + 1}",
                        flush=True,
                    )
                driver.wait_closed(session.dir, len(before) + args.episodes)
        except (ChildDied, TimeoutError, KeyboardInterrupt) as err:
            why = str(err) if str(err) else "interrupted (Ctrl-C)"
            print(f"collect: stopped the session: {why}\ncollect: node logs in {log_dir}/",
                  file=sys.stderr)  # fmt: skip
            code = 130 if isinstance(err, KeyboardInterrupt) else 1
    codes = driver.graph.codes if driver is not None else {}
    for line in summary(session, ended, before, codes, log_dir, args):
        print(line)
    return code


def summary(session: SessionSpec, ended: list, before: list, codes: dict, log_dir, args):
    """Lines comparing what the sim reported with what the recorder closed, and what to run
    when they differ: the sim ends an episode before the recorder closes its bag."""
    asked = args.episodes
    wins = sum(s.success for s in ended)
    lines = [f"summary: the sim ended {len(ended)} of {asked} episodes, {wins} successful"]
    try:
        records = read_manifest(session.dir).episodes
    except ManifestError as err:
        records = []
        lines.append(f"collect: the recorder wrote no manifest: {err}")
    new = [e for e in records if e.episode not in before]  # this run's, with --resume
    closed = [e for e in new if e.status != "recording"]
    unmatched = sum(sum(e.unmatched.values()) for e in closed)
    lines.append(f"summary: the recorder closed {len(closed)} episodes in {session.dir}, "
                 f"{sum(e.success for e in closed)} successful, {sum(e.steps for e in closed)} "
                 f"steps, {unmatched} unmatched samples; statuses "
                 f"{sorted({e.status for e in new})}")  # fmt: skip
    if len(closed) != len(ended):
        lines.append(f"collect: the two differ: {len(ended) - len(closed)} episode(s) the sim "
                     "ended are not closed in the manifest")  # fmt: skip
    if any(e.status == "recording" for e in new) or codes.get("recorder", 0) != 0:
        lines.append(f"collect: to salvage what the recorder left open, run:\n"
                     f"  ros2 run dart_teleop recorder --repair {session.dir}")  # fmt: skip
    if len(closed) < asked:
        missing = asked - len(closed)
        lines.append(
            f"collect: {missing} of the {asked} episodes asked for are not closed; to record "
            "them, the recorder repairing the session first (what it salvages of an open "
            f"episode stays, with status 'repaired'), run:\n  {resume_command(args, missing)}"
        )
    lines.append(f"summary: node exit codes {codes}; node logs in {log_dir}/")
    return lines


def resume_command(args, episodes: int) -> str:
    """The collect command that continues this run's session with its settings."""
    defaults, flags = parser().parse_args([]), []
    skip = ("help", "episodes", "resume", "seed", "data_dir", "session")
    for action in parser()._actions:
        if action.dest in skip or getattr(args, action.dest) == getattr(defaults, action.dest):
            continue
        value = getattr(args, action.dest)
        flags += [
            action.option_strings[0],
            *map(str, value if isinstance(value, list) else [value]),
        ]
    return shlex.join(["ros2", "run", "dart_bringup", "collect", "--data-dir",
                       str(args.data_dir.resolve()), "--session", args.session, *flags,
                       "--resume", "--episodes", str(episodes)])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())

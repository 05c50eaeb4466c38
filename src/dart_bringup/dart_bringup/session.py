"""A supervisor session: a person (or a simulated one) drives the real-time sim, DART rounds in it.

    source launch_scripts/env.sh
    ros2 run dart_bringup session --source keyboard --mode dart3
    ros2 run dart_bringup session --source joy --joy-device /dev/input/js0 --mode bc
    ros2 run dart_bringup session --source console --mode dart3 --episodes 40
    ros2 run dart_bringup session --source simulated --mode dart6 --episodes 12 --train-after 4

Starts the sim in real time (`lockstep:=false` at --rate Hz), the chosen teleop source (the
keyboard one in this terminal), the injector with the method's noise mode, the recorder, the
operator console (a web page: its URL is printed) and, for a method with noise (dart3, dart6,
isotropic), the trainer: after the first --train-after ended episodes it fits the policy on
what was recorded, estimates Sigma_hat on held-out demonstrations and publishes
alpha x Sigma_hat; the injector applies it to the rest of the session, and the console shows
it. Episode 0 starts once the recorder hears the whole graph; then the operator's episode
keys run the session (next, discard and re-record, pause, quit). It ends on quit, on Ctrl-C,
or after --episodes ended episodes, and prints a summary: episodes kept and discarded,
success, what the recorder could not record, the Sigma of each round.

Node faults: every node but the sim is restarted when it dies (--respawn-delay after, at
most --respawn-max times; 0: never), and the session goes on: meanwhile the sim stops the
base (watchdog_timeout), a restarted teleop or injector picks up the current observation, a
restarted recorder repairs the episode the dead one left open (status `repaired`) and
records from the sim's next episode on. The nodes die with the session even when it is
SIGKILLed (dart_bringup.launch). `--resume` continues an existing session (the next seed
after its last one unless --seed says otherwise); without it an existing one is refused,
naming the episodes a kill left open and the command that repairs them.
Exit codes: 0 after a clean end, 1 when a node died for good, 2 on bad arguments.
"""

import argparse
import os
import secrets
import shlex
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import Float64MultiArray

from dart_bringup.config import METHODS, ConfigError
from dart_bringup.driver import run_graph
from dart_bringup.graphs import STOP_FIRST, SessionSpec, label_listeners, session_graph
from dart_bringup.launch import ChildDied, NodeSpec, free_domain
from dart_interface import names, qos
from dart_interface.manifest import ManifestError, read_manifest
from dart_interface.messages import sigma_from_msg
from dart_interface.status import KeyResult, NewKeyResults, TeleopStatus
from dart_interface.supervisors import SupervisorError, load_supervisor, supervisor_names
from dart_teleop.recorder import open_episodes_note
from dart_teleop.session import check_data_dir

ALIASES = {"dart": "dart3"}
LOOPBACK = ("127.0.0.1", "localhost", "::1")
HUMAN_DELAY = 0.25  # s: a person's reaction delay, for the default label offset


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="session", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add = p.add_argument
    add("--source", default="keyboard", help="who supervises: keyboard (this terminal), joy, "
        "console (the browser), simulated (the expert with a person's delays), algorithmic "
        "(default keyboard)")  # fmt: skip
    add("--mode", default="bc", help="the method: bc (no noise), dart3 (= dart), dart6, "
        "isotropic (dart_bringup/config/methods.yaml), or DART at any alpha as dart<alpha> "
        "(dart2, dart0p5; default bc)")  # fmt: skip
    add("--episodes", type=int, default=0, help="end after this many ended episodes (0: run "
        "until quit; default 0)")  # fmt: skip
    add("--train-after", type=int, default=10, help="episodes before the trainer fits and "
        "publishes Sigma (the paper: 10; noisy methods only)")  # fmt: skip
    add("--epochs", type=int, default=30, help="training epochs of the trainer's rounds")
    add("--label-offset", type=int, default=None, help="pair frame i's image with frame "
        "i+k's label when training (default: a person's 0.25 s reaction in frames for human "
        "sources, 0 for algorithmic)")  # fmt: skip
    add("--seed", type=int, default=None, help="first episode's sim seed, +1 per episode "
        "(default 0; with --resume one above the session's last)")  # fmt: skip
    add("--horizon", type=int, default=300, help="steps before an episode ends (default 300: "
        "30 s at 10 Hz)")  # fmt: skip
    add("--rate", type=float, default=10.0, help="control rate in Hz (default 10)")
    add("--image", default="128x128", help="head camera WIDTHxHEIGHT (default 128x128)")
    add("--lockstep", action="store_true", help="run the sim in lockstep instead of real time "
        "(for the simulated and algorithmic sources: as fast as the machine)")  # fmt: skip
    add("-p", "--source-param", action="append", default=[], metavar="NAME:=VALUE",
        help="a parameter of the source, e.g. -p key_timeout:=0.8 (repeatable)")  # fmt: skip
    add("--no-console", action="store_true", help="do not start the operator console")
    add("--host", default="127.0.0.1", help="console bind address (off loopback a token is "
        "required; it is printed in the URL)")  # fmt: skip
    add("--port", type=int, default=8090, help="console port (default 8090)")
    add("--foxglove", type=int, nargs="?", const=8765, default=None, metavar="PORT",
        help="also start the Foxglove bridge on ws://127.0.0.1:PORT (default 8765; "
        "docs/foxglove/dart_session_layout.json is the layout to open)")  # fmt: skip
    add(
        "--secure",
        metavar="KEYSTORE",
        type=Path,
        default=None,
        help="run every node with DDS-Security (Enforce) from KEYSTORE's enclaves "
        "(launch_scripts/make_keystore.py); these wheels lack the plugins: docs/security.md",
    )
    add("--joy-device", default=None, help="joy: start the gamepad reader on this device "
        "(/dev/input/js0 or /dev/input/eventN); else a joy driver must publish joy")  # fmt: skip
    add("--joy-config", default="xbox", help="joy: controller layout (default xbox)")
    add("--data-dir", type=Path, default=Path("data"), help="where sessions go (default data)")
    add("--session", default=None, help="session name (default session_<source>_<time>)")
    add("--storage", default="mcap", choices=["mcap", "sqlite3"], help="rosbag2 storage")
    add("--resume", action="store_true", help="continue the existing --session: what a kill "
        "left open is repaired first, new episodes are numbered on")  # fmt: skip
    add("--discovery-range", default="localhost", choices=["localhost", "subnet"],
        help="how far the nodes look for each other (ROS_AUTOMATIC_DISCOVERY_RANGE): "
        "localhost (default) or subnet, for a graph split over hosts (a node run on another "
        "host with --prefix); on subnet anyone on the network reaches the robot: "
        "docs/security.md")  # fmt: skip
    add("--prefix", action="append", default=[], metavar="NODE=COMMAND",
        help="run NODE under COMMAND (ROS launch's prefix), e.g. 'trainer=ip netns exec "
        "hostb' or 'trainer=nice -n 10'; COMMAND must exec the node (repeatable)")  # fmt: skip
    add("--respawn-delay", type=float, default=1.0, help="s before a node that died is "
        "started again (default 1)")  # fmt: skip
    add("--respawn-max", type=int, default=3, help="restarts of each node at most (0: a node "
        "that dies ends the session; default 3)")  # fmt: skip
    return p


class SessionError(ValueError):
    """Bad arguments: exit 2 with the reason."""


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SessionError(f"--image must be WIDTHxHEIGHT, e.g. 128x128; got {text!r}") from None
    return width, height


def _source_params(items) -> dict:
    params = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise SessionError(f"--source-param must be NAME:=VALUE; got {item!r}")
        try:
            params[name] = yaml.safe_load(value)
        except yaml.YAMLError:  # a value YAML cannot read stays a string
            params[name] = value
    return params


def plan(args) -> dict:
    """Everything the session starts, from the arguments; SessionError when they do not fit."""
    method_id = ALIASES.get(args.mode, args.mode)
    try:
        method = METHODS[method_id]  # a registered method, or dart<alpha> (dart2: alpha 2)
    except ConfigError:
        known = METHODS.ids() + list(ALIASES)
        raise SessionError(f"--mode must be one of {known} or dart<alpha> (dart2: DART at "
                           f"alpha 2); got {args.mode!r}") from None  # fmt: skip
    if method.needs_policy:
        raise SessionError(f"--mode {args.mode}: DAgger needs a learned policy in the loop; "
                           "a supervisor session runs bc, dart3, dart6 or isotropic")  # fmt: skip
    if args.source not in supervisor_names():
        raise SessionError(f"--source must be one of {supervisor_names()}; got {args.source!r}")
    if args.lockstep and args.source not in ("simulated", "algorithmic"):
        raise SessionError("--lockstep: a person needs the sim in real time; only the "
                           "simulated and algorithmic sources run in lockstep")  # fmt: skip
    bounds = (("--episodes", args.episodes, 0), ("--train-after", args.train_after, 2),
              ("--epochs", args.epochs, 1), ("--horizon", args.horizon, 1),
              ("--respawn-max", args.respawn_max, 0), ("--seed", args.seed or 0, 0))  # fmt: skip
    for name, value, low in bounds:
        if value < low:
            raise SessionError(f"{name} must be >= {low}; got {value}")
    if not 0 <= args.respawn_delay <= 600:
        raise SessionError(f"--respawn-delay must be in [0, 600] s; got {args.respawn_delay}")
    if not 0.5 <= args.rate <= 200:
        raise SessionError(f"--rate must be in [0.5, 200] Hz; got {args.rate}")
    if args.foxglove is not None and not 1 <= args.foxglove <= 65535:
        raise SessionError(f"--foxglove PORT must be in [1, 65535]; got {args.foxglove}")
    width, height = _size(args.image)
    source_params = _source_params(args.source_param)
    if args.source == "simulated" and args.episodes:
        source_params.setdefault("episodes", args.episodes)  # it quits after the last one
    offset = args.label_offset
    if offset is None:
        delay = source_params.get("reaction_delay", HUMAN_DELAY)
        offset = 0 if args.source == "algorithmic" else round(float(delay) * args.rate)
    name = args.session or time.strftime(f"session_{args.source}_%Y%m%d_%H%M%S")
    spec = SessionSpec(args.data_dir.resolve(), name, args.storage, resume=args.resume)
    try:
        check_data_dir(spec.dir.parent)
    except ValueError as err:
        raise SessionError(f"--data-dir: {err}") from None
    seed = _first_seed(spec, args.seed)
    token = ""
    if args.host not in LOOPBACK:
        token = secrets.token_urlsafe(16)
    console = None
    if not args.no_console:
        console = {"host": args.host, "port": args.port, "token": token}
    joy = {"device": args.joy_device} if args.joy_device else None
    teleop_args = ()
    if args.source == "joy":
        from dart_teleop.joy import layout_path

        try:
            teleop_args = ("--params-file", str(layout_path(args.joy_config)))
        except (ValueError, FileNotFoundError) as err:
            raise SessionError(f"--joy-config: {err}") from None
    trainer = None
    if method.alpha is not None:  # a noisy method: DART rounds inside the session
        trainer = {"sessions": [str(spec.dir)], "out_dir": str(spec.dir.with_name(
                   f".{name}.rounds")), "alpha": float(method.alpha), "relative": True,
                   "train_after": [args.train_after], "epochs": args.epochs,
                   "label_offset": offset}  # fmt: skip
    sim = {"lockstep": args.lockstep, "control_rate_hz": float(args.rate), "seed": seed,
           "horizon": args.horizon, "image_width": width, "image_height": height}  # fmt: skip
    injector = {"mode": method.mode, "seed": seed}
    respawn = (args.respawn_delay, args.respawn_max) if args.respawn_max else None
    url = None
    if console is not None:
        host = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
        url = f"http://{host}:{args.port}/" + (f"?token={token}" if token else "")
    specs = session_graph(spec, source=args.source, source_params=source_params,
                          injector=injector, sim=sim, console=console, trainer=trainer,
                          joy=joy, teleop_args=teleop_args, respawn=respawn)  # fmt: skip
    foxglove = None
    if args.foxglove is not None:  # loopback only: the protocol has no authentication
        specs.append(NodeSpec("dart_bringup", "foxglove", {"port": args.foxglove}))
        foxglove = f"ws://127.0.0.1:{args.foxglove}"
    specs = _with_prefixes(specs, args.prefix)
    discovery_env = {}
    if args.discovery_range == "subnet":  # every node and the session's own driver
        discovery_env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
        specs = [replace(s, env={**s.env, **discovery_env}) for s in specs]
    secure_env = {}
    if args.secure is not None:  # one enclave per node, and one for the session's own driver
        from dart_bringup import security

        try:
            envs = security.secure_graph_env(args.secure, [s.executable for s in specs] +
                                             ["session"])  # fmt: skip
        except (security.SecurityError, security.SecurityUnavailable) as err:
            text = str(err)
            raise SessionError(
                text if text.startswith("--secure") else f"--secure: {text}"
            ) from None
        specs = [replace(s, env={**s.env, **envs[s.executable]}) for s in specs]
        secure_env = envs["session"]
    return {"method": method, "spec": spec, "url": url, "offset": offset, "specs": specs,
            "foxglove": foxglove, "secure_env": secure_env,
            "discovery_env": discovery_env}  # fmt: skip


def _with_prefixes(specs: list, items: list[str]) -> list:
    """`--prefix NODE=COMMAND` items applied to the graph's node specs."""
    prefixes = {}
    nodes = [s.executable for s in specs]
    for item in items:
        node, sep, command = item.partition("=")
        if not sep or not command.strip():
            raise SessionError(f"--prefix must be NODE=COMMAND; got {item!r}")
        if node not in nodes:
            raise SessionError(f"--prefix: NODE must be one of this session's nodes {nodes}; "
                               f"got {node!r}")  # fmt: skip
        try:
            prefixes[node] = tuple(shlex.split(command))
        except ValueError as err:
            raise SessionError(f"--prefix {node}: COMMAND {command!r}: {err}") from None
    return [replace(s, prefix=prefixes.get(s.executable, s.prefix)) for s in specs]


def _first_seed(spec: SessionSpec, seed: int | None) -> int:
    """The first sim seed; SessionError for an existing session without --resume (naming what
    a kill left open) or a --resume without one."""
    if not spec.resume:
        if spec.dir.exists():
            raise SessionError(
                f"{spec.dir} exists already{open_episodes_note(spec.dir)}; pass --resume to "
                "continue it, or choose another --session"
            )
        return 0 if seed is None else seed
    try:
        records = read_manifest(spec.dir).episodes
    except ManifestError as err:
        raise SessionError(f"--resume: no session to continue in {spec.dir}: {err}") from None
    if seed is not None:
        return seed
    return max((r.seed for r in records), default=-1) + 1


def key_help(source: str) -> str:
    try:
        return getattr(load_supervisor(source), "KEY_HELP", "") or ""
    except SupervisorError:
        return ""


class Monitor:
    """What the session tells the operator as it goes: episodes, rounds, Sigma, key results."""

    def __init__(self, driver):
        self.driver = driver
        self.reported = set()  # episodes whose end was printed
        self.rounds = []  # (round, Sigma) published by the trainer
        self.trainer_state = None
        self.teleop = None
        self.key_results = NewKeyResults()  # each said once
        driver.subscribe(Float64MultiArray, names.SIGMA, self._sigma, qos.LATCHED_EVENTS_QOS)
        driver.subscribe(DiagnosticStatus, names.TELEOP_STATUS, self._teleop,
                         qos.LATCHED_EVENTS_QOS)  # fmt: skip
        # Each key's result is a message of its own there (each delivered once): the status
        # holds only the latest, and a session that ran late got only that.
        driver.subscribe(DiagnosticStatus, names.KEY_RESULTS, self._key_result,
                         qos.EVENT_LOG_QOS)  # fmt: skip

    def _sigma(self, msg) -> None:
        try:
            sigma = sigma_from_msg(msg)
        except ValueError as err:
            say(f"a Sigma on {names.SIGMA} was refused: {err}")
            return
        self.rounds.append((self.driver.trainer.round, sigma))
        diag = np.sqrt(np.diag(sigma))
        say(f"Sigma of round {self.driver.trainer.round} published: standard deviations "
            f"vx {diag[0]:.3f} m/s, vy {diag[1]:.3f} m/s, wz {diag[2]:.3f} rad/s; the "
            "injector applies it from now on")  # fmt: skip

    def _teleop(self, msg) -> None:
        self.teleop = TeleopStatus.from_msg(msg)

    def _key_result(self, msg) -> None:
        try:
            result = KeyResult.from_msg(msg)
        except ValueError as err:
            say(f"a key result on {names.KEY_RESULTS} was refused: {err}")
            return
        if self.key_results.take(result):
            say(f"{result.key}: {result.result}")

    def poll(self) -> None:
        driver = self.driver
        # hsr/episode_end, not hsr/episode: a session that ran late (starved of CPU) while
        # one episode ended and the next began got only the newer status there.
        for episode, status in sorted(driver.ends.items()):
            if episode not in self.reported:
                self.reported.add(episode)
                wins = sum(driver.ends[e].success for e in self.reported)
                say(f"episode {episode} (seed {status.seed}) "
                    f"{'success' if status.success else 'failed: ' + status.message} in "
                    f"{status.step} steps; success so far {wins}/{len(self.reported)}")  # fmt: skip
        trainer = driver.trainer
        if (trainer.round, trainer.state) != self.trainer_state and trainer.round > 0:
            self.trainer_state = (trainer.round, trainer.state)
            say(f"trainer round {trainer.round}: {trainer.state} {trainer.message}")


def say(text: str) -> None:
    # \r: the keyboard teleop may hold the terminal without output post-processing.
    print(f"session: {text}\r", flush=True)


def summary(
    spec: SessionSpec,
    monitor: Monitor,
    codes: dict,
    log_dir: Path,
    horizon: int,
    restarts: tuple = (),
) -> list[str]:
    try:
        records = read_manifest(spec.dir).episodes
    except ManifestError as err:
        return [f"summary: the recorder wrote no manifest: {err}"]
    kept = [e for e in records if e.status in ("complete", "repaired")]
    discarded = [e for e in records if e.status == "discarded"]
    short = [e for e in kept if not e.success and e.steps < horizon]
    late = sum(e.late for e in records)
    unmatched = sum(sum(e.unmatched.values()) for e in kept)
    paused = sum(sum(e.paused.values()) for e in records)
    lines = [
        f"summary: {len(kept)} episodes kept in {spec.dir}, {len(discarded)} discarded "
        f"(in {spec.dir / 'discarded'}), {sum(e.success for e in kept)}/{len(kept)} successful"
        + (f", {len(short)} cut short (quit mid-episode)" if short else ""),
        f"summary: drops: {unmatched} unmatched samples, {late} late, "
        f"{sum(e.duplicates for e in records)} duplicates, {paused} not written while paused",
    ]
    for number, sigma in monitor.rounds:
        lines.append(f"summary: round {number} Sigma diag {np.round(np.diag(sigma), 6).tolist()}")
    open_ones = [e.dir for e in records if e.status == "recording"]
    if open_ones:
        lines.append(f"summary: {open_ones} left open; run: ros2 run dart_teleop recorder "
                     f"--repair {spec.dir}")  # fmt: skip
    for line in restarts:
        lines.append(f"summary: {line}")
    lines.append(f"summary: node exit codes {codes}; node logs in {log_dir}/")
    return lines


def _supervise(graph, shown: list) -> bool:
    """Restart the nodes that died (their policy permitting), saying so (also what the
    driver's waits restarted: `shown` holds how many events were said); ChildDied for one
    that died for good. True once the teleop has quit (exit 0: the operator's quit)."""
    graph.check(expected=("teleop",))
    for line in graph.events[shown[0] :]:
        say(line)
    shown[0] = len(graph.events)
    return graph.nodes["teleop"].returncode == 0


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        setup = plan(args)
    except SessionError as err:
        print(f"session: {err}", file=sys.stderr)
        return 2
    spec, specs = setup["spec"], setup["specs"]
    os.environ.update(setup["secure_env"])  # the driver joins as /session (read at rclpy.init)
    log_dir = spec.dir.with_name(f".{spec.name}.logs")
    before = len(read_manifest(spec.dir).episodes) if spec.resume else 0  # resumed: recorded
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # unwinds into the cleanup below
    code, graph, monitor = 0, None, None
    with free_domain() as domain:
        os.environ.update(setup["discovery_env"])  # free_domain set LOCALHOST
        say(f"{args.source} supervisor, method {setup['method'].label}, sim "
            f"{'in lockstep' if args.lockstep else f'in real time at {args.rate:g} Hz'}; "
            f"bags go to {spec.dir}/; node logs in {log_dir}/; ROS_DOMAIN_ID={domain}")  # fmt: skip
        if setup["discovery_env"]:
            say("discovery range SUBNET: nodes on other hosts of this subnet (same "
                f"ROS_DOMAIN_ID={domain}) join the graph, and can reach the robot")  # fmt: skip
        for node_spec in specs:
            if node_spec.prefix:
                say(f"{node_spec.executable} runs under: {' '.join(node_spec.prefix)}")
        if setup["url"]:
            say(f"operator console: {setup['url']}")
        if setup["foxglove"]:
            say(f"Foxglove: Open connection -> Foxglove WebSocket -> {setup['foxglove']}; "
                "layout: docs/foxglove/dart_session_layout.json")  # fmt: skip
        if setup["method"].alpha is not None:
            say(f"DART: after {args.train_after} episodes the trainer fits and publishes Sigma "
                f"(alpha {setup['method'].alpha:g}, label offset {setup['offset']})")  # fmt: skip
        try:
            with run_graph(specs, domain=domain, log_dir=log_dir, stop_first=STOP_FIRST) as driver:
                graph, monitor = driver.graph, Monitor(driver)
                driver.wait_ready()
                # The teleop hears the frames, and its labels reach every label reader of the
                # graph, the injector, the recorder and the operator console when there is one
                # (as the teleop's own publisher counts them), else the first frames of
                # episode 0 go unlabelled or unexecuted. A wait for 2 was met by the console
                # and the injector before the recorder had matched.
                frames = names.OBJECTS if args.source == "algorithmic" else names.CAMERA_INFO
                readers = label_listeners(specs)
                driver.wait(lambda: driver.node.count_subscribers(frames) >= 2
                            and monitor.teleop is not None
                            and monitor.teleop.listeners >= readers,
                            60, f"the teleop to reach its {readers} label readers")  # fmt: skip
                driver.spin_for(0.5)  # discovery seen here; matching follows within moments
                for line in key_help(args.source).splitlines():
                    print(line + "\r", flush=True)
                driver.reset()
                say("episode 0 started; node pids: " + ", ".join(
                    f"{name} {pid}" for name, pid in graph.pids().items()))  # fmt: skip
                shown = [0]
                while not _supervise(graph, shown):
                    driver.spin_for(0.1)
                    monitor.poll()
                    if args.episodes and len(monitor.reported) >= args.episodes:
                        say(f"{args.episodes} episodes ended")
                        break
                # The ended episodes' bags close within close_grace (the open one, if any, at
                # shutdown); the teleop may have quit already, so its exit is no failure here.
                driver.graph = None
                driver.wait_closed(spec.dir, before + len(monitor.reported), timeout=30)
        except (ChildDied, TimeoutError, KeyboardInterrupt) as err:
            why = str(err) if str(err) else "interrupted (Ctrl-C)"
            if isinstance(err, KeyboardInterrupt):
                say("Ctrl-C: ending the session")
            else:
                print(f"session: stopped: {why}", file=sys.stderr)
                code = 1
    codes = graph.codes if graph is not None else {}
    if monitor is not None:
        restarts = tuple(graph.events) if graph is not None else ()
        for line in summary(spec, monitor, codes, log_dir, args.horizon, restarts):
            print(line)
    return code


if __name__ == "__main__":
    sys.exit(main())

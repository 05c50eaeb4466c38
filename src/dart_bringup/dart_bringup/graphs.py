"""The graphs the protocol launches, described once as NodeSpec lists (launch.Graph starts
them; the nodes know nothing of how they are launched).

  collection_graph   recorder, sim (lockstep), injector, algorithmic teleop: demonstrations
  evaluation_graph   recorder, sim, teleop (labels on the policy's own states), the policy
                     driving hsr/cmd_vel alone
  dagger_nodes       what DAgger adds to a collection graph: the policy in the loop on
                     dart/robot/cmd_vel, and the trainer node when it retrains

  session_graph      a supervisor session: the sim in real time, the chosen source
                     (keyboard, joy, console, simulated), injector, recorder, the operator
                     console, and the trainer for DART rounds
Nodes are listed in start order; STOP_FIRST is the order to stop them in (the recorder last,
so that it closes its bag with everything the others sent).

Start-up race: DDS matches a writer and a reader each on its own side, so a recorder that
already hears the sim may not be heard by it yet, and what the sim or the injector sends
before then is lost to the bag (a lockstep episode is over in a second or two). Every builder
therefore tells the sim how many camera subscriptions to wait for before an episode's first
observation (`wait_for_subscribers`: image_listeners, counted from the graph's own specs) and
the injector how many hsr/cmd_vel subscriptions to wait for before its first executed
command (command_listeners), and the policy how many subscriptions of its output to wait for
before its first command (policy_listeners: in evaluation hsr/cmd_vel's, in DAgger
dart/robot/cmd_vel's). A miscount never hangs a graph: each gives up after its MATCH_TIMEOUT
(10 s) with a warning naming the parameter and the count it did match.
Parameters given by the caller (a session's `sim`, a collection's `injector`) win. The labels
are the teleop's: whoever resets waits until its status's `listeners` reach label_listeners.
"""

from dataclasses import dataclass, replace
from pathlib import Path

from dart_bringup.launch import NodeSpec
from dart_bringup.probe import RECORDED
from dart_interface import names

__all__ = [
    "STOP_FIRST",
    "SessionSpec",
    "collection_graph",
    "command_listeners",
    "dagger_nodes",
    "evaluation_graph",
    "image_listeners",
    "label_listeners",
    "policy_listeners",
    "recorded_topics",
    "session_graph",
]

STOP_FIRST = ("teleop", "policy", "injector", "sim")  # then the rest, newest first
# Who subscribes to the head camera, and to hsr/cmd_vel (the sim always: it executes them).
CAMERA_READERS = ("recorder", "policy", "console")
COMMAND_READERS = ("sim", "recorder", "console")
LABEL_READERS = ("injector", "recorder", "console")
STATE_SOURCES = ("algorithmic", "simulated")  # teleop sources that act on the sim's state
ROBOT_READERS = ("recorder",)  # dart/robot/cmd_vel: and an injector in dagger mode


@dataclass(frozen=True)
class SessionSpec:
    """Where the recorder writes: DATA_DIR/NAME/episode_NNNN/."""

    data_dir: Path
    name: str
    storage: str = "mcap"  # mcap | sqlite3
    resume: bool = False  # continue an existing session (the recorder repairs it first)

    @property
    def dir(self) -> Path:
        return Path(self.data_dir) / self.name

    def recorder(self) -> NodeSpec:
        params = {"data_dir": str(self.data_dir), "session": self.name, "storage": self.storage}
        return NodeSpec(
            "dart_teleop", "recorder", params | ({"resume": True} if self.resume else {})
        )


def _sim(seed: int, horizon: int, **params) -> NodeSpec:
    """The sim in lockstep, waiting for hsr/reset: deterministic, as fast as the machine;
    `params` on top."""
    params = {"seed": seed, "autostart": False, "horizon": horizon, "lockstep": True, **params}
    return NodeSpec("hsr_sim", "sim", params)


def _teleop(source: str = "algorithmic", params: dict | None = None) -> NodeSpec:
    return NodeSpec("dart_teleop", "teleop", {"source": source, **(params or {})})


def collection_graph(
    session: SessionSpec,
    *,
    seed: int,
    horizon: int,
    injector: dict,
    source: str = "algorithmic",
    source_params: dict | None = None,
    extra=(),
) -> list[NodeSpec]:
    """Demonstrations: episode k starts from sim seed `seed + k`; `injector` holds the
    injector's parameters (mode, sigma, beta, ...; its seed is `seed`); the teleop runs
    `source` with `source_params`; `extra` nodes (dagger_nodes) start last."""
    return _matched([
        session.recorder(),
        _sim(seed, horizon),
        NodeSpec("dart_teleop", "injector", {"seed": seed, **injector}),
        _teleop(source, source_params),
        *extra,
    ])  # fmt: skip


def evaluation_graph(
    session: SessionSpec,
    *,
    seed: int,
    horizon: int,
    checkpoint: str,
    labeller: dict | None = None,
) -> list[NodeSpec]:
    """The policy alone drives the sim; the teleop's labels on its states (the algorithmic
    source with `labeller`'s parameters, e.g. top_speed) are recorded beside its commands (the
    loss on the robot's own distribution). The sim steps once it has both the policy's command
    and the label of a state (lockstep_labels), so every state is labelled whatever the load."""
    policy = {"checkpoint": checkpoint, "output": names.EXECUTED_CMD}
    return _matched([
        session.recorder(),
        _sim(seed, horizon, lockstep_labels=True),
        _teleop("algorithmic", labeller),
        NodeSpec("dart_trainer", "policy", policy),
    ])  # fmt: skip


def dagger_nodes(checkpoint: str, trainer: dict | None = None) -> list[NodeSpec]:
    """The policy on dart/robot/cmd_vel for the injector to mix in; with `trainer` (the
    trainer node's parameters: sessions, out_dir, epochs, seed, ...) the trainer node too,
    and the policy loads every checkpoint it announces."""
    policy = {"checkpoint": checkpoint, "output": names.ROBOT_CMD}
    if trainer is None:
        return [NodeSpec("dart_trainer", "policy", policy)]
    return [
        NodeSpec("dart_trainer", "policy", {**policy, "follow_trainer": True}),
        NodeSpec("dart_trainer", "trainer", trainer),
    ]


def image_listeners(specs: list[NodeSpec]) -> int:
    """The nodes of `specs` that subscribe to the head camera (the recorder, every policy, the
    console): what the sim waits for, and the driver before the first reset."""
    return sum(spec.executable in CAMERA_READERS for spec in specs)


def state_listeners(specs: list[NodeSpec]) -> int:
    """The nodes of `specs` that subscribe to the sim's joint_states and objects (the recorder,
    and a teleop whose source labels from the sim's state): what the sim waits for. Without
    it an evaluation's labeller missed its first observations (5 labels of episode 0 in one
    fresh-clone CI run), so the robot loss was taken over fewer states."""
    return sum(
        spec.executable == "recorder"
        or (spec.executable == "teleop" and spec.params.get("source") in STATE_SOURCES)
        for spec in specs
    )


def command_listeners(specs: list[NodeSpec]) -> int:
    """The nodes of `specs` that subscribe to hsr/cmd_vel (the sim, the recorder, the
    console): what the injector waits for before it executes."""
    return sum(spec.executable in COMMAND_READERS for spec in specs)


def label_listeners(specs: list[NodeSpec]) -> int:
    """The nodes of `specs` that subscribe to the teleop's labels (the injector, the recorder,
    the console, and a sim with lockstep_labels): what its status's `listeners` must reach
    before the first reset."""
    return sum(
        spec.executable in LABEL_READERS
        or (spec.executable == "sim" and spec.params.get("lockstep_labels", False))
        for spec in specs
    )


def policy_listeners(specs: list[NodeSpec]) -> int:
    """The nodes of `specs` that subscribe to the policy's output: in evaluation
    (hsr/cmd_vel) the command listeners; in DAgger (dart/robot/cmd_vel) the recorder and an
    injector in dagger mode. What the policy waits for before its first command."""
    policy = next((s for s in specs if s.executable == "policy"), None)
    if policy is None:
        return 0
    if policy.params.get("output", names.ROBOT_CMD) == names.EXECUTED_CMD:
        return command_listeners(specs)
    dagger = sum(s.executable == "injector" and s.params.get("mode") == "dagger" for s in specs)
    return dagger + sum(spec.executable in ROBOT_READERS for spec in specs)


def _matched(specs: list[NodeSpec]) -> list[NodeSpec]:
    """`specs` with the sim's, the injector's and the policy's wait_for_subscribers set from
    the graph's own counts, where the caller did not set them."""
    waits = {"sim": image_listeners(specs), "injector": command_listeners(specs),
             "policy": policy_listeners(specs)}  # fmt: skip
    state = {"wait_for_state_subscribers": state_listeners(specs)}

    def waiting(spec: NodeSpec) -> NodeSpec:
        if spec.executable not in waits:
            return spec
        extra = state if spec.executable == "sim" else {}
        return replace(spec, params={"wait_for_subscribers": waits[spec.executable], **extra,
                                     **spec.params})  # fmt: skip

    return [waiting(spec) for spec in specs]


def recorded_topics(specs: list[NodeSpec]) -> tuple[str, ...]:
    """What the recorder must hear before the first reset; with DAgger the policy's too."""
    dagger = any(
        s.executable == "policy" and s.params.get("output") == names.ROBOT_CMD for s in specs
    )
    return RECORDED + ((names.ROBOT_CMD,) if dagger else ())


def session_graph(
    session: SessionSpec,
    *,
    source: str,
    source_params: dict,
    injector: dict,
    sim: dict,
    console: dict | None = None,
    trainer: dict | None = None,
    joy: dict | None = None,
    teleop_args: tuple = (),
    respawn: tuple[float, int] | None = None,
) -> list[NodeSpec]:
    """A supervisor session (dart_bringup.session): the sim with `sim`'s parameters (real
    time unless lockstep), the teleop with `source` (the keyboard one in this terminal), the
    injector, the recorder; the console node, the trainer (DART rounds) and the joy device
    reader when given their parameters.

    `respawn` (delay s, most restarts): every node but the sim is started again when it dies,
    the recorder with resume:=true (it repairs what the dead one left open and records on).
    The sim is not: a new one would start its episodes and its clock over."""
    teleop = NodeSpec("dart_teleop", "teleop", {"source": source, **source_params},
                      args=tuple(teleop_args), terminal=source == "keyboard")  # fmt: skip
    specs = [
        session.recorder(),
        NodeSpec("hsr_sim", "sim", {"autostart": False, **sim}),
        NodeSpec("dart_teleop", "injector", injector),
        teleop,
    ]
    if joy is not None:
        specs.append(NodeSpec("dart_teleop", "joy", joy))
    if console is not None:
        specs.append(NodeSpec("dart_teleop", "console", console))
    if trainer is not None:
        specs.append(NodeSpec("dart_trainer", "trainer", trainer))
    specs = _matched(specs)
    if respawn is None:
        return specs
    delay, retries = respawn
    return [
        spec if spec.executable == "sim" else replace(
            spec, respawn=True, respawn_delay=delay, respawn_max_retries=retries,
            respawn_params={"resume": True} if spec.executable == "recorder" else {},
        )
        for spec in specs
    ]  # fmt: skip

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
    "dagger_nodes",
    "evaluation_graph",
    "image_listeners",
    "recorded_topics",
    "session_graph",
]

STOP_FIRST = ("teleop", "policy", "injector", "sim")  # then the rest, newest first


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


def _sim(seed: int, horizon: int) -> NodeSpec:
    """The sim in lockstep, waiting for hsr/reset: deterministic, as fast as the machine."""
    params = {"seed": seed, "autostart": False, "horizon": horizon, "lockstep": True}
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
    return [
        session.recorder(),
        _sim(seed, horizon),
        NodeSpec("dart_teleop", "injector", {"seed": seed, **injector}),
        _teleop(source, source_params),
        *extra,
    ]


def evaluation_graph(
    session: SessionSpec, *, seed: int, horizon: int, checkpoint: str
) -> list[NodeSpec]:
    """The policy alone drives the sim; the teleop's labels on its states are recorded
    beside its commands (the loss on the robot's own distribution)."""
    policy = {"checkpoint": checkpoint, "output": names.EXECUTED_CMD}
    return [
        session.recorder(),
        _sim(seed, horizon),
        _teleop(),
        NodeSpec("dart_trainer", "policy", policy),
    ]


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
    """Nodes that must hear the camera before the first reset: the recorder and policies."""
    return 1 + sum(spec.executable == "policy" for spec in specs)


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

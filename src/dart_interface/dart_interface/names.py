"""Topic and service names of the contract (docs/interface.md), relative but for /clock.

Nodes use these relative names so that `--ros-args -r __ns:=/robot2` moves a whole graph.
Code that reads a recorded bag, where names are resolved (`/robot2/hsr/cmd_vel`), finds the
graph's namespace with `namespace_of` and resolves contract names in it with `resolve`.
"""

from collections.abc import Iterable

CLOCK = "/clock"
IMAGE = "hsr/head_camera/image_raw"
CAMERA_INFO = "hsr/head_camera/camera_info"
JOINT_STATES = "hsr/joint_states"
OBJECTS = "hsr/objects"
EPISODE = "hsr/episode"
EPISODE_END = "hsr/episode_end"  # each ended episode's final status, kept for late readers
EXECUTED_CMD = "hsr/cmd_vel"  # the command the robot executes
SUPERVISOR_CMD = "dart/supervisor/cmd_vel"  # the clean label
ROBOT_CMD = "dart/robot/cmd_vel"  # the learned policy's command
SIGMA = "dart/sigma"
RECORDER_STATUS = "dart/recorder/status"  # latched: publishers matched per recorded topic
TRAINER_CHECKPOINT = "dart/trainer/checkpoint"  # latched: the latest checkpoint directory
TRAINER_STATUS = "dart/trainer/status"  # latched: the latest round, training/done/failed
JOY = "joy"
OPERATOR_KEY = "dart/operator/key"  # std_msgs/String: an episode key (dart_interface.keys)
CONSOLE_CMD = "dart/console/cmd"  # the browser operator's command, for the `console` source
TELEOP_STATUS = "dart/teleop/status"  # latched: source, input state, paused, last episode key
KEY_RESULTS = "dart/teleop/key_results"  # each episode key's result, kept for late readers
INJECTOR_STATUS = "dart/injector/status"  # latched: noise mode and whether noise is on

RESET = "hsr/reset"  # std_srvs/Trigger
TRAIN = "dart/trainer/train"  # std_srvs/Trigger
RECORDER_PAUSE = "dart/recorder/pause"  # std_srvs/SetBool
RECORDER_DISCARD = "dart/recorder/discard"  # std_srvs/Trigger

# Entry-point group through which packages offer teleop supervisor sources.
SUPERVISOR_GROUP = "dart_interface.supervisors"

__all__ = [
    "CAMERA_INFO",
    "CLOCK",
    "CONSOLE_CMD",
    "EPISODE",
    "EPISODE_END",
    "EXECUTED_CMD",
    "IMAGE",
    "INJECTOR_STATUS",
    "JOINT_STATES",
    "JOY",
    "KEY_RESULTS",
    "OBJECTS",
    "OPERATOR_KEY",
    "RECORDER_DISCARD",
    "RECORDER_PAUSE",
    "RECORDER_STATUS",
    "RESET",
    "ROBOT_CMD",
    "SIGMA",
    "SUPERVISOR_CMD",
    "SUPERVISOR_GROUP",
    "TELEOP_STATUS",
    "TRAIN",
    "TRAINER_CHECKPOINT",
    "TRAINER_STATUS",
    "graph_namespace",
    "namespace_of",
    "resolve",
]

# The topics that tell a recorded graph's namespace, in the order they are looked for.
ANCHORS = (IMAGE, EPISODE, SUPERVISOR_CMD, EXECUTED_CMD)


def resolve(name: str, namespace: str = "/") -> str:
    """The absolute name of contract name `name` in `namespace` (`/robot2` or `/`)."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def namespace_of(topics: Iterable[str], anchor: str = IMAGE, default: str | None = None) -> str:
    """The namespace of a recorded graph, from the resolved name of `anchor` among `topics`.

    `/robot2/hsr/head_camera/image_raw` gives `/robot2`; `/hsr/...` gives `/`. When no topic is
    `anchor` in any namespace: `default`, or ValueError if it is None. ValueError when several
    namespaces hold it (a bag of two graphs).
    """
    suffix = "/" + anchor
    found = sorted({t[: -len(suffix)] or "/" for t in topics if t.endswith(suffix)})
    if len(found) > 1:
        raise ValueError(f"topics .../{anchor} of several namespaces {found}: one graph per bag")
    if not found:
        if default is not None:
            return default
        raise ValueError(f"cannot tell the graph's namespace: no topic named .../{anchor}")
    return found[0]


def graph_namespace(topics: Iterable[str]) -> str:
    """The namespace of the graph that recorded `topics`, from the first of ANCHORS among
    them; `/` when none is there. ValueError when one of them is in several namespaces."""
    topics = list(topics)
    for anchor in ANCHORS:
        if (found := namespace_of(topics, anchor, default="")) != "":
            return found
    return "/"

"""Write fake recorder sessions (rosbag2 v9, one bag per episode) and remember what went in.

    truth = make_session(tmp_path / "s1", [EpisodeSpec(steps=12)], storage="sqlite3")
    truth.episodes[0].labels  # (12, 3): the label of each non-terminal frame, in stamp order

Each episode has `steps` answered frames plus, when `done`, one terminal observation without a
label or command (as the sim and recorder produce them). Labels and executed commands carry
their image's stamp; executed = label + noise. Unmatched samples are made on request.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as T
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from dart_interface.manifest import EpisodeRecord, Manifest, write_manifest

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
IMAGE = "/hsr/head_camera/image_raw"
CAMERA_INFO = "/hsr/head_camera/camera_info"
LABEL = "/dart/supervisor/cmd_vel"
EXECUTED = "/hsr/cmd_vel"
ROBOT = "/dart/robot/cmd_vel"
SIGMA = "/dart/sigma"
EPISODE = "/hsr/episode"
PERIOD_NS = 100_000_000  # 10 Hz observations
SIGMA_A = np.diag([4e-4, 2e-4, 1e-4])
SIGMA_B = np.array([[1e-4, 5e-5, 0.0], [5e-5, 6e-4, 0.0], [0.0, 0.0, 2e-4]])


def qos(depth: int, *, latched: bool = False, history=QosHistory.KEEP_LAST, best_effort=False):
    zero = T(0, 0)
    durability = QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE
    reliability = QosReliability.BEST_EFFORT if best_effort else QosReliability.RELIABLE
    return Qos(
        history, depth, reliability, durability, zero, zero, QosLiveliness.AUTOMATIC, zero, False
    )


TOPIC_QOS = {
    IMAGE: qos(10),
    CAMERA_INFO: qos(10),
    LABEL: qos(50),
    EXECUTED: qos(50),
    ROBOT: qos(50),
    SIGMA: qos(1, latched=True),
    EPISODE: qos(1, latched=True),
}


@dataclass
class EpisodeSpec:
    steps: int = 10  # answered frames (with label and command)
    done: bool = True  # one terminal observation after them
    status: str = "complete"  # in the manifest
    height: int = 4
    width: int = 6
    encoding: str = "rgb8"
    drop_labels: tuple[int, ...] = ()  # frames whose label is not written
    drop_executed: tuple[int, ...] = ()  # frames whose executed command is not written
    orphan_labels: int = 0  # labels stamped between frames (no image)
    orphan_executed: int = 0
    sigma_changes: dict[int, np.ndarray] = field(default_factory=dict)  # frame -> new Sigma
    sigma_first_after: bool = False  # the start Sigma logged just after the first image
    robot: bool = False  # also write /dart/robot/cmd_vel
    resend: tuple[int, ...] = ()  # frames whose image is written twice (a lockstep resend)
    nan_labels: tuple[int, ...] = ()  # frames whose label is written with vx = NaN
    terminal_executed: bool = False  # the terminal observation gets a command, no label
    camera_info: tuple[int, int] | None = None  # (width, height) of a camera_info per image


@dataclass
class EpisodeTruth:
    dir: str
    stamps: np.ndarray  # (M,) every image stamp, terminal included
    images: np.ndarray  # (M, H, W, 3)
    labels: np.ndarray  # (M, 3), NaN where none was written
    executed: np.ndarray  # (M, 3), NaN where none was written
    sigma: np.ndarray  # (M, 3, 3) in force at each frame
    spec: EpisodeSpec


@dataclass
class SessionTruth:
    path: Path
    episodes: list[EpisodeTruth]


def _stamp(ns: int):
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ns: int, frame: str):
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id=frame)


def twist_msg(ns: int, action):
    types = TYPESTORE.types
    vx, vy, wz = (float(a) for a in action)
    twist = types["geometry_msgs/msg/Twist"](
        linear=types["geometry_msgs/msg/Vector3"](x=vx, y=vy, z=0.0),
        angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=wz),
    )
    return types["geometry_msgs/msg/TwistStamped"](
        header=_header(ns, "base_footprint"), twist=twist
    )


def image_msg(ns: int, image: np.ndarray, encoding: str = "rgb8"):
    height, width = image.shape[:2]
    return TYPESTORE.types["sensor_msgs/msg/Image"](
        header=_header(ns, "head_camera"), height=height, width=width, encoding=encoding,
        is_bigendian=0, step=3 * width, data=np.ascontiguousarray(image, np.uint8).ravel(),
    )  # fmt: skip


def camera_info_msg(ns: int, width: int, height: int):
    types = TYPESTORE.types
    return types["sensor_msgs/msg/CameraInfo"](
        header=_header(ns, "head_camera"), height=height, width=width,
        distortion_model="plumb_bob", d=np.zeros(5), k=np.eye(3).ravel(), r=np.eye(3).ravel(),
        p=np.eye(3, 4).ravel(), binning_x=0, binning_y=0,
        roi=types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                      width=0, do_rectify=False),
    )  # fmt: skip


def sigma_msg(sigma: np.ndarray):
    types = TYPESTORE.types
    dim = types["std_msgs/msg/MultiArrayDimension"]
    layout = types["std_msgs/msg/MultiArrayLayout"](
        dim=[dim(label="rows", size=3, stride=9), dim(label="cols", size=3, stride=3)],
        data_offset=0,
    )
    return types["std_msgs/msg/Float64MultiArray"](
        layout=layout, data=np.asarray(sigma, float).ravel()
    )


def status_msg(values: dict):
    types = TYPESTORE.types
    kv = types["diagnostic_msgs/msg/KeyValue"]
    return types["diagnostic_msgs/msg/DiagnosticStatus"](
        level=0, name="hsr/episode", message="", hardware_id="hsr_sim",
        values=[kv(key=k, value=str(v).lower() if isinstance(v, bool) else str(v))
                for k, v in values.items()],
    )  # fmt: skip


# What rosbag2 (and the project's recorder) records: history unknown, depth 0.
RECORDED_QOS = {
    topic: qos(0, latched=topic in (SIGMA, EPISODE), history=QosHistory.UNKNOWN)
    for topic in TOPIC_QOS
}


class BagWriter:
    """A rosbags Writer that adds each topic's connection (with its recorded QoS) on first use."""

    def __init__(self, path: Path, storage: str, topic_qos=None, namespace: str = ""):
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin[storage.upper()])
        self.connections = {}
        self.topic_qos = topic_qos or TOPIC_QOS
        self.namespace = namespace.rstrip("/")  # prefixed to every topic written

    def __enter__(self):
        self.writer.open()
        return self

    def __exit__(self, *exc):
        self.writer.close()

    def write(self, topic: str, log_ns: int, msg) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(
                self.namespace + topic, msg.__msgtype__, typestore=TYPESTORE,
                offered_qos_profiles=[self.topic_qos.get(topic, qos(10))],
            )  # fmt: skip
        self.writer.write(
            self.connections[topic], log_ns, TYPESTORE.serialize_cdr(msg, msg.__msgtype__)
        )


def write_episode(
    bag: Path, index: int, spec: EpisodeSpec, storage: str, rng, namespace: str = ""
) -> EpisodeTruth:
    frames = spec.steps + int(spec.done)
    start = (index + 1) * 1000 * 10**9 + 7  # sim time runs on; odd ns catch rounding
    stamps = start + PERIOD_NS * np.arange(frames, dtype=np.int64)
    images = rng.integers(0, 256, size=(frames, spec.height, spec.width, 3), dtype=np.uint8)
    labels = np.full((frames, 3), np.nan)
    executed = np.full((frames, 3), np.nan)
    sigma = np.empty((frames, 3, 3))
    current = SIGMA_A
    with BagWriter(bag, storage, namespace=namespace) as out:
        first_sigma_ns = int(stamps[0]) + (1000 if spec.sigma_first_after else 0)
        for i, ns in enumerate(stamps.tolist()):
            if i in spec.sigma_changes:
                current = spec.sigma_changes[i]
                out.write(SIGMA, ns, sigma_msg(current))
            sigma[i] = current
            if i == 0 and not spec.sigma_first_after:
                out.write(SIGMA, first_sigma_ns, sigma_msg(current))
            out.write(IMAGE, ns, image_msg(ns, images[i], spec.encoding))
            if spec.camera_info is not None:
                out.write(CAMERA_INFO, ns + 500, camera_info_msg(ns, *spec.camera_info))
            if i in spec.resend:
                out.write(IMAGE, ns + 4000, image_msg(ns, images[i], spec.encoding))
            if i == 0 and spec.sigma_first_after:
                out.write(SIGMA, first_sigma_ns, sigma_msg(current))
            done = spec.done and i == frames - 1
            out.write(EPISODE, ns, status_msg(
                {"episode": index, "seed": 100 + index, "step": i, "done": done,
                 "success": done, "goal_visible": done, "path_clear": done, "stamp": ns}
            ))  # fmt: skip
            if i >= spec.steps:  # the terminal observation: no label, a command on request
                if spec.terminal_executed:
                    out.write(EXECUTED, ns + 3000, twist_msg(ns, [0.1, 0.0, 0.0]))
                continue
            label = rng.uniform(-0.2, 0.2, 3)
            if i in spec.nan_labels:
                label[0] = np.nan
            if spec.robot:
                out.write(ROBOT, ns + 1000, twist_msg(ns, rng.uniform(-0.2, 0.2, 3)))
            if i not in spec.drop_labels:
                labels[i] = label
                out.write(LABEL, ns + 2000, twist_msg(ns, label))
            if i not in spec.drop_executed:
                executed[i] = label + rng.multivariate_normal(np.zeros(3), current)
                out.write(EXECUTED, ns + 3000, twist_msg(ns, executed[i]))
        for j in range(spec.orphan_labels):
            out.write(
                LABEL,
                int(stamps[0]) + 50_000 + j,
                twist_msg(int(stamps[0]) + 50_000 + j, [0.1, 0, 0]),
            )
        for j in range(spec.orphan_executed):
            out.write(
                EXECUTED,
                int(stamps[0]) + 60_000 + j,
                twist_msg(int(stamps[0]) + 60_000 + j, [0.1, 0, 0]),
            )
    return EpisodeTruth(bag.name, stamps, images, labels, executed, sigma, spec)


def make_session(
    path: Path, specs, *, storage: str = "mcap", seed: int = 0, namespace: str = ""
) -> SessionTruth:
    """A session directory as the recorder writes it, with a `discarded/` episode to ignore.

    `namespace` ("/robot2") prefixes every topic, as a graph run under `-r __ns:=/robot2`."""
    rng = np.random.default_rng(seed)
    path.mkdir(parents=True)
    truths, entries = [], []
    for index, spec in enumerate(specs):
        bag = path / f"episode_{index:04d}"
        truth = write_episode(bag, index, spec, storage, rng, namespace)
        truths.append(truth)
        entries.append(EpisodeRecord(
            episode=index, dir=truth.dir, seed=100 + index, steps=spec.steps,
            success=spec.done, mode="gaussian", sigma=SIGMA_A.ravel().tolist(),
            status=spec.status,
        ))  # fmt: skip
    (path / "discarded").mkdir()
    write_episode(path / "discarded" / "episode_0099", 99, EpisodeSpec(steps=3), storage, rng)
    write_manifest(path, Manifest(session=path.name, storage=storage, episodes=entries))
    return SessionTruth(path, truths)


def make_replay_bag(path: Path, *, twists: int = 200, images: int = 20, storage: str = "mcap"):
    """One bag for replay tests: `twists` labels at 100 Hz, `images` small images, two Sigmas,
    with the QoS a rosbag2 recorder records.

    Returns {topic: [(log_ns, message), ...]} in log-time order.
    """
    rng = np.random.default_rng(5)
    start = 500 * 10**9
    written = {LABEL: [], IMAGE: [], SIGMA: []}
    with BagWriter(path, storage, RECORDED_QOS) as out:
        events = [(start, SIGMA, sigma_msg(SIGMA_A)), (start + 10**9, SIGMA, sigma_msg(SIGMA_B))]
        for i in range(twists):
            ns = start + 1000 + i * 10_000_000
            events.append((ns, LABEL, twist_msg(ns, rng.uniform(-0.2, 0.2, 3))))
        for i in range(images):
            ns = start + 2000 + i * twists * 10_000_000 // max(images, 1)
            events.append((ns, IMAGE, image_msg(ns, rng.integers(0, 256, (8, 10, 3), np.uint8))))
        for ns, topic, msg in sorted(events, key=lambda e: e[0]):
            out.write(topic, ns, msg)
            written[topic].append((ns, msg))
    return written

"""The recorder node: one rosbag2 bag per episode, clean labels beside executed commands.

Subscribes with raw=True and writes the serialized bytes straight into the bag (rosbags), with
the QoS the publishers offered, so latched topics replay as latched. Episodes are split on
hsr/episode: a stamped message goes to the episode whose observations it belongs to (by its
header stamp), so cross-topic arrival order does not matter. The Sigma in force is written at
the start of every bag. See dart_teleop.session for the layout and the manifest, and
dart_teleop.bag for crash safety (`recorder --repair DIR` after a SIGKILL).

  pub dart/recorder/status  (DiagnosticStatus, latched) publishers matched per recorded topic
                                        (key: the topic, value: the count), on every change
  srv dart/recorder/pause   (SetBool)  pause / resume writing; paused messages are counted
  srv dart/recorder/discard (Trigger)  move the current (or last) episode aside
"""

import shutil
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, TwistStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rcl_interfaces.srv import GetParameters
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from dart_teleop import interface
from dart_teleop.bag import STORAGES, EpisodeBag
from dart_teleop.node_main import run_node
from dart_teleop.session import EpisodeRecord, Session, repair_session, stamp_report

DEEP = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=200, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
IMAGE = "hsr/head_camera/image_raw"
EPISODE = "hsr/episode"
# Relative topic: (message class, ROS type name, subscription QoS). All but Sigma and the
# episode status start with a std_msgs/Header.
TOPICS = {
    IMAGE: (Image, "sensor_msgs/msg/Image", DEEP),
    "hsr/head_camera/camera_info": (CameraInfo, "sensor_msgs/msg/CameraInfo", DEEP),
    interface.SUPERVISOR_CMD: (TwistStamped, "geometry_msgs/msg/TwistStamped", DEEP),
    interface.EXECUTED_CMD: (TwistStamped, "geometry_msgs/msg/TwistStamped", DEEP),
    interface.ROBOT_CMD: (TwistStamped, "geometry_msgs/msg/TwistStamped", DEEP),
    interface.SIGMA: (Float64MultiArray, "std_msgs/msg/Float64MultiArray", LATCHED),
    EPISODE: (DiagnosticStatus, "diagnostic_msgs/msg/DiagnosticStatus", LATCHED),
    "hsr/joint_states": (JointState, "sensor_msgs/msg/JointState", DEEP),
    "hsr/objects": (PoseArray, "geometry_msgs/msg/PoseArray", DEEP),
}
LATCHED_STATUS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
STATUS_PERIOD = 0.1  # s between checks of the matched publishers
PENDING_LIMIT = 500  # stamped messages held until the episode they belong to is announced


def header_stamp(data: bytes) -> int:
    """Header stamp (ns) of a serialized message that starts with std_msgs/Header.

    CDR: a 4-byte encapsulation header, then stamp.sec (int32) and stamp.nanosec (uint32).
    """
    little = data[1] == 1
    sec, nsec = struct.unpack_from("<iI" if little else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


def _qos_time(duration) -> QosTime:
    sec, nsec = divmod(duration.nanoseconds, 1_000_000_000)
    return QosTime(min(sec, 2**31 - 1), nsec if sec < 2**31 - 1 else 2**32 - 1)


def bag_qos(profile: QoSProfile) -> Qos:
    """rclpy's QoS profile as rosbags records it (the enums share their values)."""
    return Qos(
        QosHistory(profile.history.value),
        profile.depth,
        QosReliability(profile.reliability.value),
        QosDurability(profile.durability.value),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        QosLiveliness(profile.liveliness.value),
        _qos_time(profile.liveliness_lease_duration),
        profile.avoid_ros_namespace_conventions,
    )


@dataclass
class OpenEpisode:
    record: EpisodeRecord
    bag: EpisodeBag
    start_stamp: int
    last_stamp: int
    wall_start: float = field(default_factory=time.monotonic)
    stamps: dict = field(default_factory=lambda: {"image": set(), "label": set(), "exec": set()})
    done_at: float | None = None  # wall time its done status arrived
    seen: set = field(default_factory=set)  # (topic, stamp) written: one sample per stamp


class Recorder(Node):
    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        stamp = time.strftime("%Y%m%d_%H%M%S")
        p = {
            name: self.declare_parameter(name, default, ParameterDescriptor(**desc)).value
            for name, default, desc in (
                ("data_dir", "data", {"description": "where sessions go", "read_only": True}),
                ("session", f"session_{stamp}", {"description": "session name", "read_only": True}),
                (
                    "storage",
                    "mcap",
                    {"additional_constraints": "mcap or sqlite3", "read_only": True},
                ),
                ("min_free_mb", 200, {"description": "MB of free disk below which to stop"}),
                (
                    "flush_period",
                    0.5,
                    {
                        "floating_point_range": [
                            FloatingPointRange(from_value=0.01, to_value=10.0)
                        ],
                        "description": "s between flushes: the most a SIGKILL loses",
                    },
                ),
                (
                    "close_grace",
                    0.5,
                    {
                        "floating_point_range": [FloatingPointRange(from_value=0.0, to_value=10.0)],
                        "description": "s an ended episode waits for late messages",
                    },
                ),
            )
        }
        if p["storage"] not in STORAGES:
            raise ValueError(f"storage must be one of {sorted(STORAGES)}; got {p['storage']!r}")
        self.storage, self.flush_period = p["storage"], p["flush_period"]
        self.close_grace, self.min_free = p["close_grace"], p["min_free_mb"] * 2**20
        root = Path(p["data_dir"]).expanduser().resolve() / p["session"]
        root.parent.mkdir(parents=True, exist_ok=True)
        free = shutil.disk_usage(root.parent).free
        if free < self.min_free:
            raise ValueError(
                f"min_free_mb: {root.parent} has {free / 2**20:.0f} MB free, "
                f"below min_free_mb={p['min_free_mb']}"
            )
        try:
            self.session = Session(root, storage=self.storage)
        except FileExistsError as err:  # never overwrite a recording
            raise ValueError(f"session: {err}") from err
        self.current: OpenEpisode | None = None
        self.closing: OpenEpisode | None = None  # done, waiting close_grace for late messages
        self.last_closed: OpenEpisode | None = None
        self.finished = set()  # numbers of the episodes whose bags are closed
        self.pending = []  # (topic, stamp, data) ahead of their episode's announcement
        self.sigma = None  # latest serialized Sigma: written at the start of every bag
        self.qos = {}  # resolved topic -> offered QoS list, looked up once
        self.paused = False
        self.stopped = None  # why recording stopped for good (disk space)
        self.mode, self.sigma_param = "unknown", None
        self.latest_stamp = 0
        self.names = {}  # relative -> resolved topic
        self.subscriptions_by_topic = {}
        for topic, (cls, _, qos) in TOPICS.items():
            sub = self.create_subscription(
                cls, topic, lambda data, t=topic: self.message_callback(t, data), qos, raw=True
            )
            self.names[topic] = sub.topic_name
            self.subscriptions_by_topic[topic] = sub
        # Whoever starts episodes can wait on this until every source is connected: a
        # publisher not yet matched would lose its first messages to the bag.
        self.status_pub = self.create_publisher(DiagnosticStatus, interface.RECORDER_STATUS,
                                                LATCHED_STATUS)  # fmt: skip
        self.matched = None  # (counts, stopped) last published
        self.publish_status()
        self.injector_params = self.create_client(GetParameters, "injector/get_parameters")
        self.create_service(SetBool, "dart/recorder/pause", self.pause_callback)
        self.create_service(Trigger, "dart/recorder/discard", self.discard_callback)
        self.create_timer(self.flush_period, self.housekeeping_callback)
        self.create_timer(STATUS_PERIOD, self.publish_status)
        self.add_post_set_parameters_callback(self.parameters_callback)
        self.get_logger().info(f"recording into {root} ({self.storage})")

    def parameters_callback(self, params) -> None:
        for param in params:
            if param.name == "min_free_mb":
                self.min_free = param.value * 2**20  # checked within a flush period

    # --- routing ------------------------------------------------------------------------
    def message_callback(self, topic: str, data: bytes) -> None:
        if self.stopped:
            return
        if topic == EPISODE:
            self.episode_callback(data)
            return
        if topic == interface.SIGMA:
            self.sigma = data
            if self.current:
                self._write(self.current, topic, self.latest_stamp, data)
            return
        stamp = header_stamp(data)
        self.latest_stamp = max(self.latest_stamp, stamp)
        episode = self._episode_of(stamp)
        if episode is None:
            self.pending.append((topic, stamp, data))
            if len(self.pending) > PENDING_LIMIT:
                self._drop_unassigned(len(self.pending) - PENDING_LIMIT)
                del self.pending[:-PENDING_LIMIT]
        elif episode == "late":
            self._count_late()
        else:
            self._write(episode, topic, stamp, data)

    def _episode_of(self, stamp: int):
        """The open episode a stamp belongs to; "late" if its episode closed; None if ahead.

        An episode covers the stamps from its first status to its latest one. The sim
        publishes each observation's status after the observation, so a message ahead of
        every status is held until one covers it: a new episode's first image is never
        mistaken for the end of the previous one.
        """
        for episode in (self.current, self.closing):
            if episode and episode.start_stamp <= stamp <= episode.last_stamp:
                return episode
        if self.last_closed and stamp <= self.last_closed.last_stamp:
            return "late"
        return None

    def episode_callback(self, data: bytes) -> None:
        msg = deserialize_message(data, DiagnosticStatus)
        v = {kv.key: kv.value for kv in msg.values}
        try:
            number, stamp = int(v["episode"]), int(v["stamp"])
            start = int(v.get("start_stamp", stamp))
        except (KeyError, ValueError):
            self.get_logger().error(
                f"hsr/episode without integer 'episode' and 'stamp' values: {v}",
                throttle_duration_sec=5.0,
            )
            return
        if number in self.finished:  # e.g. the rest of a discarded episode: not recorded
            self._drop_unassigned(1)
            return
        if self.current is None or number != self.current.record.episode:
            if self.current:
                self._finish(self.current)
            # The status is latched with depth 1: under load a reader may miss some, never
            # the latest; start_stamp still places the episode's first observation.
            self._start(number, min(start, stamp), v)
        cur = self.current
        cur.last_stamp = max(cur.last_stamp, stamp)
        self._write(cur, EPISODE, stamp, data)
        cur.record.steps = int(v.get("step", 0))
        cur.record.success = v.get("success") == "true"
        if v.get("done") == "true" and cur.done_at is None:
            cur.done_at = time.monotonic()
            cur.stamps["terminal"] = stamp
        self._release_pending()

    def _start(self, number: int, stamp: int, values: dict) -> None:
        path = self.session.episode_dir(number)
        record = EpisodeRecord(episode=number, dir=path.name, seed=int(values.get("seed", -1)))
        record.mode, record.sigma = self.mode, self.sigma_param
        if int(values.get("step", 0)) > 0:
            record.note = f"first status seen at step {values['step']}"
        self.current = OpenEpisode(
            record,
            EpisodeBag(path, storage=self.storage, flush_period=self.flush_period),
            stamp,
            stamp,
        )
        self.session.put(record)
        if self.sigma is not None:
            self._write(self.current, interface.SIGMA, stamp, self.sigma)
        self._ask_injector()
        self.get_logger().info(f"episode {number} (seed {record.seed}) -> {path.name}")
        unheard = [self.names[t] for t in (interface.SUPERVISOR_CMD, interface.EXECUTED_CMD)
                   if not self.subscriptions_by_topic[t].get_publisher_count()]  # fmt: skip
        if unheard:
            self.get_logger().warning(f"episode {number} starts with no publisher on {unheard}: "
                                      "its observations will lack those")  # fmt: skip

    def _release_pending(self) -> None:
        held, self.pending = self.pending, []
        for topic, stamp, data in held:
            episode = self._episode_of(stamp)
            if episode is None and stamp < self.current.start_stamp:
                self._drop_unassigned(1)  # older than the first episode we saw
            elif episode is None:
                self.pending.append((topic, stamp, data))
            elif episode == "late":
                self._count_late()
            else:
                self._write(episode, topic, stamp, data)

    def _write(self, episode: OpenEpisode, topic: str, stamp: int, data: bytes) -> None:
        if self.paused:
            name = self.names[topic]
            episode.record.paused[name] = episode.record.paused.get(name, 0) + 1
            return
        if topic != interface.SIGMA:
            if (topic, stamp) in episode.seen:  # the sim resent an unanswered observation
                episode.record.duplicates += 1
                return
            episode.seen.add((topic, stamp))
        bag = episode.bag
        name = self.names[topic]
        if not bag.has_topic(name):
            bag.add_topic(name, TOPICS[topic][1], self._offered_qos(topic))
        try:
            bag.write(name, stamp, data)
        except OSError as err:
            self._stop(f"write failed: {err}")
            return
        kind = {
            IMAGE: "image",
            interface.SUPERVISOR_CMD: "label",
            interface.EXECUTED_CMD: "exec",
        }.get(topic)
        if kind:
            episode.stamps[kind].add(stamp)

    def _offered_qos(self, topic: str) -> list[Qos]:
        name = self.names[topic]
        if name not in self.qos:
            offered = [bag_qos(i.qos_profile) for i in self.get_publishers_info_by_topic(name)]
            self.qos[name] = offered or [bag_qos(TOPICS[topic][2])]
        return self.qos[name]

    def _count_late(self) -> None:
        """A message for an episode whose bag is closed: counted in its record."""
        self.last_closed.record.late += 1
        self.session.put(self.last_closed.record)

    def _drop_unassigned(self, count: int) -> None:
        """Messages that belong to no episode we recorded (e.g. before the first one)."""
        self.session.data["unassigned"] = self.session.data.get("unassigned", 0) + count

    # --- closing --------------------------------------------------------------------------
    def _finish(self, episode: OpenEpisode) -> None:
        """Close (or keep for close_grace) an episode superseded by a new one."""
        if self.closing:
            self._close(self.closing)
        self.closing = episode
        if episode.done_at is None:  # superseded before it ended (a reset mid-episode)
            episode.done_at = time.monotonic()
        self.current = None

    def _close(self, episode: OpenEpisode, status: str = "complete") -> None:
        record = episode.record
        episode.bag.close()
        s = episode.stamps
        record.counts = dict(episode.bag.counts)
        record.unmatched = stamp_report(s["image"], s["label"], s["exec"], s.get("terminal"))
        record.sim_duration_s = (episode.last_stamp - episode.start_stamp) * 1e-9
        record.wall_duration_s = time.monotonic() - episode.wall_start
        record.status = status
        self.session.put(record)
        self.last_closed = episode
        self.finished.add(record.episode)
        if self.closing is episode:
            self.closing = None
        if self.current is episode:
            self.current = None
        bad = {k: n for k, n in record.unmatched.items() if n}
        self.get_logger().info(
            f"{record.dir}: {record.steps} steps, success={record.success}, "
            f"{sum(record.counts.values())} messages" + (f", UNMATCHED {bad}" if bad else "")
        )

    def publish_status(self) -> None:
        """dart/recorder/status: publishers matched per recorded topic (and whether recording
        stopped), whenever either changes."""
        matched = {self.names[t]: sub.get_publisher_count()
                   for t, sub in self.subscriptions_by_topic.items()}  # fmt: skip
        if (matched, self.stopped) == self.matched:
            return
        self.matched = matched, self.stopped
        msg = DiagnosticStatus(name="recorder", message=self.stopped or "recording")
        msg.values = [KeyValue(key=topic, value=str(n)) for topic, n in matched.items()]
        self.status_pub.publish(msg)

    def housekeeping_callback(self) -> None:
        now = time.monotonic()
        for episode in (self.closing, self.current):
            if (
                episode
                and episode.done_at is not None
                and now - episode.done_at >= self.close_grace
            ):
                self._close(episode)
            elif episode:
                episode.bag.flush()
        if not self.stopped:
            free = shutil.disk_usage(self.session.root).free
            if free < self.min_free:
                self._stop(f"disk space low: {free / 2**20:.0f} MB free < min_free_mb")

    def _stop(self, reason: str) -> None:
        """Stop recording for good, closing what is open; the node keeps running."""
        self.stopped = reason
        self.get_logger().error(f"recording stopped: {reason}")
        try:
            for episode in (self.closing, self.current):
                if episode:
                    episode.record.note = f"recording stopped: {reason}"
                    self._close(episode)
            self.session.data["stopped"] = reason
            self.session.save()
        except OSError as err:  # the disk is full: what is flushed stays for --repair
            self.get_logger().error(f"could not close the session cleanly: {err}")
        self.closing = self.current = None

    def destroy_node(self):
        """Ctrl-C, SIGTERM and normal ends all close the open bags cleanly."""
        if not self.stopped:
            for episode in (self.closing, self.current):
                if episode:
                    try:
                        self._close(episode)
                    except Exception as err:  # the others still close; the manifest is saved
                        self.get_logger().error(f"{episode.record.dir}: close failed: {err!r}")
            self.session.data["stopped"] = "shut down"
            self.session.save()
        super().destroy_node()

    # --- services and injector metadata ------------------------------------------------------
    def pause_callback(self, request, response):
        self.paused = request.data
        response.success, response.message = True, "paused" if self.paused else "recording"
        self.get_logger().info(response.message)
        return response

    def discard_callback(self, request, response):
        episode = self.current or self.closing
        if episode is None:
            response.success, response.message = False, "no episode to discard"
            return response
        self._close(episode, status="discarded")
        target = self.session.move_aside(self.session.root / episode.record.dir, "discarded")
        episode.record.dir = str(target.relative_to(self.session.root))
        self.session.put(episode.record)
        response.success, response.message = True, f"moved to {episode.record.dir}"
        return response

    def _ask_injector(self) -> None:
        """Note the injector's mode and Sigma in the manifest (when an injector answers)."""
        if not self.injector_params.service_is_ready():
            return
        request = GetParameters.Request(names=["mode", "sigma"])
        record = self.current.record
        future = self.injector_params.call_async(request)

        def done(f):
            mode, sigma = (parameter_value_to_python(v) for v in f.result().values)
            self.mode, self.sigma_param = mode, list(sigma)
            record.mode, record.sigma = self.mode, self.sigma_param
            self.session.put(record)

        future.add_done_callback(done)


def main(args=None):
    argv = sys.argv[1:] if args is None else args
    if argv[:1] == ["--repair"]:
        if len(argv) != 2:
            print("usage: recorder --repair SESSION_DIR", file=sys.stderr)
            return 2
        try:
            repaired = repair_session(Path(argv[1]))
        except FileNotFoundError as err:
            print(f"recorder --repair: {err}", file=sys.stderr)
            return 2
        print(f"{len(repaired)} episode(s) needed repair")
        return 0
    return run_node(Recorder, "recorder", args)


if __name__ == "__main__":
    sys.exit(main())

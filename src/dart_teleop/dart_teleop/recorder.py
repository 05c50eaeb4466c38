"""The recorder node: one rosbag2 bag per episode; `recorder --repair SESSION_DIR` after a kill.

Subscribes with raw=True and writes the serialized bytes straight into the bag (rosbags), with
the QoS the publishers offered, so latched topics replay as latched. Which episode each
message goes to is dart_teleop.router's job (by header stamp, so cross-topic arrival order
does not matter); this node feeds it and is its sink. The Sigma in force is written at the
start of every bag. See dart_teleop.session for the layout and the manifest, and
dart_teleop.bag for crash safety (`recorder --repair SESSION_DIR` after a SIGKILL). Ctrl-C and
SIGTERM first take in what reaches the recorder until 0.2 s of quiet, at most 2 s (node_main's
drain: the backlog of a recorder starved of CPU), beginning no new episode, then close the
bags.
`cameras:=[hsr/hand_camera, ...]` records more cameras (each one's image_raw and camera_info)
beside the head camera, into the same bags.

  pub dart/recorder/status  (DiagnosticStatus, latched) publishers matched per recorded topic
                                        (key: the topic, value: the count), on every change
  srv dart/recorder/pause   (SetBool)  pause / resume writing; paused messages are counted
  srv dart/recorder/discard (Trigger)  move the current (or last) episode aside

An existing session is refused unless `resume:=true` (the refusal names the episodes a kill
left open and the command that repairs them): then what a kill left open is repaired first
and new episodes are numbered on after the session's last one. A resumed recorder that
first hears the sim inside an episode (step > 0, or ended: a respawn of a killed recorder in
a running session) records from the sim's next episode on: the rest of that one, whose start
the dead recorder wrote (now repaired), goes to no bag (counted as unassigned).
"""

import re
import shutil
import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray, TwistStamped
from rcl_interfaces.srv import GetParameters
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.interfaces import Qos
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from dart_interface import names
from dart_interface.manifest import LOADABLE, EpisodeRecord, ManifestError
from dart_interface.memory import keep_freed_memory
from dart_interface.node_main import RCLError, run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.qos import LATCHED_QOS
from dart_interface.status import EpisodeStatus, RecorderStatus
from dart_interface.throttle import Throttle
from dart_teleop.bag import STORAGES, EpisodeBag, summarize
from dart_teleop.cdr import bag_qos, header_stamp, image_size
from dart_teleop.router import ROLES, EpisodeRouter, Topics
from dart_teleop.session import Session, check_data_dir, repair_session

PARAMS = (
    ParamSpec("data_dir", "data", "where sessions go", read_only=True),
    ParamSpec("session", "", "session directory name (empty: session_<date>_<time>)",
              read_only=True),
    ParamSpec("storage", "mcap", "bag storage", choices=tuple(STORAGES), read_only=True),
    ParamSpec("min_free_mb", 200, "MB of free disk below which to refuse to start, or stop",
              low=0, high=10**12),
    ParamSpec("flush_period", 0.5, "s between flushes: the most a SIGKILL loses",
              low=0.01, high=10.0, read_only=True),
    ParamSpec("close_grace", 0.5, "s an ended episode's bag stays open for late messages",
              low=0.0, high=10.0),
    ParamSpec("resume", False, "continue an existing session: repair it, then append episodes",
              read_only=True),
    ParamSpec("cameras", Parameter.Type.STRING_ARRAY, "more cameras to record beside the head "
              "camera: their namespaces (hsr/hand_camera), each one's image_raw and "
              "camera_info", read_only=True),
)  # fmt: skip
# Subscriptions deep enough to ride out a slow disk.
DEEP = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
DEEP_LATCHED = QoSProfile(
    depth=200, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
# Relative topic: (message class, ROS type name, subscription QoS). All but Sigma and the
# episode status start with a std_msgs/Header.
TOPICS = {
    names.IMAGE: (Image, "sensor_msgs/msg/Image", DEEP),
    names.CAMERA_INFO: (CameraInfo, "sensor_msgs/msg/CameraInfo", DEEP),
    names.SUPERVISOR_CMD: (TwistStamped, "geometry_msgs/msg/TwistStamped", DEEP),
    names.EXECUTED_CMD: (TwistStamped, "geometry_msgs/msg/TwistStamped", DEEP),
    names.ROBOT_CMD: (TwistStamped, "geometry_msgs/msg/TwistStamped", DEEP),
    names.SIGMA: (Float64MultiArray, "std_msgs/msg/Float64MultiArray", DEEP_LATCHED),
    names.EPISODE: (DiagnosticStatus, "diagnostic_msgs/msg/DiagnosticStatus", DEEP_LATCHED),
    names.JOINT_STATES: (JointState, "sensor_msgs/msg/JointState", DEEP),
    names.OBJECTS: (PoseArray, "geometry_msgs/msg/PoseArray", DEEP),
}
STATUS_PERIOD = 0.1  # s between checks of the matched publishers
INJECTOR_ANSWER_TIMEOUT = 2.0  # s after which an unanswered parameter query is asked again
SESSION_NAME = re.compile(r"[A-Za-z0-9._-]+")  # one directory name, nothing that climbs out


def camera_topics(cameras, resolve) -> dict:
    """TOPICS-style entries for the `cameras` parameter: each namespace's image and info;
    ValueError naming the parameter for a name `resolve` (the node's) cannot resolve."""
    head = names.IMAGE.rsplit("/", 1)[0]
    if len(set(cameras)) != len(cameras) or head in cameras:
        raise ValueError(f"cameras: {list(cameras)} names a camera twice (the head camera, "
                         f"{head}, is always recorded); expected distinct other "
                         "cameras")  # fmt: skip
    topics = {}
    for camera in cameras:
        if not camera or camera.endswith("/"):
            raise ValueError(f"cameras: {camera!r} is not a camera namespace; expected "
                             "a name such as hsr/hand_camera")  # fmt: skip
        try:
            resolve(f"{camera}/image_raw")
        except RCLError as err:
            raise ValueError(f"cameras: {camera!r} is not a camera namespace ({err}); expected "
                             "a name such as hsr/hand_camera") from err  # fmt: skip
        topics[f"{camera}/image_raw"] = TOPICS[names.IMAGE]
        topics[f"{camera}/camera_info"] = TOPICS[names.CAMERA_INFO]
    return topics


class Recorder(Node):
    """Feeds the episode router, and is its sink: the bags of one session directory."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        self.errors = Throttle(5.0)  # bad messages: each kind once per 5 s
        self.taken = 0  # messages taken in (run_node's drain watches it)
        p = declare_parameters(self, PARAMS)
        self.storage, self.flush_period = p["storage"], p["flush_period"]
        self.min_free = p["min_free_mb"] * 2**20
        cameras = camera_topics(p["cameras"], self.resolve_topic_name)  # before any directory
        name = check_session_name(p["session"]) or time.strftime("session_%Y%m%d_%H%M%S")
        root = Path(p["data_dir"]).expanduser().resolve() / name
        check_data_dir(root.parent)
        free = shutil.disk_usage(root.parent).free
        if free < self.min_free:
            raise ValueError(
                f"min_free_mb: {root.parent} has {free / 2**20:.0f} MB free, "
                f"below min_free_mb={p['min_free_mb']}"
            )
        self.session = self._resume(root) if p["resume"] else self._create(root)
        self.bags: dict[int, EpisodeBag] = {}  # episode number -> its open bag
        self.qos = {}  # resolved topic -> offered QoS list, looked up once
        self.mode, self.sigma_param = "unknown", None  # the injector's, when it answers
        self.names = {}  # relative -> resolved topic
        # Each camera's image topic <-> its camera_info topic (relative), and the latest
        # (height, width) heard on each: a camera_info that does not describe its images is
        # logged as it comes (both are still recorded; the dataset names it again).
        self.camera_partner = {}
        for image in [names.IMAGE, *(t for t in cameras if t.endswith("/image_raw"))]:
            info = image.rsplit("/", 1)[0] + "/camera_info"
            self.camera_partner.update({image: info, info: image})
        self.camera_size = {}
        self.kinds = {}  # resolved topic -> (ROS type name, subscription QoS)
        self.subscriptions_by_topic = {}
        for topic, (cls, msgtype, qos) in {**TOPICS, **cameras}.items():
            sub = self.create_subscription(
                cls, topic, lambda data, t=topic: self.message_callback(t, data), qos, raw=True
            )
            self.names[topic], self.kinds[sub.topic_name] = sub.topic_name, (msgtype, qos)
            self.subscriptions_by_topic[topic] = sub
        self.router = EpisodeRouter(
            self,
            topics=Topics(**{role: self.names[topic] for role, topic in ROLES.items()}),
            close_grace=p["close_grace"],
            episode_offset=self.session.next_episode() if p["resume"] else 0,
        )
        self.rejoining = p["resume"]  # the numbering waits for the first status heard
        # Whoever starts episodes can wait on this until every source is connected: a
        # publisher not yet matched would lose its first messages to the bag.
        self.status_pub = self.create_publisher(DiagnosticStatus, names.RECORDER_STATUS,
                                                LATCHED_QOS)  # fmt: skip
        self.last_status = None  # the RecorderStatus last published
        self.heard_episode = -1  # the sim episode of the latest hsr/episode status taken in
        self.publish_status()
        self.injector_params = self.create_client(GetParameters, "injector/get_parameters")
        self.unasked: list[EpisodeRecord] = []  # opened since the injector last answered
        self.injector_query = None  # (future, time sent) of the question in flight
        self.create_service(SetBool, names.RECORDER_PAUSE, self.pause_callback)
        self.create_service(Trigger, names.RECORDER_DISCARD, self.discard_callback)
        self.create_timer(self.flush_period, self.housekeeping_callback)
        self.create_timer(STATUS_PERIOD, self.publish_status)
        self.add_post_set_parameters_callback(self.parameters_callback)
        self.get_logger().info(f"recording into {root} ({self.storage})")

    def _create(self, root: Path) -> Session:
        try:
            return Session(root, storage=self.storage)
        except FileExistsError as err:  # never overwrite a recording
            raise ValueError(f"session: {err}{open_episodes_note(root)}; pass -p resume:=true "
                             "to continue it, or choose another session") from err  # fmt: skip
        except OSError as err:
            raise ValueError(f"data_dir: cannot create the session {root}: {err}") from err

    def _resume(self, root: Path) -> Session:
        """The existing session at `root`, repaired, ready to take more episodes."""
        if not root.is_dir():
            raise ValueError(f"resume: no session {root} to continue")
        try:
            storage = Session.open(root).manifest.storage
            if storage != self.storage:
                raise ValueError(f"storage: session {root.name} is recorded in {storage}; "
                                 f"pass -p storage:={storage} to continue it")  # fmt: skip
            repaired = repair_session(root, log=self.get_logger().info)
            session = Session.open(root)
        except ManifestError as err:
            raise ValueError(f"resume: {err}") from err
        session.manifest.stopped = None
        session.save()
        self.get_logger().info(
            f"resuming {root}: {len(session.manifest.episodes)} episodes recorded "
            f"({len(repaired)} repaired), the next is episode {session.next_episode()}"
        )
        return session

    def parameters_callback(self, params) -> None:
        for param in params:
            if param.name == "min_free_mb":
                self.min_free = param.value * 2**20  # checked within a flush period
            elif param.name == "close_grace":
                self.router.close_grace = param.value

    # --- input ----------------------------------------------------------------------------
    def message_callback(self, topic: str, data: bytes) -> None:
        self.taken += 1
        if topic == names.EPISODE:
            self.episode_callback(data)
        elif topic == names.SIGMA:
            self.router.sigma(data)
        else:
            try:
                stamp = header_stamp(data)
            except ValueError as err:
                self.router.unassigned += 1
                if line := self.errors.line(f"{self.names[topic]}: {err}"):
                    self.get_logger().error(line)
                return
            if topic in self.camera_partner:
                self._check_camera_info(topic, stamp, data)
            self.router.message(self.names[topic], stamp, data)

    def _check_camera_info(self, topic: str, stamp: int, data: bytes) -> None:
        try:
            size = self.camera_size[topic] = image_size(data)
        except ValueError as err:
            self.camera_size.pop(topic, None)
            if line := self.errors.line(f"{self.names[topic]}: {err}"):
                self.get_logger().error(line)
            return
        partner = self.camera_partner[topic]
        other = self.camera_size.get(partner)
        if other is None or other == size:
            return
        info_topic, info, image = (topic, size, other) if topic.endswith("/camera_info") \
            else (partner, other, size)  # fmt: skip
        line = self.errors.line(
            f"{self.names[info_topic]} at stamp {stamp} has width {info[1]}, height {info[0]}; "
            f"expected the image's width {image[1]}, height {image[0]} (both recorded)"
        )
        if line:
            self.get_logger().error(line)

    def episode_callback(self, data: bytes) -> None:
        try:
            status = EpisodeStatus.from_msg(deserialize_message(data, DiagnosticStatus))
        except (ValueError, RuntimeError) as err:  # RuntimeError: rmw's, for broken CDR
            if line := self.errors.line(f"not recorded: {err}"):
                self.get_logger().error(line)
            return
        if self.rejoining:
            self._rejoin(status)
        self.router.status(status, data)
        if status.episode != self.heard_episode:
            # At once, not at the next status check: a teleop's discard that follows a reset
            # waits for this (the episode it would discard).
            self.heard_episode = status.episode
            self.publish_status()

    def _rejoin(self, status: EpisodeStatus) -> None:
        """A resumed recorder's first status: number the sim's episodes on from the session's
        next one; one already under way (a respawn mid-session) is not recorded."""
        self.rejoining = False
        following = self.session.next_episode()
        if status.step == 0 and not status.done:
            self.router.episode_offset = following - status.episode
            return
        self.router.episode_offset = following - (status.episode + 1)
        self.router.finished.add(following - 1)  # the rest of it: recorded nowhere
        self.get_logger().warning(
            f"joined during the sim's episode {status.episode} (step {status.step}"
            f"{', ended' if status.done else ''}): its rest is not recorded; the sim's next "
            f"episode is recorded as episode {following}"
        )

    def draining(self) -> int:
        """run_node's drain: the messages taken in so far (none once recording stopped: there
        is nothing to wait for). From the first call on (a stop signal came) no new episode is
        begun: what comes now finishes the open ones."""
        self.router.draining = True
        return 0 if self.router.stopped else self.taken

    # --- the router's sink ------------------------------------------------------------------
    def open(self, record: EpisodeRecord) -> None:
        path = self.session.episode_dir(record.episode)
        record.dir = path.name
        record.mode, record.sigma = self.mode, self.sigma_param
        self.bags[record.episode] = EpisodeBag(
            path, storage=self.storage, flush_period=self.flush_period
        )
        self.save(record)
        self._ask_injector(record)
        self.get_logger().info(f"episode {record.episode} (seed {record.seed}) -> {path.name}")
        unheard = [self.names[t] for t in (names.SUPERVISOR_CMD, names.EXECUTED_CMD)
                   if not self.subscriptions_by_topic[t].get_publisher_count()]  # fmt: skip
        if unheard:
            self.get_logger().warning(f"episode {record.episode} starts with no publisher on "
                                      f"{unheard}: its observations will lack those")  # fmt: skip

    def write(self, record: EpisodeRecord, topic: str, stamp: int, data: bytes) -> None:
        bag = self.bags[record.episode]
        if not bag.has_topic(topic):
            bag.add_topic(topic, self.kinds[topic][0], self._offered_qos(topic))
        bag.write(topic, stamp, data)

    def close(self, record: EpisodeRecord) -> None:
        self.bags.pop(record.episode).close()
        self.save(record)
        bad = {k: n for k, n in record.unmatched.items() if n}
        self.get_logger().info(
            f"{record.dir}: {record.steps} steps, success={record.success}, "
            f"{sum(record.counts.values())} messages" + (f", UNMATCHED {bad}" if bad else "")
        )

    def save(self, record: EpisodeRecord) -> None:
        self.session.manifest.unassigned = self.router.unassigned
        try:
            self.session.put(record)
        except OSError as err:  # a full disk: the manifest stays as last written, whole
            self.router.stop(f"manifest write failed: {err}")

    def stop(self, reason: str, error: OSError | None) -> None:
        root = self.session.root
        self.get_logger().error(
            f"recording stopped: {reason} (data_dir {root.parent}); what was flushed stays: "
            f"`ros2 run dart_teleop recorder --repair {root}` salvages it once there is room"
        )
        if error is not None:
            self.get_logger().error(f"could not close the session cleanly: {error}")
        self.bags.clear()  # any still open stay as they are on disk, for --repair
        self._save_session(stopped=reason)

    def _save_session(self, stopped: str) -> None:
        self.session.manifest.unassigned = self.router.unassigned
        self.session.manifest.stopped = stopped
        try:
            self.session.save()
        except OSError as err:  # the disk is full: what is flushed stays for --repair
            self.get_logger().error(f"could not save the manifest: {err}")

    def _offered_qos(self, topic: str) -> list[Qos]:
        if topic not in self.qos:
            offered = [bag_qos(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
            self.qos[topic] = offered or [bag_qos(self.kinds[topic][1])]
        return self.qos[topic]

    # --- timers ------------------------------------------------------------------------------
    def publish_status(self) -> None:
        """dart/recorder/status: publishers matched per recorded topic (and whether recording
        stopped), whenever either changes."""
        status = RecorderStatus(
            {self.names[t]: sub.get_publisher_count()
             for t, sub in self.subscriptions_by_topic.items()},
            self.router.stopped,
            self.router.paused,
            self.drops(),
            self.heard_episode,
        )  # fmt: skip
        if status != self.last_status:
            self.last_status = status
            self.status_pub.publish(status.to_msg())

    def drops(self) -> dict[str, int]:
        """What this session did not record, so far (the console shows it to the operator)."""
        records = self.session.manifest.episodes
        return {
            "late": sum(r.late for r in records),
            "duplicates": sum(r.duplicates for r in records),
            "paused": sum(sum(r.paused.values()) for r in records),
            "unmatched": sum(sum(r.unmatched.values()) for r in records if r.status != "recording"),
            "unassigned": self.router.unassigned,
        }

    def housekeeping_callback(self) -> None:
        self.router.tick()
        self._query_injector()
        try:
            for bag in self.bags.values():
                bag.flush()
        except OSError as err:
            self.router.stop(f"flush failed: {err}")
        if not self.router.stopped:
            free = shutil.disk_usage(self.session.root).free
            if free < self.min_free:
                self.router.stop(f"disk space low: {free / 2**20:.0f} MB free < min_free_mb")

    def destroy_node(self):
        """Ctrl-C, SIGTERM and normal ends all close the open bags cleanly."""
        if not self.router.stopped:
            for record, err in self.router.shutdown():
                self.get_logger().error(f"{record.dir}: close failed: {err!r}")
            self._save_session(stopped="shut down")
        super().destroy_node()

    # --- services and injector metadata ------------------------------------------------------
    def pause_callback(self, request, response):
        self.router.paused = request.data
        self.publish_status()
        response.success, response.message = True, "paused" if request.data else "recording"
        self.get_logger().info(response.message)
        return response

    def discard_callback(self, request, response):
        record = self.router.discard()
        if record is None:
            response.success, response.message = False, "no episode to discard"
            return response
        target = self.session.move_aside(self.session.root / record.dir, "discarded")
        record.dir = str(target.relative_to(self.session.root))
        self.save(record)
        response.success, response.message = True, f"moved to {record.dir}"
        return response

    def _ask_injector(self, record: EpisodeRecord) -> None:
        """Note the injector's mode and Sigma in the manifest, once an injector answers.

        The record keeps the last answer until then. An injector this recorder has not
        discovered yet (a graph's first episode can open before its service is matched) or
        whose answer is lost is asked again on every flush period, and the answer goes to
        every record opened since the last one.
        """
        self.unasked.append(record)
        self._query_injector()

    def _query_injector(self) -> None:
        if not self.unasked:
            return
        if self.injector_query is not None:
            future, sent = self.injector_query
            if time.monotonic() - sent < INJECTOR_ANSWER_TIMEOUT:
                return
            self.injector_params.remove_pending_request(future)  # lost: ask again
            self.injector_query = None
        if not self.injector_params.service_is_ready():
            return
        future = self.injector_params.call_async(GetParameters.Request(names=["mode", "sigma"]))
        self.injector_query = (future, time.monotonic())

        def done(f):
            if self.injector_query is None or self.injector_query[0] is not f:
                return  # an answer given up on
            self.injector_query = None
            if f.cancelled() or f.result() is None:
                return
            mode, sigma = (parameter_value_to_python(v) for v in f.result().values)
            self.mode, self.sigma_param = mode, list(sigma)
            records, self.unasked = self.unasked, []
            for record in records:
                record.mode, record.sigma = self.mode, self.sigma_param
                self.save(record)

        future.add_done_callback(done)


def open_episodes_note(root: Path) -> str:
    """`; it has episode(s) [...] left open ... run: ...` for a session a kill left open."""
    try:
        records = Session.open(root).manifest.episodes
    except ManifestError:
        return ""
    left = [r.dir for r in records if r.status == "recording"]
    if not left:
        return ""
    return (f"; it has {len(left)} episode(s) left open by a recorder that did not stop "
            f"cleanly ({', '.join(left)}): resume:=true repairs them first, and so does "
            f"`ros2 run dart_teleop recorder --repair {root}`")  # fmt: skip


def check_session_name(name: str) -> str:
    """`name` when it is one plain directory name inside data_dir; else ValueError naming it."""
    if name and (not SESSION_NAME.fullmatch(name) or name in (".", "..")):
        raise ValueError(
            f"session must be one directory name inside data_dir (letters, digits, '.', '_', "
            f"'-'; not '.' or '..', no '/'); got {name!r}"
        )
    return name


def reopen_unreadable(root: Path, log=print) -> list[str]:
    """Hand the closed episodes whose bags cannot be read to repair_session as unclosed ones.

    An episode listed `complete` (or `repaired`) whose metadata.yaml is gone or whose bag
    does not read (truncated, corrupt) is marked `recording` again, its metadata.yaml (if
    any) renamed to metadata.yaml.unreadable, so that --repair salvages what it holds and
    keeps the bag as it was under broken/. Returns their directory names.
    """
    session = Session.open(root)
    reopened = []
    for record in session.manifest.episodes:
        bag = session.root / record.dir
        if record.status not in LOADABLE or not bag.is_dir():
            continue
        metadata = bag / "metadata.yaml"
        try:
            if not metadata.exists():
                raise ValueError("no metadata.yaml")
            summarize(bag)
            continue
        except Exception as err:  # rosbags raises many kinds for a corrupt bag
            why = str(err) or type(err).__name__
        if metadata.exists():
            metadata.rename(bag / "metadata.yaml.unreadable")
        record.note = " ".join([record.note, f"was {record.status} but unreadable: {why};"])
        record.status = "recording"
        reopened.append(record.dir)
        log(f"{record.dir}: listed closed but unreadable ({why}): salvaging it")
    if reopened:
        session.save()
    return reopened


def main(args=None):
    argv = sys.argv[1:] if args is None else list(args)
    if argv[:1] == ["--repair"]:
        if len(argv) != 2:
            print("usage: recorder --repair SESSION_DIR", file=sys.stderr)
            return 2
        try:
            reopen_unreadable(Path(argv[1]))
            repaired = repair_session(Path(argv[1]))
        except ManifestError as err:
            print(f"recorder --repair: {err}", file=sys.stderr)
            return 2
        print(f"{len(repaired)} episode(s) needed repair")
        return 0
    # rclpy's EventsExecutor: SingleThreadedExecutor rebuilds its wait set in Python on every
    # wait (the recorder's 9 subscriptions, 8 services, 2 timers and their event handlers,
    # about 0.3 ms a wait); this one takes about half the user CPU per VGA image
    # (docs/results/throughput). Freed memory kept: see dart_interface.memory.
    keep_freed_memory()
    # drain: a stop first writes what the middleware delivered before it (node_main's doc).
    return run_node(Recorder, "recorder", args, params=PARAMS, doc=__doc__,
                    executor_class=EventsExecutor, drain=Recorder.draining)  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())

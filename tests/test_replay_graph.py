"""`ros2 run dart_trainer replay` (the same as dart_teleop's) as a separate process, heard by a
plain subscriber over DDS."""

import re
import subprocess
import time

import pytest
import rclpy
from bagmaker import IMAGE, LABEL, SIGMA, SIGMA_A, SIGMA_B, make_replay_bag, qos
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosHistory
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray

from dart_bringup.launch import NodeProcess, ros_args, spin_until
from dart_interface.qos import LATCHED_QOS
from dart_teleop.cdr import qos_from_bag
from dart_teleop.replay import relative

pytestmark = pytest.mark.graph

DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = LATCHED_QOS


def stamp_ns(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


class ReplayProbe:
    def __init__(self, context):
        self.node = rclpy.create_node("replay_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.twists, self.images, self.sigmas, self.late_sigmas = [], [], [], []
        self.arrivals = []  # monotonic time of each twist
        sub = self.node.create_subscription
        sub(TwistStamped, LABEL.lstrip("/"), self._twist, DEEP)
        sub(Image, IMAGE.lstrip("/"), self._image, DEEP)
        sub(
            Float64MultiArray,
            SIGMA.lstrip("/"),
            lambda m: self.sigmas.append(list(m.data)),
            LATCHED,
        )

    def _twist(self, msg):
        t = msg.twist
        self.twists.append((stamp_ns(msg.header), t.linear.x, t.linear.y, t.angular.z))
        self.arrivals.append(time.monotonic())

    def _image(self, msg):
        self.images.append((stamp_ns(msg.header), msg.height, msg.width, bytes(msg.data)))

    def join_sigma_late(self):
        self.node.create_subscription(
            Float64MultiArray,
            "dart/sigma",
            lambda m: self.late_sigmas.append(list(m.data)),
            LATCHED,
        )

    def spin_until(self, done, timeout: float) -> bool:
        return spin_until(self.executor, done, timeout)

    def destroy(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def probe(ros_context):
    probe = ReplayProbe(ros_context)
    yield probe
    probe.destroy()


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "episode_0000"
    return path, make_replay_bag(path, twists=200, images=20)


def expected_twists(written):
    return [
        (stamp_ns(m.header), m.twist.linear.x, m.twist.linear.y, m.twist.angular.z)
        for _, m in written[LABEL]
    ]


@pytest.mark.parametrize(
    ("rate", "topics"),
    [(1.0, None), (4.0, None), (4.0, [LABEL.lstrip("/"), SIGMA])],
    ids=["rate1", "rate4", "rate4-selected"],
)
def test_replay_delivers_every_message_in_order_at_the_recorded_pace(
    domain, probe, bag, tmp_path, rate, topics
):
    path, written = bag
    # Start once the probe is there, with a queue deep enough for all: on a busy machine the
    # probe may see the replay later than the replay sees it, and catch up then.
    params = {"bag": str(path), "rate": rate, "wait_for_subscribers": 1, "start_delay": 0.5}
    params |= {"linger": 2.0, "depth": 1000}
    if topics:
        params["topics"] = topics
    with NodeProcess("dart_trainer", "replay", params, domain=domain, log_dir=tmp_path) as node:
        assert probe.spin_until(lambda: len(probe.twists) >= 120, 20), node.log()
        probe.join_sigma_late()  # after the second Sigma (log time 1 s, twist 100) went out
        assert probe.spin_until(lambda: probe.late_sigmas, 10), node.log()
        assert probe.spin_until(lambda: not node.alive(), 15), node.log()
        probe.spin_until(lambda: False, 0.2)  # anything still in flight
    assert node.returncode == 0, node.log()
    assert "done: published" in node.log()

    assert probe.twists == expected_twists(written)  # same count, order and values
    assert probe.sigmas == [SIGMA_A.ravel().tolist(), SIGMA_B.ravel().tolist()]
    assert probe.late_sigmas == [SIGMA_B.ravel().tolist()]  # latched: the last one only
    if topics:
        assert probe.images == []
    else:
        assert probe.images == [
            (stamp_ns(m.header), m.height, m.width, m.data.tobytes()) for _, m in written[IMAGE]
        ]
    # 200 twists 10 ms apart: 1.99 s recorded, divided by the rate. The replay is never early
    # (its schedule is absolute); a busy machine may make it, or the delivery, late.
    recorded = 1.99 / rate
    elapsed = float(re.search(r"done: published \d+ messages in ([\d.]+) s", node.log())[1])
    assert recorded - 0.01 <= elapsed < recorded + 1.0, node.log()
    span = probe.arrivals[-1] - probe.arrivals[0]
    assert 0.5 * recorded < span < elapsed + 1.0, (span, elapsed)


def test_ctrl_c_stops_a_replay_cleanly(domain, probe, bag, tmp_path):
    path, _ = bag
    params = {"bag": str(path), "rate": 0.1, "start_delay": 0.0, "wait_for_subscribers": 1}
    with NodeProcess("dart_trainer", "replay", params, domain=domain, log_dir=tmp_path) as node:
        assert probe.spin_until(lambda: len(probe.twists) >= 3, 30), node.log()
        assert node.stop() == 0, node.log()
    assert "interrupted after" in node.log()
    assert len(probe.twists) < 50


def run_replay(params, *, domain, log_dir) -> NodeProcess:
    """A replay process run to its end (the caller spins its probe meanwhile)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    return NodeProcess("dart_teleop", "replay", params, domain=domain, log_dir=log_dir)


def test_a_subscriber_listening_before_the_replay_gets_every_message_each_time(
    domain, probe, tmp_path
):
    path = tmp_path / "episode_0000"
    written = make_replay_bag(path, twists=100, images=42)
    images = [stamp_ns(m.header) for _, m in written[IMAGE]]
    for run in range(3):  # the first publishes raced DDS matching in 6 of 11 runs before
        probe.images.clear()
        probe.twists.clear()
        # README's command: the bag and nothing else.
        with run_replay({"bag": str(path)}, domain=domain, log_dir=tmp_path / f"{run}") as node:
            assert probe.spin_until(lambda n=node: not n.alive(), 60), node.log()
            probe.spin_until(lambda: False, 0.2)  # anything still in flight
        assert node.returncode == 0, node.log()
        assert [stamp for stamp, *_ in probe.images] == images, (run, node.log())
        assert probe.twists == expected_twists(written), (run, node.log())
        sent = f"{SIGMA} 2, {LABEL} 100, {IMAGE} 42"  # per topic, as the replay counted them
        assert "done: published 144 messages in" in node.log() and sent in node.log()


def test_unmatched_subscribers_are_named_and_wait_for_subscribers_times_out(
    domain, probe, bag, tmp_path
):
    path, written = bag
    # A subscriber whose QoS cannot match the recorded one (volatile): the graph shows it,
    # the replay's publisher never matches it.
    probe.node.create_subscription(Image, IMAGE.lstrip("/"), lambda m: None, LATCHED)
    params = {"bag": str(path), "topics": [IMAGE], "match_timeout": 1.0, "start_delay": 0.0}
    with run_replay(params, domain=domain, log_dir=tmp_path / "a") as node:
        assert probe.spin_until(lambda: not node.alive(), 60), node.log()
    assert node.returncode == 0, node.log()
    assert f"after match_timeout=1.0 s, going on: {IMAGE}: 1 matched of 2 subscribers" in (
        node.log()
    )
    assert len(probe.images) == len(written[IMAGE])  # the probe's own one got every image
    params |= {"topics": [], "wait_for_subscribers": 3}
    with run_replay(params, domain=domain, log_dir=tmp_path / "b") as node:
        assert probe.spin_until(lambda: not node.alive(), 60), node.log()
    assert node.returncode == 2, node.log()
    assert "fewer than wait_for_subscribers=3 subscribers are matched on" in node.log()
    assert "done: published" not in node.log()


def test_help_starts_nothing(tmp_path):
    run = subprocess.run(["ros2", "run", "dart_trainer", "replay", "--help"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 0 and "usage: replay" in run.stdout and "match_timeout" in run.stdout
    assert list(tmp_path.iterdir()) == []


def test_bad_parameters_exit_2_with_the_reason(bag, tmp_path):
    path, _ = bag
    (tmp_path / "session" / "episode_0000").mkdir(parents=True)
    (tmp_path / "session" / "manifest.json").write_text("{}")
    for params, reason in (
        ({"bag": str(tmp_path / "nope")}, f"bag {tmp_path / 'nope'}: no such directory"),
        ({}, "bag: name the rosbag2 directory"),
        ({"bag": str(tmp_path / "session")}, "is a session directory"),
        ({"bag": str(path), "topics": ["/hsr/nope"]}, "topics ['/hsr/nope'] are not in bag"),
        ({"bag": str(path), "rate": 0.0}, "rate out of range"),
    ):
        run = subprocess.run(
            ["ros2", "run", "dart_trainer", "replay", *ros_args(params)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert run.returncode == 2, run.stderr
        assert "replay: invalid start-up parameters" in run.stderr, run.stderr
        assert reason in run.stderr, run.stderr


def test_recorded_qos_becomes_the_publishers_qos():
    def profile(q):
        return (q.history, q.depth, q.reliability, q.durability)

    keep_last, reliable = HistoryPolicy.KEEP_LAST, ReliabilityPolicy.RELIABLE
    volatile, latched = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL
    unknown = QosHistory.UNKNOWN
    assert profile(qos_from_bag([qos(50)])) == (keep_last, 50, reliable, volatile)
    assert profile(qos_from_bag([qos(0, history=unknown)])) == (keep_last, 10, reliable, volatile)
    # Latched without a recorded depth: the last message only, as the contract's depth 1.
    assert profile(qos_from_bag([qos(0, latched=True, history=unknown)])) == (
        keep_last, 1, reliable, latched
    )  # fmt: skip
    assert profile(qos_from_bag([qos(5, history=QosHistory.KEEP_ALL)]))[0] == HistoryPolicy.KEEP_ALL
    # Several recorded publishers: reliable and latched only if all were; the deepest depth.
    mixed = qos_from_bag([qos(5, latched=True), qos(20, best_effort=True)])
    assert profile(mixed) == (keep_last, 20, ReliabilityPolicy.BEST_EFFORT, volatile)
    assert profile(qos_from_bag([])) == (keep_last, 10, reliable, volatile)


def test_recorded_names_are_published_relative_to_the_recorded_namespace():
    assert relative("/robot2/hsr/cmd_vel", "/robot2") == "hsr/cmd_vel"
    assert relative("/hsr/cmd_vel", "/") == "hsr/cmd_vel"
    assert relative("/clock", "/") == "/clock"  # absolute in every namespace
    assert relative("/other/topic", "/robot2") == "/other/topic"  # outside the graph: as is

"""The teleop's keys report an outcome when Fast DDS drops a service's answer: a reset counts
once the sim announces the episode it started (its message rebuilt as the sim writes it), any
other unanswered call is reported after ANSWER_TIMEOUT, and no request is sent twice. The
teleop node runs in this process (source joy, which needs no device) against the
reset_server fixture (tests/reset_server.py) over real DDS."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from starved import end_reader

from dart_interface.status import LOST_ANSWER_GRACE, reset_message
from dart_teleop import teleop as teleop_module
from dart_teleop.teleop import Teleop

pytestmark = pytest.mark.graph


@pytest.fixture
def teleop(ros_context, reset_server, monkeypatch):
    monkeypatch.setattr(teleop_module, "ANSWER_TIMEOUT", 4.0)
    node = Teleop(context=ros_context, parameter_overrides=[Parameter("source", value="joy")])
    node.reports = []  # every (key, result) the node reports on dart/teleop/status
    report = node._report
    node._report = lambda key, result, **kw: (
        node.reports.append((key, result)),
        report(key, result, **kw),
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node
    executor.shutdown(timeout_sec=5)
    thread.join(5)
    node.destroy_node()


def wait_for(predicate, timeout: float) -> float:
    """Seconds until predicate() held; AssertionError after timeout."""
    start = time.monotonic()
    while not predicate():
        assert time.monotonic() - start < timeout, "timed out"
        time.sleep(0.02)
    return time.monotonic() - start


def press(node: Teleop, key: str, timeout: float = 15.0) -> tuple[str, float]:
    """Press `key`; the result it reports and the seconds it took."""
    seen = len(node.reports)
    node.request_episode_key(key)
    took = wait_for(lambda: len(node.reports) > seen, timeout)
    time.sleep(0.3)  # nothing else follows
    assert len(node.reports) == seen + 1 and node.reports[-1][0] == key, node.reports[seen:]
    return node.reports[-1][1], took


def test_next_reports_the_episode_when_the_resets_answer_is_lost(reset_server, teleop):
    wait_for(teleop.reset_client.service_is_ready, 10)
    time.sleep(0.5)  # a fresh client's first call can beat the server's match of it
    assert press(teleop, "next")[0] == "answered"  # an answer that comes wins
    wait_for(lambda: teleop.episode is not None and teleop.episode.episode == 0, 10)

    reset_server.behaviour = "hold"
    result, took = press(teleop, "next")
    assert result == reset_message(1, 101) == "episode 1 seed 101"
    assert took >= LOST_ANSWER_GRACE  # the answer was waited for after the episode came
    assert reset_server.requests == 2  # sent once: a second request would start a second episode

    reset_server.behaviour = "nothing"  # neither an answer nor an episode: said so, not resent
    result, took = press(teleop, "next")
    assert result.startswith("no answer from hsr/reset in 4 s: it may have been carried out")
    assert took >= 4.0
    assert (reset_server.requests, reset_server.episode) == (3, 1)
    assert teleop.pending == []  # nothing left waiting

    reset_server.behaviour = "answer"  # the node goes on: the next answer is reported as before
    assert press(teleop, "next")[0] == "answered" and reset_server.requests == 4


def test_an_answer_that_came_while_the_teleop_ran_late_is_taken_not_timed_out(reset_server, teleop):
    """The teleop's executor is held (a slow callback; under load, a process starved of CPU)
    past ANSWER_TIMEOUT while the reset's answer comes. When it runs again its answer check
    (a timer: rclpy runs them before clients) finds the time up first; the answer is still
    taken (Deadline). Before, it reported "no answer ... in 4 s" and dropped the answer."""
    wait_for(teleop.reset_client.service_is_ready, 10)
    time.sleep(0.5)  # a fresh client's first call can beat the server's match of it
    held = threading.Event()

    def hold():
        teleop.destroy_timer(timer)
        held.set()
        time.sleep(5.0)  # past ANSWER_TIMEOUT (4 s here)

    timer = teleop.create_timer(0.01, hold)
    assert held.wait(5)
    seen = len(teleop.reports)
    teleop.request_episode_key("next")  # sent from this thread; answered while held
    wait_for(lambda: len(teleop.reports) > seen, 15)
    time.sleep(0.5)  # nothing else follows
    assert teleop.reports[seen:] == [("next", "answered")]
    assert reset_server.requests == 1 and teleop.pending == []


class StandInRecorder:
    """The recorder's discard service and status, stood in for on the test's context: a real
    one cannot be made to lag on one topic at will. `discards`: when each call came."""

    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticStatus
        from std_srvs.srv import Trigger

        from dart_interface import names
        from dart_interface.qos import LATCHED_QOS

        self.node = rclpy.create_node("recorder", context=context)
        self.status = self.node.create_publisher(DiagnosticStatus, names.RECORDER_STATUS,
                                                 LATCHED_QOS)  # fmt: skip
        self.discards = []
        self.node.create_service(Trigger, names.RECORDER_DISCARD, self._discard)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _discard(self, request, response):
        self.discards.append(time.monotonic())
        response.success, response.message = True, "moved to discarded/episode_0001"
        return response

    def heard(self, episode: int, teleop) -> None:
        """Say it has heard `episode` last; wait until the teleop knows."""
        from dart_interface.status import RecorderStatus

        self.status.publish(RecorderStatus(episode=episode).to_msg())
        wait_for(lambda: teleop.recorder_episode == episode, 10)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5)
        self.thread.join(5)
        self.node.destroy_node()


@pytest.fixture
def recorder(ros_context, teleop):
    """A stand-in recorder that has heard no episode yet, the teleop's clients ready."""
    stand_in = StandInRecorder(ros_context)
    try:
        stand_in.heard(-1, teleop)
        wait_for(lambda: teleop.reset_client.service_is_ready()
                 and teleop.discard_client.service_is_ready(), 10)  # fmt: skip
        time.sleep(0.5)  # a fresh client's first call can beat the server's match of it
        yield stand_in
    finally:
        stand_in.close()


def test_a_discard_after_next_waits_until_the_recorder_has_heard_the_new_episode(
    reset_server, teleop, recorder, monkeypatch
):
    """`n` then `d` at once. The recorder discards the episode it heard last, so the discard
    waits until the recorder's status says it has heard the episode the reset started, not
    only until the teleop has."""
    # Past the test's 0.8 s and any stall of a loaded machine: given up on, the discard is
    # refused (test_a_discard_the_recorder_cannot_aim_at_the_episode_is_refused_not_sent).
    monkeypatch.setattr(teleop_module, "LOST_ANSWER_GRACE", 10.0)
    reset_server.answer = None  # as the sim answers: "episode 0 seed 100"
    teleop.request_episode_key("next")
    teleop.request_episode_key("discard")
    wait_for(lambda: teleop.episode is not None and teleop.episode.episode == 0, 10)
    time.sleep(0.8)  # the teleop has heard episode 0 start; the recorder has not
    assert recorder.discards == []
    recorder.heard(0, teleop)
    wait_for(lambda: recorder.discards, 5)
    assert teleop.reports[0] == ("discard", "waits for next to be done")


def test_a_discard_the_recorder_cannot_aim_at_the_episode_is_refused_not_sent(
    reset_server, teleop, recorder
):
    """`d` while the recorder has not heard the episode the teleop saw start: the recorder
    discards the episode it heard last, a recorded one. The discard waits LOST_ANSWER_GRACE
    for the recorder, then is refused with what it would have hit; nothing is discarded.
    Once both have heard the same episode, `d` goes at once. A recorder ahead of the teleop
    is waited for in the same way (the teleop would re-record the start it saw)."""
    reset_server.answer = None
    assert press(teleop, "next")[0] == "episode 0 seed 100"
    wait_for(lambda: teleop.episode is not None and teleop.episode.episode == 0, 10)
    time.sleep(LOST_ANSWER_GRACE + 0.3)  # the reset's own wait is over
    refused = "; nothing discarded: press discard again"

    def discard_refused(waits: str, why: str) -> None:
        seen, start = len(teleop.reports), time.monotonic()
        teleop.request_episode_key("discard")
        wait_for(lambda: len(teleop.reports) >= seen + 2, 15)
        took = time.monotonic() - start
        assert teleop.reports[seen:] == [
            ("discard", f"waits for {waits}"),
            ("discard", f"not carried out: {why}{refused}"),
        ]
        assert took >= LOST_ANSWER_GRACE and recorder.discards == []

    discard_refused("the recorder to hear episode 0 start",
                    "the recorder has not heard episode 0 start (it has heard no episode), "
                    "so it would discard nothing")  # fmt: skip
    recorder.heard(1, teleop)  # ahead of the teleop
    discard_refused("episode 1 to start", "this teleop has not heard episode 1 start (it "
                    "saw episode 0 last), so it would re-record another start")  # fmt: skip
    recorder.heard(0, teleop)
    seen = len(teleop.reports)
    teleop.request_episode_key("discard")
    wait_for(lambda: recorder.discards, 5)
    assert all(key != "discard" or not text.startswith("waits")
               for key, text in teleop.reports[seen:])  # fmt: skip


# A reader of dart/teleop/key_results (and of dart/teleop/status, as the session's monitor read
# key results before, and of a busy topic) in a process of its own, which the test starves
# (SIGSTOP).
KEY_READER = """
import signal, sys, rclpy
from rclpy.signals import SignalHandlerOptions
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import String
from dart_interface import names, qos
from dart_interface.status import KeyResult, TeleopStatus
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("starved_key_reader")
out = open(sys.argv[1], "a", buffering=1)
def result(m):
    r = KeyResult.from_msg(m)
    out.write(f"result|{r.number}|{r.key}|{r.result}|{r.final}\\n")
def status(m):
    s = TeleopStatus.from_msg(m)
    out.write(f"status|{s.key}|{s.result}\\n")
node.create_subscription(DiagnosticStatus, names.KEY_RESULTS, result, qos.EVENT_LOG_QOS)
node.create_subscription(DiagnosticStatus, names.TELEOP_STATUS, status, qos.LATCHED_EVENTS_QOS)
node.create_subscription(String, "busy", lambda m: None, 10)
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


def test_a_reader_that_ran_late_gets_every_key_result_in_order(reset_server, teleop, domain,
                                                                tmp_path):  # fmt: skip
    """Four keys are answered while a reader is stopped (SIGSTOP: starved of CPU) and 2,000
    messages of 1 kB on a topic it reads come after each (a session reads hsr/episode at the
    control rate). On dart/teleop/key_results it gets each result once, numbered in order,
    the two identical ones too. Its dart/teleop/status reader got 3 of the 7 statuses in 3 of
    3 runs (the initial one, the first result and the last): that latched writer keeps only
    the latest, so what it could not deliver at once (the reader's buffers full) is lost.
    Without the busy topic it got all 7 (2 of 2 runs): the transport held them. The status
    is not asserted: what the transport holds is Fast DDS's."""
    lines = tmp_path / "keys.txt"

    def heard(kind):
        text = lines.read_text() if lines.exists() else ""
        return [line.split("|")[1:] for line in text.splitlines() if line.split("|")[0] == kind]

    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    reader = subprocess.Popen([sys.executable, "-c", KEY_READER, str(lines)], env=env)
    try:
        wait_for(teleop.reset_client.service_is_ready, 10)
        wait_for(lambda: teleop.key_result_pub.get_subscription_count() >= 1
                 and teleop.status_pub.get_subscription_count() >= 1, 30)  # fmt: skip
        from std_msgs.msg import String

        busy = teleop.create_publisher(String, "busy", 10)  # from the teleop's participant
        wait_for(lambda: busy.get_subscription_count() >= 1, 30)
        time.sleep(1.0)  # the reader's side matches within moments of the teleop's
        reader.send_signal(signal.SIGSTOP)
        for key in ("next", "next", "pause", "pause"):
            seen = len(teleop.reports)
            teleop.request_episode_key(key)
            wait_for(lambda seen=seen: len(teleop.reports) > seen, 15)
            for _ in range(2000):
                busy.publish(String(data="x" * 1000))
        time.sleep(0.5)
        expected = [[str(n), key, result, "True"] for n, (key, result) in enumerate(teleop.reports)]
        reader.send_signal(signal.SIGCONT)
        wait_for(lambda: heard("result") == expected, 15)
    finally:
        end_reader(reader)
    keys = [key for _, key, _, _ in expected]
    # Each pause reports its toggle and its call (no recorder here: "no ... service").
    assert keys == ["next", "next", "pause", "pause", "pause", "pause"], expected

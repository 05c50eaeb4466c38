"""A reset whose answer Fast DDS drops still counts once the sim announces the episode it
started (EpisodeProbe.reset). A fresh-clone CI run waited out 30 s for an answer the sim had
tried to send ("failed to send response (timeout)"), although the episode had started. The
drop cannot be forced on the real sim, so a node of this test's own serves hsr/reset over
real DDS: it announces the episode on hsr/episode as the sim does, then answers, holds the
answer back (as a dropped one looks to the client), or does neither."""

import threading

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future
from std_srvs.srv import Trigger

from dart_bringup.probe import EpisodeProbe
from dart_interface import names, qos
from dart_interface.status import EpisodeStatus, reset_message

pytestmark = pytest.mark.graph


class ResetServer:
    """hsr/reset and hsr/episode on a context of their own; `behaviour` per request."""

    def __init__(self, domain: int):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("sim", context=self.context)
        self.episodes = self.node.create_publisher(DiagnosticStatus, names.EPISODE,
                                                   qos.LATCHED_QOS)  # fmt: skip
        # Reentrant: a held request's pending coroutine must not keep out the next one.
        self.node.create_service(Trigger, names.RESET, self._reset,
                                 callback_group=ReentrantCallbackGroup())  # fmt: skip
        self.behaviour, self.episode, self.requests = "answer", -1, 0
        self.never = Future()  # what a held request waits for: its answer is never sent
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    async def _reset(self, request, response):
        self.requests += 1
        if self.behaviour in ("answer", "hold"):
            self.episode += 1
            status = EpisodeStatus(episode=self.episode, stamp=1, start_stamp=1,
                                   seed=100 + self.episode)  # fmt: skip
            self.episodes.publish(status.to_msg())
        if self.behaviour == "answer":
            response.success, response.message = True, "answered"
            return response
        await self.never  # the client never sees an answer, as when Fast DDS drops it

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5)
        self.thread.join(5)
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def server(domain):
    server = ResetServer(domain)
    yield server
    server.close()


def test_a_reset_whose_answer_is_lost_returns_the_episode_the_sim_announced(server, ros_context):
    probe = EpisodeProbe(ros_context, "reset_probe")
    try:
        assert probe.reset(timeout=30) == "answered"  # an answer that comes wins
        assert probe.spin_until(lambda: 0 in probe.statuses, 10)
        server.behaviour = "hold"
        assert probe.reset(timeout=30) == reset_message(1, 101) == "episode 1 seed 101"
        assert server.requests == 2  # sent once: a second request would start a second episode
        server.behaviour = "nothing"  # neither an answer nor an episode: a timeout naming it
        with pytest.raises(TimeoutError, match=r"waiting for an answer from hsr/reset$"):
            probe.reset(timeout=3)
        assert (server.requests, server.episode) == (3, 1)
    finally:
        probe.destroy()

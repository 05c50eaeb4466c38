"""A reset whose answer Fast DDS drops still counts once the sim announces the episode it
started (EpisodeProbe.reset). A fresh-clone CI run waited out 30 s for an answer the sim had
tried to send ("failed to send response (timeout)"), although the episode had started. The
sim is stood in for by the reset_server fixture (tests/reset_server.py), over real DDS."""

import time

import pytest

from dart_bringup.probe import EpisodeProbe
from dart_interface.status import reset_message

pytestmark = pytest.mark.graph


def test_a_reset_whose_answer_is_lost_returns_the_episode_the_sim_announced(
    reset_server, ros_context
):
    probe = EpisodeProbe(ros_context, "reset_probe")
    try:
        assert probe.reset(timeout=30) == "answered"  # an answer that comes wins
        assert probe.spin_until(lambda: 0 in probe.statuses, 10)
        reset_server.behaviour = "hold"
        assert probe.reset(timeout=30) == reset_message(1, 101) == "episode 1 seed 101"
        assert reset_server.requests == 2  # once: a second request would start a second episode
        reset_server.behaviour = "nothing"  # neither an answer nor an episode: a timeout naming it
        with pytest.raises(TimeoutError, match=r"waiting for an answer from hsr/reset$"):
            probe.reset(timeout=3)
        assert (reset_server.requests, reset_server.episode) == (3, 1)
    finally:
        probe.destroy()


def test_a_wait_that_ran_late_takes_in_the_answer_that_came_before_it_gives_up(
    reset_server, ros_context
):
    """The probe's process runs late (here its check sleeps; under load, starved of CPU) past
    a call's timeout while the answer comes: the wait looks at what has come before it gives
    up (launch.last_look). Before, it raised TimeoutError with the answer waiting unread."""
    from std_srvs.srv import Trigger

    probe = EpisodeProbe(ros_context, "late_probe")
    try:
        probe.ready(probe.reset_client, 30, settle=True)
        future = probe.reset_client.call_async(Trigger.Request())
        checks = []

        def done():
            if not checks:
                time.sleep(1.5)  # the answer comes meanwhile; the time is up
            checks.append(future.done())
            return future.done()

        probe.wait(done, 1.0, "the answer")
        assert checks[0] is False and future.result().message == "answered"
    finally:
        probe.destroy()

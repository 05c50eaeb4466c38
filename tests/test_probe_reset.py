"""A reset whose answer Fast DDS drops still counts once the sim announces the episode it
started (EpisodeProbe.reset). A fresh-clone CI run waited out 30 s for an answer the sim had
tried to send ("failed to send response (timeout)"), although the episode had started. The
sim is stood in for by the reset_server fixture (tests/reset_server.py), over real DDS."""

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

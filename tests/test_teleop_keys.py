"""Episode keys read together: `n` then `d` at once, as a key reader that ran late after a
stall reads them. The teleop runs in this process (source joy, which needs no device); the
sim and the recorder are real nodes over real DDS."""

import threading
import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from dart_bringup.launch import NodeProcess
from dart_interface.manifest import ManifestError, read_manifest
from dart_teleop.teleop import Teleop

pytestmark = pytest.mark.graph


def records(session):
    try:
        return read_manifest(session).episodes
    except ManifestError:
        return []


class KeyGraph:
    """A real-time sim and a recorder, and a teleop in this process that logs its reports."""

    def __init__(self, domain, ros_context, tmp_path):
        self.session = tmp_path / "data" / "s"
        sim = {"lockstep": False, "horizon": 10000, "image_width": 32, "image_height": 32}
        self.sim = NodeProcess("hsr_sim", "sim", sim, domain=domain, log_dir=tmp_path)
        self.recorder = NodeProcess("dart_teleop", "recorder", {"data_dir": str(tmp_path / "data"),
                                    "session": "s"}, domain=domain, log_dir=tmp_path)  # fmt: skip
        self.teleop = Teleop(context=ros_context,
                             parameter_overrides=[Parameter("source", value="joy")])  # fmt: skip
        self.reports = []
        report = self.teleop._report

        def logged(key, result, **kwargs):
            self.reports.append((key, result))
            report(key, result, **kwargs)

        self.teleop._report = logged
        self.executor = SingleThreadedExecutor(context=ros_context)
        self.executor.add_node(self.teleop)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, (what, self.reports, self.recorder.log())
            time.sleep(0.05)

    def episode_0_recorded(self):
        teleop = self.teleop
        ready = (teleop.reset_client, teleop.discard_client, teleop.seed_client)
        self.wait(lambda: all(c.service_is_ready() for c in ready), 60, "the services")
        self.wait(lambda: [r.episode for r in records(self.session)] == [0]
                  and teleop.episode is not None and teleop.episode.step >= 3, 60,
                  "episode 0 recorded")  # fmt: skip
        time.sleep(1.0)  # a fresh client's first call can beat the server's match of it

    def wait_settled(self):
        """Until both keys have reported and episodes 0 and 1 are closed (0 after close_grace)
        with 2 under way."""
        self.wait(lambda: len(self.reports) >= 3, 60, "both keys' results")
        self.wait(lambda: [r.status != "recording" for r in records(self.session)]
                  == [True, True, False], 30, "episodes 0 and 1 closed, 2 recorded")  # fmt: skip

    def close(self) -> list[int]:
        self.executor.shutdown(timeout_sec=5)
        self.thread.join(5)
        self.teleop.destroy_node()
        return [node.stop() for node in (self.sim, self.recorder)]

    def check_the_new_episode_was_discarded(self):
        assert [key for key, _ in self.reports] == ["discard", "next", "discard"], self.reports
        assert self.reports[0][1] == "waits for next to be done"
        assert "re-recording seed" in self.reports[2][1], self.reports
        by_episode = {r.episode: r for r in records(self.session)}
        assert by_episode[0].status == "complete", by_episode
        assert by_episode[1].status == "discarded", by_episode
        assert by_episode[2].seed == by_episode[1].seed != by_episode[0].seed


@pytest.fixture
def graph(domain, ros_context, tmp_path):
    graph = KeyGraph(domain, ros_context, tmp_path)
    yield graph
    codes = graph.close()
    assert codes == [0, 0], [graph.sim.log(), graph.recorder.log()]


def test_next_then_discard_read_together_discard_the_new_episode_not_the_kept_one(graph):
    """`next` ends episode 0 (kept) and starts 1; `discard`, read at the same moment, means
    the episode now current: 1 goes to discarded/ and its start is recorded again as 2.
    Before, the discard reached the recorder before the sim had announced episode 1: the
    recorder discarded episode 0, and its seed was recorded again."""
    graph.episode_0_recorded()
    graph.teleop.request_episode_key("next")
    graph.teleop.request_episode_key("discard")  # waits for next, then for episode 1
    graph.wait_settled()
    graph.check_the_new_episode_was_discarded()

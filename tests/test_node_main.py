"""run_node's drain after a stop signal, as a function of what the executor's spins take in
(the recorder's use of it over real DDS: test_recorder_graph's stop test)."""

import time

from dart_interface import node_main
from dart_interface.node_main import DRAIN_QUIET, _drain


class Spins:
    """An executor whose spin_once runs the next scripted step: ("message", s) takes one in
    after s seconds; ("timer", s) runs another callback for s seconds; ("idle",) waits out
    the timeout."""

    def __init__(self, steps):
        self.steps, self.taken = list(steps), 0

    def spin_once(self, timeout_sec):
        kind, *seconds = self.steps.pop(0) if self.steps else ("idle",)
        time.sleep(seconds[0] if seconds else timeout_sec)
        self.taken += kind == "message"


def test_a_drain_takes_in_a_backlog_past_a_slow_callback_and_ends_once_quiet():
    # A flush slower than the quiet time between messages does not end the drain.
    spins = Spins([("message", 0.0), ("timer", 1.5 * DRAIN_QUIET), ("message", 0.0),
                   ("message", 0.01)])  # fmt: skip
    assert _drain(spins, lambda: spins.taken) == 3
    assert spins.steps == []  # then it waited, and ended


def test_a_drain_of_a_graph_that_keeps_sending_ends_after_drain_most(monkeypatch):
    monkeypatch.setattr(node_main, "DRAIN_MOST", 0.5)
    spins = Spins([("message", 0.02)] * 1000)  # 20 s of messages
    taken = _drain(spins, lambda: spins.taken)
    assert 0 < taken < 1000 and len(spins.steps) == 1000 - taken  # cut off, not quiet

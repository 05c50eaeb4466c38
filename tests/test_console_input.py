"""The console's operator input (dart_teleop.console.node.OperatorInput), ROS-free with a clock
of the test's own: motion starts only from a press the node saw.

A console starved of CPU finds a page silent although its messages wait in the socket; read
late, the heartbeats sent before the key-up still hold the key. They must not move the robot
again after the stop (a fresh-clone CI run once saw 0.1 s of motion after a key-up this way).
"""

import numpy as np
import pytest

from dart_teleop.console.node import OperatorInput

STALE = 0.5
FORWARD = [0.2, 0.0, 0.0]  # 'i' at the default speed
# W3C standard layout: LB (button 4) is the deadman; the left stick up (axis 1 = -1) is
# forward, at half speed without turbo.
PAD_FORWARD = {"type": "gamepad", "axes": [0, -1, 0, 0], "buttons": [0, 0, 0, 0, 1]}
PAD_REST = {"type": "gamepad", "axes": [0, 0, 0, 0], "buttons": [0, 0, 0, 0, 0]}


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


@pytest.fixture
def console():
    clock = Clock()
    operator = OperatorInput(STALE, clock=clock)
    operator.connect(1)
    operator.message(1, {"type": "keys", "held": []})  # the page's first, on open
    return operator, clock


def keys(operator, *held, page=1):
    operator.message(page, {"type": "keys", "held": list(held)})


def test_a_press_moves_and_its_release_stops(console):
    operator, clock = console
    keys(operator, "i")
    action, why = operator.command()
    np.testing.assert_allclose(action, FORWARD)
    assert why == "'i' held"
    clock.now += 0.1
    keys(operator, "i")  # the heartbeat
    np.testing.assert_allclose(operator.command()[0], FORWARD)
    keys(operator)
    assert operator.command() == (pytest.approx(np.zeros(3)), "released")


def test_heartbeats_read_after_a_silence_do_not_move_again(console):
    operator, clock = console
    keys(operator, "i")
    np.testing.assert_allclose(operator.command()[0], FORWARD)
    clock.now += STALE + 0.1  # the console hears nothing (its process starved)
    action, why = operator.command()
    assert not action.any() and why == f"page silent for {STALE:g} s: stopped"
    # The socket's backlog, read late: heartbeats holding 'i', then the key-up.
    keys(operator, "i")
    action, why = operator.command()
    assert not action.any(), action
    assert why == "'i' held through a silence of the page: release it and press again"
    clock.now += 0.05
    keys(operator, "i")
    assert not operator.command()[0].any()
    keys(operator)
    assert operator.command() == (pytest.approx(np.zeros(3)), "released")
    # Released, the key is a key again: a new press moves.
    keys(operator, "i")
    np.testing.assert_allclose(operator.command()[0], FORWARD)


def test_a_silence_seen_only_when_the_backlog_is_read_latches_too(console):
    """The web thread reads the late heartbeat before the node's timer looks: the gap since
    the page's previous message is a silence all the same."""
    operator, clock = console
    keys(operator, "i")
    np.testing.assert_allclose(operator.command()[0], FORWARD)
    clock.now += STALE + 0.1  # no command() in the gap
    keys(operator, "i")
    action, why = operator.command()
    assert not action.any() and "through a silence of the page" in why, why
    keys(operator)
    keys(operator, "i")
    np.testing.assert_allclose(operator.command()[0], FORWARD)


def test_a_key_held_through_a_silence_and_another_pressed_after_it(console):
    operator, clock = console
    keys(operator, "i")
    clock.now += STALE + 0.1
    assert not operator.command()[0].any()
    keys(operator, "i", "J")  # a new press after the silence drives; 'i' is still latched
    np.testing.assert_allclose(operator.command()[0], [0.0, 0.2, 0.0])
    keys(operator, "i")  # 'J' released: back to the latched 'i', which moves nothing
    assert not operator.command()[0].any()


def test_a_page_that_connects_with_a_key_held_moves_only_after_a_new_press():
    clock = Clock()
    operator = OperatorInput(STALE, clock=clock)
    operator.connect(7)  # a reconnect: the page still holds 'i' and its speed key
    keys(operator, "i", "n", page=7)
    action, why = operator.command()
    assert not action.any() and "'i' held when the page connected" in why, why
    assert operator.take_keys() == []  # 'n' was held, not pressed: no episode key
    keys(operator, "i", "n", page=7)
    assert not operator.command()[0].any()
    keys(operator, "n", page=7)
    keys(operator, "n", "i", page=7)
    np.testing.assert_allclose(operator.command()[0], FORWARD)
    assert operator.take_keys() == []  # 'n' still held since the first message


def test_a_gamepad_that_asks_to_move_in_its_first_message_or_at_a_silence_waits_for_zero(
        console):  # fmt: skip
    operator, clock = console
    operator.message(1, PAD_FORWARD)
    action, why = operator.command()
    assert not action.any(), action
    assert "when the page connected: centre it or let go first" in why, why
    operator.message(1, PAD_FORWARD)
    assert not operator.command()[0].any()
    operator.message(1, PAD_REST)
    assert not operator.command()[0].any()
    operator.message(1, PAD_FORWARD)
    np.testing.assert_allclose(operator.command()[0], [0.1, 0.0, 0.0])
    clock.now += STALE + 0.1
    assert operator.command()[1] == f"page silent for {STALE:g} s: stopped"
    operator.message(1, PAD_FORWARD)  # read late, or the operator still holding it
    action, why = operator.command()
    assert not action.any() and "through a silence of the page" in why, why
    operator.message(1, PAD_REST)
    operator.message(1, PAD_FORWARD)
    np.testing.assert_allclose(operator.command()[0], [0.1, 0.0, 0.0])


def test_a_latched_page_does_not_stop_another_that_drives(console):
    operator, clock = console
    keys(operator, "i")
    clock.now += STALE + 0.1
    assert not operator.command()[0].any()
    operator.connect(2)
    keys(operator, page=2)
    keys(operator, "J", page=2)
    keys(operator, "i")  # page 1 speaks again, its 'i' latched
    np.testing.assert_allclose(operator.command()[0], [0.0, 0.2, 0.0])

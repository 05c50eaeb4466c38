"""The keyboard source: the key decoder and the timeouts (no ROS graph), then the teleop run in a
pseudo-terminal that the test plays, beside a real-time sim and the injector.

The graph tests type what a terminal sends: a plain one (xterm: answers device attributes,
not the kitty query; a held key is one byte, then after the auto-repeat delay one every 30 ms,
and nothing on release) and a kitty-protocol one (answers the kitty query; press / repeat /
release sequences). The probe listens to the label (dart/supervisor/cmd_vel) and to what the
robot executes (hsr/cmd_vel). The crashes chosen: SIGHUP, what an SSH connection that drops
sends (the teleop restores the terminal and quits cleanly, with a zero label), and SIGQUIT, a
hard death (Ctrl-\\ elsewhere; its default action, re-raised after restoring: no cleanup runs
but the terminal is given back, kitty flags popped).
"""

import os
import resource
import signal
import subprocess
import termios
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped

from dart_bringup.launch import (
    NodeProcess,
    Process,
    default_signals,
    free_domain,
    graph_env,
    ros_args,
)
from dart_bringup.probe import DEEP, GraphProbe
from dart_interface import names, qos
from dart_interface.human import HeldCommand
from dart_interface.messages import twist_to_action
from dart_interface.status import EpisodeStatus
from dart_teleop.keyboard import KeyInterpreter, StallWatch
from dart_teleop.keymap import Speeds
from dart_teleop.terminal import (
    KITTY_FLAGS,
    POP,
    Decoder,
    KeyEvent,
    NotATerminal,
    PseudoTerminal,
    Reply,
    Terminal,
)

graph = pytest.mark.graph
SIM = {"lockstep": False, "image_width": 32, "image_height": 32, "control_rate_hz": 10.0,
       "horizon": 100000}  # fmt: skip
FORWARD = [0.2, 0.0, 0.0]  # 'i' at the starting speeds (the actuator limits)


# --- the decoder ----------------------------------------------------------------------------


def keys(data: bytes) -> list:
    return Decoder().feed(data)


def test_plain_bytes_are_presses_of_the_keys_typed():
    i, shift_j, less, ctrl_c = keys(b"iJ<\x03")
    assert i == KeyEvent("i", "i")
    assert (shift_j.key, shift_j.code, shift_j.shift) == ("J", "j", True)
    assert (less.key, less.code, less.shift) == ("<", ",", True)  # Shift+, strafes back
    assert (ctrl_c.key, ctrl_c.ctrl, ctrl_c.kind) == ("\x03", True, "press")
    assert not any(e.kitty for e in (i, shift_j, less, ctrl_c))


def test_plain_escape_sequences_alt_and_utf8():
    up, alt_i, delete = keys(b"\x1b[A\x1bi\x1b[3~")
    assert up.key == "up" and (alt_i.key, alt_i.alt) == ("i", True) and delete.key == "delete"
    assert keys("é".encode()) == [KeyEvent("é", "é")]


def test_sequences_split_across_reads_wait_for_their_end():
    decoder = Decoder()
    stream = b"\x1b[105;2:3u" + "é".encode() + b"\x1b[B"
    events = [e for byte in stream for e in decoder.feed(bytes([byte]))]
    assert [(e.key, e.kind) for e in events] == [
        ("I", "release"),
        ("é", "press"),
        ("down", "press"),
    ]
    assert not decoder.pending


def test_a_lone_escape_is_the_escape_key_after_a_pause():
    decoder = Decoder()
    assert decoder.feed(b"\x1b") == [] and decoder.pending
    assert decoder.flush() == [KeyEvent("escape", "escape")]
    assert decoder.feed(b"\x1b\x1bi")[0].key == "escape"  # ESC ESC: the first was Escape


def test_kitty_keys_carry_their_event_type():
    press, repeat, release = keys(b"\x1b[105u\x1b[105;1:2u\x1b[105;1:3u")
    assert [e.kind for e in (press, repeat, release)] == ["press", "repeat", "release"]
    assert all(e.kitty and e.key == "i" and e.code == "i" for e in (press, repeat, release))


def test_kitty_shift_maps_to_the_shifted_key_with_or_without_the_alternate():
    alternate, bare, comma = keys(b"\x1b[105:73;2u\x1b[106;2u\x1b[44;2u")
    assert (alternate.key, alternate.code, alternate.shift) == ("I", "i", True)
    assert (bare.key, bare.code) == ("J", "j")
    assert (comma.key, comma.code) == ("<", ",")
    (caps,) = keys(b"\x1b[106;65u")  # caps lock on: a letter types upper case, like a plain tty
    assert caps.key == "J"


def test_kitty_ctrl_c_modifiers_and_functional_keys():
    ctrl_c, shift, up_release, enter = keys(b"\x1b[99;5u\x1b[57441;2u\x1b[1;1:3A\x1b[13u")
    assert (ctrl_c.key, ctrl_c.code, ctrl_c.ctrl) == ("\x03", "c", True)
    assert shift.key == "left_shift"  # reported because of "all keys as escape codes"
    assert (up_release.key, up_release.kind, up_release.kitty) == ("up", "release", True)
    assert enter.key == "enter"


def test_terminal_replies_are_told_apart_from_keys():
    items = keys(b"\x1b[?15u\x1b[?62;22ci\x1b[12;1R")
    assert items == [Reply("kitty", "15"), Reply("attributes", "62;22"), KeyEvent("i", "i")]
    assert keys(b"\x1b[;;u") == []  # garbage numbers: dropped, not raised


# --- the interpreter and the timeouts ---------------------------------------------------------


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


class Sink:
    """The source's three calls, into a HeldCommand on the same fake clock."""

    def __init__(self, clock):
        self.held = HeldCommand(clock=clock)
        self.calls, self.episode_keys = [], []

    def set_command(self, action, *, hold, input=""):
        self.calls.append(("set", np.round(action, 6).tolist(), hold))
        self.held.set(action, hold=hold, input=input)

    def stop(self, reason="stopped"):
        self.calls.append(("stop", reason))
        self.held.stop(reason)

    def episode_key(self, key):
        self.episode_keys.append(key)


def interpreter(key_timeout=0.8, repeat_timeout=0.12):
    clock = FakeClock()
    sink = Sink(clock)
    keys = KeyInterpreter(sink, Speeds(), key_timeout=key_timeout, repeat_timeout=repeat_timeout,
                          clock=clock)  # fmt: skip
    return keys, sink, clock


def plain(key: str) -> KeyEvent:
    return Decoder().feed(key.encode())[0]


def kitty(key: str, kind: str = "press", shift: bool = False) -> KeyEvent:
    code = key.lower() if key.isalpha() else key
    return KeyEvent(key, code, shift=shift, kind=kind, kitty=True)


def test_a_held_key_in_a_plain_terminal_holds_past_the_repeat_delay_then_briefly():
    keys, sink, clock = interpreter()
    keys.handle(plain("i"))
    assert sink.calls[-1] == ("set", FORWARD, 0.8)  # first press: key_timeout
    clock.now += 0.5  # X11/GNOME-like delay, then repeats every 30 ms
    keys.handle(plain("i"))
    assert sink.calls[-1] == ("set", FORWARD, 0.12)
    for _ in range(10):
        clock.now += 0.03
        keys.handle(plain("i"))
        assert sink.held.current().tolist() == FORWARD
    assert keys.hold == 0.12  # 2 x 30 ms is under repeat_timeout
    clock.now += 0.11  # released: nothing more comes
    assert sink.held.current().tolist() == FORWARD
    clock.now += 0.02
    assert sink.held.current().tolist() == [0.0, 0.0, 0.0]


def test_a_slow_repeating_terminal_gets_a_longer_hold_never_above_key_timeout():
    keys, _, clock = interpreter()
    keys.handle(plain("l"))
    for gap in (0.5, 0.1, 0.1):
        clock.now += gap
        keys.handle(plain("l"))
    assert keys.hold == pytest.approx(0.2)  # twice the 100 ms gap between repeats
    clock.now += 0.45
    keys.handle(plain("l"))
    assert keys.hold == 0.8  # capped at key_timeout


def test_plain_keys_read_late_stop_and_the_next_repeat_moves_at_its_short_hold():
    keys, sink, clock = interpreter()
    watch = StallWatch(0.3, clock=clock)

    def read(*typed):  # one read of the key reader: its keys, late or not by the watch
        late = watch.take()
        for key in typed:
            keys.handle(plain(key), late=late)

    read("i")
    for _ in range(10):  # the teleop stalls; its watch does not tick
        clock.now += 0.2
    read(*"iiiii")  # the backlog, read before the watch runs again
    assert sink.calls[-1] == ("stop", "key 'i' read late (the teleop stalled): moves on its "
                              "next repeat")  # fmt: skip
    assert not sink.held.current().any()
    watch.tick()  # the watch runs: it counts the stall the reader has already taken
    clock.now += 0.03
    read("i")  # the next repeat: the key is still held
    assert sink.calls[-1] == ("set", FORWARD, 0.12)
    clock.now += 2.0
    watch.tick()  # a stall the watch finds first
    read("p", "i")  # an episode key is carried out, late or not; the movement key is late
    assert sink.episode_keys == ["pause"] and sink.calls[-1][0] == "stop"
    clock.now += 0.03
    read("i")
    assert sink.calls[-1][0] == "set"
    kitty_keys, kitty_sink, _ = interpreter()
    kitty_keys.handle(kitty("i"), late=True)  # kitty: its release would wait in order too
    assert kitty_sink.held.current().tolist() == FORWARD


def test_the_stall_watch_tells_the_first_read_after_a_stall_whichever_thread_runs_first():
    clock = FakeClock()
    watch = StallWatch(0.3, clock=clock)
    for _ in range(10):
        clock.now += 0.05
        watch.tick()
        assert not watch.take()
    clock.now += 1.0  # stopped: no tick
    assert watch.take()  # the reader runs first
    watch.tick()  # then the watch: the stall it counts was taken
    assert not watch.take()
    clock.now += 1.0
    watch.tick()  # the watch runs first
    assert watch.pending() and watch.pending()  # what the labels see: not taken
    clock.now += 0.4  # and the reader later (starved): still told, once
    watch.tick()
    assert watch.take() and not watch.take() and not watch.pending()
    clock.now += 0.29  # a gap under the threshold is no stall
    watch.tick()
    assert not watch.take()
    clock.now += 1.0
    watch.tick()  # a stall with nothing typed meanwhile
    for _ in range(11):
        clock.now += 0.05
        watch.tick()
    assert not watch.pending() and not watch.take()  # a press 0.55 s later is a new one


def test_keys_waiting_when_the_watch_found_the_stall_are_late_however_late_they_are_read():
    """The watch runs first after a stall and the reader thread only 2 s later (starved): by
    the window alone its read would be a new press, and the backlog of a key let go during
    the stall would move (for the short hold of its repeats; CI33 saw 1 label move). Bytes
    waiting in the terminal when the stall was found make that read late all the same."""
    clock, typed = FakeClock(), [0]
    watch = StallWatch(0.3, clock=clock, waiting=lambda: typed[0])
    watch.tick()
    clock.now += 1.5  # stopped, while 27 repeats of 'i' wait in the terminal
    typed[0] = 27
    watch.tick()  # the watch runs first
    for _ in range(40):  # the reader thread 2 s later
        clock.now += 0.05
        watch.tick()
    assert watch.pending() and watch.take() and not watch.take()
    typed[0] = 0
    clock.now += 1.5
    watch.tick()  # a stall with nothing typed meanwhile: the window decides, as before
    for _ in range(12):
        clock.now += 0.05
        watch.tick()
    assert not watch.take()  # a press 0.6 s later is a new one


def test_the_terminal_counts_the_bytes_waiting_to_be_read():
    pty = PseudoTerminal("none")
    try:
        term = Terminal(pty.slave, pty.slave)
        term.enter_raw()
        assert term.waiting() == 0
        pty.send(b"iii")
        deadline = time.monotonic() + 5
        while term.waiting() < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert term.waiting() == 3
        assert [e.key for e in term.read_events(timeout=1.0)] == ["i", "i", "i"]
        assert term.waiting() == 0
        term.close()
    finally:
        pty.close()


def test_a_single_tap_moves_for_key_timeout_then_stops():
    keys, sink, clock = interpreter(key_timeout=0.6)
    keys.handle(plain("u"))
    assert sink.held.current().tolist() == [0.2, 0.0, 0.2]
    clock.now += 0.59
    assert sink.held.current().any()
    clock.now += 0.02
    assert not sink.held.current().any()


def test_bindings_shift_strafes_speeds_scale_and_cap():
    keys, sink, _ = interpreter()
    keys.handle(plain("J"))
    assert sink.calls[-1][1] == [0.0, 0.2, 0.0]  # holonomic: left, no turn
    keys.handle(plain(">"))
    assert sink.calls[-1][1] == [-0.2, -0.2, 0.0]
    keys.handle(plain("q"))  # +10%: capped at the actuator limits
    keys.handle(plain("z"))  # -10%
    keys.handle(plain("i"))
    assert sink.calls[-1][1] == [0.18, 0.0, 0.0]
    keys.handle(plain("e"))  # angular +10%: 0.198
    keys.handle(plain("e"))  # and again: capped at 0.2
    keys.handle(plain("j"))
    assert sink.calls[-1][1] == [0.0, 0.0, 0.2]
    keys.handle(plain("k"))
    assert sink.calls[-1] == ("stop", "key 'k': stop")
    keys.handle(plain(" "))  # any other printable key stops (teleop_twist_keyboard)
    assert sink.calls[-1] == ("stop", "key ' ': stop")
    keys.handle(Decoder().feed(b"\x1b[A")[0])  # a named key (up) does nothing
    assert sink.calls[-1] == ("stop", "key ' ': stop")


def test_episode_keys_fire_once_not_on_their_auto_repeat():
    keys, sink, clock = interpreter()
    for _ in range(3):  # holding n: its auto-repeat is not three resets
        keys.handle(plain("n"))
        clock.now += 0.03
    clock.now += 1.0
    for key in ("n", "d", "p", "\x03", "\x04"):
        keys.handle(plain(key))
    assert sink.episode_keys == ["next", "next", "discard", "pause", "quit", "quit"]


def test_kitty_holds_until_release_and_the_latest_held_key_wins():
    keys, sink, clock = interpreter()
    keys.handle(kitty("i"))
    assert sink.calls[-1][2] == float("inf")
    clock.now += 60.0
    assert sink.held.current().tolist() == FORWARD  # no timeout with real releases
    keys.handle(kitty("j"))
    assert sink.held.current().tolist() == [0.0, 0.0, 0.2]
    keys.handle(kitty("i", "repeat"))  # a repeat is not a new press: j still wins
    assert sink.held.current().tolist() == [0.0, 0.0, 0.2]
    keys.handle(kitty("j", "release"))
    assert sink.held.current().tolist() == FORWARD
    keys.handle(kitty("i", "release"))
    assert sink.calls[-1] == ("stop", "key 'i' released")
    keys.handle(kitty("o", "release"))  # never pressed: nothing
    assert sink.calls[-1] == ("stop", "key 'i' released")


def test_kitty_shift_strafes_and_its_release_matches_the_unshifted_key():
    keys, sink, _ = interpreter()
    keys.handle(kitty("j"))
    keys.handle(kitty("J", "repeat", shift=True))  # Shift pressed while j is held
    assert sink.held.current().tolist() == [0.0, 0.2, 0.0]
    keys.handle(kitty("j", "release"))
    assert not sink.held.current().any()
    keys.handle(kitty("q", "repeat"))  # speed keys act on repeats too
    keys.handle(kitty("n", "repeat"))  # episode keys only on their press
    keys.handle(kitty("\x03"))
    assert sink.episode_keys == ["quit"]


# --- the terminal, on a pty (no ROS) -----------------------------------------------------------


@pytest.fixture
def pty():
    terminal = PseudoTerminal("kitty")
    yield terminal
    terminal.close()


def test_raw_mode_and_kitty_are_given_back(pty):
    before = pty.attributes()
    term = Terminal(pty.slave, pty.slave)
    term.enter_raw()
    raw = pty.attributes()
    assert not raw[3] & (termios.ECHO | termios.ICANON | termios.ISIG)
    supported, early = term.query_kitty(timeout=5.0)
    assert supported and early == []
    term.enable_kitty()
    term.close()
    assert pty.attributes() == before
    assert pty.wait_for(lambda t: t.pops == 1, 5.0) and pty.pushes == [KITTY_FLAGS]
    term.restore()  # idempotent: no second pop
    time.sleep(0.05)
    assert pty.pops == 1 and pty.output.count(POP) == 1


def test_keys_typed_before_raw_mode_are_dropped(pty):
    pty.send(b"iii")  # typed while the teleop started (cooked mode: they wait in the terminal)
    term = Terminal(pty.slave, pty.slave)
    term.enter_raw()
    try:
        pty.send(b"k")
        assert [event.key for event in term.read_events(timeout=5.0)] == ["k"]
    finally:
        term.close()


@pytest.mark.parametrize("answer", ["plain", "none"])
def test_a_terminal_without_the_kitty_protocol_is_plain(answer):
    pty = PseudoTerminal(answer)
    try:
        term = Terminal(pty.slave, pty.slave)
        term.enter_raw()
        pty.send(b"i")  # typed while the query waits: kept
        supported, early = term.query_kitty(timeout=0.3)
        assert not supported and [e.key for e in early] == ["i"]
        term.close()
    finally:
        pty.close()


def test_a_closed_terminal_ends_reading():
    master, slave = os.openpty()
    term = Terminal(slave, slave)
    os.close(master)  # the terminal emulator (or sshd) went away
    with pytest.raises(EOFError):
        term.read_events(timeout=5.0)
    term.close()
    os.close(slave)


def test_stdin_not_a_terminal_is_refused_by_name():
    read, write = os.pipe()
    try:
        with pytest.raises(NotATerminal, match="stdin is not a terminal"):
            Terminal(read)
    finally:
        os.close(read)
        os.close(write)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({}, "keyboard: stdin is not a terminal"),
        ({"key_timeout": 0.5, "repeat_timeout": 1.0}, "repeat_timeout must be at most key_timeout"),
    ],
)
def test_the_teleop_refuses_to_start_without_a_terminal_or_with_bad_timeouts(
    tmp_path, params, message
):
    command = ["ros2", "run", "dart_teleop", "teleop",
               *ros_args({"source": "keyboard", **params})]  # fmt: skip
    run = subprocess.run(command, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert message in run.stderr
    if not params:
        assert "source:=console" in run.stderr  # and what to use instead


# --- the graph: the teleop in a pseudo-terminal, a real-time sim, the injector -----------------


class KeyProbe(GraphProbe):
    """Labels, executed commands and episodes, in arrival order."""

    def __init__(self, context):
        super().__init__(context, "keyboard_probe")
        self.labels, self.commands, self.episode = [], [], None
        self.subscribe(
            TwistStamped,
            names.SUPERVISOR_CMD,
            lambda m: self.labels.append(twist_to_action(m.twist).tolist()),
            DEEP,
        )
        self.subscribe(
            TwistStamped,
            names.EXECUTED_CMD,
            lambda m: self.commands.append(twist_to_action(m.twist).tolist()),
            DEEP,
        )
        self.subscribe(DiagnosticStatus, names.EPISODE, self._episode, qos.LATCHED_QOS)  # fmt: skip

    def _episode(self, msg):
        self.episode = EpisodeStatus.from_msg(msg)

    def latest(self, which="labels"):
        values = getattr(self, which)
        return values[-1] if values else None


class PtyTeleop(Process):
    """`ros2 run dart_teleop teleop -p source:=keyboard`, its stdin and stdout a pseudo-terminal
    the test plays (stderr, the ROS log, to a file)."""

    count = 0

    def __init__(self, probe, *, domain, log_dir, answer="plain", **params):
        PtyTeleop.count += 1
        self.probe, self.name, self._own_log_dir = probe, "teleop", None
        self.log_path = Path(log_dir) / f"teleop-{PtyTeleop.count}.log"
        self.terminal = PseudoTerminal(answer)
        self.before = self.terminal.attributes()
        self.command = ["ros2", "run", "dart_teleop", "teleop",
                        *ros_args({"source": "keyboard", **params})]  # fmt: skip
        env = {**os.environ, **graph_env(domain), "PYTHONUNBUFFERED": "1",
               "RCUTILS_COLORIZED_OUTPUT": "0"}  # fmt: skip
        with open(self.log_path, "wb") as log:
            self.process = self.terminal.spawn(self.command, env=env, stderr=log,
                                               preexec_fn=_no_core_dumps)  # fmt: skip
        try:
            mode = b"keyboard: kitty" if answer == "kitty" else b"keyboard: plain"
            assert self.terminal.wait_output(mode, 60), (self.terminal.text(), self.log())
            heard = len(probe.labels)
            probe.wait(lambda: len(probe.labels) > heard + 2 or not self.alive(), 60, "labels")
            assert self.alive(), self.log()
        except BaseException:
            self.stop()
            raise

    def send(self, data):
        self.terminal.send(data)

    def hold(self, key: bytes, seconds: float, *, delay=0.5, period=0.03, repeat=None):
        """Hold a key: once, after `delay` every `period` (`repeat`: the repeat's bytes)."""
        self.send(key)
        self.probe.spin_for(delay)
        end = time.monotonic() + seconds - delay
        while time.monotonic() < end:
            self.send(repeat or key)
            self.probe.spin_for(period)

    def wait_label(self, predicate, what, timeout=10.0):
        self.probe.wait(lambda: self.probe.labels and predicate(self.probe.labels[-1]), timeout,
                        what)  # fmt: skip
        return self.probe.labels[-1]

    def wait_exit(self, timeout=30.0) -> int:
        """Its exit code once it ended on its own; a failure (after stopping it) if it did not
        within `timeout` s: a stop() here would end it anyway and hide that."""
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            pytest.fail(f"the teleop did not end on its own within {timeout:g} s:\n"
                        f"{self.log()[-3000:]}")  # fmt: skip
        return self.stop()

    def stop(self, timeout: float = 10.0) -> int:
        """Stop it (if still running); `after`: the terminal's attributes once it is gone."""
        code = super().stop(timeout)
        if not hasattr(self, "after"):
            self.after = self.terminal.attributes()
            self.terminal.close()
        return code


def _no_core_dumps():
    """The teleop's preexec: default signals (a pytest started as `cmd &` from a script
    ignores SIGINT and SIGQUIT, and its children would too; one under nohup ignores SIGHUP,
    which the teleop then leaves ignored, as nohup asks), and no core file."""
    default_signals()
    signal.signal(signal.SIGHUP, signal.SIG_DFL)  # the SSH drop the SIGHUP test plays
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # the SIGQUIT test's death dumps nothing


def zero(label) -> bool:
    return not any(label)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A real-time sim (tiny images) and the injector on a domain of the module's own."""
    logs = tmp_path_factory.mktemp("keyboard_logs")
    with free_domain() as domain:
        sim = NodeProcess("hsr_sim", "sim", SIM, domain=domain, log_dir=logs)
        injector = NodeProcess("dart_teleop", "injector", {"mode": "none"}, domain=domain,
                               log_dir=logs)  # fmt: skip
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        probe = KeyProbe(context)
        try:
            probe.wait(lambda: probe.episode is not None, 60, "the sim's hsr/episode")
            yield probe, domain, logs
        finally:
            probe.destroy()
            context.try_shutdown()
            codes = [injector.stop(), sim.stop()]
    assert codes == [0, 0], (injector.log()[-2000:], sim.log()[-2000:])


def start(world, **kwargs) -> PtyTeleop:
    probe, domain, logs = world
    return PtyTeleop(probe, domain=domain, log_dir=logs, **kwargs)


@pytest.fixture(scope="class")
def plain_teleop(world):
    teleop = start(world, answer="plain")
    yield teleop
    assert teleop.stop() == 0, teleop.log()
    assert teleop.after == teleop.before


@pytest.fixture(scope="class")
def kitty_teleop(world):
    # key_timeout large: a plain-terminal timeout cannot explain any stop seen here.
    teleop = start(world, answer="kitty", key_timeout=10.0)
    yield teleop
    assert teleop.stop() == 0, teleop.log()
    assert teleop.terminal.pops == 1 and teleop.after == teleop.before


@graph
class TestPlainTerminal:
    @pytest.fixture
    def teleop(self, plain_teleop):
        return plain_teleop

    def test_it_is_raw_and_says_plain(self, teleop):
        raw = teleop.terminal.attributes()
        assert not raw[3] & (termios.ECHO | termios.ICANON | termios.ISIG)
        assert teleop.terminal.pushes == []  # no kitty flags for a plain terminal
        assert "Holonomic (hold Shift)" in teleop.terminal.text()

    def test_a_held_key_gives_its_command_then_zero_once_released(self, teleop):
        probe = teleop.probe
        start_labels, start_commands = len(probe.labels), len(probe.commands)
        teleop.hold(b"i", 1.2)
        moving = [label for label in probe.labels[start_labels:] if any(label)]
        teleop.wait_label(zero, "a zero label after the release")
        assert moving and all(label == FORWARD for label in moving)
        probe.wait(lambda: probe.commands and zero(probe.commands[-1]), 10, "hsr/cmd_vel zero")
        assert FORWARD in probe.commands[start_commands:]  # the robot got it (mode none)
        assert "plain" in teleop.terminal.text().rsplit("\r", 1)[-1]  # the status line

    def test_shift_strafes(self, teleop):
        first = len(teleop.probe.labels)
        teleop.hold(b"J", 1.0)
        moving = [label for label in teleop.probe.labels[first:] if any(label)]
        assert moving and all(vy > 0 and vx == 0 and wz == 0 for vx, vy, wz in moving)
        teleop.wait_label(zero, "a zero label after the release")

    def test_no_key_means_a_zero_label_within_the_timeout(self, teleop):
        teleop.send(b"l")  # one tap, no repeats
        teleop.wait_label(lambda label: label == [0.0, 0.0, -0.2], "the turn")
        teleop.wait_label(zero, "zero after key_timeout without a key")

    def test_keys_read_late_after_a_stall_move_nothing_until_the_next_repeat(self, teleop):
        """The teleop stops (SIGSTOP: a process starved of CPU) while 'i' is held. The
        repeats the terminal sends meanwhile wait in it and are read at once when the teleop
        runs again: late, they move nothing, whether the key was released during the stall
        (nothing more comes) or is still held (its next repeat moves again)."""
        probe, group = teleop.probe, teleop.process.pid
        for still_held in (False, True):
            teleop.hold(b"i", 1.0)
            teleop.wait_label(lambda label: label == FORWARD, "moving before the stall")
            os.killpg(group, signal.SIGSTOP)
            try:
                teleop.hold(b"i", 0.8, delay=0.0)  # repeats that wait in the terminal
                if not still_held:
                    probe.spin_for(0.5)  # released during the stall
                mark = len(probe.labels)
            finally:
                os.killpg(group, signal.SIGCONT)
            if still_held:
                teleop.hold(b"i", 1.0, delay=0.0)  # the repeats go on after the stall
                assert FORWARD in probe.labels[mark:], "a key held through the stall moves on"
                teleop.wait_label(zero, "a zero label after the release")
                continue
            probe.spin_for(1.0)
            after = probe.labels[mark:]
            moving = sum(map(any, after))
            assert not moving, f"{moving} of {len(after)} labels after the stall moved"

    def test_episode_key_n_starts_the_next_episode(self, teleop):
        probe = teleop.probe
        before = probe.episode.episode
        teleop.send(b"n")
        probe.wait(lambda: probe.episode.episode > before, 30, "the next episode")


@graph
class TestKittyTerminal:
    @pytest.fixture
    def teleop(self, kitty_teleop):
        return kitty_teleop

    def test_the_protocol_is_enabled(self, teleop):
        assert teleop.terminal.pushes == [KITTY_FLAGS]

    def test_a_release_gives_zero_at_once(self, teleop):
        probe = teleop.probe
        teleop.hold(b"\x1b[105u", 0.8, repeat=b"\x1b[105;1:2u")
        # Waited for, not asserted at once: under load the label can arrive after the hold.
        teleop.wait_label(lambda label: label == FORWARD, "forward while held")
        probe.spin_for(0.5)  # no repeats, no release: a kitty hold does not time out
        assert probe.labels[-1] == FORWARD
        teleop.send(b"\x1b[105;1:3u")
        teleop.wait_label(zero, "zero on the release")
        probe.wait(lambda: probe.commands and zero(probe.commands[-1]), 10, "hsr/cmd_vel zero")

    def test_shift_strafes_and_the_latest_held_key_wins(self, teleop):
        teleop.send(b"\x1b[106:74;2u")  # Shift+j: J
        teleop.wait_label(lambda label: label == [0.0, 0.2, 0.0], "the strafe")
        teleop.send(b"\x1b[105u")  # i pressed too: the latest wins
        teleop.wait_label(lambda label: label == FORWARD, "forward")
        teleop.send(b"\x1b[105;1:3u")  # i released: back to J, still held
        teleop.wait_label(lambda label: label == [0.0, 0.2, 0.0], "the strafe again")
        teleop.send(b"\x1b[106:74;2:3u")
        teleop.wait_label(zero, "zero once both are released")


@graph
class TestEndings:
    def test_ctrl_c_ends_the_node_with_a_zero_label(self, world):
        teleop = start(world, answer="plain", key_timeout=10.0, repeat_timeout=10.0)
        teleop.send(b"i")  # moving for 10 s unless something stops it
        teleop.wait_label(lambda label: label == FORWARD, "forward")
        teleop.send(b"\x03")
        assert teleop.wait_exit() == 0, teleop.log()
        teleop.probe.spin_for(0.5)
        assert zero(teleop.probe.labels[-1]) and zero(teleop.probe.commands[-1])
        assert teleop.after == teleop.before
        assert "quit: quitting" in teleop.log()

    def test_sighup_restores_the_terminal_and_stops_the_robot(self, world):
        teleop = start(world, answer="plain", key_timeout=10.0, repeat_timeout=10.0)
        teleop.send(b"i")
        teleop.wait_label(lambda label: label == FORWARD, "forward")
        os.kill(teleop.process.pid, signal.SIGHUP)  # the SSH connection dropped
        assert teleop.wait_exit() == 0, teleop.log()
        teleop.probe.spin_for(0.5)
        assert zero(teleop.probe.labels[-1])
        assert teleop.after == teleop.before

    def test_a_hard_crash_still_restores_the_terminal(self, world):
        teleop = start(world, answer="kitty")
        assert teleop.terminal.attributes() != teleop.before  # raw while it ran
        os.kill(teleop.process.pid, signal.SIGQUIT)
        assert teleop.wait_exit() == -signal.SIGQUIT, teleop.log()
        assert teleop.after == teleop.before
        assert teleop.terminal.pops == 1 and POP in teleop.terminal.output

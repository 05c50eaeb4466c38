"""The `keyboard` source: teleop_twist_keyboard's keys, in the terminal the teleop runs in.

Bindings (dart_teleop.keymap, the browser console's too): `u i o / j k l / m , .` move, Shift
strafes (`U I O / J K L / M < >`), `q/z w/x e/c` scale the speeds (capped at the actuator
limits), any other printable key (Space) stops; `n` next episode, `d` discard and re-record,
`p` pause, Ctrl-C or Ctrl-D quit (the terminal is raw with ISIG off: Ctrl-C is a key, sent
to the teleop as the episode key `quit`: a zero label, then exit 0). Works over SSH: only the
terminal is read (no X, no root, no input device).

When does a key's command end? A terminal reports what the operator does in one of two ways:

- kitty keyboard protocol (kitty, foot, WezTerm, Ghostty, recent Alacritty and iTerm2; asked
  at start, `kitty:=auto`): real press / repeat / release events. A held key's command lasts
  until its release (hold=inf) and stops at once then; with several held, the most recently
  pressed one still held wins.
- plain terminal (xterm, GNOME Terminal, tmux, the Linux console): only bytes; holding a key
  sends it once, then after the auto-repeat delay again every repeat interval, and its release
  sends nothing. So no key for a while means stop:
  * a first press holds for `key_timeout` (0.8 s): above the auto-repeat delay, so a held key
    keeps moving until its repeats start (X11's default delay is 660 ms, GNOME's 500 ms,
    Windows' 250-1000 ms, default 500), with 140 ms to spare for SSH jitter; `xset q` shows
    X11's delay: raise key_timeout above a longer one;
  * once the key repeats (the same key again within key_timeout), each repeat holds for
    `repeat_timeout` (0.12 s: three times a 40 ms repeat interval, X11's 25 Hz), or twice the
    longest of the last repeat gaps when that is more (a slow-repeating terminal, SSH
    bunching), never above key_timeout. So a released key stops within about 0.12 s, not
    0.8 s: only a single tap moves for key_timeout;
  * an episode key arriving again within key_timeout is its own auto-repeat, ignored (holding
    `n` does not reset twice);
  * the keys of the first read after a stall of the teleop (it did not run for STALL s:
    SIGSTOP, a starved CPU, swap) waited in the terminal through it when bytes were waiting
    there as the stall was found (or, when none were, the read came within LATE_WINDOW of
    it): a movement key among them moves nothing (the operator may have let go long before; a
    key still held moves on its next repeat, read after them). With the kitty protocol the
    releases wait there too, in order, so nothing is late; in both, the labels sent before
    that first read carry zero (the executor labels the observations queued meanwhile).

A reader thread decodes keys (dart_teleop.terminal) and calls `set_command` / `stop` /
`episode_key`; publishing is the base class's (dart_interface.human: a label per observation and
at once on every change). A display thread shows the key map once and a one-line status
(mode, speeds, command, input), redrawn at most every DISPLAY_PERIOD and only when it changed.
The terminal is restored, and a zero label sent, on exit, crash, Ctrl-C, SIGTERM and SIGHUP (the
SSH connection dropped: the teleop quits cleanly); stdin not a terminal refuses to start (exit 2).
"""

import math
import os
import threading
import time
from collections import deque

import numpy as np

from dart_interface.human import HumanSource
from dart_interface.params import ParamSpec
from dart_teleop import keymap
from dart_teleop.keymap import EPISODE_BINDINGS, MOVE_BINDINGS, SPEED_BINDINGS, Speeds
from dart_teleop.terminal import KITTY_FLAGS, QUERY_TIMEOUT, KeyEvent, Terminal

__all__ = ["DISPLAY_PERIOD", "PARAMS", "KeyInterpreter", "KeyboardSource", "StallWatch"]

PARAMS = (
    ParamSpec("key_timeout", 0.8, "keyboard: seconds a first key press holds its command in a "
              "plain terminal (which sends no releases): above the auto-repeat delay (X11 660 "
              "ms, GNOME 500 ms)", low=0.05, high=10.0, read_only=True),
    ParamSpec("repeat_timeout", 0.12, "keyboard: seconds each auto-repeat of a held key holds its "
              "command in a plain terminal: above the repeat interval (25-40 ms); a released "
              "key stops within about this", low=0.02, high=10.0, read_only=True),
    ParamSpec("kitty", "auto", "keyboard: the kitty keyboard protocol (real key releases, "
              "stop at once): auto (ask the terminal), on, off", choices=("auto", "on", "off"),
              read_only=True),
)  # fmt: skip
DISPLAY_PERIOD = 0.2  # s between status-line redraws, at most
STALL = 0.3  # s the teleop did not run after which the keys read next are late
LATE_WINDOW = 0.5  # s after a stall within which the first read is its backlog
STALL_TICK = 0.05  # s between the stall watch's looks at the clock
REPEAT_MARGIN = 2.0  # a repeat holds for this many times the longest recent repeat gap
REPEAT_GAPS = 8  # how many recent repeat gaps count


class StallWatch:
    """Tells the key reader whether what it read may have waited through a stall of this
    process (it did not run for `gap` seconds or more).

    `tick()` (a thread calls it every STALL_TICK s) notes the time; a tick `gap` or more after
    the previous one counts a stall. `take()`, once per read, is true for the first read after
    a stall, whichever thread ran first when the process ran again: the watch (the stall is
    counted and not yet taken) or the reader (the last tick is `gap` old: the next tick counts
    that stall, already taken). `waiting()` (the bytes waiting in the terminal, or None) is
    asked when the watch counts a stall: if some were, they waited through it, and the first
    read is late however long the reader takes to get to it (a reader thread starved after
    the stall). Otherwise a first read more than `window` after the stall was counted is a
    new press, not the backlog (the reader may have read the backlog just before the watch
    counted the stall, and taken it just after). `pending()` says the same without taking it
    (the labels sent before the reader has read the backlog). ROS-free, clock injected."""

    def __init__(self, gap: float = STALL, clock=time.monotonic, window: float = LATE_WINDOW,
                 waiting=None):  # fmt: skip
        self.gap, self.clock, self.window, self.waiting = gap, clock, window, waiting
        self._lock = threading.Lock()
        self.last = clock()
        self.stalls = 0  # counted by tick
        self.found = -math.inf  # when the latest one was counted
        self.backlog = False  # whether keys waited in the terminal when it was counted
        self._taken = 0  # stalls the reader has been told of

    def tick(self) -> None:
        with self._lock:
            now = self.clock()
            if now - self.last >= self.gap:
                self.stalls += 1
                self.found = now
                self.backlog = self.waiting is not None and self.waiting() > 0
            self.last = now

    def take(self) -> bool:
        with self._lock:
            under_way, late = self._late()
            self._taken = self.stalls + under_way
            return late

    def pending(self) -> bool:
        with self._lock:
            return self._late()[1]

    def _late(self) -> tuple[bool, bool]:
        """(a stall under way, whether a read now is late); under the lock."""
        now = self.clock()
        under_way = now - self.last >= self.gap
        recent = self.stalls != self._taken and (self.backlog or now - self.found < self.window)
        return under_way, under_way or recent


class KeyInterpreter:
    """Key events -> `sink.set_command` / `stop` / `episode_key`; ROS-free (clock injected).

    `sink` is the source (anything with those three methods). Events in the kitty form are
    interpreted by press and release; legacy bytes by the plain-terminal timeouts (module doc).
    """

    def __init__(self, sink, speeds: Speeds, *, key_timeout: float, repeat_timeout: float,
                 clock=time.monotonic):  # fmt: skip
        self.sink, self.speeds, self.clock = sink, speeds, clock
        self.key_timeout, self.repeat_timeout = key_timeout, repeat_timeout
        self.held = {}  # kitty: physical key -> key as typed, in press order
        self._last_key, self._last_time = None, -math.inf  # plain: the previous byte
        self._repeating = False
        self._repeat_time = -math.inf  # plain: when the held key last came
        self._gaps = deque(maxlen=REPEAT_GAPS)
        self.hold = None  # plain: the hold the latest movement key got

    def handle(self, event: KeyEvent, *, late: bool = False) -> None:
        """One key event; `late`: read just after a stall of the teleop (StallWatch), so a
        plain terminal's movement key in it stops instead of moving (the module doc)."""
        if event.kitty:
            self._kitty(event)
        else:
            self._plain(event, late)

    # --- plain terminal: every byte a press; timeouts end commands ---------------------------
    def _plain(self, event: KeyEvent, late: bool = False) -> None:
        now = self.clock()
        again = event.key == self._last_key and now - self._last_time < self.key_timeout
        self._last_key, self._last_time = event.key, now
        key = event.key
        if event.alt:
            return
        if key in EPISODE_BINDINGS:
            if not again:  # else it is its own auto-repeat
                self.sink.episode_key(EPISODE_BINDINGS[key])
            return
        if key in SPEED_BINDINGS:
            self.speeds.scale(key)
            return
        if key in MOVE_BINDINGS:
            action = self.speeds.action(key)
            self.hold = self._plain_hold(again, now)
            if late:
                self.sink.stop(f"key {key!r} read late (the teleop stalled): moves on its "
                               "next repeat")  # fmt: skip
                return
            if not action.any():
                self.sink.stop(f"key {key!r}: stop")
                return
            self.sink.set_command(action, hold=self.hold,
                                  input=f"key {key!r} (plain, hold {self.hold:.2f} s)")  # fmt: skip
            return
        if len(key) == 1 and key.isprintable():
            self.sink.stop(f"key {key!r}: stop")

    def _plain_hold(self, again: bool, now: float) -> float:
        if not again:  # a first press: hold until the auto-repeat can start
            self._repeating = False
            self._gaps.clear()
            self._repeat_time = now
            return self.key_timeout
        if self._repeating:  # the gap between two repeats (press -> first repeat is the delay)
            self._gaps.append(now - self._repeat_time)
        self._repeating, self._repeat_time = True, now
        longest = max(self._gaps, default=0.0)
        return min(self.key_timeout, max(self.repeat_timeout, REPEAT_MARGIN * longest))

    # --- kitty protocol: presses, repeats and releases -------------------------------------
    def _kitty(self, event: KeyEvent) -> None:
        key, code = event.key, event.code
        if event.kind == "release":
            if self.held.pop(code, None) is not None:
                self._apply_held(f"key {key!r} released")
            return
        if event.alt:
            return
        if key in EPISODE_BINDINGS:
            if event.kind == "press":
                self.sink.episode_key(EPISODE_BINDINGS[key])
            return
        if key in SPEED_BINDINGS:
            self.speeds.scale(key)  # on repeats too, like a plain terminal's
            if self.held:
                self._apply_held("speed changed")
            return
        if key in MOVE_BINDINGS and not event.ctrl:
            if event.kind == "press":
                self.held.pop(code, None)  # to the end: the most recent press wins
            self.held[code] = key  # a repeat may bring Shift in or out
            self._apply_held("")
            return
        if event.kind == "press" and len(key) == 1 and key.isprintable():
            self.held.clear()
            self.sink.stop(f"key {key!r}: stop")

    def _apply_held(self, reason: str) -> None:
        if not self.held:
            self.sink.stop(reason or "released")
            return
        key = next(reversed(self.held.values()))
        action = self.speeds.action(key)
        if not action.any():
            self.sink.stop(f"key {key!r} held: stop")
            return
        self.sink.set_command(action, hold=math.inf, input=f"key {key!r} held (kitty)")


class KeyboardSource(HumanSource):
    """Keys from the teleop's own terminal -> held commands and episode keys (module doc)."""

    PARAMS = PARAMS
    KEY_HELP = keymap.KEY_HELP

    def __init__(self, node, publish):
        values = {spec.name: node.get_parameter(spec.name).value for spec in PARAMS}
        if values["repeat_timeout"] > values["key_timeout"]:
            raise ValueError(
                f"keyboard: repeat_timeout must be at most key_timeout "
                f"({values['key_timeout']} s); got {values['repeat_timeout']} s"
            )
        self.terminal = Terminal(0)  # NotATerminal (a ValueError: exit 2) for a pipe
        super().__init__(node, publish)
        self.speeds = Speeds()
        self.keys = KeyInterpreter(self, self.speeds, key_timeout=values["key_timeout"],
                                   repeat_timeout=values["repeat_timeout"])  # fmt: skip
        self._closing = threading.Event()
        self._shown = None
        try:
            self.terminal.enter_raw()
            self.terminal.install_guards(on_hangup=self._hang_up)
            early = []
            if values["kitty"] == "auto":
                self.kitty, early = self.terminal.query_kitty(QUERY_TIMEOUT)
            else:
                self.kitty = values["kitty"] == "on"
            if self.kitty:
                self.terminal.enable_kitty(KITTY_FLAGS)
            mode = self.mode_text()
            self.terminal.write(f"{keymap.KEY_HELP}\n{mode}\n".encode())
            for event in early:
                self.keys.handle(event)
            # From now on (the query above may take a while).
            self.stall = StallWatch(waiting=self.terminal.waiting)
            self._threads = [
                threading.Thread(target=self._read_keys, name="keyboard-reader", daemon=True),
                threading.Thread(target=self._display, name="keyboard-display", daemon=True),
                threading.Thread(target=self._watch, name="keyboard-stall-watch", daemon=True),
            ]
            for thread in self._threads:
                thread.start()
        except BaseException:
            self.terminal.close()
            raise
        node.get_logger().info(mode)

    def _action(self) -> np.ndarray:
        """Zero while a stall of the teleop is not yet taken by the key reader: the labels the
        executor sends for the observations queued meanwhile must not carry a held key whose
        release still waits in the terminal (the kitty protocol's too)."""
        action = super()._action()
        stall = getattr(self, "stall", None)  # made once the terminal is set up
        return np.zeros_like(action) if stall is not None and stall.pending() else action

    def mode_text(self) -> str:
        if self.kitty:
            return "keyboard: kitty protocol: a key moves while held and stops on its release"
        return (f"keyboard: plain terminal (no key releases): a key stops "
                f"{self.keys.repeat_timeout:.2f} s after its last auto-repeat, a single tap "
                f"moves {self.keys.key_timeout:.2f} s")  # fmt: skip

    def status_line(self) -> str:
        cmd = self.sent if self.sent is not None else self.held.current()
        paused = " | PAUSED" if self.paused else ""
        return (f"[{'kitty' if self.kitty else 'plain'}] speed {self.speeds.linear:.2f} m/s "
                f"{self.speeds.angular:.2f} rad/s | cmd vx {cmd[0]:+.2f} vy {cmd[1]:+.2f} "
                f"wz {cmd[2]:+.2f} | {self.input}{paused}")  # fmt: skip

    def close(self) -> None:
        """Zero label (the base's), then stop the threads and give the terminal back."""
        first = not self.closed
        super().close()
        if not first:
            return
        self._closing.set()
        self.terminal.wake()
        for thread in getattr(self, "_threads", ()):
            if thread is not threading.current_thread():
                thread.join(timeout=1.0)
        self.terminal.write(b"\r\n")
        self.terminal.close()

    # --- threads ------------------------------------------------------------------------
    def _read_keys(self) -> None:
        log = self.node.get_logger()
        try:
            while not self._closing.is_set():
                events = self.terminal.read_events()
                if events is None:
                    return
                late = self.stall.take()
                for event in events:
                    self.keys.handle(event, late=late)
        except EOFError:
            log.warning("keyboard: the terminal closed: stopping and quitting")
            self._quit("terminal closed")
        except Exception as err:  # a bug must not leave the robot moving
            log.error(f"keyboard: key reader failed ({type(err).__name__}: {err}): quitting")
            self._quit("key reader failed")

    def _watch(self) -> None:
        while not self._closing.wait(STALL_TICK):
            self.stall.tick()

    def _display(self) -> None:
        while not self._closing.wait(DISPLAY_PERIOD):
            line = self.status_line()
            if line == self._shown:
                continue
            self._shown = line
            try:
                width = os.get_terminal_size(self.terminal.fd_out).columns or 80
            except OSError:
                width = 80
            self.terminal.write(f"\r{line[: max(width - 1, 20)]}\x1b[K".encode())

    def _hang_up(self) -> None:
        """SIGHUP (the SSH connection or the terminal went away): stop, then quit cleanly."""
        self._quit("terminal hung up")

    def _quit(self, reason: str) -> None:
        self.stop(reason)
        self.episode_key("quit")

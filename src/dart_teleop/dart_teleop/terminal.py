"""The terminal the keyboard source reads, without ROS: raw mode, the kitty protocol, key events.

`Terminal(fd)` takes over a tty (the node's stdin; refused with NotATerminal, a ValueError,
when it is a pipe or /dev/null) and gives it back in every exit path:

- raw: no echo, no line buffering, ISIG off (Ctrl-C arrives as the byte 0x03, an episode key,
  not as SIGINT), IXON off (Ctrl-S does not freeze the terminal); output processing stays on,
  so logs still end their lines;
- restore (idempotent, any thread, a signal handler too): pop the kitty flags it pushed, then
  the termios attributes saved at start. `install_guards` calls it from atexit, from SIGTERM,
  SIGHUP and SIGQUIT handlers (restore, then the handler that was there before: run_node's
  clean stop for SIGTERM; `on_hangup` for SIGHUP, the SSH connection dropped; else the
  default action, re-raised: SIGQUIT still dumps core) and from threading.excepthook. Only
  SIGKILL leaves a raw terminal (`reset` or `stty sane` repairs it).

The kitty keyboard protocol (https://sw.kovidgoyal.net/kitty/keyboard-protocol/) reports
press, repeat and release events. `query_kitty` asks `CSI ? u` followed by a primary device
attributes query `CSI c`, which every VT100-compatible terminal answers: a `CSI ? flags u`
before the `CSI ? ... c` answer means supported; no answer within the timeout means not.
`enable_kitty` pushes progressive-enhancement flags (KITTY_FLAGS: disambiguate, report event
types, report alternate keys, report all keys as escape codes); `restore` pops them (`CSI < u`).

`Decoder` turns bytes into `KeyEvent`s (the character as typed, Shift/Ctrl/Alt, press / repeat /
release) and terminal `Reply`s, for the legacy byte stream (a plain terminal: every byte a
press, auto-repeat as more presses) and for kitty's `CSI code[:shifted[:base]] ; mods[:event] u`
and `CSI 1 ; mods[:event] A`-style keys. A sequence split across reads waits for its end; a lone
ESC is the Escape key once `flush` is called after a pause (ESC_TIMEOUT).

`PseudoTerminal` is the other end of a pty, played by a program: it answers the queries a
terminal would (kitty, plain or none), records what the program wrote and types bytes; tests
and the latency benchmark run the teleop on it.
"""

import atexit
import contextlib
import fcntl
import os
import re
import select
import signal
import struct
import subprocess
import termios
import threading
import time
from dataclasses import dataclass, replace

__all__ = [
    "ESC_TIMEOUT",
    "KITTY_FLAGS",
    "QUERY_TIMEOUT",
    "Decoder",
    "KeyEvent",
    "NotATerminal",
    "PseudoTerminal",
    "Reply",
    "Terminal",
]

# Progressive enhancement: 1 disambiguate escape codes, 2 report event types (repeat and
# release), 4 report alternate keys (Shift+i also says 'I'), 8 report all keys as escape codes
# (plain letters too, so that their releases come).
KITTY_FLAGS = 1 | 2 | 4 | 8
QUERY = b"\x1b[?u\x1b[c"  # the kitty flags, then primary device attributes
POP = b"\x1b[<u"
QUERY_TIMEOUT = 0.5  # s: a terminal that answers nothing (or only late) is a plain one
ESC_TIMEOUT = 0.05  # s of silence after which a lone ESC is the Escape key
KINDS = {1: "press", 2: "repeat", 3: "release"}
SHIFTED = dict(zip("`1234567890-=[]\\;',./", '~!@#$%^&*()_+{}|:"<>?', strict=True))
UNSHIFTED = {v: k for k, v in SHIFTED.items()}
NAMED = {9: "tab", 10: "enter", 13: "enter", 27: "escape", 127: "backspace", 8: "backspace"}
# kitty's functional keys in the private use area that have a name worth knowing
KITTY_NAMED = {57441: "left_shift", 57442: "left_control", 57443: "left_alt",
               57444: "left_super", 57447: "right_shift", 57448: "right_control",
               57449: "right_alt", 57450: "right_super", 57358: "caps_lock"}  # fmt: skip
TILDE = {1: "home", 2: "insert", 3: "delete", 4: "end", 5: "page_up", 6: "page_down",
         7: "home", 8: "end", 11: "f1", 12: "f2", 13: "f3", 14: "f4", 15: "f5", 17: "f6",
         18: "f7", 19: "f8", 20: "f9", 21: "f10", 23: "f11", 24: "f12"}  # fmt: skip
LETTER = {"A": "up", "B": "down", "C": "right", "D": "left", "E": "begin", "F": "end",
          "H": "home", "P": "f1", "Q": "f2", "S": "f4"}  # fmt: skip


class NotATerminal(ValueError):
    """stdin is a pipe, a file or /dev/null: there are no keys to read."""


@dataclass(frozen=True)
class KeyEvent:
    """One key event. `key` is the character as typed ('i', 'I' for Shift+i, '\\x03' for
    Ctrl-C) or a name ('escape', 'enter', 'up', 'left_shift', ...); `code` names the physical
    key (the unshifted character), so a press and its release match whatever Shift did."""

    key: str
    code: str
    shift: bool = False
    ctrl: bool = False
    alt: bool = False
    kind: str = "press"  # press | repeat | release (a plain terminal only sends presses)
    kitty: bool = False  # came in the kitty protocol's form (so a release will come)


@dataclass(frozen=True)
class Reply:
    """A terminal's answer to a query: kind "kitty" (value: its flags) or "attributes"."""

    kind: str
    value: str


def _legacy_char(char: str) -> KeyEvent:
    code = char.lower() if char.isalpha() else UNSHIFTED.get(char, char)
    return KeyEvent(char, code, shift=char.isupper() or char in UNSHIFTED)


class Decoder:
    """Bytes from a terminal -> KeyEvent and Reply items; see the module doc."""

    MAX_SEQUENCE = 64  # bytes: a longer unfinished escape sequence is garbage, dropped

    def __init__(self):
        self._buf = bytearray()

    @property
    def pending(self) -> bool:
        """Bytes wait for the rest of their sequence (or, for a lone ESC, for `flush`)."""
        return bool(self._buf)

    def feed(self, data: bytes) -> list:
        self._buf += data
        items = []
        while self._buf:
            item, used = self._parse(self._buf)
            if used == 0:
                break
            del self._buf[:used]
            if item is not None:
                items.append(item)
        return items

    def flush(self) -> list:
        """After a pause: a lone ESC is the Escape key; any unfinished sequence is dropped."""
        lone = bytes(self._buf) == b"\x1b"
        self._buf.clear()
        return [KeyEvent("escape", "escape")] if lone else []

    # --- parsing: (item or None, bytes used); used 0 means "wait for more" -----------------
    def _parse(self, buf: bytearray):
        if buf[0] != 0x1B:
            return self._plain(buf, 0)
        if len(buf) == 1:
            return None, 0
        if buf[1] == ord("["):
            return self._csi(buf)
        if buf[1] == ord("O"):  # SS3: application-mode arrows and F1-F4
            if len(buf) < 3:
                return None, 0
            name = LETTER.get(chr(buf[2]), "f3" if buf[2] == ord("R") else f"ss3-{buf[2]}")
            return KeyEvent(name, name), 3
        if buf[1] == 0x1B:  # ESC ESC: the first one was the Escape key
            return KeyEvent("escape", "escape"), 1
        event, used = self._plain(buf, 1)  # ESC + key: Alt+key
        return (replace(event, alt=True), used) if used else (None, 0)

    def _plain(self, buf: bytearray, i: int):
        byte = buf[i]
        if byte in NAMED:
            return KeyEvent(NAMED[byte], NAMED[byte]), i + 1
        if byte < 0x20:  # Ctrl+letter (and Ctrl+@ [ \ ] ^ _)
            return KeyEvent(chr(byte), chr(byte + 0x60), ctrl=True), i + 1
        if byte < 0x80:
            return _legacy_char(chr(byte)), i + 1
        size = 2 if byte < 0xE0 else 3 if byte < 0xF0 else 4
        if byte < 0xC0 or byte >= 0xF8:
            size = 1  # a stray continuation byte: U+FFFD, one byte
        if len(buf) < i + size:
            return None, 0
        char = bytes(buf[i : i + size]).decode("utf-8", errors="replace")[:1]
        return _legacy_char(char), i + size

    def _csi(self, buf: bytearray):
        for j in range(2, min(len(buf), self.MAX_SEQUENCE)):
            byte = buf[j]
            if 0x40 <= byte <= 0x7E:
                break
            if not 0x20 <= byte <= 0x3F:
                return None, j  # malformed: drop ESC [ ..., go on from this byte
        else:
            return (None, 0) if len(buf) < self.MAX_SEQUENCE else (None, len(buf))
        params, final = bytes(buf[2:j]).decode("ascii"), chr(buf[j])
        try:
            return self._sequence(params, final), j + 1
        except ValueError:
            return None, j + 1  # numbers that are not: dropped

    def _sequence(self, params: str, final: str):
        if params.startswith("?"):
            if final == "u":
                return Reply("kitty", params[1:])
            if final == "c":
                return Reply("attributes", params[1:])
            return None
        fields = params.split(";")
        mods, event = _modifiers(fields[1] if len(fields) > 1 else "")
        bits = mods - 1
        shift, alt, ctrl, caps = bool(bits & 1), bool(bits & 2), bool(bits & 4), bool(bits & 64)
        kind = KINDS.get(event, "press")
        kitty = final == "u" or (len(fields) > 1 and ":" in fields[1])
        if final == "u":
            codes = fields[0].split(":")
            code = int(codes[0])
            shifted = int(codes[1]) if len(codes) > 1 and codes[1] else None
            name = NAMED.get(code) or KITTY_NAMED.get(code)
            if name is None and 57344 <= code <= 63743:
                name = f"key{code}"  # another of kitty's functional keys
            if name is not None:
                return KeyEvent(name, name, shift, ctrl, alt, kind, kitty=True)
            base = chr(code)
            key = base
            if shift and shifted:
                key = chr(shifted)
            elif shift or (caps and base.isalpha()):
                key = base.upper() if base.isalpha() else SHIFTED.get(base, base)
            if ctrl and base.isascii() and base.isalpha():
                key = chr(ord(base.lower()) & 0x1F)  # Ctrl-C is '\x03', as in a plain terminal
            return KeyEvent(key, base, shift, ctrl, alt, kind, kitty=True)
        name = TILDE.get(int(fields[0] or 0)) if final == "~" else LETTER.get(final)
        if name is None:
            return None  # a cursor report, focus event or other answer: not a key
        return KeyEvent(name, name, shift, ctrl, alt, kind, kitty=kitty)


def _modifiers(field: str) -> tuple[int, int]:
    """kitty's `mods[:event]` field: (1 + modifier bits, event type); (1, 1) when absent."""
    if not field:
        return 1, 1
    mods, _, event = field.partition(":")
    return int(mods or 1), int(event or 1)


def _write(fd: int, data: bytes, timeout: float = 0.5) -> None:
    """Write all of `data`, giving up after `timeout` (a terminal that stopped reading)."""
    deadline = time.monotonic() + timeout
    view = memoryview(data)
    while view:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([], [fd], [], left)[1]:
            return
        view = view[os.write(fd, view) :]


class Terminal:
    """A tty taken over for key reading, given back in every exit path; see the module doc."""

    def __init__(self, fd_in: int = 0, fd_out: int | None = None, *, who: str = "keyboard"):
        if not _isatty(fd_in):
            raise NotATerminal(
                f"{who}: stdin is not a terminal (a pipe, a file or /dev/null), so there are "
                "no keys to read; run the teleop in a terminal (over SSH: ssh -t), or use "
                "source:=console (a browser) or source:=joy (a gamepad)"
            )
        self.fd_in = fd_in
        if fd_out is None:
            fd_out = 1 if _isatty(1) else fd_in
        self.fd_out = fd_out
        self.saved = termios.tcgetattr(fd_in)
        self.decoder = Decoder()
        self.kitty_flags = None  # the flags pushed, while they are
        self.on_hangup = None
        self._lock = threading.RLock()  # reentrant: a signal handler may restore mid-restore
        self._restored = True  # nothing to give back yet
        self._previous = {}  # signal -> the handler before ours
        self._previous_hook = None
        self._wake_r, self._wake_w = os.pipe()

    # --- taking over --------------------------------------------------------------------
    def enter_raw(self) -> None:
        attrs = termios.tcgetattr(self.fd_in)
        attrs[0] &= ~(termios.IXON | termios.ICRNL | termios.INLCR | termios.IGNCR)
        attrs[3] &= ~(termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN)
        attrs[6][termios.VMIN], attrs[6][termios.VTIME] = 1, 0
        with self._lock:
            self._restored = False
            termios.tcsetattr(self.fd_in, termios.TCSANOW, attrs)
            # Keys typed before (while `ros2 run` started, in cooked mode) are dropped, not
            # read as presses the moment the teleop runs.
            termios.tcflush(self.fd_in, termios.TCIFLUSH)

    def query_kitty(self, timeout: float = QUERY_TIMEOUT) -> tuple[bool, list]:
        """(supported, the key events that came meanwhile); in raw mode."""
        self.write(QUERY)
        supported, events = False, []
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([self.fd_in], [], [], left)[0]:
                break
            data = self._read()
            if not data:
                break
            for item in self.decoder.feed(data):
                if isinstance(item, Reply):
                    if item.kind == "kitty":
                        supported = True
                    elif item.kind == "attributes":
                        return supported, events
                else:
                    events.append(item)
        return supported, events

    def enable_kitty(self, flags: int = KITTY_FLAGS) -> None:
        with self._lock:
            self.kitty_flags = flags
            self.write(f"\x1b[>{flags}u".encode())

    def install_guards(self, on_hangup=None) -> None:
        """Restore from atexit, SIGTERM/SIGHUP/SIGQUIT and threading.excepthook (module doc)."""
        self.on_hangup = on_hangup
        atexit.register(self.restore)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
                previous = signal.getsignal(sig)
                if previous == signal.SIG_IGN:
                    continue  # nohup and friends: leave it ignored
                self._previous[sig] = previous
                signal.signal(sig, self._on_signal)
        self._previous_hook = threading.excepthook
        threading.excepthook = self._on_thread_exception

    def uninstall_guards(self) -> None:
        atexit.unregister(self.restore)
        if threading.current_thread() is threading.main_thread():
            for sig, previous in self._previous.items():
                if signal.getsignal(sig) == self._on_signal:
                    signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()
        if self._previous_hook is not None and threading.excepthook == self._on_thread_exception:
            threading.excepthook = self._previous_hook
        self._previous_hook = None

    # --- using it -----------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        """Best effort: a terminal gone (EIO) or stalled loses what is written."""
        with contextlib.suppress(OSError):
            _write(self.fd_out, data)

    def read_events(self, timeout: float | None = None) -> list | None:
        """Key events (replies dropped) from what arrives within `timeout`; [] on silence,
        None once `wake` was called; EOFError when the terminal is gone (hung up, closed)."""
        if self.decoder.pending:
            timeout = ESC_TIMEOUT if timeout is None else min(timeout, ESC_TIMEOUT)
        ready = select.select([self.fd_in, self._wake_r], [], [], timeout)[0]
        if self._wake_r in ready:
            return None
        if not ready:
            return [e for e in self.decoder.flush() if isinstance(e, KeyEvent)]
        data = self._read()
        if not data:
            raise EOFError("the terminal closed")
        return [e for e in self.decoder.feed(data) if isinstance(e, KeyEvent)]

    def waiting(self) -> int:
        """Bytes the terminal holds for reading now, not yet read (FIONREAD); 0 if it cannot
        tell."""
        try:
            return struct.unpack("i", fcntl.ioctl(self.fd_in, termios.FIONREAD, b"\0" * 4))[0]
        except OSError:
            return 0

    def wake(self) -> None:
        """Make a `read_events` waiting in another thread return None."""
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def _read(self) -> bytes:
        try:
            return os.read(self.fd_in, 4096)
        except OSError:  # EIO: the other end of the pty is gone
            return b""

    # --- giving it back ------------------------------------------------------------------
    def restore(self) -> None:
        """Pop the kitty flags, then the saved termios attributes. Idempotent, any thread."""
        with self._lock:
            if self._restored:
                return
            self._restored = True
            if self.kitty_flags is not None:
                self.kitty_flags = None
                self.write(POP)
            with contextlib.suppress(termios.error, OSError):
                termios.tcsetattr(self.fd_in, termios.TCSANOW, self.saved)

    def close(self) -> None:
        self.restore()
        self.uninstall_guards()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    @property
    def restored(self) -> bool:
        return self._restored

    def _on_signal(self, signum, frame) -> None:
        self.restore()
        previous = self._previous.get(signum)
        if callable(previous):
            previous(signum, frame)  # run_node's clean stop for SIGTERM
            return
        if signum == signal.SIGHUP and self.on_hangup is not None:
            self.on_hangup()
            return
        signal.signal(signum, signal.SIG_DFL)  # the default action, as if we were not here
        os.kill(os.getpid(), signum)

    def _on_thread_exception(self, args) -> None:
        self.restore()
        (self._previous_hook or threading.__excepthook__)(args)


def _isatty(fd: int) -> bool:
    try:
        return os.isatty(fd)
    except OSError:
        return False


class PseudoTerminal:
    """The terminal side of a pty, played by a program (tests, benchmarks); see the module doc.

    `answer`: "kitty" answers the kitty query and device attributes (a kitty-protocol
    terminal), "plain" only device attributes (xterm, GNOME Terminal), "none" nothing.
    `output` is everything the program wrote; `pushes` and `pops` count kitty flag changes.
    """

    ATTRIBUTES = b"\x1b[?62;22c"  # a VT220-class terminal

    def __init__(self, answer: str = "plain"):
        if answer not in ("kitty", "plain", "none"):
            raise ValueError(f"answer must be one of ['kitty', 'plain', 'none']; got {answer!r}")
        self.answer = answer
        self.master, self.slave = os.openpty()
        self.output = bytearray()
        self.pushes, self.pops = [], 0
        self._scan = 0
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, name="pty-reader", daemon=True)
        self._thread.start()

    def spawn(self, command: list[str], **popen) -> subprocess.Popen:
        """Start `command` with this terminal as its stdin and stdout, in a session of its own."""
        popen.setdefault("start_new_session", True)
        return subprocess.Popen(command, stdin=self.slave, stdout=self.slave, **popen)

    def send(self, data: bytes | str) -> None:
        """Type `data` (bytes, or text as UTF-8)."""
        os.write(self.master, data.encode() if isinstance(data, str) else data)

    def attributes(self) -> list:
        """The termios attributes of the program's side."""
        return termios.tcgetattr(self.slave)

    def text(self) -> str:
        with self._changed:
            return self.output.decode(errors="replace")

    def wait_for(self, predicate, timeout: float) -> bool:
        """Until predicate(self) holds (True) or `timeout` passes (False)."""
        with self._changed:
            return self._changed.wait_for(lambda: predicate(self), timeout)

    def wait_output(self, data: bytes, timeout: float) -> bool:
        return self.wait_for(lambda t: data in t.output, timeout)

    def close(self) -> None:
        """Close both ends; call it once the program is gone (the slave closing ends the
        reader's read on the master)."""
        with contextlib.suppress(OSError):
            os.close(self.slave)
        self._thread.join(timeout=2.0)
        with contextlib.suppress(OSError):
            os.close(self.master)

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            if not data:
                return
            with self._changed:
                self.output += data
                self._answer()
                self._changed.notify_all()

    _QUERIES = re.compile(rb"\x1b\[(\?u|c|>(\d+)u|<(\d*)u)")

    def _answer(self) -> None:
        end = self._scan
        for match in self._QUERIES.finditer(self.output, self._scan):
            end = match.end()
            what = match.group(1)
            if what == b"?u" and self.answer == "kitty":
                flags = self.pushes[-1] if len(self.pushes) > self.pops else 0
                self.send(f"\x1b[?{flags}u".encode())
            elif what == b"c" and self.answer != "none":
                self.send(self.ATTRIBUTES)
            elif match.group(2) is not None:
                self.pushes.append(int(match.group(2)))
            elif what.startswith(b"<"):
                self.pops += int(match.group(3) or 1)
        self._scan = max(end, len(self.output) - 8)  # a query split across reads is found next

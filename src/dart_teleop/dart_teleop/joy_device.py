"""Gamepads read straight from the Linux kernel, without ROS: the joystick API and evdev.

No joy driver is on the registries here, so the `joy` node (dart_teleop.joy_node) reads the
device itself through one of the kernel's two interfaces, chosen by the device's name:

- the joystick API, `/dev/input/jsN` (and by-id names without `event`): 8-byte records
  `struct js_event {u32 time_ms; s16 value; u8 type; u8 number}`, type JS_EVENT_BUTTON 1,
  JS_EVENT_AXIS 2, or'ed with JS_EVENT_INIT 0x80 for the state the driver reports at open.
  Axes come in [-32767, 32767]; the axis and button counts from the JSIOCGAXES/JSIOCGBUTTONS
  ioctls when the file is a device.
- evdev, `/dev/input/eventN` (any name containing `event`): `struct input_event {struct timeval
  time; u16 type; u16 code; s32 value}` (24 bytes on 64-bit Linux), EV_SYN 0 ends a report,
  EV_KEY 1 is a button, EV_ABS 3 an axis. Each axis's range comes from the EVIOCGABS ioctl;
  codes are numbered like the joystick API numbers them (joydev's order: buttons from
  BTN_JOYSTICK up, then BTN_MISC up; axes by code), from EVIOCGBIT when the file is a device.
  A file that is not a device (a FIFO or a recording, as in the tests) gets XPAD_LAYOUT's
  order and DEFAULT_ABS ranges.

Both give a `JoyState` the way ROS's joy_linux publishes it: axes in [-1, 1] with its sign
convention (joy_linux negates the kernel's value, so a stick left or up is +1, a trigger at
rest is +1 and fully pressed -1), a `deadzone` around zero with the rest rescaled to reach 1,
buttons 0/1. For the xpad driver (Xbox pads) both interfaces give one layout:

    axes     0 LX, 1 LY, 2 LT, 3 RX, 4 RY, 5 RT, 6 d-pad X, 7 d-pad Y
    buttons  0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB, 6 back, 7 start, 8 guide, 9 LS, 10 RS

When an evdev client's buffer overflows (the reader stalled: SIGSTOP, a starved CPU), the
kernel drops the events it holds and sends SYN_DROPPED: the events up to the next SYN_REPORT
are incomplete and dropped here too, and the state is read again from the device (EVIOCGKEY,
EVIOCGABS), or, for a file that is not a device, taken as every button released and every
axis at 0. A deadman released among the dropped events is released here too. The joystick API
needs none of this: after an overflow it sends the whole state again (JS_EVENT_INIT).

`read()` raises `DeviceLost` when the device goes away (ENODEV or EIO from read, or EOF: the
writer of a FIFO closed it, a recording ended), distinct from an `OSError` of any other kind.
"""

import contextlib
import errno
import fcntl
import os
import stat
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "DEFAULT_ABS",
    "XPAD_LAYOUT",
    "AbsInfo",
    "DeviceLost",
    "EvdevDecoder",
    "JoyReader",
    "JoyState",
    "JsDecoder",
    "interface_of",
    "normalise",
]

# --- the joystick API (linux/joystick.h) ---------------------------------------------------
JS_EVENT = struct.Struct("<IhBB")  # time (ms), value, type, number
JS_EVENT_BUTTON, JS_EVENT_AXIS, JS_EVENT_INIT = 0x01, 0x02, 0x80
JS_MAX = 32767
JSIOCGAXES, JSIOCGBUTTONS = 0x80016A11, 0x80016A12  # _IOR('j', 0x11 / 0x12, __u8)

# --- evdev (linux/input.h, input-event-codes.h) ---------------------------------------------
INPUT_EVENT = struct.Struct("<qqHHi")  # struct timeval (64-bit), type, code, value
EV_SYN, EV_KEY, EV_ABS = 0x00, 0x01, 0x03
SYN_REPORT, SYN_DROPPED = 0, 3
BTN_MISC, BTN_JOYSTICK, KEY_MAX, ABS_MAX = 0x100, 0x120, 0x2FF, 0x3F
ABS_INFO = struct.Struct("<6i")  # value, minimum, maximum, fuzz, flat, resolution


def _ioc(direction: int, kind: int, number: int, size: int) -> int:
    return (direction << 30) | (size << 16) | (kind << 8) | number


def eviocgabs(code: int) -> int:
    return _ioc(2, ord("E"), 0x40 + code, ABS_INFO.size)  # _IOR('E', 0x40 + abs, absinfo)


def eviocgbit(ev_type: int, size: int) -> int:
    return _ioc(2, ord("E"), 0x20 + ev_type, size)  # _IOR('E', 0x20 + ev, bits)


def eviocgkey(size: int) -> int:
    return _ioc(2, ord("E"), 0x18, size)  # _IOR('E', 0x18, len): the keys held now


# The xpad driver's codes in the joystick API's order (see the module doc): evdev code -> index.
XPAD_LAYOUT = {
    "axes": {0x00: 0, 0x01: 1, 0x02: 2, 0x03: 3, 0x04: 4, 0x05: 5, 0x10: 6, 0x11: 7},
    # BTN_A/SOUTH, B/EAST, X/NORTH, Y/WEST, TL, TR, SELECT, START, MODE, THUMBL, THUMBR
    "buttons": {0x130: 0, 0x131: 1, 0x133: 2, 0x134: 3, 0x136: 4, 0x137: 5, 0x13A: 6,
                0x13B: 7, 0x13C: 8, 0x13D: 9, 0x13E: 10},
}  # fmt: skip


@dataclass(frozen=True)
class AbsInfo:
    """An evdev axis's range (struct input_absinfo's minimum and maximum)."""

    minimum: int
    maximum: int


# Ranges when the file is not a device to ask: xpad's sticks, triggers and d-pad.
DEFAULT_ABS = {0x00: AbsInfo(-32768, 32767), 0x01: AbsInfo(-32768, 32767),
               0x03: AbsInfo(-32768, 32767), 0x04: AbsInfo(-32768, 32767),
               0x02: AbsInfo(0, 255), 0x05: AbsInfo(0, 255),
               0x10: AbsInfo(-1, 1), 0x11: AbsInfo(-1, 1)}  # fmt: skip
DEFAULT_RANGE = AbsInfo(-32768, 32767)  # any other axis of a non-device file


class DeviceLost(OSError):
    """The device went away (unplugged: ENODEV/EIO; EOF: the FIFO's writer closed it)."""


def normalise(value: float, minimum: float, maximum: float, deadzone: float = 0.0) -> float:
    """A kernel axis value in ROS joy's terms: [-1, 1], negated (joy_linux: left/up is +1),
    0 within `deadzone` of the centre and rescaled beyond it so that full travel is 1."""
    half = (maximum - minimum) / 2.0
    if half <= 0:
        return 0.0
    x = float(np.clip((value - (maximum + minimum) / 2.0) / half, -1.0, 1.0))
    if abs(x) <= deadzone:
        return 0.0
    x = (abs(x) - deadzone) / (1.0 - deadzone) * np.sign(x)
    return -x + 0.0  # + 0.0: no -0.0 in a message


@dataclass
class JoyState:
    """What a sensor_msgs/Joy carries: axes in [-1, 1] (ROS signs), buttons 0/1."""

    axes: list[float] = field(default_factory=list)
    buttons: list[int] = field(default_factory=list)

    @classmethod
    def zeros(cls, n_axes: int, n_buttons: int) -> "JoyState":
        return cls([0.0] * n_axes, [0] * n_buttons)

    def set_axis(self, index: int, value: float) -> bool:
        """Set axis `index` (growing the list); whether it changed."""
        if index >= len(self.axes):
            self.axes.extend([0.0] * (index + 1 - len(self.axes)))
        changed = self.axes[index] != value
        self.axes[index] = value
        return changed

    def set_button(self, index: int, value: int) -> bool:
        if index >= len(self.buttons):
            self.buttons.extend([0] * (index + 1 - len(self.buttons)))
        changed = self.buttons[index] != value
        self.buttons[index] = value
        return changed

    def copy(self) -> "JoyState":
        return JoyState(list(self.axes), list(self.buttons))


class _Decoder:
    """Bytes in (whole or partial records), state changes out."""

    record: struct.Struct

    def __init__(self, state: JoyState, deadzone: float = 0.0):
        if not 0.0 <= deadzone < 1.0:
            raise ValueError(f"deadzone must be in [0, 1); got {deadzone}")
        self.state, self.deadzone = state, deadzone
        self._buffer = b""
        self.unknown = 0  # events of codes or types this decoder does not map

    def feed(self, data: bytes) -> bool:
        """Apply every whole record in `data` (a partial one waits for the rest); whether the
        state changed."""
        self._buffer += data
        size = self.record.size
        whole = len(self._buffer) - len(self._buffer) % size
        changed = False
        for fields in self.record.iter_unpack(self._buffer[:whole]):
            changed |= self._apply(*fields)
        self._buffer = self._buffer[whole:]
        return changed

    def _apply(self, *fields) -> bool:
        raise NotImplementedError


class JsDecoder(_Decoder):
    """struct js_event records (the joystick API)."""

    record = JS_EVENT

    def _apply(self, _time_ms, value, kind, number) -> bool:
        kind &= ~JS_EVENT_INIT
        if kind == JS_EVENT_AXIS:
            return self.state.set_axis(number, normalise(value, -JS_MAX, JS_MAX, self.deadzone))
        if kind == JS_EVENT_BUTTON:
            return self.state.set_button(number, 1 if value else 0)
        self.unknown += 1
        return False


class EvdevDecoder(_Decoder):
    """struct input_event records (evdev); `layout` maps codes to indices, `ranges` the axes."""

    record = INPUT_EVENT

    def __init__(self, state: JoyState, deadzone: float = 0.0, *, layout=None, ranges=None,
                 resync=None):  # fmt: skip
        """resync: reads the device's state into `state` after a SYN_DROPPED (JoyReader's);
        None: every button released and every axis at 0 (the module doc)."""
        super().__init__(state, deadzone)
        self.layout = XPAD_LAYOUT if layout is None else layout
        self.ranges = DEFAULT_ABS if ranges is None else ranges
        self.resync = resync
        self.dropping = False  # after SYN_DROPPED, until the next SYN_REPORT
        self.drops = 0  # SYN_DROPPED seen

    def _apply(self, _sec, _usec, kind, code, value) -> bool:
        if kind == EV_SYN:
            if code == SYN_DROPPED:
                self.dropping = True
                self.drops += 1
            elif code == SYN_REPORT and self.dropping:
                self.dropping = False
                return self._resync()
            return False
        if self.dropping:
            return False
        if kind == EV_KEY and code in self.layout["buttons"]:
            return self.state.set_button(self.layout["buttons"][code], 1 if value else 0)
        if kind == EV_ABS and code in self.layout["axes"]:
            info = self.ranges.get(code, DEFAULT_RANGE)
            x = normalise(value, info.minimum, info.maximum, self.deadzone)
            return self.state.set_axis(self.layout["axes"][code], x)
        self.unknown += 1
        return False

    def _resync(self) -> bool:
        before = self.state.copy()
        if self.resync is not None:
            self.resync(self.state)
        else:
            self.state.axes[:] = [0.0] * len(self.state.axes)
            self.state.buttons[:] = [0] * len(self.state.buttons)
        return self.state != before


def interface_of(path) -> str:
    """`evdev` for a name containing `event` (/dev/input/event3, by-id ...-event-joystick),
    else `js` (the joystick API: /dev/input/js0, by-id ...-joystick)."""
    return "evdev" if "event" in Path(path).name else "js"


def _bits(data: bytes, count: int) -> list[int]:
    return [i for i in range(count) if data[i // 8] >> (i % 8) & 1]


def evdev_layout(fd: int) -> tuple[dict, dict]:
    """(layout, ranges) of an evdev device, numbered like joydev numbers them."""
    keys = fcntl.ioctl(fd, eviocgbit(EV_KEY, KEY_MAX // 8 + 1), bytes(KEY_MAX // 8 + 1))
    abses = fcntl.ioctl(fd, eviocgbit(EV_ABS, ABS_MAX // 8 + 1), bytes(ABS_MAX // 8 + 1))
    present = _bits(keys, KEY_MAX + 1)
    codes = [c for c in present if c >= BTN_JOYSTICK] + [
        c for c in present if BTN_MISC <= c < BTN_JOYSTICK
    ]
    axes = _bits(abses, ABS_MAX + 1)
    ranges = {}
    for code in axes:
        _value, low, high, *_ = ABS_INFO.unpack(fcntl.ioctl(fd, eviocgabs(code),
                                                            bytes(ABS_INFO.size)))  # fmt: skip
        ranges[code] = AbsInfo(low, high)
    return {"axes": {c: i for i, c in enumerate(axes)},
            "buttons": {c: i for i, c in enumerate(codes)}}, ranges  # fmt: skip


class JoyReader:
    """An open gamepad: `fileno()` for select, `read()` applies what came and says whether the
    state changed; DeviceLost when the device goes away. A context manager (closes the file).

    A file that is not a character device (a FIFO in the tests) is read with the xpad layout:
    8 axes and 11 buttons, growing if an event names a higher index.
    """

    CHUNK = 64 * 24  # bytes per read: whole records of either interface

    def __init__(self, path, *, deadzone: float = 0.0, interface: str | None = None):
        self.path = str(path)
        self.interface = interface or interface_of(path)
        if self.interface not in ("js", "evdev"):
            raise ValueError(f"interface must be 'js' or 'evdev'; got {self.interface!r}")
        self.fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        self.bytes_read = 0
        try:
            self.is_device = stat.S_ISCHR(os.fstat(self.fd).st_mode)
            n_axes, n_buttons = len(XPAD_LAYOUT["axes"]), len(XPAD_LAYOUT["buttons"])
            if self.interface == "js":
                if self.is_device:
                    n_axes = fcntl.ioctl(self.fd, JSIOCGAXES, b"\0")[0]
                    n_buttons = fcntl.ioctl(self.fd, JSIOCGBUTTONS, b"\0")[0]
                self.state = JoyState.zeros(n_axes, n_buttons)
                self.decoder = JsDecoder(self.state, deadzone)
            else:
                layout, ranges = evdev_layout(self.fd) if self.is_device else (None, None)
                if layout is not None:
                    n_axes, n_buttons = len(layout["axes"]), len(layout["buttons"])
                self.state = JoyState.zeros(n_axes, n_buttons)
                resync = self._evdev_state if ranges else None
                self.decoder = EvdevDecoder(self.state, deadzone, layout=layout, ranges=ranges,
                                            resync=resync)  # fmt: skip
                if ranges:  # an axis at rest reports its value, not 0: start from there
                    self._evdev_state(self.state)
        except BaseException:
            os.close(self.fd)
            raise

    def _evdev_state(self, state: JoyState) -> None:
        """The device's axes and buttons now (EVIOCGABS, EVIOCGKEY) into `state`."""
        decoder, layout = self.decoder, self.decoder.layout
        for code, index in layout["axes"].items():
            value = ABS_INFO.unpack(fcntl.ioctl(self.fd, eviocgabs(code), bytes(ABS_INFO.size)))[0]
            info = decoder.ranges[code]
            state.set_axis(index, normalise(value, info.minimum, info.maximum, decoder.deadzone))
        held = set(_bits(fcntl.ioctl(self.fd, eviocgkey(KEY_MAX // 8 + 1),
                                     bytes(KEY_MAX // 8 + 1)), KEY_MAX + 1))  # fmt: skip
        for code, index in layout["buttons"].items():
            state.set_button(index, 1 if code in held else 0)

    def fileno(self) -> int:
        return self.fd

    def read(self) -> bool:
        """Read what is there (never blocks); whether the state changed."""
        changed = False
        while True:
            try:
                data = os.read(self.fd, self.CHUNK)
            except BlockingIOError:
                return changed
            except OSError as err:
                if err.errno in (errno.ENODEV, errno.EIO):
                    raise DeviceLost(err.errno, f"{self.path}: {os.strerror(err.errno)}") from err
                raise
            if not data:
                raise DeviceLost(errno.ENODEV, f"{self.path}: end of file (device closed)")
            self.bytes_read += len(data)
            changed |= self.decoder.feed(data)

    def close(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

"""The operator console node: a web page that shows the session and takes the operator's input.

    ros2 run dart_teleop console [--ros-args -p host:=0.0.0.0 -p port:=8090]
    ros2 run dart_teleop teleop --ros-args -p source:=console     (labels from the page)

The page (console/static, served by console.web in a thread of its own) shows the live head
camera, the label beside the executed command per axis (the noise is their difference), the
Sigma in force (numbers, and the ellipse of its planar (vx, vy) block inside the limit box),
noise on or off, episode, step and success so far, recording state and the recorder's drop
counts, the teleop's input state, the key map and buttons for the episode keys.

Operator input: the page sends the keys it holds (real key-down and key-up; blur or a hidden
tab releases them all) on every change and every ~100 ms, and the raw Gamepad API state. Keys
map through dart_teleop.keymap (the terminal keyboard's table, here in Python, not in the page);
the gamepad through a JoyMapping of the W3C standard layout (deadman LB, turbo RB, left stick
vx/vy, right stick wz; A next, B discard, start pause, back quit), its axes negated to joy's
sign (stick left/up = +1). The command goes out on dart/console/cmd on every change and at
20 Hz while non-zero; zero at once on key-up, blur, a closed page, or a page silent for
`stale_timeout`. Motion starts only from a press the node saw: keys a page already holds in its
first message (a reconnect with a key still down), or held when it fell silent, move nothing
until released and pressed again; a gamepad asking for motion then, until it asks for zero. (A
console starved of CPU finds a page silent whose messages wait in its socket: read late, the
ones sent before a key-up would move the robot again after the stop.) Episode keys (buttons,
n/d/p, gamepad buttons) go to dart/operator/key, which the teleop carries out whatever its
source. With several pages open, the one that started moving last drives.

  sub  hsr/head_camera/image_raw, hsr/episode, hsr/episode_end, dart/supervisor/cmd_vel,
       hsr/cmd_vel, dart/sigma,
       dart/{recorder,teleop,injector,trainer}/status, dart/teleop/key_results (the last
       KEY_LOG episode keys' results, shown on the page)
  pub  dart/console/cmd   (TwistStamped)  the browser operator's command (read by the console
                                          source)
  pub  dart/operator/key  (String)        episode keys

The state sent to the pages says, under console.listeners, how many subscriptions the key and
command publishers have matched on the console's own side: a key pressed while `keys` is 0 is
lost (volatile, like any ROS topic), and a reader that sees the console may not be seen by it
yet (DDS matches each side on its own).

The server binds 127.0.0.1 by default. Bound anywhere else it needs a token in the URL (a
random one unless `token` is given), logged with the URL to open.
"""

import math
import re
import secrets
import sys
import threading
import time
from collections import OrderedDict, deque

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray, String

from dart_interface import names, qos
from dart_interface.actions import ACTION_NAMES, MAX_ANGULAR, MAX_LINEAR, limits
from dart_interface.keys import DESCRIPTIONS, EPISODE_KEYS
from dart_interface.messages import command_msg, sigma_from_msg, stamp_key, twist_to_action
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.status import (
    EpisodeStatus,
    InjectorStatus,
    KeyResult,
    NewKeyResults,
    RecorderStatus,
    TeleopStatus,
    TrainerStatus,
)
from dart_interface.throttle import Throttle
from dart_teleop.console.web import ConsoleServer, ProtocolError, is_loopback, pack_frame
from dart_teleop.keymap import EPISODE_BINDINGS, KEY_HELP, MOVE_BINDINGS, SPEED_BINDINGS, Speeds

__all__ = ["PARAMS", "ConsoleNode", "OperatorInput", "main", "standard_gamepad"]

PARAMS = (
    ParamSpec("host", "127.0.0.1", "address to serve the page on (off loopback a token is "
              "required)", read_only=True),
    ParamSpec("port", 8090, "TCP port; 0: any free one (the log names it)", low=0, high=65535,
              read_only=True),
    ParamSpec("token", "", "the URL's ?token=; empty: a random one when host is not loopback, "
              "none on loopback", read_only=True),
    ParamSpec("jpeg_quality", 80, "JPEG quality of the camera frames", low=10, high=100),
    ParamSpec("max_fps", 30.0, "most camera frames a second sent to the page", low=1.0,
              high=120.0),
    ParamSpec("stale_timeout", 0.5, "seconds without a message from a page before its command "
              "is zero", low=0.05, high=10.0),
)  # fmt: skip
COMMAND_PERIOD = 0.05  # s: the command is republished at 20 Hz while non-zero
STATE_PERIOD = 0.1  # s between state messages to the pages
KEY_LOG = 5  # episode keys' results the pages are shown, newest last
TOKEN = re.compile(r"[A-Za-z0-9_-]{8,128}")
# Why a page's keys or gamepad are latched (OperatorInput._block), as its text says it.
CONNECTED = "when the page connected"
SILENCE = "through a silence of the page"


def standard_gamepad():
    """The JoyMapping of the W3C standard gamepad layout (axes in joy's sign, see the doc)."""
    from dart_teleop.joy import JoyMapping  # lazily: the joy source's module

    return JoyMapping(require_enable_button=True, enable_button=4, enable_turbo_button=5,
                      axis_linear_x=1, axis_linear_y=0, axis_angular_yaw=2,
                      scale_linear_x=MAX_LINEAR / 2, scale_linear_y=MAX_LINEAR / 2,
                      scale_angular_yaw=MAX_ANGULAR / 2, scale_linear_turbo_x=MAX_LINEAR,
                      scale_linear_turbo_y=MAX_LINEAR, scale_angular_turbo_yaw=MAX_ANGULAR,
                      button_next=0, button_discard=1, button_pause=9,
                      button_quit=8)  # fmt: skip


class _Page:
    """One browser page's input."""

    def __init__(self, now: float):
        self.held: list[str] = []
        self.pad_action = np.zeros(3)
        self.pad_why = ""
        self.pad_buttons: list[float] | None = None  # None until the first gamepad message
        self.seen = now  # its latest message
        self.moving_since = math.inf  # when its command last became non-zero
        self.keys_seen = False  # whether a keys message came yet
        self.blocked: set[str] = set()  # movement keys that must be released before they move
        self.pad_blocked = False  # the gamepad must ask for zero before it moves
        self.blocked_why = ""  # CONNECTED or SILENCE


class OperatorInput:
    """What the pages ask for now, ROS-free and thread-safe (a clock is injected for tests).

    `message` is called with parsed page messages from the web thread; the node reads
    `command()` and `take_keys()` on its executor.
    """

    def __init__(self, stale_timeout: float, clock=time.monotonic):
        self.stale_timeout = stale_timeout
        self.clock = clock
        self.speeds = Speeds()
        self._pages: dict[int, _Page] = {}
        self._keys: list[str] = []  # episode keys not yet published
        self._lock = threading.Lock()
        self._gamepad = None  # the JoyMapping, built on the first gamepad message

    def connect(self, page: int) -> None:
        with self._lock:
            self._pages[page] = _Page(self.clock())

    def disconnect(self, page: int) -> None:
        with self._lock:
            self._pages.pop(page, None)

    def message(self, page: int, msg: dict) -> None:
        """Apply one parsed page message; ProtocolError names what cannot be used."""
        with self._lock:
            state = self._pages.setdefault(page, _Page(self.clock()))
            now = self.clock()
            self._silent(state, now)  # silent until now: this message may have waited
            state.seen = now
            before = self._page_action(state).any()
            if msg["type"] == "keys":
                self._keys_message(state, msg["held"])
            elif msg["type"] == "gamepad":
                self._gamepad_message(state, msg["axes"], msg["buttons"])
            elif msg["type"] == "episode":
                self._keys.append(msg["key"])
            if self._page_action(state).any() and not before:
                state.moving_since = self.clock()

    def _keys_message(self, state: _Page, held: list[str]) -> None:
        if not state.keys_seen:  # the page's first: what it holds already was not pressed here
            state.keys_seen = True
            state.held = list(held)
            self._block(state, CONNECTED, pad=False)
            return
        state.blocked &= set(held)  # a blocked key released is a key like any other again
        for key in held:
            if key in state.held:
                continue  # held already: only a new press counts
            if key in EPISODE_BINDINGS:
                self._keys.append(EPISODE_BINDINGS[key])
            self.speeds.scale(key)
        state.held = list(held)

    def _gamepad_message(self, state: _Page, axes: list[float], buttons: list[float]) -> None:
        if not axes and not buttons:  # no gamepad (any more)
            state.pad_action, state.pad_why, state.pad_buttons = np.zeros(3), "", None
            return
        if self._gamepad is None:
            try:
                self._gamepad = standard_gamepad()
            except ImportError as err:
                raise ProtocolError("axes", f"gamepad input needs dart_teleop.joy: {err}") from None
        pressed = [1 if b > 0.5 else 0 for b in buttons]
        ros_axes = [-a for a in axes]  # the Gamepad API's down/right is +1; joy's up/left is
        problem = self._gamepad.problem(ros_axes, pressed)
        if problem is not None:
            state.pad_action, state.pad_why = np.zeros(3), "refused"
            raise ProtocolError("axes" if problem.startswith("axes") else "buttons",
                                f"gamepad (standard layout): {problem}")  # fmt: skip
        if state.pad_buttons is not None:  # episode keys on the press, not while held
            for key, index in self._gamepad.episode_buttons().items():
                if 0 <= index < len(pressed) and pressed[index] and not (
                        index < len(state.pad_buttons) and state.pad_buttons[index]):  # fmt: skip
                    self._keys.append(key)
        first = state.pad_buttons is None
        state.pad_buttons = pressed
        state.pad_action, state.pad_why = self._gamepad.action(ros_axes, pressed)
        if not state.pad_action.any():
            state.pad_blocked = False
        elif first or state.pad_blocked:
            self._block_pad(state, CONNECTED if first else state.blocked_why)

    def _silent(self, state: _Page, now: float) -> bool:
        """Whether `state` has sent nothing for stale_timeout; if so, what it held is latched
        (`_block`): its messages still to be read say what the operator held before."""
        if now - state.seen <= self.stale_timeout:
            return False
        self._block(state, SILENCE)
        return True

    @classmethod
    def _block(cls, state: _Page, why: str, *, pad: bool = True) -> None:
        """Latch what `state` asks for now: its held movement keys move nothing until released
        (and pressed again), nor its gamepad until it asks for zero."""
        state.blocked = {key for key in state.held if key in MOVE_BINDINGS}
        if state.blocked:
            state.blocked_why = why
        if pad and state.pad_action.any():
            cls._block_pad(state, why)

    @staticmethod
    def _block_pad(state: _Page, why: str) -> None:
        state.pad_blocked, state.pad_action, state.blocked_why = True, np.zeros(3), why
        state.pad_why = f"asked to move {why}: centre it or let go first"

    def _key_action(self, state: _Page) -> tuple[np.ndarray | None, str]:
        why = ""
        for key in reversed(state.held):  # the latest pressed movement key drives
            if key in state.blocked:
                why = why or f"{key!r} held {state.blocked_why}: release it and press again"
            elif key in MOVE_BINDINGS:
                return self.speeds.action(key), f"{key!r} held"
        return None, why

    def _page_action(self, state: _Page) -> np.ndarray:
        action, _ = self._key_action(state)
        return action if action is not None else state.pad_action

    def command(self) -> tuple[np.ndarray, str]:
        """The command in force now and what it comes from. A page found silent here is
        stopped, and what it held is latched (`_block`): its queued messages, read late,
        say what the operator held before the silence, not now."""
        with self._lock:
            now = self.clock()
            if not self._pages:
                return np.zeros(3), "no page connected"
            best, text = None, "released"
            for state in self._pages.values():
                if self._silent(state, now):
                    if state.held or state.pad_blocked:  # it asked for something
                        text = f"page silent for {self.stale_timeout:g} s: stopped"
                    continue
                action, why = self._key_action(state)
                if action is None:
                    action = state.pad_action
                    if state.pad_buttons is not None and (action.any() or not why):
                        why = f"gamepad {state.pad_why}"
                if action.any() and (best is None or state.moving_since > best[2]):
                    best = (action, why, state.moving_since)
                elif best is None and why:
                    text = why
            if best is None:
                return np.zeros(3), text
            return best[0].copy(), best[1]

    def take_keys(self) -> list[str]:
        with self._lock:
            keys, self._keys = self._keys, []
        return keys

    @property
    def pages(self) -> int:
        return len(self._pages)


class ConsoleNode(Node):
    def __init__(self, **kwargs):
        super().__init__("console", **kwargs)
        self.errors = Throttle(5.0)  # refused messages: each kind once per 5 s
        values = declare_parameters(self, PARAMS)
        host, token = values["host"], values["token"]
        if token and not TOKEN.fullmatch(token):
            raise ValueError("token must be 8 to 128 characters of A-Z a-z 0-9 _ -; got "
                             f"{len(token)} characters")  # fmt: skip
        if not token and not is_loopback(host):
            token = secrets.token_urlsafe(16)
        self.input = OperatorInput(values["stale_timeout"])
        self.sent = None  # the latest command published
        self.frames, self.frame_seq = 0, 0
        self._last_frame = -math.inf
        self._frame_times: list[float] = []
        self.camera = None  # (width, height)
        self.label = self.executed = self.pair = None
        self._labels = OrderedDict()  # stamp -> label, the latest few: pairs with executed
        self.sigma = None
        self.episode = None
        self.outcomes: dict[int, tuple[bool, bool]] = {}  # episode -> (done, success)
        self.recorder = self.teleop = self.injector = self.trainer = None
        self.problems: dict[str, str] = {}  # topic -> why its latest message was refused

        self.cmd_pub = self.create_publisher(TwistStamped, names.CONSOLE_CMD, qos.COMMAND_QOS)
        self.key_pub = self.create_publisher(String, names.OPERATOR_KEY, 10)
        self.create_subscription(Image, names.IMAGE, self._image, qos.SENSOR_QOS)
        self.create_subscription(TwistStamped, names.SUPERVISOR_CMD, self._label,
                                 qos.COMMAND_QOS)  # fmt: skip
        self.create_subscription(TwistStamped, names.EXECUTED_CMD, self._executed,
                                 qos.COMMAND_QOS)  # fmt: skip
        self.create_subscription(Float64MultiArray, names.SIGMA, self._sigma, qos.LATCHED_QOS)
        for topic, parse, attr in (
            (names.EPISODE, EpisodeStatus.from_msg, "episode"),
            (names.RECORDER_STATUS, RecorderStatus.from_msg, "recorder"),
            (names.TELEOP_STATUS, TeleopStatus.from_msg, "teleop"),
            (names.INJECTOR_STATUS, InjectorStatus.from_msg, "injector"),
            (names.TRAINER_STATUS, TrainerStatus.from_msg, "trainer"),
        ):
            self.create_subscription(DiagnosticStatus, topic, self._status(topic, parse, attr),
                                     qos.LATCHED_QOS)  # fmt: skip
        # Every end, whatever hsr/episode this node missed while it ran late.
        self.create_subscription(DiagnosticStatus, names.EPISODE_END, self._end,
                                 qos.EVENT_LOG_QOS)  # fmt: skip
        # Every key result, also those that came and went between two state messages.
        self.key_log = deque(maxlen=KEY_LOG)  # "key: result", newest last
        self.key_results = NewKeyResults()
        self.create_subscription(DiagnosticStatus, names.KEY_RESULTS, self._key_result,
                                 qos.EVENT_LOG_QOS)  # fmt: skip
        self._wake = self.create_guard_condition(self._flush)
        self.create_timer(COMMAND_PERIOD, self._tick)
        self.create_timer(STATE_PERIOD, self._push_state)

        self.server = ConsoleServer(host, values["port"], token, self)
        try:
            port = self.server.start()
        except OSError as err:
            raise ValueError(f"cannot serve the console on host {host!r} port "
                             f"{values['port']}: {err}") from None  # fmt: skip
        query = f"?token={token}" if token else ""
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{port}/{query}"
        note = "" if is_loopback(host) else " (from another machine: this machine's address)"
        self.get_logger().info(f"listening on {self.url}{note}")

    # --- the web thread calls these (ConsoleServer's handler) -----------------------------
    def connected(self, page: int) -> dict:
        self.input.connect(page)
        self._wake.trigger()
        bound = sorted(set(MOVE_BINDINGS) | set(SPEED_BINDINGS) | set(EPISODE_BINDINGS))
        return {"keys": bound, "key_help": KEY_HELP, "limits": limits().tolist(),
                "axes": list(ACTION_NAMES), "episode_keys": list(EPISODE_KEYS),
                "descriptions": DESCRIPTIONS, "page": page}  # fmt: skip

    def message(self, page: int, msg: dict) -> None:
        try:
            self.input.message(page, msg)
        finally:
            self._wake.trigger()

    def disconnected(self, page: int) -> None:
        self.input.disconnect(page)
        self._wake.trigger()

    # --- the operator's command -------------------------------------------------------------
    def _flush(self) -> None:
        for key in self.input.take_keys():
            self.key_pub.publish(String(data=key))
            self.get_logger().info(f"episode key from the page: {key}")
        action, _ = self.input.command()
        if self.sent is None or not np.array_equal(action, self.sent):
            self._send(action)

    def _tick(self) -> None:
        action, _ = self.input.command()
        if action.any() or self.sent is None or not np.array_equal(action, self.sent):
            self._send(action)  # 20 Hz while moving: the source's hold never runs out

    def _send(self, action: np.ndarray) -> None:
        self.sent = action
        self.cmd_pub.publish(command_msg(self.get_clock().now().to_msg(), action))

    # --- what the page shows ----------------------------------------------------------------
    def _image(self, msg: Image) -> None:
        now = time.time()
        self._frame_times = [t for t in self._frame_times if now - t < 2.0] + [now]
        self.camera = (msg.width, msg.height)
        max_fps = self.get_parameter("max_fps").value
        if self.server.clients == 0 or time.monotonic() - self._last_frame < 0.9 / max_fps:
            return
        try:
            bgr = _bgr(msg)
        except ValueError as err:
            self._refuse(names.IMAGE, str(err))
            return
        quality = int(self.get_parameter("jpeg_quality").value)
        ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            self._refuse(names.IMAGE, "OpenCV could not encode the image as JPEG")
            return
        self._last_frame = time.monotonic()
        self.frame_seq += 1
        header = {"seq": self.frame_seq, "sec": msg.header.stamp.sec,
                  "nanosec": msg.header.stamp.nanosec, "width": msg.width,
                  "height": msg.height, "rx": now}  # fmt: skip
        self.server.push_frame(pack_frame(jpeg.tobytes(), header))

    def _label(self, msg: TwistStamped) -> None:
        self.label = twist_to_action(msg.twist)
        self._labels[stamp_key(msg.header)] = self.label
        while len(self._labels) > 100:
            self._labels.popitem(last=False)

    def _executed(self, msg: TwistStamped) -> None:
        self.executed = twist_to_action(msg.twist)
        label = self._labels.get(stamp_key(msg.header))
        if label is not None:
            self.pair = (label, self.executed)

    def _sigma(self, msg: Float64MultiArray) -> None:
        try:
            self.sigma = sigma_from_msg(msg)
        except ValueError as err:
            self._refuse(names.SIGMA, str(err))

    def _status(self, topic: str, parse, attr: str):
        def callback(msg):
            try:
                setattr(self, attr, parse(msg))
            except ValueError as err:
                self._refuse(topic, str(err))
                return
            self.problems.pop(topic, None)
            if attr == "episode" and not self.outcomes.get(self.episode.episode, (False,))[0]:
                e = self.episode  # (an end heard on hsr/episode_end stays)
                self.outcomes[e.episode] = (e.done, e.success)

        return callback

    def _end(self, msg) -> None:
        try:
            status = EpisodeStatus.from_msg(msg)
        except ValueError as err:
            self._refuse(names.EPISODE_END, str(err))
            return
        self.outcomes[status.episode] = (True, status.success)

    def _key_result(self, msg) -> None:
        try:
            result = KeyResult.from_msg(msg)
        except ValueError as err:
            self._refuse(names.KEY_RESULTS, str(err))
            return
        if self.key_results.take(result):
            self.key_log.append(f"{result.key}: {result.result}")

    def _refuse(self, topic: str, why: str) -> None:
        self.problems[topic] = why
        if line := self.errors.line(f"{topic}: {why}"):
            self.get_logger().error(line)

    def state(self) -> dict:
        """Everything the page shows, as JSON-able values."""
        action, text = self.input.command()
        sigma, sigma_from = None, None
        injector = self.injector
        if injector is not None and len(injector.sigma) == 9:
            sigma, sigma_from = np.reshape(injector.sigma, (3, 3)), names.INJECTOR_STATUS
        elif self.sigma is not None:
            sigma, sigma_from = self.sigma, names.SIGMA
        label, executed = self.pair if self.pair is not None else (self.label, self.executed)
        finished = [o for o in self.outcomes.values() if o[0]]
        e, r, t = self.episode, self.recorder, self.teleop
        return {
            "time": time.time(),
            "label": _list(label),
            "executed": _list(executed),
            "sigma": _list(sigma),
            "sigma_from": sigma_from,
            "injector": None if injector is None else {
                "mode": injector.mode, "noise_on": injector.noise_on},
            "episode": None if e is None else {
                "episode": e.episode, "step": e.step, "done": e.done, "success": e.success,
                "seed": e.seed, "message": e.message},
            "success": {"finished": len(finished), "succeeded": sum(o[1] for o in finished)},
            "recorder": None if r is None else {
                "message": r.message, "paused": getattr(r, "paused", None),
                "drops": dict(getattr(r, "drops", {}) or {}), "matched": dict(r.matched)},
            "teleop": None if t is None else {
                "source": t.source, "input": t.input, "paused": t.paused, "key": t.key,
                "result": t.result, "labels": t.labels, "latched": t.latched},
            "keys": list(self.key_log),
            "trainer": None if self.trainer is None else {
                "round": self.trainer.round, "state": self.trainer.state,
                "message": self.trainer.message},
            "console": {"command": action.tolist(), "input": text, "pages": self.input.pages,
                        "speeds": [self.input.speeds.linear, self.input.speeds.angular],
                        "listeners": self.listeners()},
            "camera": None if self.camera is None else {
                "width": self.camera[0], "height": self.camera[1],
                "rate": _rate(self._frame_times)},
            "problems": dict(self.problems),
        }  # fmt: skip

    def listeners(self) -> dict[str, int]:
        """Subscriptions each output has matched on the console's own side (DDS matches the
        two sides apart): a key sent while `keys` is 0 reaches nobody (no teleop yet)."""
        return {"keys": self.key_pub.get_subscription_count(),
                "command": self.cmd_pub.get_subscription_count()}  # fmt: skip

    def _push_state(self) -> None:
        if self.server.clients:
            self.server.push_state(self.state())

    def destroy_node(self):
        """Stop serving, then a zero command: a console that goes away stops the robot."""
        self.server.stop()
        self._send(np.zeros(3))
        self.cmd_pub.wait_for_all_acked(Duration(seconds=0.5))  # the zero reaches the source
        super().destroy_node()


def _bgr(msg: Image) -> np.ndarray:
    """The image as OpenCV's BGR (or grey) array; ValueError for an encoding it cannot show."""
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}.get(msg.encoding)
    if channels is None:
        raise ValueError(f"encoding must be one of rgb8, bgr8, mono8; got {msg.encoding!r}")
    row = msg.width * channels
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise ValueError(f"data must hold height x step = {msg.height} x {msg.step} bytes "
                         f"(step >= {row}); got {len(msg.data)}")  # fmt: skip
    rows = np.frombuffer(msg.data, np.uint8)[: msg.step * msg.height].reshape(msg.height, -1)
    pixels = rows[:, :row].reshape(msg.height, msg.width, channels)
    if msg.encoding == "rgb8":
        return cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)
    return pixels


def _list(value):
    return None if value is None else np.asarray(value, dtype=float).tolist()


def _rate(times: list[float]) -> float:
    if len(times) < 2 or times[-1] <= times[0]:
        return 0.0
    return (len(times) - 1) / (times[-1] - times[0])


def main(args=None):
    return run_node(ConsoleNode, "console", args, params=PARAMS, doc=__doc__)


if __name__ == "__main__":
    sys.exit(main())

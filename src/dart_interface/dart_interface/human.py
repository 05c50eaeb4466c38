"""The base of the supervisor sources a person drives: the held command and its stop rules.

Part of the contract (like the source registry, dart_interface.supervisors): the teleop's
keyboard, joy and console sources and hsr_sim's simulated human all stand on it, and a source
of another package (a real robot's expert, a VR controller) gets the same stop rules.

A device (keyboard, joystick, browser console, simulated human) only says what the operator
does now: `HumanSource.set_command(action, hold=s, input=...)` from any thread (a key-reading
thread, a Joy callback, a browser message), `stop(reason)` on a release. The source turns that
into labels on the contract's terms:

- one label per observation (each new `hsr/head_camera/camera_info` stamp: the frame the
  operator sees), stamped like that observation, so the recorder pairs it with its image;
- at once, stamped like the latest observation, whenever the command changes: a release or a
  timeout reaches `hsr/cmd_vel` without waiting for the next frame;
- zero once a command's `hold` runs out (no key for a timeout, a stale Joy): a steady-clock
  timer is set to the hold's end and cancelled while nothing can run out (the 100 Hz poll
  it replaced kept an idle teleop with the simulated human at 17% of a core; now 1.6%, as
  with the algorithmic source, 1.4%); zero while paused; zero on close;
- a source whose device says its releases (`LATCH = True`: the console and joy; not the
  terminal keyboard, whose release in a plain terminal is the timeout, and which holds
  without one where the terminal reports key-up) treats a hold that runs out as a lost
  link: after it, moving commands are refused until the device asks for zero (a release, the
  stick centred). What reaches the teleop after a silence may have been sent before it (a
  starved driver's or browser's queue, read late): the robot does not start again on it.

`HeldCommand` is the ROS-free core (a clock is injected for tests).
"""

import math
import queue
import threading
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo

from dart_interface import names, qos
from dart_interface.actions import limits as action_limits
from dart_interface.messages import stamp_key
from dart_interface.params import ParamSpec

__all__ = ["HeldCommand", "HumanSource"]

EXPIRY_SLACK_NS = 1_000_000  # the expiry timer fires this late, so that the hold has run out


class HeldCommand:
    """The operator's command as of now: the latest one set, zero once its hold runs out."""

    def __init__(self, limits=None, clock=time.monotonic, *, latch: bool = False):
        self.limits = action_limits() if limits is None else np.asarray(limits, dtype=float)
        self.clock = clock
        self.latch = latch  # a hold that ran out refuses moving commands until a zero one
        self.latched = False
        self._lock = threading.Lock()
        self._action = np.zeros(len(self.limits))
        self._expires = math.inf
        self.input = "no input yet"

    def set(self, action, *, hold: float = math.inf, input: str = "") -> np.ndarray:
        """Hold `action` (clipped to the limits) for `hold` seconds; the clipped action (zero
        while latched: a moving command after a hold ran out, before any zero one).

        ValueError, naming the field, for a wrong size or a non-finite value: the held command
        stays as it was."""
        action = np.asarray(action, dtype=float)
        if action.shape != self.limits.shape:
            raise ValueError(f"command must have {len(self.limits)} values [vx, vy, wz]; "
                             f"got shape {action.shape}")  # fmt: skip
        if not np.isfinite(action).all():
            raise ValueError(f"command must be finite; got {action.tolist()}")
        action = np.clip(action, -self.limits, self.limits)
        with self._lock:
            self._expire()  # a hold that ran out latches here too, not only when next read
            if self.latched and action.any():
                return np.zeros(len(self.limits))  # self.input still says why
            self.latched = False
            self._action, self._expires = action, self.clock() + hold
            self.input = input or ("moving" if action.any() else "stopped")
        return action

    def stop(self, reason: str = "stopped", *, release: bool = True) -> None:
        """Zero now. `release`: the device let go (a key-up, the deadman), which ends a latch;
        False for a stop that is not one (a refused or malformed command)."""
        with self._lock:
            self._expire()
            self._action, self._expires = np.zeros(len(self.limits)), math.inf
            self.input = reason
            if release:
                self.latched = False

    def time_left(self) -> float:
        """Seconds until the held command runs out (0 if it has); inf while none can."""
        with self._lock:
            if not self._action.any() or math.isinf(self._expires):
                return math.inf
            return max(0.0, self._expires - self.clock())

    def current(self) -> np.ndarray:
        """The command in force now (a copy): zero once the hold ran out."""
        with self._lock:
            self._expire()
            return self._action.copy()

    def _expire(self) -> None:
        """Zero (and latch, with `latch`) a hold that has run out; under the lock."""
        if self.clock() < self._expires:
            return
        if self._action.any():
            self.input = f"{self.input}: timed out, stopped"
            if self.latch:
                self.latched = True
                self.input += "; moves again after a release"
        self._action, self._expires = np.zeros(len(self.limits)), math.inf


class HumanSource:
    """Base of the sources a person (or a model of one) drives; see the module doc.

    Subclasses read their device and call `set_command` / `stop` / `episode_key`. `PARAMS` are
    their own parameters: the teleop declares them with its own (so `--help` and the unknown-
    parameter check know them), and the subclass reads them with `node.get_parameter`.
    """

    PARAMS: tuple[ParamSpec, ...] = ()
    KEY_HELP = ""  # what the operator presses, printed by the teleop and the session command
    LATCH = False  # whether a hold that ran out waits for a zero command (see the module doc)

    def __init__(self, node: Node, publish):
        self.node, self._publish = node, publish
        self.held = HeldCommand(latch=self.LATCH)
        self.stamp = None  # the latest observation's stamp
        self._stamp_key = None
        self.sent = None  # the latest label published
        self.paused = False
        self.closed = False
        self._keys = queue.SimpleQueue()  # episode keys from device threads
        node.create_subscription(CameraInfo, names.CAMERA_INFO, self._observation_callback,
                                 qos.SENSOR_QOS)  # fmt: skip
        # A command set from another thread wakes the executor at once through this.
        self._wake = node.create_guard_condition(self._flush)
        self._expiry = node.create_timer(1.0, self._flush, clock=Clock(
            clock_type=ClockType.STEADY_TIME), autostart=False)  # fmt: skip

    # --- what devices call (any thread) -------------------------------------------------
    def set_command(self, action, *, hold: float = math.inf, input: str = "") -> None:
        try:
            self.held.set(action, hold=hold, input=input)
        except ValueError as err:
            self.node.get_logger().error(f"operator command refused: {err}",
                                         throttle_duration_sec=1.0)  # fmt: skip
            self.held.stop(f"refused: {err}", release=False)
        self._wake.trigger()

    def stop(self, reason: str = "stopped", *, release: bool = True) -> None:
        """Zero at once; `release=False` for a stop that is no release (HeldCommand.stop)."""
        self.held.stop(reason, release=release)
        self._wake.trigger()

    def episode_key(self, key: str) -> None:
        """Hand an episode key to the teleop node, which carries it out on its executor."""
        self._keys.put(key)
        self._wake.trigger()

    # --- the teleop node calls these ------------------------------------------------------
    def set_paused(self, paused: bool) -> None:
        self.paused = paused
        self._wake.trigger()

    def close(self) -> None:
        """Send a zero label (the node is going away). Idempotent."""
        if self.closed:
            return
        self.closed = True
        self.held.stop("closed")
        if self.stamp is not None:
            self._send(np.zeros(len(self.held.limits)))

    @property
    def input(self) -> str:
        return self.held.input

    # --- internals --------------------------------------------------------------------------
    def _observation_callback(self, msg: CameraInfo) -> None:
        key = stamp_key(msg.header)
        if key == self._stamp_key:
            return  # the sim resent an observation: its label went out already
        self.stamp, self._stamp_key = msg.header.stamp, key
        self._send(self._action())

    def _flush(self) -> None:
        while not self._keys.empty():
            self.node.request_episode_key(self._keys.get(), origin=type(self).__name__)
        action = self._action()
        if self.stamp is not None and (self.sent is None or not np.array_equal(action, self.sent)):
            self._send(action)
        self._arm()

    def _arm(self) -> None:
        """The next expiry check at the held command's end; none while nothing can run out.
        On the executor's thread only (from _flush), like every use of the timer."""
        left = self.held.time_left()
        if math.isinf(left):
            self._expiry.cancel()
            return
        self._expiry.timer_period_ns = int(left * 1e9) + EXPIRY_SLACK_NS
        self._expiry.reset()

    @property
    def expiry_armed(self) -> bool:
        """Whether an expiry check is pending (what the tests see)."""
        return not self._expiry.is_canceled()

    def _action(self) -> np.ndarray:
        action = self.held.current()
        return np.zeros_like(action) if self.paused or self.closed else action

    def _send(self, action: np.ndarray) -> None:
        self.sent = action
        self._publish(self.stamp, action)

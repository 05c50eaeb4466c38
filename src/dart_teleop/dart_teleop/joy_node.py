"""The `joy` node: a Linux gamepad read straight from the kernel, published as sensor_msgs/Joy.

    ros2 run dart_teleop joy --ros-args -p device:=/dev/input/js0

A stand-in for ROS's joy_linux (no joy driver is on the registries here), with its numbering
and signs (dart_teleop.joy_device): the joystick API for `/dev/input/jsN`, evdev for a device
whose name contains `event`. A reader thread waits on the device and publishes a Joy (stamped,
frame `joy`) once `coalesce_interval` after the first change of a burst, and the current state
again at `autorepeat_rate` while the device is open, so the teleop's staleness timeout tells a
quiet stick from a dead driver.

On device loss (read error ENODEV/EIO, or end of file) it publishes one all-zero Joy at once
(the teleop stops without waiting for its timeout), logs an error, and reopens the device every
REOPEN_PERIOD seconds until it comes back. A device missing at start is a warning, not a crash.

  pub  joy (sensor_msgs/Joy)
"""

import select
import sys
import threading
import time

from rclpy.node import Node
from sensor_msgs.msg import Joy

from dart_interface import names
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_teleop.joy_device import DeviceLost, JoyReader, JoyState, interface_of

__all__ = ["PARAMS", "REOPEN_PERIOD", "JoyNode", "main"]

PARAMS = (
    ParamSpec("device", "/dev/input/js0", "the gamepad: /dev/input/jsN (joystick API) or a name "
              "containing 'event' (evdev)", read_only=True),
    ParamSpec("deadzone", 0.05, "stick travel around the centre read as 0 (the rest rescaled to "
              "reach 1)", low=0.0, high=0.9, read_only=True),
    ParamSpec("autorepeat_rate", 20.0, "Hz: republish the current state while the device is "
              "open (0: only on change)", low=0.0, high=1000.0, read_only=True),
    ParamSpec("coalesce_interval", 0.001, "s: wait this long after a change for more events "
              "before publishing", low=0.0, high=1.0, read_only=True),
)  # fmt: skip
REOPEN_PERIOD = 0.5  # s between tries to open a missing device
WAIT = 0.05  # s: the longest the reader waits before it checks whether to stop


class JoyNode(Node):
    def __init__(self, **kwargs):
        super().__init__("joy", **kwargs)
        values = declare_parameters(self, PARAMS)
        self.device = values["device"]
        self.deadzone = float(values["deadzone"])
        rate = float(values["autorepeat_rate"])
        self.repeat_period = 1.0 / rate if rate > 0 else None
        self.coalesce = float(values["coalesce_interval"])
        self.pub = self.create_publisher(Joy, names.JOY, 10)
        self.published = 0
        self.losses = 0
        self.reader = None
        self.lost = False  # the device went away and has not sent anything since
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="joy-reader", daemon=True)
        self._thread.start()
        self.get_logger().info(f"reading {self.device} ({interface_of(self.device)}), "
                               f"publishing {names.JOY}")  # fmt: skip

    # --- the reader thread ----------------------------------------------------------------
    def _run(self) -> None:
        warned = False
        while not self._stop.is_set():
            try:
                reader = JoyReader(self.device, deadzone=self.deadzone)
            except OSError as err:
                if not warned:
                    why = err.strerror or err
                    self.get_logger().warning(f"cannot open {self.device}: {why}; trying "
                                              f"again every {REOPEN_PERIOD} s")  # fmt: skip
                    warned = True
                self._stop.wait(REOPEN_PERIOD)
                continue
            warned = False
            self.reader = reader
            if not self.lost:
                self._opened(reader)
            try:
                self._read(reader)
            except DeviceLost as err:
                # A FIFO still without a writer reopens and ends at once: not a new loss.
                if reader.bytes_read or not self.lost:
                    self.losses += 1
                    self._publish(JoyState.zeros(len(reader.state.axes),
                                                 len(reader.state.buttons)))  # fmt: skip
                    self.get_logger().error(f"device lost: {err.strerror}; published an "
                                            f"all-zero Joy; reopening every "
                                            f"{REOPEN_PERIOD} s")  # fmt: skip
                self.lost = True
                self._stop.wait(REOPEN_PERIOD)
            except OSError as err:
                self.get_logger().error(f"reading {self.device} failed: {err}; reopening")
                self._stop.wait(REOPEN_PERIOD)
            finally:
                reader.close()

    def _opened(self, reader: JoyReader) -> None:
        self.get_logger().info(f"{'reopened' if self.lost else 'opened'} {self.device}: "
                               f"{len(reader.state.axes)} axes, "
                               f"{len(reader.state.buttons)} buttons")  # fmt: skip
        self.lost = False
        self._publish(reader.state)

    def _read(self, reader: JoyReader) -> None:
        """Publish changes (coalesced) and the autorepeat until the device goes or we stop."""
        pending = None  # when the coalesced change is due
        repeat = self._next_repeat(time.monotonic())
        while not self._stop.is_set():
            now = time.monotonic()
            due = min(t for t in (pending, repeat, now + WAIT) if t is not None)
            ready, _, _ = select.select([reader], [], [], max(0.0, due - now))
            if ready and reader.read() and pending is None:
                pending = time.monotonic() + self.coalesce
            if self.lost and reader.bytes_read:  # back after a loss
                self._opened(reader)
            now = time.monotonic()
            if self.lost:
                continue  # reopened, but silent so far (a FIFO with no writer): no repeats
            if (pending is not None and now >= pending) or (repeat is not None and now >= repeat):
                self._publish(reader.state)
                pending, repeat = None, self._next_repeat(now)

    def _next_repeat(self, now: float) -> float | None:
        return None if self.repeat_period is None else now + self.repeat_period

    def _publish(self, state: JoyState) -> None:
        msg = Joy()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "joy"
        msg.axes = [float(a) for a in state.axes]
        msg.buttons = [int(b) for b in state.buttons]
        self.pub.publish(msg)
        self.published += 1

    def destroy_node(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        super().destroy_node()


def main(args=None):
    return run_node(JoyNode, "joy", args, params=PARAMS, doc=__doc__)


if __name__ == "__main__":
    sys.exit(main())

"""The joy source and the joy node: the teleop_twist_joy mapping, the kernel's event structs,
and the graph (real sim in real time, teleop with source:=joy and the shipped Xbox YAML, the
injector) driven by Joy messages from the probe or by the joy node reading a fake device (a
FIFO the test writes js_event / input_event structs into)."""

import errno
import math
import os
import struct
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import Joy

from dart_bringup.launch import Graph, NodeProcess, NodeSpec, free_domain
from dart_bringup.probe import GraphProbe
from dart_interface import names, qos
from dart_interface.messages import twist_to_action
from dart_interface.status import EpisodeStatus, TeleopStatus
from dart_teleop.joy import JoyMapping, JoySource, layout_path, layouts
from dart_teleop.joy_device import (
    DEFAULT_ABS,
    EV_ABS,
    EV_KEY,
    EV_SYN,
    INPUT_EVENT,
    JS_EVENT,
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    JS_EVENT_INIT,
    DeviceLost,
    EvdevDecoder,
    JoyReader,
    JoyState,
    JsDecoder,
    interface_of,
    normalise,
)

LB, RB, A = 4, 5, 0  # xpad buttons
LX, LY, RX = 0, 1, 3  # xpad axes


def xbox_joy(lx=0.0, ly=0.0, rx=0.0, pressed=()):
    axes = [0.0] * 8
    axes[LX], axes[LY], axes[RX] = lx, ly, rx
    return axes, [1 if i in pressed else 0 for i in range(11)]


def js(value, kind, number, time_ms=0) -> bytes:
    """struct js_event {__u32 time; __s16 value; __u8 type; __u8 number}"""
    return struct.pack("=IhBB", time_ms, value, kind, number)


def ev(kind, code, value) -> bytes:
    """struct input_event {struct timeval time (64-bit); __u16 type, code; __s32 value}"""
    return struct.pack("=qqHHi", 1, 2, kind, code, value)


# --- the mapping ------------------------------------------------------------------------------


def test_deadman_stick_gives_the_scaled_command():
    action, why = JoyMapping().action(*xbox_joy(lx=-0.5, ly=1.0, rx=0.5, pressed=(LB,)))
    assert why == "normal"
    np.testing.assert_allclose(action, [0.1, -0.05, 0.05])


def test_turbo_uses_the_turbo_scales_and_enables_on_its_own():
    action, why = JoyMapping().action(*xbox_joy(lx=-0.5, ly=1.0, rx=0.5, pressed=(RB,)))
    assert why == "turbo"
    np.testing.assert_allclose(action, [0.2, -0.1, 0.1])


def test_without_the_deadman_the_command_is_zero():
    action, why = JoyMapping().action(*xbox_joy(ly=1.0, rx=1.0))
    assert why == "deadman released" and not action.any()
    action, why = JoyMapping(require_enable_button=False).action(*xbox_joy(ly=1.0))
    assert why == "normal"
    np.testing.assert_allclose(action, [0.1, 0.0, 0.0])


def test_unmapped_and_missing_indices_give_zero_like_get_val():
    mapping = JoyMapping(axis_linear_y=-1, axis_angular_yaw=9, enable_turbo_button=20)
    action, _ = mapping.action([0.5, 1.0, 1.0, 1.0], [0, 0, 0, 0, 1])
    np.testing.assert_allclose(action, [0.1, 0.0, 0.0])
    assert mapping.action([0.5, 1.0], [0, 0])[1] == "deadman released"  # no button 4


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"enable_button": -1}, "enable_button must be a button index >= 0"),
        ({"axis_linear_x": -2}, "axis_linear_x must be an index >= 0, or -1"),
        ({"scale_linear_y": math.nan}, "scale_linear_y must be finite"),
        ({"scale_angular_yaw": "fast"}, "scale_angular_yaw must be a number"),
        ({"enable_button": 1.5}, "enable_button must be an integer"),
        ({"require_enable_button": 1}, "require_enable_button must be true or false"),
        ({"button_next": 4}, "button_next must differ from the enable buttons"),
    ],
)
def test_a_bad_mapping_is_refused_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        JoyMapping(**kwargs)


def test_a_malformed_joy_is_named():
    mapping = JoyMapping()
    axes, buttons = xbox_joy(ly=math.nan, pressed=(LB,))
    assert mapping.problem(axes, buttons) == "axes[1] must be finite; got nan"
    assert mapping.problem([0.0, 0.0], buttons) == (
        "axes has 2 values; axis_angular.yaw = 3 needs at least 4"
    )
    assert "enable_button = 4 needs at least 5" in mapping.problem([0.0] * 8, [0, 0])
    assert mapping.problem(*xbox_joy()) is None


def test_the_shipped_xbox_yaml_is_the_default_mapping_in_ros_names():
    assert "xbox" in layouts()
    data = yaml.safe_load(layout_path("xbox").read_text())
    params = data["teleop"]["ros__parameters"]
    flat = {}
    for key, value in params.items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    known = {spec.name for spec in JoySource.PARAMS}
    assert set(flat) <= known, set(flat) - known
    assert JoyMapping.from_params(flat) == JoyMapping()
    with pytest.raises(ValueError, match="joy layout must be one of"):
        layout_path("ps5")


# --- the kernel's event structs ---------------------------------------------------------------


def test_the_struct_sizes_are_the_kernels():
    assert (JS_EVENT.size, INPUT_EVENT.size) == (8, 24)


def test_normalise_follows_joy_linux_signs_and_deadzone():
    assert normalise(-32767, -32767, 32767) == 1.0  # left/up is +1
    assert normalise(32767, -32767, 32767) == -1.0
    assert normalise(0, -32767, 32767) == 0.0
    assert normalise(1000, -32767, 32767, deadzone=0.05) == 0.0
    assert normalise(-16383.5, -32767, 32767, deadzone=0.1) == pytest.approx((0.5 - 0.1) / 0.9)
    assert normalise(0, 0, 255) == 1.0  # a trigger at rest
    assert normalise(-1, -1, 1) == 1.0  # d-pad left


def test_js_events_update_the_state_and_wait_for_partial_records():
    state = JoyState.zeros(8, 11)
    decoder = JsDecoder(state)
    init = js(0, JS_EVENT_AXIS | JS_EVENT_INIT, 2) + js(1, JS_EVENT_BUTTON | JS_EVENT_INIT, 7)
    assert decoder.feed(init) and state.buttons[7] == 1 and state.axes[2] == 0.0
    data = js(-16384, JS_EVENT_AXIS, LY) + js(1, JS_EVENT_BUTTON, LB)
    assert not decoder.feed(data[:5])  # half a record: nothing yet
    assert decoder.feed(data[5:])
    assert state.axes[LY] == pytest.approx(16384 / 32767) and state.buttons[LB] == 1
    assert not decoder.feed(js(1, JS_EVENT_BUTTON, LB))  # no change
    assert decoder.feed(js(1, JS_EVENT_BUTTON, 12)) and len(state.buttons) == 13  # grows
    decoder.feed(js(0, 0x04, 0))
    assert decoder.unknown == 1


def test_evdev_events_map_xpad_codes_to_joy_indices():
    state = JoyState.zeros(8, 11)
    decoder = EvdevDecoder(state)
    data = (ev(EV_ABS, 0x01, -32768) + ev(EV_ABS, 0x03, 32767) + ev(EV_ABS, 0x05, 255)
            + ev(EV_ABS, 0x10, -1) + ev(EV_KEY, 0x136, 1) + ev(EV_KEY, 0x13E, 1)
            + ev(EV_SYN, 0, 0))  # fmt: skip
    assert decoder.feed(data)
    assert state.axes[LY] == 1.0 and state.axes[RX] == pytest.approx(-1.0, abs=1e-4)
    assert state.axes[5] == -1.0 and state.axes[6] == 1.0  # RT pressed, d-pad left
    assert state.buttons[LB] == 1 and state.buttons[10] == 1
    assert not decoder.feed(ev(EV_KEY, 0x2C0, 1)) and decoder.unknown == 1
    assert DEFAULT_ABS[0x02].maximum == 255


def test_an_evdev_overflow_drops_the_incomplete_report_and_releases_the_deadman():
    """A stalled reader's evdev buffer overflowed: the kernel dropped what it held (LB's
    release among it) and sent SYN_DROPPED. The events up to the next SYN_REPORT are
    incomplete; a file that is not a device cannot be asked its state, so every button is
    taken as released and every axis at 0, and LB must be pressed again to drive."""
    state = JoyState.zeros(8, 11)
    decoder = EvdevDecoder(state)
    assert decoder.feed(ev(EV_KEY, 0x136, 1) + ev(EV_ABS, 0x01, -32768) + ev(EV_SYN, 0, 0))
    assert state.buttons[LB] == 1 and state.axes[LY] == 1.0
    assert decoder.feed(ev(EV_SYN, 3, 0) + ev(EV_ABS, 0x01, -32768) + ev(EV_SYN, 0, 0))
    assert state.buttons[LB] == 0 and state.axes[LY] == 0.0 and decoder.drops == 1
    assert decoder.feed(ev(EV_ABS, 0x01, -32768) + ev(EV_SYN, 0, 0))  # the stick: LB still up
    assert state.axes[LY] == 1.0 and state.buttons[LB] == 0
    # A device is asked instead (JoyReader's EVIOCGKEY and EVIOCGABS).
    asked = EvdevDecoder(state := JoyState.zeros(8, 11), resync=lambda s: s.set_button(RB, 1))
    asked.feed(ev(EV_KEY, 0x136, 1) + ev(EV_SYN, 0, 0) + ev(EV_SYN, 3, 0) + ev(EV_SYN, 0, 0))
    assert state.buttons[LB] == 1 and state.buttons[RB] == 1  # what the device said, only


def test_interface_follows_the_device_name():
    assert interface_of("/dev/input/js0") == "js"
    assert interface_of("/dev/input/event7") == "evdev"
    assert interface_of("/dev/input/by-id/usb-Microsoft_X-Box_pad-event-joystick") == "evdev"
    assert interface_of("/dev/input/by-id/usb-Microsoft_X-Box_pad-joystick") == "js"


def test_reader_of_a_fifo_reports_eof_as_device_loss(tmp_path):
    path = tmp_path / "js0"
    os.mkfifo(path)
    writer = os.open(path, os.O_RDWR)  # never blocks; the test's end of the "device"
    with JoyReader(path) as reader:
        assert not reader.read() and len(reader.state.axes) == 8
        os.write(writer, js(-32767, JS_EVENT_AXIS, RX) + js(1, JS_EVENT_BUTTON, RB))
        assert reader.read()
        assert reader.state.axes[RX] == 1.0 and reader.state.buttons[RB] == 1
        os.close(writer)
        with pytest.raises(DeviceLost, match="end of file"):
            reader.read()


def test_read_errors_enodev_and_eio_are_device_loss_others_are_not(tmp_path, monkeypatch):
    path = tmp_path / "event0"
    path.write_bytes(ev(EV_KEY, 0x130, 1))
    with JoyReader(path) as reader:
        assert reader.interface == "evdev"
        with pytest.raises(DeviceLost, match="end of file"):  # a recording ends
            reader.read()
        assert reader.state.buttons[A] == 1
        for code, lost in ((errno.ENODEV, True), (errno.EIO, True), (errno.EACCES, False)):

            def fail(*_, code=code):
                raise OSError(code, os.strerror(code))

            monkeypatch.setattr(os, "read", fail)
            with pytest.raises(OSError) as raised:
                reader.read()
            assert isinstance(raised.value, DeviceLost) == lost, code
            monkeypatch.undo()


# --- the graph --------------------------------------------------------------------------------

JOY_TIMEOUT = 0.4
DEEP = 1000


class JoyProbe(GraphProbe):
    """Publishes Joy; follows labels, executed commands, the teleop's and the sim's status, and
    the joy node's Joy messages (frame `joy`; the probe's own are `probe`)."""

    def __init__(self, context, graph):
        super().__init__(context, "joy_probe", graph=graph)
        self.labels, self.executed, self.joys = [], [], []
        self.status = self.episode = None
        self.joy_pub = self.node.create_publisher(Joy, names.JOY, 10)
        self.subscribe(
            TwistStamped,
            names.SUPERVISOR_CMD,
            lambda m: self.labels.append(twist_to_action(m.twist)),
            DEEP,
        )
        self.subscribe(
            TwistStamped,
            names.EXECUTED_CMD,
            lambda m: self.executed.append(twist_to_action(m.twist)),
            DEEP,
        )
        self.subscribe(DiagnosticStatus, names.TELEOP_STATUS, self._status, qos.LATCHED_QOS)
        self.subscribe(DiagnosticStatus, names.EPISODE, self._episode, qos.LATCHED_QOS)
        self.subscribe(Joy, names.JOY, self._joy, DEEP)  # fmt: skip

    def _status(self, msg):
        self.status = TeleopStatus.from_msg(msg)

    def _episode(self, msg):
        self.episode = EpisodeStatus.from_msg(msg)

    def _joy(self, msg):
        if msg.header.frame_id == "joy":
            self.joys.append((list(msg.axes), list(msg.buttons)))

    def publish(self, axes, buttons):
        msg = Joy(axes=[float(a) for a in axes], buttons=[int(b) for b in buttons])
        msg.header.frame_id = "probe"
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.joy_pub.publish(msg)

    def drive(self, joy, done, what, timeout=15.0, period=0.05):
        """Publish `joy` (axes, buttons) every `period` s, like a driver's autorepeat, until
        `done()`."""
        state = {"next": 0.0}

        def step():
            if time.monotonic() >= state["next"]:
                self.publish(*joy)
                state["next"] = time.monotonic() + period
            return done()

        self.wait(step, timeout, what)

    def label_is(self, expected):
        return bool(self.labels) and np.allclose(self.labels[-1], expected, atol=1e-9)

    def executed_is(self, expected):
        return bool(self.executed) and np.allclose(self.executed[-1], expected, atol=1e-9)

    def moving(self, expected, joy, what):
        self.drive(joy, lambda: self.label_is(expected) and self.executed_is(expected), what)

    def release(self):
        self.drive(xbox_joy(), lambda: self.label_is([0, 0, 0]) and self.executed_is([0, 0, 0]),
                   "a zero command after the release")  # fmt: skip


@pytest.fixture(scope="module")
def joy_graph(tmp_path_factory):
    logs = tmp_path_factory.mktemp("joy_logs")
    with free_domain() as domain:
        sim = {"lockstep": False, "image_width": 32, "image_height": 32,
               "control_rate_hz": 10.0, "horizon": 100000}  # fmt: skip
        graph = Graph([
            NodeSpec("hsr_sim", "sim", sim),
            NodeSpec("dart_teleop", "injector", {"mode": "none"}),
            # The layout's file, and joy_timeout by name over it (node_command: -p wins).
            NodeSpec("dart_teleop", "teleop", {"source": "joy", "joy_timeout": JOY_TIMEOUT},
                     args=("--params-file", str(layout_path("xbox")))),
        ], domain=domain, log_dir=logs)  # fmt: skip
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        probe = JoyProbe(context, graph)
        try:
            probe.wait(lambda: probe.joy_pub.get_subscription_count() >= 1
                       and probe.labels and probe.executed and probe.episode is not None
                       and probe.status is not None, 60, "the graph to come up")  # fmt: skip
            yield probe, domain, logs, graph
        finally:
            probe.destroy()
            context.try_shutdown()
            codes = graph.stop()
        assert codes == {"teleop": 0, "injector": 0, "sim": 0}, [
            n.log()[-2000:] for n in graph.nodes.values()
        ]


@pytest.fixture
def probe(joy_graph):
    probe = joy_graph[0]
    probe.release()
    return probe


@pytest.mark.graph
def test_the_xbox_yaml_loads_through_params_file(joy_graph):
    probe = joy_graph[0]
    data = yaml.safe_load(layout_path("xbox").read_text())["teleop"]["ros__parameters"]
    assert probe.parameter("/teleop", "axis_linear.x") == data["axis_linear"]["x"]
    assert (
        probe.parameter("/teleop", "scale_angular_turbo.yaw")
        == (data["scale_angular_turbo"]["yaw"])
    )
    assert probe.parameter("/teleop", "enable_button") == data["enable_button"]
    assert probe.parameter("/teleop", "joy_timeout") == JOY_TIMEOUT  # -p beside the file
    assert probe.status.source == "joy"


@pytest.mark.graph
def test_stick_with_deadman_gives_the_mapped_command(probe):
    probe.moving([0.05, -0.05, 0.1], xbox_joy(lx=-0.5, ly=0.5, rx=1.0, pressed=(LB,)),
                 "the mapped command")  # fmt: skip
    probe.wait(lambda: probe.status.input.startswith("normal"), 5, "the status to say normal")


@pytest.mark.graph
def test_turbo_gives_the_turbo_command(probe):
    probe.moving([0.1, -0.1, 0.2], xbox_joy(lx=-0.5, ly=0.5, rx=1.0, pressed=(LB, RB)),
                 "the turbo command")  # fmt: skip


@pytest.mark.graph
def test_deadman_release_stops_the_robot(probe):
    probe.moving([0.1, 0.0, 0.0], xbox_joy(ly=1.0, pressed=(LB,)), "moving")
    probe.drive(xbox_joy(ly=1.0), lambda: probe.label_is([0, 0, 0]), "a zero label on release")
    probe.wait(lambda: probe.executed_is([0, 0, 0]), 5, "a zero executed command")
    probe.wait(lambda: probe.status.input == "deadman released", 5, "the status to say why")
    count = len(probe.labels)
    probe.drive(xbox_joy(ly=1.0), lambda: len(probe.labels) >= count + 3, "more labels")
    assert not np.any(probe.labels[count:]), "the stick alone must not move the robot"


@pytest.mark.graph
def test_joy_stopping_stops_the_robot_after_the_timeout(probe):
    turning = xbox_joy(rx=-1.0, pressed=(LB,))
    probe.moving([0.0, 0.0, -0.1], turning, "turning")
    probe.wait(lambda: probe.label_is([0, 0, 0]), 10, "a zero label once Joy stops")
    probe.wait(lambda: probe.executed_is([0, 0, 0]), 5, "a zero executed command")
    probe.wait(lambda: "timed out" in probe.status.input, 5, "the status to say timed out")
    # Joys again, the deadman still held (a stalled driver's queue, read late): nothing moves
    # until the deadman is released.
    probe.wait(lambda: probe.status.input.endswith("moves again after a release")
               and probe.status.latched, 5, "the status to say what restarts it")  # fmt: skip
    count = len(probe.labels)
    probe.drive(turning, lambda: len(probe.labels) >= count + 3, "labels after the timeout")
    assert not np.any(probe.labels[count:]), "Joys after a timeout must not move the robot"
    probe.release()
    probe.wait(lambda: not probe.status.latched, 5, "the status to say the latch is gone")
    probe.moving([0.0, 0.0, -0.1], turning, "turning after the release")


@pytest.mark.graph
def test_a_malformed_joy_stops_the_robot_and_the_teleop_goes_on(probe):
    moving = xbox_joy(ly=1.0, pressed=(LB,))
    probe.moving([0.1, 0.0, 0.0], moving, "moving")
    probe.drive(xbox_joy(ly=math.nan, pressed=(LB,)), lambda: probe.label_is([0, 0, 0]),
                "a zero label for a NaN axis")  # fmt: skip
    probe.wait(lambda: "axes[1] must be finite" in probe.status.input, 5, "the status")
    probe.moving([0.1, 0.0, 0.0], moving, "moving again")
    probe.drive(([0.0, 1.0], moving[1]), lambda: probe.label_is([0, 0, 0]),
                "a zero label for too few axes")  # fmt: skip
    probe.wait(lambda: "axis_angular.yaw = 3 needs at least 4" in probe.status.input, 5,
               "the status to name the field")  # fmt: skip
    probe.moving([0.1, 0.0, 0.0], moving, "moving after the bad Joys")
    teleop = probe.graph.nodes["teleop"]
    assert teleop.wait_for_log("joy: malformed Joy: axes[1] must be finite; got nan"), teleop.log()[
        -2000:
    ]
    assert all(node.alive() for node in probe.graph.nodes.values())


@pytest.mark.graph
def test_the_next_button_starts_the_next_episode(probe):
    before = probe.episode.episode
    probe.drive(xbox_joy(), lambda: True, "a Joy with A released")
    probe.drive(xbox_joy(pressed=(A,)), lambda: probe.episode.episode > before,
                "the next episode")  # fmt: skip
    assert probe.episode.episode == before + 1  # one press, one reset, however long held
    probe.spin_for(0.5)
    assert probe.episode.episode == before + 1
    probe.wait(lambda: probe.status.key == "next", 5, "the status to show the key")


STICK = -16384  # LY's kernel value: about half up


def write_device(fd, interface, *, deadman=True):
    """Write one report to the fake device: LB (un)pressed, LY at STICK."""
    if interface == "js":
        data = js(STICK, JS_EVENT_AXIS, LY) + js(int(deadman), JS_EVENT_BUTTON, LB)
    else:
        data = ev(EV_ABS, 0x01, STICK) + ev(EV_KEY, 0x136, int(deadman)) + ev(EV_SYN, 0, 0)
    os.write(fd, data)


@pytest.mark.graph
@pytest.mark.parametrize("interface", ["js", "evdev"])
def test_joy_node_reads_a_fake_device_and_stops_on_device_loss(probe, joy_graph, interface):
    _, domain, logs, _ = joy_graph
    path = Path(logs) / ("js0" if interface == "js" else "event0")
    info = DEFAULT_ABS[0x01]
    stick = normalise(STICK, -32767, 32767) if interface == "js" else (
        normalise(STICK, info.minimum, info.maximum))  # fmt: skip
    assert stick == pytest.approx(0.5, abs=1e-4)
    expected = [0.1 * stick, 0.0, 0.0]
    node = NodeProcess("dart_teleop", "joy", {"device": str(path), "deadzone": 0.0},
                       domain=domain, log_dir=logs)  # fmt: skip
    probe.graph.nodes["joy"] = node  # its death fails the waits too
    fd = None
    try:
        assert node.wait_for_log(f"cannot open {path}"), node.log()  # missing at start: waits
        os.mkfifo(path)
        fd = os.open(path, os.O_RDWR)
        probe.joys.clear()
        probe.wait(lambda: probe.joys, 15, "the joy node's first Joy")
        write_device(fd, interface)
        probe.wait(lambda: probe.label_is(expected) and probe.executed_is(expected), 15,
                   "the command of the fake device's stick")  # fmt: skip
        probe.wait(lambda: probe.joys[-1][1][LB] == 1, 5, "the joy node's Joy of the stick")
        axes, buttons = probe.joys[-1]
        assert axes[LY] == pytest.approx(stick) and len(axes) == 8 and len(buttons) == 11
        # Nothing more is written: the autorepeat alone republishes the same state, again and
        # again (without it the wait times out; a changed state would fail the comparison).
        count = len(probe.joys)
        probe.wait(lambda: len(probe.joys) >= count + 3, 15, "the autorepeat's Joys")
        assert probe.joys[count:] == [probe.joys[count - 1]] * (len(probe.joys) - count)

        os.close(fd)  # device loss: the joy node publishes an all-zero Joy at once
        fd = None
        path.unlink()
        probe.wait(lambda: probe.label_is([0, 0, 0]) and probe.executed_is([0, 0, 0]), 10,
                   "a zero command on device loss")  # fmt: skip
        probe.wait(lambda: probe.joys[-1] == ([0.0] * 8, [0] * 11), 5, "an all-zero Joy")
        probe.wait(lambda: probe.status.input == "deadman released", 5,
                   "the status to say released (not timed out)")  # fmt: skip
        assert node.wait_for_log("device lost"), node.log()

        os.mkfifo(path)  # the device comes back: reopened
        fd = os.open(path, os.O_RDWR)
        write_device(fd, interface)
        probe.wait(lambda: probe.label_is(expected), 15, "moving after the device came back")
        assert node.wait_for_log("reopened"), node.log()
        write_device(fd, interface, deadman=False)
        probe.wait(lambda: probe.label_is([0, 0, 0]), 10, "a zero label on release")
        assert node.alive()
    finally:
        if fd is not None:
            os.close(fd)
        del probe.graph.nodes["joy"]
        code = node.stop()
    assert code == 0, node.log()

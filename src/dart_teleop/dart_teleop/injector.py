"""The injector node: executes the supervisor's label perturbed by the current noise model.

  sub  dart/supervisor/cmd_vel (TwistStamped)  the clean label
  sub  dart/sigma (Float64MultiArray, latched)  a new Sigma; refused when invalid
  sub  dart/robot/cmd_vel (TwistStamped)        the robot's command, in dagger mode only
  pub  hsr/cmd_vel (TwistStamped)               the executed command, stamped like its label
  pub  dart/injector/status (DiagnosticStatus)  latched: the noise model and whether noise is on

Every parameter change, from the command line, `ros2 param set` or a Sigma message, goes
through one validating callback; a refused change leaves the noise model in force untouched.
Besides finite, symmetric and PSD (dart_interface.sigma), a Sigma whose standard deviation on
an axis exceeds SIGMA_STD_MAX_FACTOR times that axis' actuator limit is refused: such noise
is all clipping, not a Gaussian around the label. A label that is not finite, or whose
header.frame_id is neither the base frame nor empty, is not executed (an error, counted).

Start-up (DDS matches a writer and a reader each on its own side): with
wait_for_subscribers:=N the executed commands are held (the newest per stamp, noise already
drawn) until hsr/cmd_vel has matched N subscriptions on the injector's own side, e.g. the sim
and the recorder, so the recorder's first pairs are not lost; after MATCH_TIMEOUT a warning
names the count and they go out anyway. It holds once, at start-up. The writer-side count is
logged whenever it changes ("hsr/cmd_vel: 2 matched subscriptions (was 1)"): a recorder that
joined late shows in the log next to the commands it missed.
"""

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import (
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from dart_interface import names, qos
from dart_interface.actions import (
    ACTION_DIM,
    ACTION_NAMES,
    BASE_FRAME,
    MAX_ANGULAR,
    MAX_LINEAR,
    limits,
)
from dart_interface.deadline import Deadline, RunClock
from dart_interface.messages import action_to_twist, sigma_from_msg, stamp_key, twist_to_action
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.sigma import sigma_from_flat
from dart_interface.status import InjectorStatus
from dart_teleop.noise import NOISE_MODES, NoiseConfig, make_noise_model

PENDING_LIMIT = 200  # labels (dagger) or robot commands kept while waiting for their partner
MATCH_TIMEOUT = 10.0  # s of wall time the first commands wait for wait_for_subscribers
HOLD_PERIOD = 0.02  # s between checks of the match count while holding
ROBOT_CHECK = 0.05  # s between checks of the labels waiting for the robot's command
SIGMA_STD_MAX_FACTOR = 10.0  # the largest std of Sigma on an axis, in actuator limits


PARAMS = (
    ParamSpec("mode", "none", "noise model applied to the supervisor's label",
              choices=tuple(sorted(NOISE_MODES))),
    ParamSpec("sigma", [0.0] * ACTION_DIM**2, "noise covariance over [vx, vy, wz], 9 doubles "
              "row-major: finite, symmetric, positive semi-definite, each axis' std at most 10 "
              "actuator limits"),
    ParamSpec("epsilon", 0.1, "epsilon_greedy: probability of a random other discrete action",
              low=0.0, high=1.0),
    ParamSpec("beta", 0.5, "dagger: probability of executing the supervisor, else the robot",
              low=0.0, high=1.0),
    ParamSpec("seed", -1, "noise seed; -1 draws one from the OS. Setting it reseeds.",
              low=-1, high=2**31 - 1),
    ParamSpec("max_linear", MAX_LINEAR, "actuator limit on |vx| and |vy| in m/s; commands are "
              "clipped to it", low=1e-3, high=2.0),
    ParamSpec("max_angular", MAX_ANGULAR, "actuator limit on |wz| in rad/s; commands are "
              "clipped to it", low=1e-3, high=3.0),
    ParamSpec("noise_on_zero_label", False, "perturb an all-zero label too (false: a hands-off "
              "supervisor stops the robot, as in the authors' HSR code)"),
    ParamSpec("robot_timeout", 0.5, "dagger: seconds to wait for the robot's command of a "
              "label before executing the supervisor instead", low=0.0, high=10.0),
    ParamSpec("wait_for_subscribers", 0, "hold the first executed commands (at most 10 s) until "
              "hsr/cmd_vel has matched this many subscriptions on the injector's side (the sim, "
              "the recorder, ...)", low=0, high=1000, read_only=True),
)  # fmt: skip
NAMES = tuple(spec.name for spec in PARAMS)


def injector_status(config: NoiseConfig) -> InjectorStatus:
    """What the operator is told: is the executed command perturbed at all?"""
    if config.mode in ("gaussian", "isotropic"):
        noise_on = bool(np.any(config.sigma))
    elif config.mode == "epsilon_greedy":
        noise_on = config.epsilon > 0
    elif config.mode == "dagger":
        noise_on = config.beta < 1
    else:
        noise_on = False
    return InjectorStatus(config.mode, noise_on, tuple(config.sigma.ravel().tolist()),
                          config.beta, config.epsilon)  # fmt: skip


class Injector(Node):
    def __init__(self, **kwargs):
        super().__init__("injector", **kwargs)
        self.rejected_labels = 0  # non-finite labels not executed
        self.robot_timeouts = 0  # dagger labels executed without the robot's command
        self._pending_labels = {}  # dagger: stamp -> (label msg, Deadline)
        self._run_clock = RunClock(ROBOT_CHECK)  # robot_timeout counts while it runs
        self._robot_cmds = {}  # dagger: stamp -> the robot's action
        self._robot_sub = None
        self._timeout_timer = None
        self._status_pub = self.create_publisher(DiagnosticStatus, names.INJECTOR_STATUS,
                                                 qos.LATCHED_QOS)  # fmt: skip
        declare_parameters(self, PARAMS)
        self._apply(self._config({}), reseed=True)  # ValueError: bad start-up parameters
        self.add_on_set_parameters_callback(self.validate_callback)
        self.add_post_set_parameters_callback(self.apply_callback)

        self._pub = self.create_publisher(TwistStamped, names.EXECUTED_CMD, qos.COMMAND_QOS)
        self.listeners = 0  # hsr/cmd_vel's matched subscriptions when last looked at
        self._wanted = self.get_parameter("wait_for_subscribers").value
        self._held = {}  # stamp -> executed msg, until wait_for_subscribers are matched
        self._held_since = None  # wall time of the first held command
        self._hold_timer = None
        if self._wanted > 0:
            self._hold_timer = self.create_timer(
                HOLD_PERIOD, self._release, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        self.create_subscription(
            TwistStamped, names.SUPERVISOR_CMD, self.label_callback, qos.COMMAND_QOS
        )
        self.create_subscription(
            Float64MultiArray, names.SIGMA, self.sigma_callback, qos.LATCHED_QOS
        )
        config = self.model.config
        self.get_logger().info(
            f"mode={config.mode} sigma={config.sigma.ravel().tolist()} "
            f"limits={config.limits.tolist()}"
        )

    # --- parameters -------------------------------------------------------------------
    def _config(self, overrides: dict) -> NoiseConfig:
        """The noise config of the current parameters with `overrides`; ValueError if invalid."""
        value = {name: self.get_parameter(name).value for name in NAMES}
        value.update(overrides)
        config = NoiseConfig(
            mode=value["mode"],
            sigma=sigma_from_flat(value["sigma"]),
            epsilon=value["epsilon"],
            beta=value["beta"],
            limits=limits(value["max_linear"], value["max_angular"]),
        )
        _check_sigma_scale(config.sigma, config.limits)
        return config

    def validate_callback(self, params: list[Parameter]) -> SetParametersResult:
        try:
            make_noise_model(self._config({p.name: p.value for p in params}))
        except (ValueError, TypeError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def apply_callback(self, params: list[Parameter]) -> None:
        names = sorted(p.name for p in params)
        self._apply(self._config({}), reseed="seed" in names)
        self.get_logger().info(f"applied {names}: mode={self.model.config.mode}")

    def _apply(self, config: NoiseConfig, *, reseed: bool) -> None:
        self.model = make_noise_model(config)
        self.noise_on_zero = self.get_parameter("noise_on_zero_label").value
        self.robot_timeout = self.get_parameter("robot_timeout").value
        if reseed:
            seed = self.get_parameter("seed").value
            self.rng = np.random.default_rng(None if seed < 0 else seed)
        self._set_robot_input(self.model.needs_robot)
        status = injector_status(config)
        if config.mode in ("gaussian", "isotropic") and not status.noise_on:
            self.get_logger().warning(
                f"mode {config.mode} with an all-zero sigma: labels are executed without "
                f"noise until a Sigma comes (parameter sigma or {names.SIGMA})"
            )
        self._status_pub.publish(status.to_msg())

    def _set_robot_input(self, wanted: bool) -> None:
        """Subscribe to the robot's command only while the mode needs it (dagger)."""
        if wanted and self._robot_sub is None:
            self._robot_sub = self.create_subscription(
                TwistStamped, names.ROBOT_CMD, self.robot_callback, qos.COMMAND_QOS
            )
            # Wall clock: in lockstep, sim time stands still while the sim waits for us.
            self._timeout_timer = self.create_timer(
                ROBOT_CHECK, self.timeout_callback, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        elif not wanted and self._robot_sub is not None:
            self.destroy_subscription(self._robot_sub)
            self.destroy_timer(self._timeout_timer)
            self._robot_sub = self._timeout_timer = None
            for msg, _ in self._pending_labels.values():
                self._execute(msg, self._action(twist_to_action(msg.twist)))
            self._pending_labels.clear()
            self._robot_cmds.clear()

    # --- topics -----------------------------------------------------------------------
    def sigma_callback(self, msg: Float64MultiArray) -> None:
        try:
            flat = sigma_from_msg(msg).ravel().tolist()
        except ValueError as err:
            self.get_logger().error(f"refused Sigma on {names.SIGMA}: {err}; previous kept")
            return
        result = self.set_parameters([Parameter("sigma", Parameter.Type.DOUBLE_ARRAY, flat)])[0]
        if not result.successful:
            self.get_logger().error(
                f"refused Sigma on {names.SIGMA}: {result.reason}; previous kept"
            )

    def label_callback(self, msg: TwistStamped) -> None:
        label = twist_to_action(msg.twist)
        if not np.isfinite(label).all():
            self.rejected_labels += 1
            self.get_logger().error(
                f"label stamped {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d} is not "
                f"finite ({label.tolist()}): not executed "
                f"({self.rejected_labels} rejected so far)",
                throttle_duration_sec=1.0,
            )
            return
        if msg.header.frame_id not in ("", BASE_FRAME):
            self.rejected_labels += 1
            self.get_logger().error(
                f"label stamped {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d} has "
                f"header.frame_id {msg.header.frame_id!r}; expected {BASE_FRAME!r} (or empty): "
                f"not executed ({self.rejected_labels} rejected so far)",
                throttle_duration_sec=1.0,
            )
            return
        if not self.model.needs_robot:
            self._execute(msg, self._action(label))
            return
        key = stamp_key(msg.header)
        robot = self._robot_cmds.pop(key, None)
        if robot is not None:
            self._execute(msg, self._action(label, robot))
            return
        self._pending_labels[key] = (msg, Deadline(self._run_clock.now() + self.robot_timeout))
        _trim(self._pending_labels)

    def robot_callback(self, msg: TwistStamped) -> None:
        robot = twist_to_action(msg.twist)
        if not np.all(np.isfinite(robot)):
            self.get_logger().error(
                f"robot command on {names.ROBOT_CMD} is not finite ({robot.tolist()}): ignored",
                throttle_duration_sec=1.0,
            )
            return
        key = stamp_key(msg.header)
        pending = self._pending_labels.pop(key, None)
        if pending is None:
            self._robot_cmds[key] = robot
            _trim(self._robot_cmds)
            return
        label_msg, _ = pending
        self._execute(label_msg, self._action(twist_to_action(label_msg.twist), robot))

    def timeout_callback(self) -> None:
        now = self._run_clock.tick()
        for key, (msg, deadline) in list(self._pending_labels.items()):
            if deadline.passed(now):  # a robot command taken in late is still used
                del self._pending_labels[key]
                self.robot_timeouts += 1
                self.get_logger().warning(
                    f"no robot command for the label stamped {key[0]}.{key[1]:09d} within "
                    f"{self.robot_timeout} s: executed the supervisor "
                    f"({self.robot_timeouts} so far)",
                    throttle_duration_sec=1.0,
                )
                label = twist_to_action(msg.twist)
                self._execute(msg, self._action(label, label))

    # --- execution ----------------------------------------------------------------------
    def _action(self, label: np.ndarray, robot: np.ndarray | None = None) -> np.ndarray:
        if not self.noise_on_zero and not self.model.needs_robot and not label.any():
            return label
        return self.model(label, self.rng, robot)

    def _execute(self, label_msg: TwistStamped, action: np.ndarray) -> None:
        """Publish `action` stamped like its label: the label message itself, rewritten
        (held instead while the start-up waits for its subscriptions)."""
        action_to_twist(action, label_msg.twist)
        if self._hold_timer is not None:
            self._held[stamp_key(label_msg.header)] = label_msg  # a resent label: the newest
            self._held_since = self._held_since or time.monotonic()
            _trim(self._held)
            self._release()
            return
        self._count_listeners()
        self._pub.publish(label_msg)

    def _count_listeners(self) -> int:
        """The writer-side match count of hsr/cmd_vel, logged when it changes."""
        count = self._pub.get_subscription_count()
        if count != self.listeners:
            self.get_logger().info(f"{names.EXECUTED_CMD}: {count} matched subscriptions "
                                   f"(was {self.listeners})")  # fmt: skip
            self.listeners = count
        return count

    def _release(self) -> None:
        """End the start-up hold once wait_for_subscribers are matched (or MATCH_TIMEOUT has
        passed since the first held command); publish what it held, in order."""
        if self._hold_timer is None:
            return
        matched = self._count_listeners()
        waited = time.monotonic() - self._held_since if self._held_since else 0.0
        if matched < self._wanted and waited <= MATCH_TIMEOUT:
            return
        if matched < self._wanted:
            self.get_logger().warning(
                f"only {matched} of wait_for_subscribers={self._wanted} subscriptions on "
                f"{names.EXECUTED_CMD} matched after {MATCH_TIMEOUT:g} s; executing anyway "
                f"({len(self._held)} held commands go out now)"
            )
        else:
            self.get_logger().info(f"{names.EXECUTED_CMD}: wait_for_subscribers={self._wanted} "
                                   f"matched; {len(self._held)} held commands go out")  # fmt: skip
        self.destroy_timer(self._hold_timer)
        self._hold_timer = None
        held, self._held = list(self._held.values()), {}
        for msg in held:
            self._pub.publish(msg)


def _check_sigma_scale(sigma: np.ndarray, axis_limits: np.ndarray) -> None:
    """ValueError when Sigma's std on an axis exceeds SIGMA_STD_MAX_FACTOR actuator limits."""
    std = np.sqrt(np.diag(sigma))
    high = SIGMA_STD_MAX_FACTOR * np.asarray(axis_limits, dtype=float)
    for name, value, most in zip(ACTION_NAMES, std, high, strict=True):
        if value > most:
            raise ValueError(
                f"sigma: std on {name} is {value:.4g}; expected at most {most:.4g} "
                f"({SIGMA_STD_MAX_FACTOR:g} x the actuator limit: beyond it every command is "
                f"clipped)"
            )


def _trim(pending: dict) -> None:
    """Drop the oldest entries beyond PENDING_LIMIT (dicts keep insertion order)."""
    while len(pending) > PENDING_LIMIT:
        pending.pop(next(iter(pending)))


def main(args=None):
    return run_node(Injector, "injector", args, params=PARAMS, doc=__doc__)


if __name__ == "__main__":
    sys.exit(main())

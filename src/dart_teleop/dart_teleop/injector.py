"""The injector node: executes the supervisor's label perturbed by the current noise model.

  sub  dart/supervisor/cmd_vel (TwistStamped)  the clean label
  sub  dart/sigma (Float64MultiArray, latched)  a new Sigma; refused when invalid
  sub  dart/robot/cmd_vel (TwistStamped)        the robot's command, in dagger mode only
  pub  hsr/cmd_vel (TwistStamped)               the executed command, stamped like its label

Every parameter change, from the command line, `ros2 param set` or a Sigma message, goes
through one validating callback; a refused change leaves the noise model in force untouched.
"""

import sys
import time

import numpy as np
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from dart_teleop import interface
from dart_teleop.covariance import ACTION_DIM, sigma_from_flat
from dart_teleop.interface import action_to_twist, sigma_from_msg, twist_to_action
from dart_teleop.node_main import run_node
from dart_teleop.noise import NOISE_MODES, NoiseConfig, make_noise_model

PENDING_LIMIT = 200  # labels (dagger) or robot commands kept while waiting for their partner


def _range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


PARAMETERS = {
    # name: (default, descriptor)
    "mode": (
        "none",
        ParameterDescriptor(
            description="noise model applied to the supervisor's label",
            additional_constraints=f"one of: {', '.join(sorted(NOISE_MODES))}",
        ),
    ),
    "sigma": (
        [0.0] * ACTION_DIM**2,
        ParameterDescriptor(
            description="noise covariance over [vx, vy, wz], 9 doubles row-major",
            additional_constraints="finite, symmetric, positive semi-definite",
        ),
    ),
    "epsilon": (
        0.1,
        ParameterDescriptor(
            description="epsilon_greedy: probability of a random other discrete action",
            floating_point_range=_range(0.0, 1.0),
        ),
    ),
    "beta": (
        0.5,
        ParameterDescriptor(
            description="dagger: probability of executing the supervisor, else the robot",
            floating_point_range=_range(0.0, 1.0),
        ),
    ),
    "seed": (
        -1,
        ParameterDescriptor(
            description="noise seed; -1 draws one from the OS. Setting it reseeds.",
            integer_range=[IntegerRange(from_value=-1, to_value=2**31 - 1, step=1)],
        ),
    ),
    "max_linear": (
        0.2,
        ParameterDescriptor(
            description="actuator limit on |vx| and |vy| in m/s; commands are clipped to it",
            floating_point_range=_range(1e-3, 2.0),
        ),
    ),
    "max_angular": (
        0.2,
        ParameterDescriptor(
            description="actuator limit on |wz| in rad/s; commands are clipped to it",
            floating_point_range=_range(1e-3, 3.0),
        ),
    ),
    "noise_on_zero_label": (
        False,
        ParameterDescriptor(
            description="perturb an all-zero label too (false: a hands-off supervisor "
            "stops the robot, as in the authors' HSR code)"
        ),
    ),
    "robot_timeout": (
        0.5,
        ParameterDescriptor(
            description="dagger: seconds to wait for the robot's command of a label before "
            "executing the supervisor instead",
            floating_point_range=_range(0.0, 10.0),
        ),
    ),
}


def _stamp_key(header) -> tuple[int, int]:
    return header.stamp.sec, header.stamp.nanosec


class Injector(Node):
    def __init__(self, **kwargs):
        super().__init__("injector", **kwargs)
        self.rejected_labels = 0  # non-finite labels not executed
        self.robot_timeouts = 0  # dagger labels executed without the robot's command
        self._pending_labels = {}  # dagger: stamp -> (label msg, wall-clock deadline)
        self._robot_cmds = {}  # dagger: stamp -> the robot's action
        self._robot_sub = None
        self._timeout_timer = None
        for name, (default, descriptor) in PARAMETERS.items():
            descriptor.name = name
            self.declare_parameter(name, default, descriptor)
        self._apply(self._config({}), reseed=True)  # ValueError: bad start-up parameters
        self.add_on_set_parameters_callback(self.validate_callback)
        self.add_post_set_parameters_callback(self.apply_callback)

        self._pub = self.create_publisher(
            TwistStamped, interface.EXECUTED_CMD, interface.COMMAND_QOS
        )
        self.create_subscription(
            TwistStamped, interface.SUPERVISOR_CMD, self.label_callback, interface.COMMAND_QOS
        )
        self.create_subscription(
            Float64MultiArray, interface.SIGMA, self.sigma_callback, interface.SIGMA_QOS
        )
        config = self.model.config
        self.get_logger().info(
            f"mode={config.mode} sigma={config.sigma.ravel().tolist()} "
            f"limits={config.limits.tolist()}"
        )

    # --- parameters -------------------------------------------------------------------
    def _config(self, overrides: dict) -> NoiseConfig:
        """The noise config of the current parameters with `overrides`; ValueError if invalid."""
        value = {name: self.get_parameter(name).value for name in PARAMETERS}
        value.update(overrides)
        return NoiseConfig(
            mode=value["mode"],
            sigma=sigma_from_flat(value["sigma"]),
            epsilon=value["epsilon"],
            beta=value["beta"],
            limits=np.array([value["max_linear"], value["max_linear"], value["max_angular"]]),
        )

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

    def _set_robot_input(self, wanted: bool) -> None:
        """Subscribe to the robot's command only while the mode needs it (dagger)."""
        if wanted and self._robot_sub is None:
            self._robot_sub = self.create_subscription(
                TwistStamped, interface.ROBOT_CMD, self.robot_callback, interface.COMMAND_QOS
            )
            # Wall clock: in lockstep, sim time stands still while the sim waits for us.
            self._timeout_timer = self.create_timer(
                0.05, self.timeout_callback, clock=Clock(clock_type=ClockType.STEADY_TIME)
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
            self.get_logger().error(f"refused Sigma on {interface.SIGMA}: {err}; previous kept")
            return
        result = self.set_parameters([Parameter("sigma", Parameter.Type.DOUBLE_ARRAY, flat)])[0]
        if not result.successful:
            self.get_logger().error(
                f"refused Sigma on {interface.SIGMA}: {result.reason}; previous kept"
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
        if not self.model.needs_robot:
            self._execute(msg, self._action(label))
            return
        key = _stamp_key(msg.header)
        robot = self._robot_cmds.pop(key, None)
        if robot is not None:
            self._execute(msg, self._action(label, robot))
            return
        self._pending_labels[key] = (msg, time.monotonic() + self.robot_timeout)
        _trim(self._pending_labels)

    def robot_callback(self, msg: TwistStamped) -> None:
        robot = twist_to_action(msg.twist)
        if not np.all(np.isfinite(robot)):
            self.get_logger().error(
                f"robot command on {interface.ROBOT_CMD} is not finite ({robot.tolist()}): ignored",
                throttle_duration_sec=1.0,
            )
            return
        key = _stamp_key(msg.header)
        pending = self._pending_labels.pop(key, None)
        if pending is None:
            self._robot_cmds[key] = robot
            _trim(self._robot_cmds)
            return
        label_msg, _ = pending
        self._execute(label_msg, self._action(twist_to_action(label_msg.twist), robot))

    def timeout_callback(self) -> None:
        now = time.monotonic()
        for key, (msg, deadline) in list(self._pending_labels.items()):
            if deadline <= now:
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
        """Publish `action` stamped like its label: the label message itself, rewritten."""
        action_to_twist(action, label_msg.twist)
        self._pub.publish(label_msg)


def _trim(pending: dict) -> None:
    """Drop the oldest entries beyond PENDING_LIMIT (dicts keep insertion order)."""
    while len(pending) > PENDING_LIMIT:
        pending.pop(next(iter(pending)))


def main(args=None):
    return run_node(Injector, "injector", args)


if __name__ == "__main__":
    sys.exit(main())

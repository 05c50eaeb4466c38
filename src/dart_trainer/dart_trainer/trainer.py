"""The trainer node: refits the policy on the recorded sessions and publishes the new Sigma.

  srv  dart/trainer/train (Trigger)       start a round now (answers at once; trains in a thread)
  pub  dart/sigma (Float64MultiArray)     the scaled Sigma of a round, latched: the injector
                                          applies it to the next demonstrations
  pub  dart/trainer/checkpoint (String)   the latest checkpoint directory, latched: a policy
                                          node reloads it (DAgger retrains)
  sub  hsr/episode                        counts ended episodes for the `train_after` schedule

A round is dart_trainer.offline.train_round: fit on all but `heldout_fraction` of the
episodes, Sigma_hat on the held-out ones, scaled by `alpha` (relative to the first round's
Sigma_hat unless `relative` is false).
"""

import threading
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from dart_teleop import interface
from dart_teleop.interface import sigma_to_msg
from dart_teleop.node_main import run_node
from dart_trainer.offline import train_round
from dart_trainer.training import TrainConfig

CHECKPOINT_TOPIC = "dart/trainer/checkpoint"


def _descriptor(description, low=None, high=None):
    kwargs = {"description": description}
    if low is not None:
        kwargs["floating_point_range"] = [FloatingPointRange(from_value=low, to_value=high)]
    return ParameterDescriptor(**kwargs)


PARAMETERS = {
    "sessions": (Parameter.Type.STRING_ARRAY, _descriptor("session directories to train on")),
    "out_dir": ("runs/trainer", _descriptor("checkpoints go to out_dir/round_NN")),
    "alpha": (3.0, _descriptor("anticipated error: absolute, or a multiple (relative)", 0.0, 1e6)),
    "relative": (True, _descriptor("alpha as a multiple of T tr(Sigma_hat_1)")),
    "heldout_fraction": (0.2, _descriptor("episodes held out to estimate Sigma", 0.0, 0.9)),
    "epochs": (30, _descriptor("most training epochs")),
    "seed": (0, _descriptor("training seed")),
    "train_after": (Parameter.Type.INTEGER_ARRAY, _descriptor("ended-episode counts to train at")),
}


class Trainer(Node):
    def __init__(self, **kwargs):
        super().__init__("trainer", **kwargs)
        for name, (default, descriptor) in PARAMETERS.items():
            descriptor.name = name
            self.declare_parameter(name, default, descriptor)
        self.round = 0
        self.sigma_reference = None  # the first round's Sigma_hat (relative alpha)
        self.sigma_history = []
        self.ended = set()  # episodes seen done on hsr/episode
        self.thread = None
        self.last_result = None
        self.sigma_pub = self.create_publisher(
            Float64MultiArray, interface.SIGMA, interface.SIGMA_QOS
        )
        self.checkpoint_pub = self.create_publisher(String, CHECKPOINT_TOPIC, interface.SIGMA_QOS)
        self.create_service(Trigger, "dart/trainer/train", self.train_callback)
        self.create_subscription(
            DiagnosticStatus, "hsr/episode", self.episode_callback, interface.SIGMA_QOS
        )

    def _value(self, name):
        value = self.get_parameter(name).value
        return [] if value is None else value

    def train_callback(self, request, response):
        response.success, response.message = self.start_round()
        return response

    def episode_callback(self, msg: DiagnosticStatus) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        if values.get("done") != "true" or values.get("episode") in self.ended:
            return
        self.ended.add(values.get("episode"))
        if len(self.ended) in set(self._value("train_after")):
            _, message = self.start_round()
            self.get_logger().info(f"{len(self.ended)} episodes ended: {message}")

    def start_round(self) -> tuple[bool, str]:
        if self.thread is not None and self.thread.is_alive():
            return False, f"round {self.round} is still training"
        sessions = self._value("sessions")
        if not sessions:
            return False, "sessions: no session directory to train on"
        self.round += 1
        out = Path(self._value("out_dir")) / f"round_{self.round:02d}"
        settings = {
            "alpha": self._value("alpha"),
            "relative": self._value("relative"),
            "heldout_fraction": self._value("heldout_fraction"),
            "train_config": TrainConfig(
                epochs=self._value("epochs"), seed=self._value("seed"), progress=False
            ),
        }
        # Off the executor thread: services and subscriptions stay responsive meanwhile.
        self.thread = threading.Thread(
            target=self._train, args=(list(sessions), out, settings), daemon=True
        )
        self.thread.start()
        return True, f"round {self.round} started -> {out}"

    def _train(self, sessions, out: Path, settings: dict) -> None:
        self.get_logger().info(f"round {self.round}: training on {sessions}")
        try:
            result = train_round(
                sessions,
                out,
                sigma_reference=self.sigma_reference,
                sigma_history=self.sigma_history,
                **settings,
            )
        except (ValueError, FileExistsError) as err:
            self.get_logger().error(f"round {self.round} failed: {err}")
            return
        self.last_result = result
        if result.sigma is not None:
            if self.sigma_reference is None:
                self.sigma_reference = result.sigma_hat
            self.sigma_history.append(result.sigma)
            self.sigma_pub.publish(sigma_to_msg(result.sigma))
        self.checkpoint_pub.publish(String(data=result.checkpoint))
        self.get_logger().info(
            f"round {self.round} done in {result.train_wall_s:.1f} s: {result.checkpoint}; "
            f"held-out MSE {result.heldout_mse:.3g}"
            + ("" if result.sigma is None else f"; published Sigma diag {_diag(result.sigma)}")
        )


def _diag(sigma) -> list:
    return [round(sigma[i][i], 8) for i in range(3)]


def main(args=None):
    return run_node(Trainer, "trainer", args)

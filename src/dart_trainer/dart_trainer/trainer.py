"""The trainer node: refits the policy on the recorded sessions and publishes the new Sigma.

  srv  dart/trainer/train (Trigger)       start a round now (answers at once; trains in a thread)
  pub  dart/sigma (Float64MultiArray)     the scaled Sigma of a round, latched: the injector
                                          applies it to the next demonstrations
  pub  dart/trainer/checkpoint (String)   the latest checkpoint directory, latched: a policy
                                          node reloads it (DAgger retrains)
  pub  dart/trainer/status (DiagnosticStatus, latched)  round, state (training, done,
                                          failed), message and checkpoint: a caller tells a
                                          failed round from a slow one
  sub  hsr/episode_end                    counts ended episodes for the `train_after` schedule

A round is dart_trainer.offline.train_round: fit on all but `heldout_fraction` of the
episodes (stopping early on `val_sessions` when given), Sigma_hat on the held-out ones, scaled
by `alpha` (relative to the first round's Sigma_hat unless `relative` is false).

A trainer started on an out_dir that holds rounds (one the session respawned after a crash)
goes on from the last: it numbers on, keeps the first round's Sigma_hat as the reference of
a relative alpha and the Sigmas so far, and republishes the last round's Sigma, checkpoint
and status (latched: they died with the old process), so that a node that (re)joins gets them.
The train_after count goes on too: the episodes seen ended are kept in out_dir/episodes_ended.json
(rewritten atomically at each one), so a respawned trainer neither counts an episode twice
(hsr/episode_end gives a reader that joins the last 100 ends again) nor forgets the ones
before its crash; and it counts those that ended while it was down. Ends are told apart by
episode and seed: a resumed session's new sim numbers its episodes from 0 again, with new seeds.
"""

import json
import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from dart_interface import names, qos
from dart_interface.files import write_json_atomically
from dart_interface.manifest import ManifestError, read_manifest
from dart_interface.messages import sigma_to_msg
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.status import EpisodeStatus, TrainerStatus
from dart_interface.throttle import Throttle
from dart_trainer.offline import train_round
from dart_trainer.training import TrainConfig

ENDED_FILE = "episodes_ended.json"  # in out_dir: the train_after count across respawns

PARAMS = (
    ParamSpec("sessions", Parameter.Type.STRING_ARRAY, "session directories to train on"),
    ParamSpec("out_dir", "runs/trainer", "checkpoints go to out_dir/round_NN"),
    ParamSpec("alpha", 3.0, "anticipated error: absolute, or a multiple (relative)",
              low=0.0, high=1e6),
    ParamSpec("relative", True, "alpha as a multiple of T tr(Sigma_hat_1)"),
    ParamSpec("heldout_fraction", 0.2, "episodes held out to estimate Sigma; 0: fit on all",
              low=0.0, high=0.9),
    ParamSpec("val_sessions", Parameter.Type.STRING_ARRAY, "sessions only to stop early on "
              "(never trained on); unset: early stopping on 20% of the fitted episodes"),
    ParamSpec("val_fraction", 0.2, "without val_sessions: fitted episodes held out for early "
              "stopping; 0: none, every epoch", low=0.0, high=0.9),
    ParamSpec("trunk", "", "conv layers from a pretrained trunk: 'default' or a cache key, "
              "built with `ros2 run dart_bringup pretrain` (a round with a trunk that is not "
              "built fails naming that command); '': from scratch"),
    ParamSpec("pose_input", False, "feed the base pose (hsr/joint_states) to the head"),
    ParamSpec("epochs", 30, "most training epochs", low=1, high=100_000),
    ParamSpec("seed", 0, "training seed", low=0, high=2**31 - 1),
    ParamSpec("train_after", Parameter.Type.INTEGER_ARRAY, "ended-episode counts to train at"),
    ParamSpec("close_wait", 10.0, "train_after: s to wait for the recorder to close the bags "
              "open when the episode ended (it closes them within its close_grace)",
              low=0.0, high=600.0),
    ParamSpec("label_offset", 0, "pair frame i's image with frame i+k's label (a human "
              "supervisor's reaction delay, in frames; the authors used 5)", low=0, high=1000),
)  # fmt: skip


class Trainer(Node):
    def __init__(self, **kwargs):
        super().__init__("trainer", **kwargs)
        declare_parameters(self, PARAMS)
        self.round = 0
        self.sigma_reference = None  # the first round's Sigma_hat (relative alpha)
        self.sigma_history = []
        self.errors = Throttle(5.0)  # bad statuses: each kind once per 5 s
        self.ended = set()  # (episode, seed) of the ends heard on hsr/episode_end
        self.thread = None
        self.last_result = None
        self.sigma_pub = self.create_publisher(Float64MultiArray, names.SIGMA, qos.LATCHED_QOS)
        self.checkpoint_pub = self.create_publisher(
            String, names.TRAINER_CHECKPOINT, qos.LATCHED_QOS
        )
        self.status_pub = self.create_publisher(
            DiagnosticStatus, names.TRAINER_STATUS, qos.LATCHED_QOS
        )
        self._status("idle", "no round yet")
        self._resume_rounds()
        self._resume_ended()
        self.pending = None  # train_after: (open bags to wait for, deadline)
        self.create_timer(0.1, self.pending_callback)
        self.create_service(Trigger, names.TRAIN, self.train_callback)
        self.create_subscription(
            DiagnosticStatus, names.EPISODE_END, self.episode_callback, qos.EVENT_LOG_QOS
        )

    def _resume_rounds(self) -> None:
        """Go on from the rounds already in out_dir (see the module's text)."""
        out = Path(self._value("out_dir"))
        results = []
        for path in sorted(out.glob("round_[0-9]*/round.json")):
            try:
                results.append((int(path.parent.name.split("_", 1)[1]),
                                json.loads(path.read_text())))  # fmt: skip
            except (OSError, ValueError) as err:
                self.get_logger().warning(f"out_dir: {path} is not a round's result ({err}); "
                                          "left out")  # fmt: skip
        if not results:
            return
        results.sort(key=lambda item: item[0])
        self.round, last = results[-1]
        hats = [r["sigma_hat"] for _, r in results if r.get("sigma_hat") is not None]
        self.sigma_reference = hats[0] if hats else None
        self.sigma_history = [r["sigma"] for _, r in results if r.get("sigma") is not None]
        if self.sigma_history:
            self.sigma_pub.publish(sigma_to_msg(self.sigma_history[-1]))
        checkpoint = last.get("checkpoint") or ""
        if checkpoint:
            self.checkpoint_pub.publish(String(data=checkpoint))
        self._status("done", f"resumed after round {self.round} in {out}", checkpoint)
        said = f"resumed after round {self.round} in {out}"
        if self.sigma_history:
            said += f"; republished Sigma diag {_diag(self.sigma_history[-1])}"
        self.get_logger().info(said)

    def _ended_path(self) -> Path:
        return Path(self._value("out_dir")) / ENDED_FILE

    def _resume_ended(self) -> None:
        path = self._ended_path()
        if not path.exists():
            return
        try:
            ended = json.loads(path.read_text())["ended"]
            # [episode, seed] pairs; a bare number (older trainers) stands for any seed
            self.ended = {(int(e), None) if isinstance(e, int) else (int(e[0]), int(e[1]))
                          for e in ended}  # fmt: skip
        except (OSError, ValueError, KeyError, TypeError, IndexError) as err:
            self.get_logger().warning(f"out_dir: {path} is not a list of ended episodes ({err}); "
                                      "the train_after count starts at 0")  # fmt: skip
            return
        self.get_logger().info(f"train_after: {len(self.ended)} episodes had ended before this "
                               f"start ({path}); the count goes on from there")  # fmt: skip

    def _save_ended(self) -> None:
        path = self._ended_path()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            pairs = sorted(self.ended, key=lambda e: (e[0], -1 if e[1] is None else e[1]))
            write_json_atomically(path, {"ended": [e[0] if e[1] is None else list(e)
                                                   for e in pairs]})  # fmt: skip
        except OSError as err:
            if line := self.errors.line(f"out_dir: cannot keep the train_after count in {path}: "
                                        f"{err}; a respawn would count from 0"):  # fmt: skip
                self.get_logger().error(line)

    def _value(self, name):
        try:
            value = self.get_parameter(name).value
        except ParameterUninitializedException:  # an array parameter never set
            return []
        return [] if value is None else value

    def _status(self, state: str, message: str, checkpoint: str = "") -> None:
        self.status_pub.publish(TrainerStatus(self.round, state, message, checkpoint).to_msg())

    def train_callback(self, request, response):
        response.success, response.message = self.start_round()
        return response

    def episode_callback(self, msg: DiagnosticStatus) -> None:
        try:
            status = EpisodeStatus.from_msg(msg)
        except ValueError as err:
            if line := self.errors.line(f"ignored a status on {names.EPISODE_END}: {err}"):
                self.get_logger().error(line)
            return
        # By episode and seed: a resumed session's new sim numbers its episodes from 0 again
        # (with the seeds going on), and a respawned trainer hears the same ends again.
        end = (status.episode, status.seed)
        if not status.done or end in self.ended or (status.episode, None) in self.ended:
            return
        self.ended.add(end)
        self._save_ended()
        if len(self.ended) in set(self._value("train_after")):
            # The sim says the episode ended before the recorder has closed its bag: a round
            # now would train without it. Wait for the bags open now to close.
            self.pending = (self._open_bags(), time.monotonic() + self._value("close_wait"))
            self.pending_callback()

    def _open_bags(self) -> set[tuple[str, int]]:
        """(session, episode) of every episode the sessions' manifests show still recording."""
        found = set()
        for session in self._value("sessions"):
            try:
                records = read_manifest(session).episodes
            except ManifestError:
                continue
            found |= {(session, r.episode) for r in records if r.status == "recording"}
        return found

    def pending_callback(self) -> None:
        if self.pending is None:
            return
        if self.thread is not None and self.thread.is_alive():
            return  # a count reached while a round trains (ends heard at once): next round
        waiting, deadline = self.pending
        still = waiting & self._open_bags()
        if still and time.monotonic() < deadline:
            return
        self.pending = None
        if still:
            self.get_logger().warning(f"training with {sorted(still)} still open after "
                                      "close_wait s: they are left out")  # fmt: skip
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
            "label_offset": self._value("label_offset"),
            "val_sessions": list(self._value("val_sessions")),
            "trunk": self._value("trunk"),
            "pose_input": self._value("pose_input"),
            "train_config": TrainConfig(
                epochs=self._value("epochs"),
                seed=self._value("seed"),
                progress=False,
                val_fraction=self._value("val_fraction"),
            ),
        }
        # Off the executor thread: services and subscriptions stay responsive meanwhile.
        self.thread = threading.Thread(
            target=self._train, args=(list(sessions), out, settings), daemon=True
        )
        self._status("training", f"training on {list(sessions)} -> {out}")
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
            self._status("failed", str(err))
            return
        self.last_result = result
        for line in result.warnings:
            self.get_logger().warning(f"round {self.round}: {line}")
        if result.sigma is not None:
            if self.sigma_reference is None:
                self.sigma_reference = result.sigma_hat
            self.sigma_history.append(result.sigma)
            self.sigma_pub.publish(sigma_to_msg(result.sigma))
        self.checkpoint_pub.publish(String(data=result.checkpoint))
        self._status("done", f"done in {result.train_wall_s:.1f} s", result.checkpoint)
        self.get_logger().info(
            f"round {self.round} done in {result.train_wall_s:.1f} s: {result.checkpoint}; "
            f"held-out MSE {result.heldout_mse:.3g}"
            + ("" if result.sigma is None else f"; published Sigma diag {_diag(result.sigma)}")
        )


def _diag(sigma) -> list:
    return [round(sigma[i][i], 8) for i in range(3)]


def main(args=None):
    return run_node(Trainer, "trainer", args, params=PARAMS, doc=__doc__)

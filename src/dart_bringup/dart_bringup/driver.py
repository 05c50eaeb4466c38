"""The driver of a launched graph (collect, the experiment's phases), on the shared probes.

Driver     runs episodes of a launched graph: waits for it to connect (the teleop's labels
           too: its status's `listeners`), resets, waits for the recorder to close what it
           recorded, retrains through the trainer node
run_graph  starts a graph and yields its Driver; stops every node on the way out
"""

import contextlib
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from dart_bringup.launch import Graph
from dart_bringup.probe import RECORDED, EpisodeProbe
from dart_interface import names, qos
from dart_interface.manifest import ManifestError, read_manifest
from dart_interface.messages import sigma_to_msg
from dart_interface.status import EpisodeStatus, TeleopStatus, TrainerStatus

__all__ = ["Driver", "run_graph"]


class Driver(EpisodeProbe):
    """Runs episodes through a launched graph (collect, the experiment's phases).

    Publishes the session's Sigma latched on dart/sigma, as a user (or the trainer) would:
    the injector applies it and the recorder writes it at the start of every bag.
    """

    period = 0.05

    def __init__(self, context, graph, name: str = "driver"):
        super().__init__(context, name, graph=graph)
        self.sigma_pub = self.node.create_publisher(Float64MultiArray, names.SIGMA, qos.LATCHED_QOS)
        self.trainer = TrainerStatus()  # the trainer's latest dart/trainer/status
        self.subscribe(DiagnosticStatus, names.TRAINER_STATUS, self._trainer, qos.LATCHED_QOS)
        self.train_client = self.node.create_client(Trigger, names.TRAIN)
        self.teleop = None  # the teleop's latest dart/teleop/status
        self.subscribe(DiagnosticStatus, names.TELEOP_STATUS, self._teleop, qos.LATCHED_QOS)

    def _trainer(self, msg) -> None:
        self.trainer = TrainerStatus.from_msg(msg)

    def _teleop(self, msg) -> None:
        self.teleop = TeleopStatus.from_msg(msg)

    def publish_sigma(self, sigma) -> None:
        self.sigma_pub.publish(sigma_to_msg(np.reshape(sigma, (3, 3))))

    def wait_ready(
        self, image_listeners: int = 1, recorded=RECORDED, trainer=False, label_listeners=0
    ) -> None:
        """Until the graph is connected, as this driver sees it and as the recorder does.

        `image_listeners`: nodes that must hear the camera before the first reset (the
        recorder, and the policy where there is one); `trainer`: wait for its train service;
        `label_listeners`: subscriptions the teleop's label writer must have matched itself
        (its status's `listeners`; graphs.label_listeners), else the first labels of episode
        0 are lost to the injector or the recorder.
        """

        def connected():
            # The recorder (and this driver) listen to hsr/episode; the teleop to the sim.
            return (
                self.reset_client.service_is_ready()
                and self.node.count_subscribers(names.EPISODE) >= 2
                and self.node.count_subscribers(names.OBJECTS) >= 1
                and self.node.count_subscribers(names.EXECUTED_CMD) >= 2
                and self.node.count_subscribers(names.IMAGE) >= image_listeners
                and (not trainer or self.train_client.service_is_ready())
                and (
                    label_listeners == 0
                    or (self.teleop is not None and self.teleop.listeners >= label_listeners)
                )
            )

        self.wait(connected, 60, "the graph to connect")
        self.wait_recorder(recorded, timeout=60)

    def run_episode(self, episode: int, timeout: float) -> EpisodeStatus:
        """Reset and wait for the sim's episode `episode` (its own count, from 0) to end."""
        self.reset()
        return self.wait_done(episode, timeout)

    def wait_closed(self, session_dir: Path, episodes: int, timeout: float = 60.0) -> None:
        """Until the session's manifest holds `episodes` closed (not `recording`) episodes:
        stopping the recorder sooner would cut off what it still has queued."""

        def closed():
            try:
                listed = read_manifest(session_dir).episodes
            except ManifestError:  # not written yet
                return False
            return sum(e.status != "recording" for e in listed) >= episodes

        self.wait(closed, timeout, f"the recorder to close {episodes} episode(s)")

    def retrain(self, policy: str = "/policy", timeout: float = 600.0) -> str:
        """A trainer round now (dart/trainer/train); returns its checkpoint once announced
        and loaded by the `policy` node (its `checkpoint` parameter equals it)."""
        before = self.trainer.round
        try:
            reply = self.call(self.train_client, Trigger.Request(), settle=True)
        except TimeoutError:
            # A lost answer (see GraphProbe.ready) after the round started: its status says so.
            if self.trainer.round <= before:
                raise
            started = f"round {self.trainer.round} (its answer was lost; its status came)"
        else:
            if not reply.success:
                raise RuntimeError(f"{names.TRAIN} refused: {reply.message}")
            started = reply.message

        def ended():
            status = self.trainer
            if status.round > before and status.state == "failed":
                raise RuntimeError(f"the trainer's round {status.round} failed: {status.message}")
            return status.round > before and status.state == "done"

        self.wait(ended, timeout, f"the trainer's {started}")
        checkpoint = self.trainer.checkpoint
        self.wait(
            lambda: self.parameter(policy, "checkpoint") == checkpoint,
            60,
            f"{policy} to load {checkpoint}",
        )
        return checkpoint


@contextlib.contextmanager
def run_graph(specs, *, domain: int, log_dir, stop_first=()):
    """Start `specs` as a Graph on `domain` and yield a Driver of it on an rclpy context of
    its own; on leaving, shut the context down and stop the nodes (`stop_first` in order,
    then the rest, newest first). `driver.graph.stop()` again returns their exit codes."""
    graph = Graph(specs, domain=domain, log_dir=log_dir)
    context = rclpy.Context()
    try:
        rclpy.init(
            context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
        )
        yield Driver(context, graph)
    finally:
        context.try_shutdown()
        graph.stop(first=stop_first)

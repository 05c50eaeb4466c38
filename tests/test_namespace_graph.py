"""Two robots on one domain, each graph moved with `-r __ns:=/robot1` and `/robot2`, collect
in parallel, each with its own recorder, and one `train` run learns from both sessions
(before, training a namespaced session failed with KeyError: '/robot2/hsr/episode')."""

import re
import subprocess

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rosbags.highlevel import AnyReader

from dart_bringup.launch import NodeProcess
from dart_bringup.probe import SimProbe
from dart_interface import names, qos
from dart_interface.manifest import read_manifest
from dart_interface.status import TeleopStatus
from dart_teleop.bag import TYPESTORE
from dart_trainer.checkpoint import load_checkpoint
from dart_trainer.dataset import load_session

pytestmark = pytest.mark.graph
ROBOTS = ("/robot1", "/robot2")
EPISODES = 3
CONTRACT = ("hsr/head_camera/image_raw", "hsr/episode", "dart/supervisor/cmd_vel", "hsr/cmd_vel")


def robot_nodes(namespace: str, data, logs, domain: int, seed: int) -> list[NodeProcess]:
    moved = {"__ns": namespace}
    logs = logs / namespace.strip("/")
    logs.mkdir(parents=True)
    return [
        NodeProcess("dart_teleop", "recorder", {"data_dir": str(data),
                                                "session": namespace.strip("/")},
                    domain=domain, log_dir=logs, remaps=moved),
        # Lockstep: two real-time graphs on 2 loaded cores left a teleop frames behind (15
        # images without a label in one CI run); lockstep answers every one, whatever the load.
        # The writers wait for their readers, matched on their own side, as the product's
        # graphs set it (graphs._matched): the camera for the recorder and the probe (without
        # it the recorder missed 22 of episode 0's 26 images in 1 of 7 runs), the state for
        # the recorder and the teleop, the executed commands for the sim, the recorder and
        # the probe.
        NodeProcess("hsr_sim", "sim", {"autostart": False, "horizon": 25, "seed": seed,
                                       "lockstep": True, "image_width": 64,
                                       "image_height": 48, "wait_for_subscribers": 2,
                                       "wait_for_state_subscribers": 2},
                    domain=domain, log_dir=logs, remaps=moved),
        NodeProcess("dart_teleop", "injector", {"mode": "none", "wait_for_subscribers": 3},
                    domain=domain, log_dir=logs, remaps=moved),
        NodeProcess("dart_teleop", "teleop", {"source": "algorithmic"}, domain=domain,
                    log_dir=logs, remaps=moved),
    ]  # fmt: skip


@pytest.fixture
def robot_contexts(domain):
    """One rclpy context per robot, whose nodes (the probes) live in its namespace."""
    contexts = []
    for namespace in ROBOTS:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain, args=["--ros-args", "-r",
                                                            f"__ns:={namespace}"])  # fmt: skip
        contexts.append(context)
    yield contexts
    for context in contexts:
        context.try_shutdown()


def test_two_namespaced_robots_collect_in_parallel_and_train_together(
    tmp_path, domain, robot_contexts
):
    logs, data = tmp_path / "logs", tmp_path / "data"
    graphs = {ns: robot_nodes(ns, data, logs, domain, seed=3 + 10 * i)
              for i, ns in enumerate(ROBOTS)}  # fmt: skip
    probes = {ns: SimProbe(context) for ns, context in zip(ROBOTS, robot_contexts, strict=True)}
    teleops = {ns: {} for ns in ROBOTS}  # the latest teleop status per robot
    for namespace, probe in probes.items():
        probe.subscribe(DiagnosticStatus, names.TELEOP_STATUS,
                        lambda msg, ns=namespace: teleops[ns].update(
                            status=TeleopStatus.from_msg(msg)), qos.LATCHED_QOS)  # fmt: skip
    try:
        for namespace, probe in probes.items():
            assert probe.node.get_namespace() == namespace
            probe.wait_recorder(topics=tuple(f"{namespace}/{t}" for t in CONTRACT), timeout=60)
            assert probe.spin_until(lambda p=probe: p.hears("hsr/episode"), 30)
            # The teleop's label writer matched with the recorder, the injector and this
            # probe (a SimProbe hears labels too), seen from its own side (what the graphs'
            # driver waits for: label_listeners): the recorder's side alone once let a first
            # label miss the bag (1 image without a label in a fresh-clone CI run), and 2
            # listeners (the injector and this probe) let the first 2 miss it in 1 of 13 runs.
            assert probe.spin_until(
                lambda ns=namespace: (
                    "status" in teleops[ns] and teleops[ns]["status"].listeners >= 3
                ),
                60,
            ), teleops[namespace]
        for k in range(EPISODES):  # both robots run each episode at once
            for probe in probes.values():
                probe.reset()
            for probe in probes.values():
                probe.wait_episode_done(k, timeout=120)
        for namespace, probe in probes.items():
            session = data / namespace.strip("/")
            closed = probe.spin_until(
                lambda s=session: (
                    [e.status for e in read_manifest(s).episodes] == ["complete"] * EPISODES
                ),
                60,
            )
            assert closed, read_manifest(session).episodes
    finally:
        for probe in probes.values():
            probe.destroy()
        codes = {ns: [node.stop() for node in reversed(nodes)] for ns, nodes in graphs.items()}
    assert codes == {ns: [0, 0, 0, 0] for ns in ROBOTS}, {
        ns: [n.log()[-2000:] for n in nodes] for ns, nodes in graphs.items()
    }

    sessions = [data / ns.strip("/") for ns in ROBOTS]
    for namespace, session in zip(ROBOTS, sessions, strict=True):
        # Each robot's bags hold its own topics only, read back by rosbags' own reader.
        with AnyReader([session / "episode_0000"], default_typestore=TYPESTORE) as reader:
            recorded = {c.topic for c in reader.connections}
        assert {f"{namespace}/{t}" for t in CONTRACT} <= recorded
        assert all(t.startswith(f"{namespace}/") for t in recorded), recorded
        dataset = load_session(session)
        assert len(dataset) > 0 and dataset.report.total["images_without_label"] == 0
        assert all(e.unmatched == 0 for e in dataset.report.episodes), dataset.report.summary()

    out = tmp_path / "ckpt"
    run = subprocess.run(
        ["ros2", "run", "dart_trainer", "train", "--sessions", *map(str, sessions),
         "--out", str(out), "--epochs", "1", "--heldout-fraction", "0.34",
         "--val-fraction", "0"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    # 6 episodes of the two robots: round(0.34 * 6) = 2 held out for Sigma_hat, 4 fit.
    assert "Sigma_hat = " in run.stdout and re.search(r"fit on 4 episodes", run.stdout)
    checkpoint = load_checkpoint(out)
    assert checkpoint.config.image_size == (48, 64)  # (height, width)
    assert len(checkpoint.meta["episodes"]) == 4

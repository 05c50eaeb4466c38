"""A whole graph moved with `-r __ns:=/robot2`: it records, and `train` learns from what it
recorded (before, training a namespaced session failed with KeyError: '/robot2/hsr/episode')."""

import subprocess

import pytest
import rclpy
from rosbags.highlevel import AnyReader

from dart_bringup.launch import NodeProcess
from dart_bringup.probe import SimProbe
from dart_interface.manifest import read_manifest
from dart_teleop.bag import TYPESTORE
from dart_trainer.checkpoint import load_checkpoint
from dart_trainer.dataset import load_session

pytestmark = pytest.mark.graph
NAMESPACE = "/robot2"
EPISODES = 3


@pytest.fixture
def robot2_context(domain):
    """An rclpy context whose nodes (the probe) live in /robot2, like the graph's."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, args=["--ros-args", "-r", f"__ns:={NAMESPACE}"])
    yield context
    context.try_shutdown()


def test_a_namespaced_session_records_and_trains(tmp_path, domain, robot2_context):
    logs, data = tmp_path / "logs", tmp_path / "data"
    logs.mkdir()
    moved = {"__ns": NAMESPACE}
    nodes = [
        NodeProcess("dart_teleop", "recorder", {"data_dir": str(data), "session": "r2"},
                    domain=domain, log_dir=logs, remaps=moved),
        NodeProcess("hsr_sim", "sim", {"autostart": False, "horizon": 25, "seed": 3,
                                       "image_width": 64, "image_height": 48},
                    domain=domain, log_dir=logs, remaps=moved),
        NodeProcess("dart_teleop", "injector", {"mode": "none"}, domain=domain, log_dir=logs,
                    remaps=moved),
        NodeProcess("dart_teleop", "teleop", {"source": "algorithmic"}, domain=domain,
                    log_dir=logs, remaps=moved),
    ]  # fmt: skip
    probe = SimProbe(robot2_context)
    try:
        assert probe.node.get_namespace() == NAMESPACE
        contract = ("hsr/head_camera/image_raw", "hsr/episode", "dart/supervisor/cmd_vel",
                    "hsr/cmd_vel")  # fmt: skip
        topics = [f"{NAMESPACE}/{t}" for t in contract]
        probe.wait_recorder(topics=tuple(topics), timeout=60)
        assert probe.spin_until(lambda: probe.hears("hsr/episode"), 30)
        for k in range(EPISODES):
            probe.reset()
            probe.wait_episode_done(k, timeout=120)
        session = data / "r2"
        closed = probe.spin_until(
            lambda: [e.status for e in read_manifest(session).episodes] == ["complete"] * EPISODES,
            60,
        )
        assert closed, read_manifest(session).episodes
    finally:
        probe.destroy()
        codes = [node.stop() for node in reversed(nodes)]
    assert codes == [0, 0, 0, 0], [n.log()[-2000:] for n in nodes]

    # What was recorded is under /robot2, read back by rosbags' own reader.
    with AnyReader([session / "episode_0000"], default_typestore=TYPESTORE) as reader:
        recorded = {c.topic for c in reader.connections}
    assert set(topics) <= recorded and not [t for t in recorded if t.startswith("/hsr/")]
    dataset = load_session(session)
    assert len(dataset) > 0 and dataset.report.total["images_without_label"] == 0
    assert all(e.unmatched == 0 for e in dataset.report.episodes), dataset.report.summary()

    out = tmp_path / "ckpt"
    run = subprocess.run(
        ["ros2", "run", "dart_trainer", "train", "--sessions", str(session), "--out", str(out),
         "--epochs", "1", "--heldout-fraction", "0.34", "--val-fraction", "0"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Sigma_hat = " in run.stdout and "fit on 2 episodes" in run.stdout
    checkpoint = load_checkpoint(out)
    assert checkpoint.config.image_size == (48, 64)  # (height, width)
    assert len(checkpoint.meta["episodes"]) == 2

"""Two robots on one domain, each graph moved with `-r __ns:=/robot1` and `/robot2`, collect
in parallel, each with its own recorder, and one `train` run learns from both sessions
(before, training a namespaced session failed with KeyError: '/robot2/hsr/episode')."""

import contextlib
import re
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from hang_watchdog import descendants  # beside this file: the suite's process-tree walk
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


FASTDDS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
PROFILE = Path(__file__).parents[1] / "src" / "dart_interface" / "dart_interface" / "fastdds.xml"


def udp_only_profile(directory: Path) -> Path:
    """The graph's Fast DDS profile (fastdds.xml) without its shared-memory transport, its
    UDPv4 transport kept to the loopback interface.

    Two robots' graphs starting at once hung this test in 2 of about 12 fresh-clone runs on
    this project's VM kernel (6.18.44-fc): the kernel's hung-task detector showed a recorder's
    unlink and DDS receive threads' path lookups blocked for minutes on one directory's lock
    (README). Those calls are Fast DDS's shared-memory transport at work in /dev/shm, opening
    and cleaning its port and segment files as participants come and go, and a hung unlink
    holds /dev/shm for every later process. This test is about namespaces, not the transport,
    so its nodes talk UDPv4 only; the single-robot graph tests keep shared memory. Under
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (graph_env) a participant gets a shared-memory
    transport of Fast DDS's defaults whatever the profile says (measured: a 0.5 MiB segment and
    two port files in /dev/shm), so these nodes run with SUBNET, 127.0.0.1 as their static peer
    and the interface whitelist here: no packet leaves the host (eth0's counters did not
    move over a run), and the test's own domain keeps other graphs out."""
    ET.register_namespace("", FASTDDS[1:-1])
    tree = ET.parse(PROFILE)
    shm = [d for d in tree.iter(f"{FASTDDS}transport_descriptor")
           if d.findtext(f"{FASTDDS}type") == "SHM"]  # fmt: skip
    assert len(shm) == 1, "fastdds.xml: expected one SHM transport descriptor"
    shm_id = shm[0].findtext(f"{FASTDDS}transport_id")
    for parent in list(tree.iter()):
        for child in list(parent):
            if child is shm[0] or (child.tag == f"{FASTDDS}transport_id"
                                   and child.text == shm_id):  # fmt: skip
                parent.remove(child)
    udp = next(d for d in tree.iter(f"{FASTDDS}transport_descriptor")
               if d.findtext(f"{FASTDDS}type") == "UDPv4")  # fmt: skip
    allowed = ET.SubElement(udp, f"{FASTDDS}interfaceWhiteList")
    ET.SubElement(allowed, f"{FASTDDS}address").text = "127.0.0.1"
    path = directory / "fastdds_udp_only.xml"
    tree.write(path, xml_declaration=True, encoding="UTF-8")
    return path


def shared_memory_files(pid: int) -> set[str]:
    """The Fast DDS files in /dev/shm that process `pid` and its descendants have mapped."""
    mapped = set()
    for member in {pid} | descendants(pid):
        with contextlib.suppress(OSError), open(f"/proc/{member}/maps") as maps:  # ended
            mapped |= {line.split()[-1] for line in maps if "/dev/shm/fastrtps" in line}
    return mapped


def robot_nodes(namespace: str, data, logs, domain: int, seed: int, env: dict
                ) -> list[NodeProcess]:  # fmt: skip
    moved = {"__ns": namespace}
    logs = logs / namespace.strip("/")
    logs.mkdir(parents=True)
    return [
        NodeProcess("dart_teleop", "recorder", {"data_dir": str(data),
                                                "session": namespace.strip("/")},
                    domain=domain, log_dir=logs, remaps=moved, env=env),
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
                    domain=domain, log_dir=logs, remaps=moved, env=env),
        NodeProcess("dart_teleop", "injector", {"mode": "none", "wait_for_subscribers": 3},
                    domain=domain, log_dir=logs, remaps=moved, env=env),
        NodeProcess("dart_teleop", "teleop", {"source": "algorithmic"}, domain=domain,
                    log_dir=logs, remaps=moved, env=env),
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
    env = {
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(udp_only_profile(tmp_path)),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "ROS_STATIC_PEERS": "127.0.0.1",
    }
    graphs = {ns: robot_nodes(ns, data, logs, domain, seed=3 + 10 * i, env=env)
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
        for namespace, nodes in graphs.items():  # no node has a file in /dev/shm mapped
            assert {n.name: shared_memory_files(n.pid) for n in nodes} == {
                n.name: set() for n in nodes}, namespace  # fmt: skip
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

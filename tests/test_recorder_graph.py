"""Collection sessions over real DDS, read back with rosbags' AnyReader (not our reader)."""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Image
from stats import assert_covariance
from std_srvs.srv import SetBool, Trigger

from dart_bringup.driver import run_graph
from dart_bringup.graphs import (
    STOP_FIRST,
    SessionSpec,
    collection_graph,
    dagger_nodes,
    evaluation_graph,
    label_listeners,
    session_graph,
)
from dart_bringup.launch import NodeProcess, free_domain, ros_args
from dart_bringup.probe import SimProbe
from dart_interface import names, qos
from dart_interface.manifest import read_manifest
from dart_interface.status import RecorderStatus, TeleopStatus
from dart_teleop.bag import TYPESTORE

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
SIGMA = np.diag([9e-4, 4e-4, 9e-4])


def read_episode(path: Path) -> dict:
    by_topic = {}
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for conn, _, data in reader.messages():
            by_topic.setdefault(conn.topic, []).append(reader.deserialize(data, conn.msgtype))
    return by_topic


def stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def action(msg) -> np.ndarray:
    return np.array([msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z])


def run_recorder(params: dict, *args: str, cwd=None) -> subprocess.CompletedProcess:
    command = ["ros2", "run", "dart_teleop", "recorder", *args, *ros_args(params)]
    return subprocess.run(command, capture_output=True, text=True, timeout=60, cwd=cwd)


def recording_graph(recorder: dict, sim: dict, *, domain, log_dir) -> list[NodeProcess]:
    """Recorder, sim (no autostart) and a pass-through injector; the test is the teleop."""
    return [
        NodeProcess("dart_teleop", "recorder", recorder, domain=domain, log_dir=log_dir),
        NodeProcess("hsr_sim", "sim", {"autostart": False, **sim}, domain=domain, log_dir=log_dir),
        NodeProcess("dart_teleop", "injector", {"mode": "none"}, domain=domain, log_dir=log_dir),
    ]


def test_gaussian_session_through_the_launcher(tmp_path):
    session = tmp_path / "data" / "gauss"
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "launch_scripts" / "collect.py"),
            "--episodes",
            "3",
            "--mode",
            "gaussian",
            "--sigma",
            *map(str, SIGMA.ravel()),
            "--seed",
            "20",
            # Limits far above the expert's 0.2: nothing is clipped, so the noise is exactly Sigma.
            "--max-linear",
            "1.5",
            "--max-angular",
            "1.5",
            "--data-dir",
            str(tmp_path / "data"),
            "--session",
            "gauss",
        ],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "episode 3 of 3" in run.stdout and "the recorder closed 3 episodes" in run.stdout
    manifest = json.loads((session / "manifest.json").read_text())
    assert [e["status"] for e in manifest["episodes"]] == ["complete"] * 3
    assert [e["seed"] for e in manifest["episodes"]] == [20, 21, 22]
    errors = []
    for entry in manifest["episodes"]:
        bag = read_episode(session / entry["dir"])
        assert {t: len(m) for t, m in bag.items()} == entry["counts"]
        assert entry["mode"] == "gaussian" and np.allclose(entry["sigma"], SIGMA.ravel())
        np.testing.assert_allclose(bag["/dart/sigma"][0].data, SIGMA.ravel())
        images = {stamp(m) for m in bag["/hsr/head_camera/image_raw"]}
        labels = {stamp(m): action(m) for m in bag["/dart/supervisor/cmd_vel"]}
        executed = {stamp(m): action(m) for m in bag["/hsr/cmd_vel"]}
        status = [{kv.key: kv.value for kv in m.values} for m in bag["/hsr/episode"]]
        terminal = int(status[-1]["stamp"])
        assert status[-1]["done"] == "true" and int(status[-1]["step"]) == entry["steps"]
        # Every image but the terminal one has a label and an executed command, same stamp.
        assert images - {terminal} <= set(labels) & set(executed)
        assert set(labels) <= images and set(executed) <= images
        assert len(images) == entry["steps"] + 1
        assert not any(entry["unmatched"].values())
        errors += [executed[s] - labels[s] for s in labels if s in executed and labels[s].any()]
    errors = np.array(errors)
    assert len(errors) > 60
    assert_covariance(errors, SIGMA)


def test_sigkilled_recorder_keeps_closed_episodes_and_the_open_one_is_repaired(
    domain, ros_context, tmp_path
):
    data = tmp_path / "data"
    params = {"data_dir": str(data), "session": "s", "flush_period": 0.1}
    # The sim holds each first observation until the recorder and the probe are matched on
    # its side: the recorder's own view can come first (a loaded run lost one image of 21).
    sim = {"seed": 30, "horizon": 400, "wait_for_subscribers": 2}
    nodes = recording_graph(params, sim, domain=domain, log_dir=tmp_path)
    probe = SimProbe(ros_context)
    try:
        drive = probe.drive_recording()
        probe.reset()  # episode 0: no teleop, so the sim waits; feed it from the probe below
        probe.feed_labels(drive, steps=20)
        probe.reset()  # episode 1 supersedes 0, which is closed after close_grace
        probe.feed_labels(drive, steps=30)
        manifest = data / "s" / "manifest.json"
        assert probe.spin_until(  # episode 0 closed; episode 1 flushed (every 0.1 s) since
            lambda: json.loads(manifest.read_text())["episodes"][0]["status"] == "complete", 10
        )
        time.sleep(0.3)
        recorder = nodes[0]
        os.kill(recorder.process.pid, signal.SIGKILL)
        recorder.process.wait()
    finally:
        probe.destroy()
        for node in nodes:
            node.stop()
    session = data / "s"
    manifest = json.loads((session / "manifest.json").read_text())
    assert [e["status"] for e in manifest["episodes"]] == ["complete", "recording"]
    first, record = read_episode(session / "episode_0000"), manifest["episodes"][0]
    images = first["/hsr/head_camera/image_raw"]
    assert len(images) == record["counts"]["/hsr/head_camera/image_raw"] == record["steps"] + 1
    assert record["steps"] >= 15
    repair = subprocess.run(
        ["ros2", "run", "dart_teleop", "recorder", "--repair", str(session)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert repair.returncode == 0, repair.stderr
    entry = json.loads((session / "manifest.json").read_text())["episodes"][1]
    assert entry["status"] == "repaired", entry
    second = read_episode(session / "episode_0001")
    images = second["/hsr/head_camera/image_raw"]
    assert 10 <= len(images) <= 31 and entry["counts"]["/hsr/head_camera/image_raw"] == len(images)
    assert [stamp(m) for m in images] == sorted(stamp(m) for m in images)
    assert (session / "broken" / "episode_0001").is_dir()


def test_pause_discard_and_refusals(domain, ros_context, tmp_path):
    data = tmp_path / "data"
    (data / "taken").mkdir(parents=True)
    refused = run_recorder({"data_dir": str(data), "session": "taken"})
    assert refused.returncode == 2 and "exists already; not overwriting" in refused.stderr
    assert "pass -p resume:=true to continue it, or choose another session" in refused.stderr
    refused = run_recorder({"data_dir": str(data), "session": "taken", "resume": True})
    assert refused.returncode == 2 and "resume: " in refused.stderr
    assert "taken/manifest.json: no such manifest" in refused.stderr
    refused = run_recorder({"data_dir": str(data), "session": "nope", "resume": True})
    assert refused.returncode == 2 and "resume: no session" in refused.stderr
    assert not (data / "nope").exists()
    helped = run_recorder({}, "--help", cwd=tmp_path / "data" / "taken")
    assert (
        helped.returncode == 0
        and "resume" in helped.stdout
        and "usage: recorder" in (helped.stdout)
    )
    assert list((data / "taken").iterdir()) == []  # --help starts no session
    full = run_recorder({"data_dir": str(data), "session": "x", "min_free_mb": 10**9})
    assert full.returncode == 2 and "below min_free_mb=1000000000" in full.stderr
    assert not (data / "x").exists()

    params = {"data_dir": str(data), "session": "s", "storage": "sqlite3"}
    nodes = recording_graph(params, {"seed": 40}, domain=domain, log_dir=tmp_path)
    probe = SimProbe(ros_context)
    try:
        pause = probe.node.create_client(SetBool, "dart/recorder/pause")
        discard = probe.node.create_client(Trigger, "dart/recorder/discard")
        assert probe.spin_until(lambda: pause.service_is_ready() and discard.service_is_ready(), 30)
        drive = probe.drive_recording()
        probe.reset()
        probe.feed_labels(drive, steps=5)
        assert probe.call(pause, SetBool.Request(data=True)).message == "paused"
        probe.feed_labels(drive, steps=5)
        assert probe.call(pause, SetBool.Request(data=False)).message == "recording"
        probe.feed_labels(drive, steps=5)
        probe.reset()
        probe.feed_labels(drive, steps=3)
        manifest = data / "s" / "manifest.json"
        assert probe.spin_until(  # the recorder has opened episode 1: it is the current one
            lambda: len(json.loads(manifest.read_text())["episodes"]) == 2, 10
        )
        reply = probe.call(discard, Trigger.Request())
        assert reply.success and reply.message == "moved to discarded/episode_0001"
    finally:
        probe.destroy()
        codes = [node.stop() for node in nodes]
    assert codes == [0, 0, 0], [n.log() for n in nodes]
    episodes = json.loads((data / "s" / "manifest.json").read_text())["episodes"]
    assert [e["status"] for e in episodes] == ["complete", "discarded"]
    images = read_episode(data / "s" / "episode_0000")["/hsr/head_camera/image_raw"]
    paused = episodes[0]["paused"].get("/hsr/head_camera/image_raw", 0)
    # About 16 observations (the start and ~15 steps), about 5 of them while paused: each of
    # them either written or counted as paused.
    assert len(images) + paused == episodes[0]["steps"] + 1 and len(images) >= 5 and paused >= 1
    assert (data / "s" / "discarded" / "episode_0001" / "metadata.yaml").is_file()


def test_recording_stops_cleanly_when_disk_space_runs_low(domain, ros_context, tmp_path):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    data = tmp_path / "data"
    params = {"data_dir": str(data), "session": "s"}
    nodes = recording_graph(params, {"seed": 50}, domain=domain, log_dir=tmp_path)
    probe = SimProbe(ros_context)
    try:
        drive = probe.drive_recording()
        probe.reset()
        probe.feed_labels(drive, steps=10)
        # The real free-space check, with the threshold raised above what the disk has.
        setter = probe.node.create_client(SetParameters, "recorder/set_parameters")
        huge = Parameter("min_free_mb", value=10**9).to_parameter_msg()
        assert probe.call(setter, SetParameters.Request(parameters=[huge])).results[0].successful
        assert nodes[0].wait_for_log("recording stopped: disk space low", timeout=10)
        assert probe.spin_until(lambda: probe.recorder_message.startswith("disk space low"), 10)
        probe.feed_labels(drive, steps=5)  # not recorded any more; the node stays up
        assert nodes[0].alive()
    finally:
        probe.destroy()
        codes = [node.stop() for node in nodes]
    assert codes == [0, 0, 0]
    manifest = json.loads((data / "s" / "manifest.json").read_text())
    assert manifest["stopped"].startswith("disk space low")
    (entry,) = manifest["episodes"]
    assert entry["status"] == "complete" and "recording stopped" in entry["note"]
    images = read_episode(data / "s" / "episode_0000")["/hsr/head_camera/image_raw"]
    # What reached the recorder before the stop is whole and readable.
    assert len(images) == entry["counts"]["/hsr/head_camera/image_raw"] >= 1


def stop_all(probe, nodes) -> None:
    probe.destroy()
    for node in nodes:
        node.stop()


def only_episode(session: Path) -> dict:
    """The manifest record of a session's one episode, which closed cleanly."""
    (entry,) = json.loads((session / "manifest.json").read_text())["episodes"]
    assert entry["status"] == "complete", entry
    return entry


def test_sigterm_closes_the_open_bag_cleanly(domain, ros_context, tmp_path):
    data = tmp_path / "data"
    params = {"data_dir": str(data), "session": "s"}
    nodes = recording_graph(params, {"seed": 80}, domain=domain, log_dir=tmp_path)
    probe = SimProbe(ros_context)
    try:
        drive = probe.drive_recording()
        probe.reset()
        probe.feed_labels(drive, steps=8)
        recorder = nodes[0].process
        os.kill(recorder.pid, signal.SIGTERM)  # mid-episode
        assert recorder.wait(timeout=20) == 0, nodes[0].log()
    finally:
        stop_all(probe, nodes)
    entry = only_episode(data / "s")
    assert (data / "s" / "episode_0000" / "metadata.yaml").is_file()
    images = read_episode(data / "s" / "episode_0000")["/hsr/head_camera/image_raw"]
    # What reached the recorder before the signal (test_a_stop_records_what_was_delivered...).
    assert len(images) == entry["counts"]["/hsr/head_camera/image_raw"] >= 1


def test_a_stop_records_what_was_delivered_before_it(domain, ros_context, tmp_path):
    """The recorder is stopped (SIGSTOP: a process starved of CPU) for 8 steps of an episode,
    so their messages wait for it in the middleware; it gets SIGTERM, then runs again. Before
    it goes it takes in and writes all of them (run_node's drain), not only those it happened
    to have taken when the signal came."""
    data = tmp_path / "data"
    nodes = recording_graph({"data_dir": str(data), "session": "s"}, {"seed": 81},
                            domain=domain, log_dir=tmp_path)  # fmt: skip
    probe = SimProbe(ros_context)
    try:
        drive = probe.drive_recording()
        probe.reset()
        probe.feed_labels(drive, steps=2)
        before = max(probe.images)  # the last observation out before the stall
        os.killpg(nodes[0].pid, signal.SIGSTOP)
        try:
            probe.feed_labels(drive, steps=8)
            probe.wait_next_observation()
            probe.spin_for(0.5)  # the last step's messages are in flight to the recorder too
            os.kill(nodes[0].pid, signal.SIGTERM)
        finally:
            os.killpg(nodes[0].pid, signal.SIGCONT)
        assert nodes[0].process.wait(timeout=30) == 0, nodes[0].log()
        assert nodes[0].wait_for_log("while draining after the stop signal"), nodes[0].log()
        # The observations sent while the recorder was stopped (the earlier ones can be lost
        # to the start-up race every test of this file allows for: sent before its reader
        # matched the sim's writer; CI lost the reset's once).
        stalled = sorted(sec * 10**9 + nanosec for sec, nanosec in probe.images
                         if (sec, nanosec) > before)  # fmt: skip
    finally:
        stop_all(probe, nodes)
    entry = only_episode(data / "s")
    bag = read_episode(data / "s" / "episode_0000")
    images = {stamp(m) for m in bag["/hsr/head_camera/image_raw"]}
    assert len(stalled) >= 8 and set(stalled) <= images, (len(images), stalled)
    labels = {stamp(m) for m in bag["/dart/supervisor/cmd_vel"]}
    assert set(stalled[:-1]) <= labels  # every one answered but the last
    assert entry["counts"]["/hsr/head_camera/image_raw"] == len(images)


def test_more_cameras_are_recorded_beside_the_head_camera(domain, ros_context, tmp_path):
    """`cameras:=[hsr/hand_camera]`: a second camera (here the test relays the sim's head
    image, flipped, with the observation's stamp, as a sim with two cameras publishes them)
    is recorded into the same episode bags, one image per observation, and counted."""
    data = tmp_path / "data"
    params = {"data_dir": str(data), "session": "s", "cameras": ["hsr/hand_camera"]}
    nodes = recording_graph(params, {"seed": 81}, domain=domain, log_dir=tmp_path)
    probe = SimProbe(ros_context)
    hand = probe.node.create_publisher(Image, "hsr/hand_camera/image_raw", qos.LOCKSTEP_QOS)

    def relay(msg: Image) -> None:
        rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)
        msg.data = rows[::-1].tobytes()
        hand.publish(msg)

    probe.node.create_subscription(Image, names.IMAGE, relay, qos.LOCKSTEP_QOS)
    try:
        drive = probe.drive_recording()
        probe.wait_recorder(topics=(names.IMAGE, names.EPISODE, "hsr/hand_camera/image_raw"))
        probe.reset()
        probe.feed_labels(drive, steps=6)
        # The last step's observation, and its relayed image, reach the recorder: on a loaded
        # machine the sim can take longer than a fixed wait to publish it (a CI run's bag
        # once had 6 head images of 7).
        probe.wait_next_observation()
        probe.spin_for(0.5)
    finally:
        probe.destroy()
        codes = [node.stop() for node in nodes]
    assert codes == [0, 0, 0], [n.log() for n in nodes]
    (entry,) = json.loads((data / "s" / "manifest.json").read_text())["episodes"]
    bag = read_episode(data / "s" / "episode_0000")
    head, hand_images = bag["/hsr/head_camera/image_raw"], bag["/hsr/hand_camera/image_raw"]
    assert len(head) >= 7 and [stamp(m) for m in hand_images] == [stamp(m) for m in head]
    for a, b in zip(head, hand_images, strict=True):
        rows = np.asarray(a.data).reshape(a.height, a.step)
        assert np.array_equal(np.asarray(b.data).reshape(b.height, b.step), rows[::-1])
    assert entry["counts"]["/hsr/hand_camera/image_raw"] == len(head)


def test_recorder_status_counts_the_publishers_it_is_matched_with(domain, ros_context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import TwistStamped

    from dart_interface.qos import LATCHED_QOS

    params = {"data_dir": str(tmp_path / "data"), "session": "s"}
    recorder = NodeProcess("dart_teleop", "recorder", params, domain=domain, log_dir=tmp_path)
    probe = SimProbe(ros_context)
    latest = {}
    latched = LATCHED_QOS
    probe.node.create_subscription(
        DiagnosticStatus,
        "dart/recorder/status",
        lambda msg: latest.update(RecorderStatus.from_msg(msg).matched),
        latched,
    )
    label = "/dart/supervisor/cmd_vel"
    try:
        assert probe.spin_until(lambda: label in latest, 30), recorder.log()
        assert latest[label] == 0 and latest["/hsr/head_camera/image_raw"] == 0
        publisher = probe.node.create_publisher(TwistStamped, "dart/supervisor/cmd_vel", 10)
        assert probe.spin_until(lambda: latest[label] == 1, 30), latest
        probe.node.destroy_publisher(publisher)
        assert probe.spin_until(lambda: latest[label] == 0, 30), latest
        assert latest["/hsr/cmd_vel"] == 0
    finally:
        probe.destroy()
        assert recorder.stop() == 0, recorder.log()


def test_a_resumed_session_numbers_its_episodes_on(domain, ros_context, tmp_path):
    data = tmp_path / "data"
    manifest = data / "s" / "manifest.json"
    for run in range(2):  # record one episode, stop everything, resume and record one more
        recorder = {"data_dir": str(data), "session": "s", "resume": run > 0}
        # The recorder reports the sim's publishers matched on its side; the sim's camera
        # writer may match it (and the probe) later: wait for that too, or images are lost.
        sim = {"seed": 70 + run, "horizon": 6, "wait_for_subscribers": 2}
        (tmp_path / f"{run}").mkdir()
        nodes = recording_graph(recorder, sim, domain=domain, log_dir=tmp_path / f"{run}")
        probe = SimProbe(ros_context)
        try:
            drive = probe.drive_recording()
            probe.reset()
            probe.feed_labels(drive, steps=6)
            probe.wait_done(0)  # the sim numbers its episodes from 0 in either run
            assert probe.spin_until(
                lambda n=run: (
                    [e["status"] for e in json.loads(manifest.read_text())["episodes"]]
                    == ["complete"] * (n + 1)
                ),
                20,
            ), [node.log() for node in nodes]
        finally:
            probe.destroy()
            codes = [node.stop() for node in nodes]
        assert codes == [0, 0, 0], [node.log() for node in nodes]
    assert "resuming" in (tmp_path / "1" / "recorder.log").read_text()
    episodes = json.loads(manifest.read_text())["episodes"]
    assert [(e["episode"], e["dir"], e["seed"]) for e in episodes] == [
        (0, "episode_0000", 70), (1, "episode_0001", 71)
    ]  # fmt: skip
    for entry in episodes:
        bag = read_episode(data / "s" / entry["dir"])
        assert {t: len(m) for t, m in bag.items()} == entry["counts"]
        assert len(bag["/hsr/head_camera/image_raw"]) == entry["steps"] + 1 == 7


def test_an_injector_found_after_the_episode_opened_still_gives_its_sigma(
    domain, ros_context, tmp_path
):
    """Episode 0 opens before the recorder knows any injector (as in a graph whose first
    reset comes before discovery matched the injector's parameter service): the injector
    that comes later is asked, and its mode and Sigma go into episode 0's record."""
    data, flat = tmp_path / "data", [float(v) for v in SIGMA.ravel()]
    manifest = data / "s" / "manifest.json"
    recorder = NodeProcess("dart_teleop", "recorder", {"data_dir": str(data), "session": "s"},
                           domain=domain, log_dir=tmp_path)  # fmt: skip
    sim = NodeProcess("hsr_sim", "sim", {"autostart": False, "seed": 41}, domain=domain,
                      log_dir=tmp_path)  # fmt: skip
    nodes, probe = [recorder, sim], SimProbe(ros_context)

    def episode0():
        episodes = json.loads(manifest.read_text())["episodes"] if manifest.exists() else []
        return episodes[0] if episodes else None

    try:
        probe.wait_recorder(timeout=60)
        probe.reset()
        probe.wait(lambda: episode0() is not None, 20, "episode 0 to open")
        probe.spin_for(1.0)  # asked again every flush period: still nobody to answer
        assert (episode0()["mode"], episode0()["sigma"]) == ("unknown", None)
        nodes.append(NodeProcess("dart_teleop", "injector", {"mode": "gaussian", "sigma": flat},
                                 domain=domain, log_dir=tmp_path))  # fmt: skip
        probe.wait(lambda: episode0()["mode"] == "gaussian", 60, "the injector's answer")
        assert episode0()["sigma"] == flat and episode0()["status"] == "recording"
    finally:
        probe.destroy()
        codes = [node.stop() for node in reversed(nodes)]
    assert codes == [0, 0, 0], [node.log() for node in nodes]
    closed = read_manifest(data / "s").episodes[0]  # closed at shut-down, the answer kept
    assert (closed.mode, closed.sigma, closed.status) == ("gaussian", flat, "complete")


def test_a_question_the_dead_injector_never_answered_goes_to_its_successor(
    domain, ros_context, tmp_path
):
    """The injector is stopped (SIGSTOP) when episode 0 opens, so the recorder's question
    waits in a process that is then SIGKILLed: that answer never comes. The recorder gives up
    on it after INJECTOR_ANSWER_TIMEOUT and asks again, and the injector started in its
    place answers: its Sigma, not the dead one's, goes into episode 0's record."""
    data, manifest = tmp_path / "data", tmp_path / "data" / "s" / "manifest.json"
    dead, alive = ([float(v) for v in (s * SIGMA).ravel()] for s in (1.0, 2.0))
    injector = {"mode": "gaussian"}
    nodes = [
        NodeProcess("dart_teleop", "recorder", {"data_dir": str(data), "session": "s"},
                    domain=domain, log_dir=tmp_path),
        NodeProcess("hsr_sim", "sim", {"autostart": False, "seed": 42}, domain=domain,
                    log_dir=tmp_path),
        NodeProcess("dart_teleop", "injector", {**injector, "sigma": dead}, domain=domain,
                    log_dir=tmp_path),
    ]  # fmt: skip
    probe = SimProbe(ros_context)

    def episode0():
        episodes = json.loads(manifest.read_text())["episodes"] if manifest.exists() else []
        return episodes[0] if episodes else None

    def injector_service():
        return "/injector/get_parameters" in dict(probe.node.get_service_names_and_types())

    try:
        probe.wait_recorder(timeout=60)
        probe.wait(injector_service, 60, "the injector's parameter service")
        probe.spin_for(2.0)  # the recorder has matched it too
        os.killpg(nodes[2].pid, signal.SIGSTOP)
        probe.reset()
        probe.wait(lambda: episode0() is not None, 20, "episode 0 to open")
        probe.spin_for(1.0)  # asked (every flush period), never answered
        os.killpg(nodes[2].pid, signal.SIGKILL)
        assert nodes[2].process.wait(10) == -signal.SIGKILL
        assert (episode0()["mode"], episode0()["sigma"]) == ("unknown", None)
        nodes.append(NodeProcess("dart_teleop", "injector", {**injector, "sigma": alive},
                                 domain=domain, log_dir=tmp_path, append=True))  # fmt: skip
        probe.wait(lambda: episode0()["mode"] == "gaussian", 60, "the new injector's answer")
        assert episode0()["sigma"] == alive and episode0()["status"] == "recording"
    finally:
        probe.destroy()
        codes = [node.stop() for node in reversed(nodes)]
    assert codes == [0, -signal.SIGKILL, 0, 0], [node.log() for node in nodes]


def test_the_first_observation_waits_for_the_sims_own_matches(domain, ros_context, tmp_path):
    params = {"lockstep": True, "autostart": True, "wait_for_subscribers": 2,
              "image_width": 32, "image_height": 32}  # fmt: skip
    with NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path):
        probe = SimProbe(ros_context)  # one camera subscription: not enough
        try:
            probe.wait(lambda: probe.hears(names.IMAGE), 60, "the sim's camera")
            probe.spin_for(2.0)
            assert probe.statuses == {} and probe.images == {}
            probe.node.create_subscription(Image, names.IMAGE, lambda _: None, qos.SENSOR_QOS)
            probe.wait(lambda: 0 in probe.statuses, 30, "the first observation")
            assert probe.statuses[0].step == 0
            probe.wait(lambda: probe.images, 30, "its image")
        finally:
            probe.destroy()


# --- start-up races: the graphs wait for their own subscriptions (issue 12) -----------------
def waits(specs) -> dict:
    return {s.executable: s.params.get("wait_for_subscribers") for s in specs
            if s.executable in ("sim", "injector", "policy")}  # fmt: skip


def test_every_graph_builder_counts_its_own_listeners(tmp_path):
    session = SessionSpec(tmp_path, "s")
    plain = {"seed": 0, "horizon": 5, "injector": {"mode": "none"}}
    # The camera: the recorder (and each policy, the console); hsr/cmd_vel: sim and recorder.
    assert waits(collection_graph(session, **plain)) == {"sim": 1, "injector": 2}
    trainer = {"sessions": ["x"], "out_dir": str(tmp_path)}
    dagger = collection_graph(session, **plain, extra=dagger_nodes("c", trainer))
    # The policy's output: in DAgger dart/robot/cmd_vel (the recorder, and the injector once
    # it mixes); in evaluation hsr/cmd_vel (the sim and the recorder).
    assert waits(dagger) == {"sim": 2, "injector": 2, "policy": 1}
    mixing = {**plain, "injector": {"mode": "dagger"}}
    assert waits(collection_graph(session, **mixing, extra=dagger_nodes("c")))["policy"] == 2
    evaluation = evaluation_graph(session, seed=0, horizon=5, checkpoint="c")
    assert waits(evaluation) == {"sim": 2, "policy": 2}
    human = {"source": "console", "source_params": {}, "injector": {"mode": "none"}}
    console = session_graph(session, **human, sim={}, console={"port": 0}, respawn=(1.0, 2))
    assert waits(console) == {"sim": 2, "injector": 3}
    assert waits(session_graph(session, **human, sim={"wait_for_subscribers": 0})) == {
        "sim": 0, "injector": 2}  # the caller's value wins  # fmt: skip
    # The labels: injector and recorder (and the console); in evaluation the recorder and the
    # sim, which steps only once a state is labelled.
    assert label_listeners(dagger) == 2 and label_listeners(console) == 3
    assert label_listeners(evaluation) == 2
    assert [s.params.get("lockstep_labels") for s in evaluation if s.executable == "sim"] == [True]
    assert not any(s.params.get("lockstep_labels") for s in dagger)

    # The sim's state (joint_states, objects): the recorder, and a teleop whose source labels
    # from it; the console's person does not.
    def state(specs):
        return next(s.params["wait_for_state_subscribers"] for s in specs if s.executable == "sim")

    assert state(collection_graph(session, **plain)) == 2 and state(evaluation) == 2
    simulated = {**plain, "source": "simulated"}
    assert state(collection_graph(session, **simulated)) == 2 and state(console) == 1


def test_the_first_observation_waits_for_the_state_readers_too(domain, ros_context, tmp_path):
    """An evaluation's labeller (the algorithmic source) reads joint_states and objects: the
    first observation waits until each of those publishers has matched it too."""
    params = {"lockstep": True, "autostart": True, "wait_for_state_subscribers": 1,
              "image_width": 32, "image_height": 32}  # fmt: skip
    with NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path):
        probe = SimProbe(ros_context)  # reads joint_states, not objects: held
        try:
            probe.wait(lambda: probe.hears(names.IMAGE), 60, "the sim's camera")
            probe.spin_for(2.0)
            assert probe.statuses == {} and probe.images == {}
            probe.node.create_subscription(PoseArray, names.OBJECTS, lambda _: None, 10)
            probe.wait(lambda: 0 in probe.statuses, 30, "the first observation")
            assert probe.statuses[0].step == 0
        finally:
            probe.destroy()


def collect_one(tmp_path, name: str, sim_wait: int | None = None):
    """One episode of a collection graph started recorder last (the worst order), reset as
    soon as the sim serves hsr/reset and the teleop's label writer has matched the injector
    and the recorder (its status's `listeners`; the sim and the injector wait for their own
    matches themselves): (its final status, its manifest entry, the log dir)."""
    session = SessionSpec(tmp_path / "data", name)
    specs = collection_graph(session, seed=21, horizon=25, injector={"mode": "none"})
    specs = specs[1:] + specs[:1]
    if sim_wait is not None:
        specs = [s if s.executable != "sim" else
                 with_params(s, wait_for_subscribers=sim_wait) for s in specs]  # fmt: skip
    logs = tmp_path / "logs" / name
    with (
        free_domain() as domain,
        run_graph(specs, domain=domain, log_dir=logs, stop_first=STOP_FIRST) as driver,
    ):
        teleop = []
        driver.subscribe(DiagnosticStatus, names.TELEOP_STATUS,
                         lambda msg: teleop.append(TeleopStatus.from_msg(msg)),
                         qos.LATCHED_QOS)  # fmt: skip
        driver.wait(lambda: driver.reset_client.service_is_ready() and teleop
                    and teleop[-1].listeners >= label_listeners(specs), 60,
                    "hsr/reset and the teleop's label listeners")  # fmt: skip
        status = driver.run_episode(0, 120)
        driver.wait_closed(session.dir, 1)
    return status, read_manifest(session.dir).episodes[0], logs


def with_params(spec, **params):
    return replace(spec, params={**spec.params, **params})


def test_a_collection_graph_records_its_first_episode_from_the_first_step(tmp_path):
    status, entry, logs = collect_one(tmp_path, "c")
    assert status.done and status.step == 25
    bag = read_episode(tmp_path / "data" / "c" / entry.dir)
    images = sorted(stamp(m) for m in bag["/hsr/head_camera/image_raw"])
    labels = sorted(stamp(m) for m in bag["/dart/supervisor/cmd_vel"])
    executed = sorted(stamp(m) for m in bag["/hsr/cmd_vel"])
    # The start race (issue 12): the first observation waits until the sim's camera writer
    # has matched the recorder, the first command until the injector's has matched sim and
    # recorder, the reset until the teleop's label writer has matched injector and recorder.
    first = status.start_stamp
    assert images[0] == labels[0] == executed[0] == first, (images[:3], labels[:3], first)
    # Every observation (the terminal one too) answered, each command recorded.
    assert len(labels) == len(executed) == 26 and labels == executed
    # Every image too: the lockstep sim's camera writer keeps each image until the recorder
    # has acknowledged it, however far a starved recorder falls behind (issue 12).
    assert images == labels, sorted(set(labels) - set(images))
    injector = (logs / "injector.log").read_text()
    assert "hsr/cmd_vel: 2 matched subscriptions" in injector, injector  # sim and recorder
    assert "starting anyway" not in (logs / "sim.log").read_text()  # the count was reached


def test_a_miscounted_graph_starts_anyway_after_the_match_timeout(tmp_path):
    status, entry, logs = collect_one(tmp_path, "m", sim_wait=5)  # 1 camera reader, not 5
    assert status.done and status.step == 25 and entry.status == "complete"
    assert ("episode 0: only 1 of wait_for_subscribers=5 subscriptions matched after 10 s; "
            "starting anyway") in (logs / "sim.log").read_text()  # fmt: skip

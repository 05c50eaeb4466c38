"""Episode bags: whole when closed, salvageable after a SIGKILL, read by rosbags' AnyReader."""

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from bagmaker import image_msg, status_msg, twist_msg
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as T

from dart_interface import names
from dart_interface.manifest import EpisodeRecord, ManifestError, read_manifest
from dart_teleop.bag import TYPESTORE, EpisodeBag, SalvageError, recorded_namespace, salvage
from dart_teleop.session import Session, repair_session, stamp_report

TWIST = "geometry_msgs/msg/TwistStamped"
LATCHED = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    T(0, 0),
    T(0, 0),
    QosLiveliness.AUTOMATIC,
    T(0, 0),
    False,
)


def twist(i: int) -> bytes:
    Twist = TYPESTORE.types[TWIST]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    Vector3 = TYPESTORE.types["geometry_msgs/msg/Vector3"]
    body = TYPESTORE.types["geometry_msgs/msg/Twist"](Vector3(i * 1.0, 0, 0), Vector3(0, 0, -i))
    msg = Twist(Header(Time(i, 0), "base_footprint"), body)
    return bytes(TYPESTORE.serialize_cdr(msg, TWIST))


def read_back(path):
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        rows = [(c.topic, t, reader.deserialize(d, c.msgtype)) for c, t, d in reader.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    return rows, qos


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_closed_bag_round_trips_with_its_qos(tmp_path, storage):
    bag = EpisodeBag(tmp_path / "ep", storage=storage)
    bag.add_topic("/hsr/cmd_vel", TWIST, [LATCHED])
    for i in range(50):
        bag.write("/hsr/cmd_vel", i * 10**9, twist(i))
    bag.close()
    rows, qos = read_back(tmp_path / "ep")
    assert [msg.header.stamp.sec for _, _, msg in rows] == list(range(50))
    assert qos["/hsr/cmd_vel"] == [LATCHED]
    with pytest.raises(Exception, match="exists already"):
        EpisodeBag(tmp_path / "ep", storage=storage)  # never overwrites


WRITER = textwrap.dedent(
    """
    import time
    from test_bag import TWIST, LATCHED, twist
    from dart_teleop.bag import EpisodeBag
    bag = EpisodeBag({path!r}, storage={storage!r}, flush_period=0.05)
    bag.add_topic("/hsr/cmd_vel", TWIST, [LATCHED])
    i = 0
    while True:
        bag.write("/hsr/cmd_vel", i * 10**9, twist(i))
        i += 1
        if i % 20 == 0:
            print(i, flush=True)
        time.sleep(0.002)
    """
)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkilled_bag_is_salvaged_up_to_its_last_flush(tmp_path, storage):
    path = tmp_path / "ep"
    script = WRITER.format(path=str(path), storage=storage)
    # The writer imports this module's helpers: the tests directory goes first on its path.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [os.path.dirname(__file__), *filter(None, [os.environ.get("PYTHONPATH")])])}  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env
    )
    for line in proc.stdout:  # let it write ~300 messages (~0.7 s), then kill it mid-write
        if int(line) >= 300:
            break
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (path / "metadata.yaml").exists()
    with pytest.raises(Exception):  # noqa: B017 (rosbags' own error: the bag is not whole)
        read_back(path)
    result = salvage(path, tmp_path / "fixed")
    rows, qos = read_back(tmp_path / "fixed")
    stamps = [msg.header.stamp.sec for _, _, msg in rows]
    # Everything up to the last flush (at most 0.05 s ~ 25 messages before the kill) is back,
    # in order, with its QoS.
    assert len(stamps) >= 250 and stamps == list(range(len(stamps)))
    assert result.counts == {"/hsr/cmd_vel": len(stamps)}
    assert qos["/hsr/cmd_vel"] == [LATCHED]


def test_salvage_of_an_empty_or_foreign_directory_says_why(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SalvageError, match=r"expected one \.mcap or \.db3 file, found 0"):
        salvage(tmp_path / "empty", tmp_path / "out")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bad.mcap").write_bytes(b"not an mcap")
    with pytest.raises(SalvageError, match="bad magic"):
        salvage(bad, tmp_path / "out2")


def test_stamp_report_counts_every_unmatched_kind_and_spares_the_terminal():
    report = stamp_report({1, 2, 3, 4}, labels={1, 2, 9}, executed={1, 3}, terminal=4)
    assert report == {
        "images_without_label": 1,  # 3
        "images_without_executed": 1,  # 2
        "labels_without_image": 1,  # 9
        "executed_without_image": 0,
    }


def test_session_refuses_an_existing_directory_and_writes_the_manifest_atomically(tmp_path):
    session = Session(tmp_path / "s", storage="mcap")
    with pytest.raises(FileExistsError, match="exists already; not overwriting"):
        Session(tmp_path / "s", storage="mcap")
    session.put(EpisodeRecord(episode=1, dir="episode_0001"))
    session.put(EpisodeRecord(episode=0, dir="episode_0000", steps=5))
    session.put(EpisodeRecord(episode=0, dir="episode_0000", steps=7))  # replaces
    again = Session.open(tmp_path / "s")
    assert [(e.episode, e.steps) for e in again.manifest.episodes] == [(0, 7), (1, 0)]
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["manifest.json"]
    (tmp_path / "s" / "episode_0004").mkdir()  # a bag the manifest has not noted yet
    assert again.next_episode() == 5


def test_repair_marks_salvaged_and_unreadable_episodes(tmp_path):
    session = Session(tmp_path / "s", storage="mcap")
    good = EpisodeBag(session.episode_dir(0), storage="mcap", flush_period=0.0)
    good.add_topic("/hsr/cmd_vel", TWIST, [LATCHED])
    for i in range(5):
        good.write("/hsr/cmd_vel", i, twist(i))  # flushed at every write, never closed
    session.put(EpisodeRecord(episode=0, dir="episode_0000"))
    session.episode_dir(1).mkdir()  # killed before anything reached the disk
    session.put(EpisodeRecord(episode=1, dir="episode_0001"))
    records = repair_session(tmp_path / "s", log=lambda _: None)
    assert [r.status for r in records] == ["repaired", "incomplete"]
    assert records[0].counts == {"/hsr/cmd_vel": 5}
    rows, _ = read_back(tmp_path / "s" / "episode_0000")
    assert len(rows) == 5
    assert (tmp_path / "s" / "broken" / "episode_0000").is_dir()  # the original is kept
    manifest = read_manifest(tmp_path / "s").episodes
    assert [e.status for e in manifest] == ["repaired", "incomplete"]
    with pytest.raises(ManifestError, match="no such manifest"):
        repair_session(tmp_path / "nope", log=lambda _: None)


def test_closing_a_bag_twice_is_harmless(tmp_path):
    bag = EpisodeBag(tmp_path / "b", storage="mcap")
    bag.add_topic("/t", "std_msgs/msg/String", [])
    bag.close()
    bag.close()  # the recorder's shutdown may reach a bag a callback already closed
    assert (tmp_path / "b" / "metadata.yaml").is_file()


START, PERIOD = 2000 * 10**9 + 7, 100_000_000


def write_unclosed(path, namespace: str, frames: int, *, done: bool, unanswered=()) -> EpisodeBag:
    """An episode as the recorder writes it, flushed at every write, not closed (as if killed).

    Observation i has an image, a status (step i; the last one done and successful when
    `done`) and, unless it is the terminal one or in `unanswered`, a label and a command.
    """
    bag = EpisodeBag(path, storage="mcap", flush_period=0.0)
    topic = {n: names.resolve(n, namespace) for n in
             (names.IMAGE, names.SUPERVISOR_CMD, names.EXECUTED_CMD, names.EPISODE)}  # fmt: skip
    for name, msgtype in ((names.IMAGE, "sensor_msgs/msg/Image"),
                          (names.SUPERVISOR_CMD, TWIST), (names.EXECUTED_CMD, TWIST),
                          (names.EPISODE, "diagnostic_msgs/msg/DiagnosticStatus")):  # fmt: skip
        bag.add_topic(topic[name], msgtype, [LATCHED])

    def put(name, ns, msg):
        bag.write(topic[name], ns, bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__)))

    for i in range(frames):
        ns, last = START + i * PERIOD, i == frames - 1
        put(names.IMAGE, ns, image_msg(ns, np.zeros((2, 3, 3), np.uint8)))
        if not (done and last) and i not in unanswered:
            put(names.SUPERVISOR_CMD, ns, twist_msg(ns, [0.1, 0.0, 0.0]))
            put(names.EXECUTED_CMD, ns, twist_msg(ns, [0.1, 0.0, 0.0]))
        put(names.EPISODE, ns, status_msg(
            {"episode": 0, "seed": 41, "step": i, "done": done and last, "success": done and last,
             "stamp": ns, "start_stamp": START}
        ))  # fmt: skip
    return bag


@pytest.mark.parametrize("namespace", ["/", "/robot2"])
def test_repair_rebuilds_the_record_from_the_salvaged_bag(tmp_path, namespace):
    session = Session(tmp_path / "s", storage="mcap")
    # What the manifest says of an episode killed before its close: its first status only.
    session.put(EpisodeRecord(episode=0, dir="episode_0000", seed=41, steps=1))
    write_unclosed(session.episode_dir(0), namespace, 68, done=True)
    (record,) = repair_session(tmp_path / "s", log=lambda _: None)
    assert (record.status, record.steps, record.success, record.seed) == ("repaired", 67, True, 41)
    image, label, executed, episode = (names.resolve(n, namespace) for n in (
        names.IMAGE, names.SUPERVISOR_CMD, names.EXECUTED_CMD, names.EPISODE))  # fmt: skip
    assert record.counts == {image: 68, label: 67, executed: 67, episode: 68}
    assert not any(record.unmatched.values())  # the terminal observation needs no answer
    assert record.sim_duration_s == pytest.approx(6.7)
    assert read_manifest(tmp_path / "s").episodes == [record]
    rows, _ = read_back(tmp_path / "s" / "episode_0000")
    assert sum(t == image for t, _, _ in rows) == 68


def test_repair_rebuilds_the_record_of_a_bag_closed_before_the_manifest_caught_up(tmp_path):
    session = Session(tmp_path / "s", storage="mcap")
    session.put(EpisodeRecord(episode=0, dir="episode_0000", note="first status seen at step 2"))
    write_unclosed(session.episode_dir(0), "/", 20, done=True).close()  # killed right after
    assert repair_session(tmp_path / "s", log=lambda _: None) == []  # nothing to salvage
    (record,) = read_manifest(tmp_path / "s").episodes
    assert (record.status, record.steps, record.success) == ("complete", 19, True)
    assert record.counts["/hsr/head_camera/image_raw"] == 20
    assert record.note == "first status seen at step 2"
    assert not (tmp_path / "s" / "broken").exists()


def test_repair_of_an_interrupted_namespaced_episode_counts_its_unanswered_observations(tmp_path):
    session = Session(tmp_path / "s", storage="mcap")
    session.put(EpisodeRecord(episode=3, dir="episode_0003"))
    write_unclosed(session.episode_dir(3), "/robot2", 12, done=False, unanswered=(4, 11))
    (record,) = repair_session(tmp_path / "s", log=lambda _: None)
    assert (record.steps, record.success, record.seed) == (11, False, 41)
    assert record.counts["/robot2/hsr/head_camera/image_raw"] == 12
    # 4 lost its answers; 11 is the last before the kill: not terminal, so it counts too.
    assert record.unmatched == {"images_without_label": 2, "images_without_executed": 2,
                                "labels_without_image": 0, "executed_without_image": 0}  # fmt: skip


def test_recorded_namespace_comes_from_the_camera_or_the_status():
    assert recorded_namespace(["/robot2/hsr/head_camera/image_raw", "/dart/sigma"]) == "/robot2"
    assert recorded_namespace(["/hsr/head_camera/image_raw"]) == "/"
    assert recorded_namespace(["/r3/hsr/episode", "/r3/hsr/cmd_vel"]) == "/r3"
    assert recorded_namespace(["/hsr/cmd_vel"]) == "/"  # neither: names as they are


def test_resume_repairs_what_a_kill_left_open_then_numbers_on(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from dart_teleop.recorder import Recorder

    session = Session(tmp_path / "s", storage="mcap")
    session.put(EpisodeRecord(episode=0, dir="episode_0000", status="complete"))
    session.put(EpisodeRecord(episode=1, dir="episode_0001"))  # open when the recorder died
    write_unclosed(session.episode_dir(1), "/", 5, done=False)
    overrides = [Parameter("data_dir", value=str(tmp_path)), Parameter("session", value="s"),
                 Parameter("resume", value=True)]  # fmt: skip
    recorder = Recorder(context=ros_context, parameter_overrides=overrides)
    try:
        assert recorder.router.episode_offset == 2  # the sim's episode 0 is recorded as 2
        manifest = read_manifest(tmp_path / "s")
        assert [e.status for e in manifest.episodes] == ["complete", "repaired"]
        assert manifest.episodes[1].steps == 4 and manifest.stopped is None
    finally:
        recorder.destroy_node()
    assert read_manifest(tmp_path / "s").stopped == "shut down"

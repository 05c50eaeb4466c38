"""Episode bags: whole when closed, salvageable after a SIGKILL, read by rosbags' AnyReader."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as T

from dart_teleop.bag import TYPESTORE, EpisodeBag, SalvageError, salvage
from dart_teleop.session import EpisodeRecord, Session, repair_session, stamp_report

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
    import sys, time
    sys.path.insert(0, {tests!r})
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
    script = WRITER.format(tests=os.path.dirname(__file__), path=str(path), storage=storage)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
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
    assert [(e["episode"], e["steps"]) for e in again.data["episodes"]] == [(0, 7), (1, 0)]
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["manifest.json"]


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
    assert [r["status"] for r in records] == ["repaired", "incomplete"]
    assert records[0]["counts"] == {"/hsr/cmd_vel": 5}
    rows, _ = read_back(tmp_path / "s" / "episode_0000")
    assert len(rows) == 5
    assert (tmp_path / "s" / "broken" / "episode_0000").is_dir()  # the original is kept
    manifest = Session.open(tmp_path / "s").data["episodes"]
    assert [e["status"] for e in manifest] == ["repaired", "incomplete"]


def test_closing_a_bag_twice_is_harmless(tmp_path):
    bag = EpisodeBag(tmp_path / "b", storage="mcap")
    bag.add_topic("/t", "std_msgs/msg/String", [])
    bag.close()
    bag.close()  # the recorder's shutdown may reach a bag a callback already closed
    assert (tmp_path / "b" / "metadata.yaml").is_file()

"""The contract package: names, status messages, the manifest, parameter tables, the registry."""

import importlib.metadata
import json
import subprocess
import sys

import pytest

from dart_interface import names, supervisors
from dart_interface.manifest import (
    EpisodeRecord,
    Manifest,
    ManifestError,
    read_manifest,
    write_manifest,
)
from dart_interface.params import ParamSpec, help_text
from dart_interface.status import EpisodeStatus, RecorderStatus, TrainerStatus


def test_names_are_relative_but_the_clock_and_resolve_in_a_namespace():
    relative = [v for k, v in vars(names).items() if k.isupper() and isinstance(v, str)]
    assert [v for v in relative if v.startswith("/")] == ["/clock"]
    assert names.resolve(names.IMAGE, "/robot2") == "/robot2/hsr/head_camera/image_raw"
    assert names.resolve(names.IMAGE) == "/hsr/head_camera/image_raw"
    assert names.resolve(names.CLOCK, "/robot2") == "/clock"


def test_namespace_of_finds_the_graphs_namespace_or_says_why_not():
    topics = ["/robot2/hsr/head_camera/image_raw", "/robot2/hsr/cmd_vel", "/clock"]
    assert names.namespace_of(topics) == "/robot2"
    assert names.namespace_of(["/hsr/head_camera/image_raw"]) == "/"
    assert names.namespace_of(["/clock"], default="/") == "/"
    with pytest.raises(ValueError, match=r"no topic named \.\.\./hsr/head_camera/image_raw"):
        names.namespace_of(["/clock"])
    with pytest.raises(ValueError, match=r"several namespaces \['/a', '/b'\]"):
        names.namespace_of(["/a/hsr/head_camera/image_raw", "/b/hsr/head_camera/image_raw"])


def test_episode_status_round_trips_through_its_message():
    status = EpisodeStatus(episode=3, stamp=10**9 + 5, start_stamp=10**9, seed=7, step=12,
                           done=True, success=True, goal_visible=True, goal_pixels=140)  # fmt: skip
    msg = status.to_msg()
    values = {kv.key: kv.value for kv in msg.values}
    assert values["done"] == "true" and values["path_clear"] == "false" and values["step"] == "12"
    assert msg.message == "success" and msg.name == "hsr/episode"
    assert EpisodeStatus.from_msg(msg) == status


@pytest.mark.parametrize(
    ("values", "error"),
    [
        ({"stamp": "5"}, r"lacks the value 'episode' \(an integer\)"),
        ({"episode": "x", "stamp": "5"}, r"'episode' must be an integer; got 'x'"),
        ({"episode": "1", "stamp": "5", "done": "yes"}, r"'done' must be 'true' or 'false'"),
    ],
)
def test_a_bad_episode_status_names_the_value(values, error):
    msg = EpisodeStatus(0, 0, 0).to_msg()
    msg.values = [type(msg.values[0])(key=k, value=v) for k, v in values.items()]
    with pytest.raises(ValueError, match=error):
        EpisodeStatus.from_msg(msg)


def test_a_status_without_start_stamp_starts_at_its_stamp():
    msg = EpisodeStatus(0, 0, 0).to_msg()
    msg.values = [type(msg.values[0])(key=k, value=v) for k, v in (("episode", "2"),
                                                                   ("stamp", "40"))]  # fmt: skip
    assert EpisodeStatus.from_msg(msg).start_stamp == 40


def test_recorder_status_round_trips():
    status = RecorderStatus({"/hsr/cmd_vel": 1, "/hsr/episode": 0}, stopped=None)
    assert RecorderStatus.from_msg(status.to_msg()) == status
    stopped = RecorderStatus({}, stopped="disk space low")
    assert RecorderStatus.from_msg(stopped.to_msg()).stopped == "disk space low"
    heard = RecorderStatus({"/hsr/episode": 1}, episode=4)
    assert RecorderStatus.from_msg(heard.to_msg()) == heard  # `episode` is no topic
    older = heard.to_msg()
    older.values = [kv for kv in older.values if kv.key != "episode"]  # an older recorder's
    assert RecorderStatus.from_msg(older).episode is None  # not known: nothing waits for it


def test_the_manifest_has_one_writer_and_one_reader(tmp_path):
    manifest = Manifest(session="s", storage="mcap")
    manifest.put(EpisodeRecord(episode=1, dir="episode_0001", status="complete", steps=9))
    manifest.put(EpisodeRecord(episode=0, dir="episode_0000"))
    manifest.put(EpisodeRecord(episode=1, dir="episode_0001", status="repaired", steps=10))
    write_manifest(tmp_path, manifest)
    back = read_manifest(tmp_path)
    assert back == manifest and [e.episode for e in back.episodes] == [0, 1]
    assert [e.dir for e in back.loadable()] == ["episode_0001"] and back.record(1).steps == 10
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically through a temporary file


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("{not json", r"manifest\.json: unreadable manifest"),
        (json.dumps({"session": "s", "episodes": [], "colour": 1}), r"unknown manifest keys"),
        (json.dumps({"session": "s", "episodes": [{"episode": 0}]}), r"lacks \['dir'\]"),
        (json.dumps({"session": "s", "episodes": [{"episode": 0, "dir": "e", "status": "ok"}]}),
         r"status must be one of \['recording', 'complete'"),
    ],
)  # fmt: skip
def test_a_bad_manifest_is_refused_naming_the_file_and_field(tmp_path, text, error):
    (tmp_path / "manifest.json").write_text(text)
    with pytest.raises(ManifestError, match=error):
        read_manifest(tmp_path)


def test_a_missing_manifest_says_it_is_not_a_session(tmp_path):
    with pytest.raises(ManifestError, match="no such manifest; not a recording session"):
        read_manifest(tmp_path)


def test_param_specs_describe_themselves():
    spec = ParamSpec("mode", "none", "noise model", choices=("none", "gaussian"))
    assert spec.check("gaussian") is None
    assert spec.check("gauss") == "mode must be one of ['none', 'gaussian']; got 'gauss'"
    ranged = ParamSpec("beta", 0.5, "mixing", low=0.0, high=1.0, read_only=True)
    assert ranged.descriptor().floating_point_range[0].to_value == 1.0
    assert ParamSpec("n", 3, "count", low=1, high=9).descriptor().integer_range[0].from_value == 1
    text = help_text([spec, ranged])
    assert "one of none, gaussian" in text and "in [0.0, 1.0]; fixed at start" in text


def test_the_registry_lists_the_sims_expert_without_importing_it():
    code = ("import sys; from dart_interface.supervisors import supervisor_names; "
            "import dart_teleop.teleop; print(supervisor_names()); "
            "print('hsr_sim' in sys.modules, 'mujoco' in sys.modules)")  # fmt: skip
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split("\n")[:2] == [
        "['algorithmic', 'console', 'joy', 'keyboard', 'simulated']",
        "False False",
    ]
    assert supervisors.load_supervisor("algorithmic").__name__ == "ExpertSource"


def test_the_registry_refuses_unknown_and_duplicate_sources(monkeypatch):
    unknown = r"one of \['algorithmic', 'console', .*\]; got 'kb'"
    with pytest.raises(supervisors.SupervisorError, match=unknown):
        supervisors.load_supervisor("kb")
    twice = [
        importlib.metadata.EntryPoint("x", "a.b:C", names.SUPERVISOR_GROUP),
        importlib.metadata.EntryPoint("x", "d.e:F", names.SUPERVISOR_GROUP),
    ]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: twice)
    with pytest.raises(supervisors.SupervisorError, match=r"'x' is registered twice: a\.b:C and"):
        supervisors.supervisor_names()


def test_trainer_status_round_trips_and_refuses_an_unknown_state():
    done = TrainerStatus(2, "done", "done in 3.1 s", "/runs/round_02")
    assert TrainerStatus.from_msg(done.to_msg()) == done
    failed = TrainerStatus(3, "failed", "no episodes to load")
    assert failed.to_msg().level == failed.to_msg().ERROR
    with pytest.raises(ValueError, match=r"state must be one of \['idle', 'training'"):
        TrainerStatus(1, "sleeping")


def test_graph_namespace_falls_back_through_the_anchor_topics():
    assert names.graph_namespace(["/r3/dart/supervisor/cmd_vel", "/clock"]) == "/r3"
    assert names.graph_namespace(["/r3/hsr/episode", "/r4/hsr/cmd_vel"]) == "/r3"  # first anchor
    assert names.graph_namespace(["/clock"]) == "/"
    with pytest.raises(ValueError, match="several namespaces"):
        names.graph_namespace(["/a/hsr/episode", "/b/hsr/episode"])


def test_a_throttle_lets_each_kind_of_line_through_once_a_period_and_counts_the_rest():
    from dart_interface.throttle import Throttle

    now = [0.0]
    throttle = Throttle(5.0, clock=lambda: now[0], kinds=2)
    a = "/hsr/cmd_vel: no header stamp at byte 12"
    assert throttle.line(a) == a
    assert throttle.line(a.replace("12", "40")) is None  # the same kind, another number
    b = "/hsr/episode: step must be an integer; got 'x'"
    assert throttle.line(b) == b  # a second, different error is not hidden (per call site it was)
    now[0] = 5.0
    assert throttle.line(a) == f"{a} (1 more like it in the last 5.0 s)"
    assert throttle.line(a) is None
    assert throttle.line("a third kind") == "a third kind"  # 2 kinds kept: b forgotten
    assert throttle.line(b) == b
    with pytest.raises(ValueError, match="period must be >= 0 s; got -1"):
        Throttle(-1)


def test_a_deadline_passes_at_the_check_after_the_one_that_found_the_time_up():
    from dart_interface.deadline import Deadline

    deadline = Deadline(10.0)
    assert not deadline.passed(9.9)
    assert not deadline.passed(12.0)  # a process that ran late: what came meanwhile goes first
    assert deadline.passed(12.05)
    assert deadline.passed(13.0)


def test_a_run_clock_leaves_out_the_time_its_process_did_not_run():
    from dart_interface.deadline import Deadline, RunClock

    wall = [100.0]

    def tick(seconds):
        wall[0] += seconds
        return clock.tick()

    clock = RunClock(0.05, clock=lambda: wall[0])  # a stall: a gap over 0.25 s
    assert clock.tick() == 100.0
    deadline = Deadline(clock.now() + 1.01)  # due at 101.01 of run time
    for _ in range(10):
        assert not deadline.passed(tick(0.05))  # 100.5
    assert tick(2.0) == pytest.approx(100.55)  # stopped for 2 s: counted as one period
    assert not deadline.passed(tick(0.2))  # 100.75: a 0.2 s gap is no stall
    assert not deadline.passed(tick(0.3))  # 100.8: a 0.3 s gap is one
    # 101.05 finds the time up; the check after it (101.1) passes it
    assert [deadline.passed(tick(0.05)) for _ in range(6)] == [False] * 5 + [True]
    assert clock.now() == pytest.approx(101.1)


def test_reset_episode_reads_the_episode_a_reset_message_names():
    from dart_interface.status import reset_episode, reset_message

    assert reset_episode(reset_message(7, 107)) == 7
    assert reset_episode(f"moved; re-recording seed 3: {reset_message(4, 3)}") == 4  # the last
    assert reset_episode("moved to discarded/episode_0001") is None

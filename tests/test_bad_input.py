"""The bad-input matrix of docs/bad_input.md (issue 12): one row per case, each with the
outcome it checks. A start-up parameter or a CLI argument that does not fit gives exit 2 and a
message naming the field and what it expects, never a traceback, and writes nothing; a bad
message to a running node gives an error naming the field and the node keeps running; nothing
already recorded is lost (an unreadable episode is named, skippable, and salvaged by --repair).

Rows that share a node share one process: the injector takes every label, Sigma and
SetParameters row; one policy every image row; one teleop every Joy row; the start-up rows run
side by side. A row the product does not pass yet is a strict xfail naming the file to fix.
"""

import contextlib
import json
import os
import re
import shutil
import subprocess
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import Image, Joy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from dart_bringup.launch import NodeProcess, ros_args
from dart_interface.qos import COMMAND_QOS, SENSOR_QOS

pytestmark = pytest.mark.graph

FILE_ERROR = "is a file; expected a directory for sessions"
SESSION_ERROR = ("session must be one directory name inside data_dir (letters, digits, '.', "
                 "'_', '-'; not '.' or '..', no '/'); got ")  # fmt: skip


def run(command, cwd):
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=120)
    return done.returncode, done.stdout + done.stderr


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "not_a_dir"
    path.write_text("x")
    return path


@contextlib.contextmanager
def read_only_dir(path, options="ro,size=1m"):
    """A tmpfs mounted at `path` (read-only by default) for the block; skips where mount fails."""
    path.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                             capture_output=True, text=True)  # fmt: skip
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs ({options}) here: {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=False)


@pytest.mark.parametrize(
    ("command", "data_dir", "expected"),
    [
        (["ros2", "run", "dart_teleop", "recorder"], "file", FILE_ERROR),
        (["ros2", "run", "dart_teleop", "recorder"], "under_file", "Not a directory"),
        (["ros2", "run", "dart_bringup", "collect"], "file", FILE_ERROR),
        (["ros2", "run", "dart_bringup", "collect"], "under_file", "Not a directory"),
        (["ros2", "run", "dart_bringup", "session"], "file", FILE_ERROR),
    ],
)
def test_a_data_dir_that_cannot_hold_sessions_is_refused_with_exit_2(
    tmp_path, domain, a_file, command, data_dir, expected
):
    path = a_file if data_dir == "file" else a_file / "data"
    if command[-1] == "recorder":
        command = [*command, *ros_args({"data_dir": str(path)})]
    else:
        command = [*command, "--data-dir", str(path)]
    code, output = run(command, tmp_path)
    assert code == 2, output
    assert "data_dir" in output and expected in output, output
    assert "Traceback" not in output
    assert a_file.read_text() == "x"  # untouched


def test_a_read_only_data_dir_is_refused_with_exit_2(tmp_path, domain):
    with read_only_dir(tmp_path / "ro") as ro:
        params = ros_args({"data_dir": str(ro / "data")})
        code, output = run(["ros2", "run", "dart_teleop", "recorder", *params], tmp_path)
    assert code == 2, output
    assert "data_dir: cannot create" in output and "Read-only file system" in output
    assert "Traceback" not in output


def test_a_noise_mode_without_a_sigma_says_it_runs_without_noise(tmp_path, domain):
    with NodeProcess("dart_teleop", "injector", {"mode": "gaussian"}, domain=domain,
                     log_dir=tmp_path) as injector:  # fmt: skip
        assert injector.wait_for_log("with an all-zero sigma: labels are executed without "
                                     "noise until a Sigma comes", 30), injector.log()  # fmt: skip
    assert injector.returncode == 0


def test_a_negative_snapshot_seed_is_refused_naming_it(tmp_path):
    code, output = run(["ros2", "run", "hsr_sim", "snapshot", "--seed", "-1", "--out",
                        str(tmp_path / "s.png")], tmp_path)  # fmt: skip
    assert code == 2 and "--seed must be an integer in [0, 2147483647]; got -1" in output, output
    assert "Traceback" not in output and not (tmp_path / "s.png").exists()


def test_the_env_refuses_a_seed_out_of_range_naming_it():
    from hsr_sim.env import HsrClutterEnv

    with HsrClutterEnv(image_width=16, image_height=16) as env:
        for seed in (-1, 2**31, 1.5, True):
            with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2147483647\]"):
                env.reset(seed)
        assert env.reset(3).step == 0


# --- start-up parameters of the wrong type or out of range: exit 2, the field named ------------

START_UP = {
    "injector beta out of range": (("dart_teleop", "injector"), {"beta": 2.0},
                                   "Parameter beta out of range Min: 0.0, Max: 1.0"),
    "injector seed of the wrong type": (("dart_teleop", "injector"), {"seed": 1.5},
                                        "parameter 'seed' to '1.5' of type 'DOUBLE', expecting "
                                        "type 'INTEGER'"),
    "injector sigma of integers": (("dart_teleop", "injector"),
                                   {"sigma": [1, 0, 0, 0, 1, 0, 0, 0, 1]},
                                   "parameter 'sigma' to '[1, 0, 0, 0, 1, 0, 0, 0, 1]' of type "
                                   "'INTEGER_ARRAY', expecting type 'DOUBLE_ARRAY'"),
    "injector huge sigma": (("dart_teleop", "injector"),
                            {"mode": "gaussian", "sigma": [1e6, 0, 0, 0, 1e-4, 0, 0, 0, 1e-4]},
                            "sigma: std on vx is 1000; expected at most 2 (10 x the actuator "
                            "limit"),
    "injector negative eigenvalue": (("dart_teleop", "injector"),
                                     {"sigma": [1e-4, 0, 0, 0, 1e-4, 0, 0, 0, -1e-4]},
                                     "Sigma must be positive semi-definite; its smallest "
                                     "eigenvalue is -0.0001"),
    "recorder storage not a choice": (("dart_teleop", "recorder"), {"storage": "zip"},
                                      "storage must be one of ['mcap', 'sqlite3']; got 'zip'"),
    "teleop source not a choice": (("dart_teleop", "teleop"), {"source": "bogus"},
                                   "source must be one of ['algorithmic', 'console', 'joy', "
                                   "'keyboard', 'simulated']; got 'bogus'"),
    "trainer alpha out of range": (("dart_trainer", "trainer"), {"alpha": -1.0},
                                   "Parameter alpha out of range Min: 0.0"),
    "policy checkpoint missing": (("dart_trainer", "policy"), {"checkpoint": "/nonexistent"},
                                  "checkpoint: no checkpoint directory at /nonexistent"),
    "sim image_width out of range": (("hsr_sim", "sim"), {"image_width": 0},
                                     "Parameter image_width out of range. Min: 16, Max: 1920"),
    "joy deadzone out of range": (("dart_teleop", "joy"), {"deadzone": 5.0},
                                  "Parameter deadzone out of range Min: 0.0, Max: 0.9"),
    "recorder session climbing out of data_dir": (("dart_teleop", "recorder"),
                                                  {"session": "../escape"}, SESSION_ERROR),
    "recorder session with a slash": (("dart_teleop", "recorder"), {"session": "a/b"},
                                      SESSION_ERROR),
    "recorder camera that is not a topic namespace": (("dart_teleop", "recorder"),
                                                      {"cameras": ["hand camera"]},
                                                      "cameras: 'hand camera' is not a camera "
                                                      "namespace"),
    "recorder camera named twice": (("dart_teleop", "recorder"),
                                    {"cameras": ["hsr/head_camera"]},
                                    "cameras: ['hsr/head_camera'] names a camera twice (the head "
                                    "camera, hsr/head_camera, is always recorded)"),
    "a parameter without a value": (("dart_teleop", "injector"), ["--ros-args", "-p", "beta:="],
                                    "injector: invalid ROS arguments: failed to initialize rcl: "
                                    "Couldn't parse parameter override rule: '-p beta:='"),
}  # fmt: skip


def test_start_up_parameters_of_the_wrong_type_or_out_of_range_exit_2_naming_them(tmp_path, domain):
    """All rows at once (the processes run side by side): each exits 2 before spinning."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    running = {}
    for case, ((package, exe), params, _) in START_UP.items():
        args = params if isinstance(params, list) else ros_args(params)
        command = ["ros2", "run", package, exe, *args]
        running[case] = subprocess.Popen(
            command, cwd=tmp_path, env=env, text=True, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT)  # fmt: skip
    failures = []
    for case, process in running.items():
        output = process.communicate(timeout=120)[0]
        (_, exe), _, expected = START_UP[case]
        if not (process.returncode == 2 and f"{exe}: invalid " in output
                and expected in output and "Traceback" not in output):  # fmt: skip
            failures.append(f"{case}: exit {process.returncode}\n{output}")
    assert not failures, "\n".join(failures)
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "a refused node wrote something"


# --- the injector at run time: labels, Sigma messages, SetParameters, all to one process -------

SIGMA_OK = np.diag([1e-4, 1e-4, 1e-4])


def sigma_msg(values, dims=((3, "rows"), (3, "cols"))):
    msg = Float64MultiArray(data=[float(v) for v in values])
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size)
                      for size, label in dims]  # fmt: skip
    return msg


BAD_SIGMA = {
    "NaN": (sigma_msg([np.nan, 0, 0, 0, 1e-4, 0, 0, 0, 1e-4]),
            "Sigma must be finite; non-finite entries at (0, 0)=nan"),
    "wrong size": (sigma_msg([1e-4] * 4, dims=()), "sigma must have 9 values"),
    "wrong layout dims": (sigma_msg(SIGMA_OK.ravel(), dims=((9, "rows"), (1, "cols"))),
                          "layout.dim sizes must be [3, 3] (rows, cols); got [9, 1]"),
    "asymmetric": (sigma_msg([1e-4, 5e-5, 0, 0, 1e-4, 0, 0, 0, 1e-4]),
                   "Sigma must be symmetric; Sigma[0, 1]=5e-05 but Sigma[1, 0]=0"),
    "negative eigenvalue": (sigma_msg([1e-4, 0, 0, 0, -1e-4, 0, 0, 0, 1e-4]),
                            "Sigma must be positive semi-definite"),
    "huge": (sigma_msg([1e6, 0, 0, 0, 1e-4, 0, 0, 0, 1e-4]),
             "sigma: std on vx is 1000; expected at most 2"),
}  # fmt: skip

BAD_SET = {  # parameter -> (value, what the refusal says)
    "beta": (2.0, "Parameter beta out of range"),
    # rclpy's own type check, which runs before the node's callbacks, named by params.py
    "seed": (1.5, "seed: Wrong parameter type, expected 'Type.INTEGER' got 'Type.DOUBLE'; got 1.5"),
    "mode": ("bogus", "mode must be one of"),
    "sigma": (
        [1, 0, 0, 0, 1, 0, 0, 0, 1],
        "sigma: Wrong parameter type, expected 'Type.DOUBLE_ARRAY' got 'Type.INTEGER_ARRAY'",
    ),
    "max_linear": (-1.0, "Parameter max_linear out of range"),
    "wait_for_subscribers": (3, "Trying to set a read-only parameter: wait_for_subscribers"),
}


def set_parameter(probe, name, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = probe.node.create_client(SetParameters, "/injector/set_parameters")
    reply = probe.call(client, SetParameters.Request(parameters=[Parameter(name, value=value)
                                                                 .to_parameter_msg()]))  # fmt: skip
    probe.node.destroy_client(client)
    return reply.results[0]


def test_the_injector_refuses_bad_labels_sigmas_and_parameters_and_keeps_running(
    tmp_path, domain, ros_context
):
    from dart_bringup.probe import InjectorProbe

    probe = InjectorProbe(ros_context)
    params = {"mode": "gaussian", "sigma": SIGMA_OK.ravel(), "seed": 3}
    with NodeProcess("dart_teleop", "injector", params, domain=domain, log_dir=tmp_path) as node:
        probe.wait_for_injector()
        # Labels: non-finite or in another frame are not executed; huge ones are clipped;
        # stamps are carried over whatever they are (the stamp is the pairing key).
        refused = {
            "nan": probe.send([np.nan, 0.0, 0.0]),
            "inf": probe.send([0.0, np.inf, 0.0]),
            "frame": probe.send([0.05, 0.0, 0.0], frame_id="map"),
        }
        huge = probe.send([1e9, -1e9, 1e9])
        after = probe.execute(np.full((5, 3), 0.05))
        assert np.all(np.isfinite(after)), after
        assert not set(refused.values()) & set(probe.executed), probe.executed
        np.testing.assert_array_equal(probe.executed[huge][0], [0.2, -0.2, 0.2])
        for stamp in ((0, 1), (2**31 - 1, 999_999_999)):  # the past; far in the future
            msg = TwistStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
            msg.header.frame_id = "base_footprint"
            probe.labels.publish(msg)
            probe.wait(lambda s=stamp: s in probe.executed, 10, f"the label stamped {stamp}")
        log = node.log()
        assert "is not finite ([nan, 0.0, 0.0]): not executed" in log, log
        assert "has header.frame_id 'map'; expected 'base_footprint' (or empty)" in log, log

        # Sigma messages: each refused with its reason, the previous Sigma kept.
        for case, (msg, reason) in BAD_SIGMA.items():
            probe.publish_sigma(msg=msg)
            assert node.wait_for_log(reason, 10), f"{case}: {node.log()}"
        assert np.allclose(probe.get_parameter("sigma"), SIGMA_OK.ravel())
        assert node.log().count("refused Sigma on dart/sigma") >= len(BAD_SIGMA), node.log()
        probe.publish_sigma(np.zeros((3, 3)))  # all zeros: valid, noise off, said so
        assert probe.wait_for_sigma(np.zeros((3, 3)))
        assert node.wait_for_log("with an all-zero sigma: labels are executed without noise", 10)

        # SetParameters of the wrong type, out of range, not a choice, read-only: refused.
        for name, (value, reason) in BAD_SET.items():
            before = probe.get_parameter(name)
            result = set_parameter(probe, name, value)
            assert not result.successful and reason in result.reason, (name, result.reason)
            assert probe.get_parameter(name) == before, name
        np.testing.assert_array_equal(probe.execute(np.full((3, 3), 0.05)), np.full((3, 3), 0.05))
        assert node.alive
    probe.destroy()
    assert node.returncode == 0, node.log()


# --- recorded data: a bad episode is named, can be skipped (and is listed), and repaired -------


@pytest.fixture
def damaged_session(tmp_path):
    """Five episodes; episode_0001's bag truncated to half, episode_0002's metadata.yaml gone."""
    from bagmaker import EpisodeSpec, make_session

    root = tmp_path / "s"
    make_session(root, [EpisodeSpec(steps=12) for _ in range(5)], storage="mcap")
    (mcap,) = (root / "episode_0001").glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    (root / "episode_0002" / "metadata.yaml").unlink()
    return root


def test_a_session_with_unreadable_episodes_names_them_all_and_trains_without_them_on_request(
    damaged_session, tmp_path
):
    train = ["ros2", "run", "dart_trainer", "train", "--sessions", str(damaged_session),
             "--epochs", "1", "--heldout-fraction", "0.25"]  # fmt: skip
    code, output = run([*train, "--out", str(tmp_path / "refused")], tmp_path)
    assert code == 2 and "Traceback" not in output, output
    assert "2 of 5 episodes cannot be read:" in output, output
    assert "episode_0001: cannot read bag: File end magic is invalid." in output
    assert "episode_0002: not a rosbag2 bag (no metadata.yaml)" in output
    assert "--skip-unreadable" in output and not (tmp_path / "refused").exists()

    code, output = run([*train, "--out", str(tmp_path / "ck"), "--skip-unreadable"], tmp_path)
    assert code == 0, output
    assert "skipped " + str(damaged_session / "episode_0001") + " (unreadable: " in output
    assert "skipped " + str(damaged_session / "episode_0002") + " (unreadable: " in output
    done = json.loads((tmp_path / "ck" / "round.json").read_text())
    assert len(done["trained_on"]) + len(done["heldout"]) == 3 and len(done["skipped"]) == 2


def test_repair_salvages_episodes_listed_complete_whose_bags_are_unreadable(damaged_session):
    from dart_interface.manifest import read_manifest
    from dart_trainer.dataset import load_session

    code, output = run(["ros2", "run", "dart_teleop", "recorder", "--repair",
                        str(damaged_session)], damaged_session.parent)  # fmt: skip
    assert code == 0 and "2 episode(s) needed repair" in output, output
    assert "episode_0002: listed closed but unreadable (no metadata.yaml): salvaging it" in output
    status = {e.dir: e.status for e in read_manifest(damaged_session).episodes}
    # Half an mcap of one chunk holds no whole message: incomplete (skipped by the loader);
    # the bag without metadata.yaml is salvaged whole (12 pairs) and kept under broken/.
    assert status["episode_0001"] == "incomplete" and status["episode_0002"] == "repaired"
    assert (damaged_session / "broken" / "episode_0002").is_dir()
    data = load_session(damaged_session)
    assert len(data.report.episodes) == 4 and len(data.labels) == 4 * 12
    code, output = run(["ros2", "run", "dart_teleop", "recorder", "--repair",
                        str(damaged_session)], damaged_session.parent)  # fmt: skip
    assert code == 0 and "0 episode(s) needed repair" in output, output


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        ("empty", "no episodes (no manifest.json, no episode_* bags)"),
        ("manifest not JSON", "manifest"),
        ("missing episode", "episode_0001: no such bag directory (episode 1, status complete)"),
        ("image of another size", "episode_0002: images are 8x6; "),
        ("image encoding bgr8", "has encoding 'bgr8'; expected 'rgb8'"),
        ("image step too long", "72 bytes, step 20, do not hold 4x6"),
    ],
)
def test_a_session_that_gives_no_data_is_refused_naming_the_path(
    tmp_path, monkeypatch, damage, expected
):
    from bagmaker import EpisodeSpec, make_session

    from dart_trainer.dataset import DatasetError, load_session

    root = tmp_path / "s"
    specs = [EpisodeSpec(steps=4), EpisodeSpec(steps=4), EpisodeSpec(steps=4, height=8)]
    if damage == "image encoding bgr8":
        specs[2] = EpisodeSpec(steps=4, encoding="bgr8")
    if damage == "image step too long":  # the bag's images claim 20 bytes a row, hold 18
        import bagmaker

        specs[2] = EpisodeSpec(steps=4)
        written = []  # images so far: episodes 0 and 1 hold 5 each (4 steps, 1 terminal)

        def padded_step(ns, image, encoding="rgb8", make=bagmaker.image_msg):
            msg, _ = make(ns, image, encoding), written.append(ns)
            if len(written) > 10:
                msg.step += 2
            return msg

        monkeypatch.setattr(bagmaker, "image_msg", padded_step)
    if damage == "empty":
        root.mkdir()
    else:
        make_session(root, specs[:2] if damage in ("manifest not JSON", "missing episode")
                     else specs)  # fmt: skip
    if damage == "manifest not JSON":
        (root / "manifest.json").write_text("{not json")
    if damage == "missing episode":
        shutil.rmtree(root / "episode_0001")
    with pytest.raises(DatasetError) as refused:
        load_session(root)
    assert expected in str(refused.value)
    if damage != "empty" and damage != "manifest not JSON":  # the others still load
        loaded = load_session(root, skip_unreadable=True).report
        assert len(loaded.episodes) == (1 if damage == "missing episode" else 2)
        assert [e.dir for e in loaded.skipped if e.status.startswith("unreadable: ")] == [
            "episode_0001" if damage == "missing episode" else "episode_0002"
        ]


# --- the recorder's target fills up while it records -------------------------------------------


def test_a_full_disk_stops_the_recording_with_the_reason_and_keeps_what_was_flushed(
    tmp_path, domain, ros_context
):
    from test_recorder_graph import read_episode, recording_graph

    from dart_bringup.probe import SimProbe

    with read_only_dir(tmp_path / "small", options="size=1m") as small:
        params = {"data_dir": str(small), "session": "s", "min_free_mb": 0,
                  "flush_period": 0.05}  # fmt: skip
        sim = {"seed": 50, "image_width": 320, "image_height": 240}  # 230 kB an image
        nodes = recording_graph(params, sim, domain=domain, log_dir=tmp_path)
        probe = SimProbe(ros_context)
        try:
            drive = probe.drive_recording()
            probe.reset()
            probe.feed_labels(drive, steps=12)  # ~2.8 MB of images into 1 MB
            assert nodes[0].wait_for_log("recording stopped: ", timeout=20), nodes[0].log()
            assert "No space left on device" in nodes[0].log(), nodes[0].log()
            probe.feed_labels(drive, steps=3)  # not recorded any more; the node stays up
            assert nodes[0].alive()
        finally:
            probe.destroy()
            codes = [node.stop() for node in nodes]
        assert codes == [0, 0, 0], [n.log() for n in nodes]
        log = nodes[0].log()
        assert "Traceback" not in log, log
        stopped = (r"recording stopped: (write|flush) failed: \[Errno 28\] No space left on "
                   rf"device \(data_dir {small}\); what was flushed stays")  # fmt: skip
        assert re.search(stopped, log), log
        shutil.copytree(small / "s", tmp_path / "s")  # room for --repair's salvage
    # The manifest could not be saved on the full disk: the episode is still `recording`.
    code, output = run(["ros2", "run", "dart_teleop", "recorder", "--repair",
                        str(tmp_path / "s")], tmp_path)  # fmt: skip
    assert code == 0, output
    (entry,) = json.loads((tmp_path / "s" / "manifest.json").read_text())["episodes"]
    images = read_episode(tmp_path / "s" / entry["dir"])["/hsr/head_camera/image_raw"]
    assert "1 episode(s) needed repair" in output and entry["status"] == "repaired", output
    assert len(images) >= 1 and len(images) == entry["counts"]["/hsr/head_camera/image_raw"]


# --- images the policy cannot use: one policy process takes every row --------------------------


@pytest.fixture(scope="module")
def policy_node(tmp_path_factory):
    """A policy node on a tiny 24x32 checkpoint, its log, and a probe on its domain."""
    import rclpy

    from dart_bringup.launch import free_domain
    from dart_bringup.probe import GraphProbe
    from dart_trainer.checkpoint import save_checkpoint
    from dart_trainer.policy_net import PolicyConfig
    from dart_trainer.training import TrainConfig, fit

    tmp = tmp_path_factory.mktemp("policy")
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(8, 24, 32, 3), dtype=np.uint8)
    config = PolicyConfig(image_size=(24, 32), input_size=(12, 16), channels=(4, 8), hidden=16)
    model, report = fit(images, rng.uniform(-0.1, 0.1, (8, 3)), np.repeat([0, 1], 4),
                        TrainConfig(epochs=1, progress=False), config)  # fmt: skip
    checkpoint = save_checkpoint(tmp / "ckpt", model, episodes=[0, 1], report=report)
    with free_domain() as domain:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        probe = GraphProbe(context, "image_probe")
        probe.answers = []
        answered = probe.answers.append
        probe.subscribe(TwistStamped, "dart/robot/cmd_vel",
                        lambda msg: answered(msg.header.stamp.sec), COMMAND_QOS)  # fmt: skip
        probe.images = probe.node.create_publisher(Image, "hsr/head_camera/image_raw", SENSOR_QOS)
        node = NodeProcess("dart_trainer", "policy", {"checkpoint": str(checkpoint)},
                           domain=domain, log_dir=tmp)  # fmt: skip
        with node:
            probe.wait(lambda: probe.images.get_subscription_count() > 0
                       and probe.node.count_publishers("dart/robot/cmd_vel") > 0, 60,
                       "the policy")  # fmt: skip
            yield node, probe
        probe.destroy()
        context.try_shutdown()


def image(sec, height=24, width=32, encoding="rgb8", step=None, size=None):
    msg = Image(height=height, width=width, encoding=encoding, step=step or 3 * width)
    msg.header.stamp.sec = sec
    msg.data = bytes(size if size is not None else msg.step * height)
    return msg


def send_and_answer(node, probe, bad, reason, sec):
    """Publish `bad`, then a good image stamped `sec`, until the node logs `reason` (its error
    log is throttled to one a second); True once it has and the good image was answered."""
    for attempt in range(40):
        bad.header.stamp.nanosec = attempt  # a new image each time, never answered
        probe.images.publish(bad)
        probe.images.publish(image(sec))
        probe.spin_until(lambda: sec in probe.answers or not node.alive(), 20)
        if not node.alive() or (sec in probe.answers and reason in node.log()):
            break
        probe.spin_for(0.25)
    return node.alive() and sec in probe.answers and reason in node.log()


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        (image(1, encoding="bgr8"), "image 32x24 bgr8: the policy needs rgb8 32x24; not answered"),
        (image(2, height=16, width=16), "image 16x16 rgb8: the policy needs rgb8 32x24"),
    ],
    ids=["wrong encoding", "another image size than the checkpoint's"],
)
def test_the_policy_does_not_answer_an_image_it_cannot_use(policy_node, bad, reason):
    node, probe = policy_node
    assert send_and_answer(node, probe, bad, reason, 100 + bad.header.stamp.sec), node.log()
    assert bad.header.stamp.sec not in probe.answers


@pytest.mark.parametrize(
    "bad",
    [image(3, step=3 * 32 - 3), image(4, size=100)],
    ids=["step shorter than a row", "data shorter than height x step"],
)
def test_the_policy_refuses_an_image_whose_step_or_size_does_not_hold_it(policy_node, bad):
    node, probe = policy_node
    assert node.alive(), "the policy died on an earlier row"
    assert send_and_answer(node, probe, bad, "step", 100 + bad.header.stamp.sec), node.log()
    assert bad.header.stamp.sec not in probe.answers


# --- Joy messages the teleop cannot use: one teleop (source:=joy) takes every row -------------


@pytest.fixture(scope="module")
def joy_teleop(tmp_path_factory):
    """A teleop with source:=joy, and a probe that publishes Joy and reads its status."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus

    from dart_bringup.launch import free_domain
    from dart_bringup.probe import GraphProbe
    from dart_interface.qos import LATCHED_QOS

    with free_domain() as domain:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        probe = GraphProbe(context, "joy_probe")
        probe.inputs = []
        seen = probe.inputs.append
        probe.subscribe(DiagnosticStatus, "dart/teleop/status", lambda m: seen(m.message),
                        LATCHED_QOS)  # fmt: skip
        probe.joy = probe.node.create_publisher(Joy, "joy", 10)
        node = NodeProcess("dart_teleop", "teleop", {"source": "joy"}, domain=domain,
                           log_dir=tmp_path_factory.mktemp("joy"))  # fmt: skip
        with node:
            probe.wait(lambda: probe.joy.get_subscription_count() > 0 and probe.inputs, 60,
                       "the teleop")  # fmt: skip
            yield node, probe
        probe.destroy()
        context.try_shutdown()


def joy(axes):
    buttons = [0] * 11
    buttons[4] = 1  # the enable button (LB) held: the axes would drive
    return Joy(axes=[float(a) for a in axes], buttons=buttons)


def joy_says(node, probe, msg, expected) -> bool:
    """Publish `msg` until the teleop's status input says `expected`."""
    for _ in range(20):
        probe.joy.publish(msg)
        if probe.spin_until(lambda: any(expected in text for text in probe.inputs), 1.0):
            break
    return node.alive() and any(expected in text for text in probe.inputs)


@pytest.mark.parametrize(
    ("axes", "expected"),
    [
        ([0, np.nan, 0, 0, 0, 0, 0, 0], "malformed Joy: axes[1] must be finite; got nan"),
        ([0, np.inf, 0, 0, 0, 0, 0, 0], "malformed Joy: axes[1] must be finite; got inf"),
        ([0, 0], "malformed Joy: axes has 2 values; axis_angular.yaw = 3 needs at least 4"),
    ],
    ids=["NaN", "Inf", "too few axes"],
)
def test_the_teleop_stops_on_a_joy_it_cannot_use_and_says_why(joy_teleop, axes, expected):
    node, probe = joy_teleop
    assert joy_says(node, probe, joy(axes), expected), (probe.inputs, node.log())
    assert joy_says(node, probe, joy([0, 0.5, 0, 0, 0, 0, 0, 0]), "normal: [+0.050"), probe.inputs


def test_the_teleop_refuses_a_joy_axis_outside_minus_one_to_one(joy_teleop):
    node, probe = joy_teleop
    probe.inputs.clear()
    huge = joy([0, 1e9, 0, 0, 0, 0, 0, 0])
    assert joy_says(node, probe, huge, "axes[1] must be in [-1, 1]"), (probe.inputs, node.log())
    for _ in range(5):  # and it stays refused: never a 1e8 m/s clean label (as it was before)
        probe.joy.publish(huge)
        probe.spin_for(0.2)
    assert node.alive(), node.log()
    assert not any("normal: [+100000000.0" in text for text in probe.inputs), probe.inputs
    assert joy_says(node, probe, joy([0, 0.5, 0, 0, 0, 0, 0, 0]), "normal: [+0.050"), probe.inputs


def test_a_camera_info_that_does_not_match_its_image_is_named_and_the_images_still_train(
    tmp_path,
):
    from bagmaker import EpisodeSpec, make_session

    from dart_trainer.dataset import load_session

    root = tmp_path / "s"  # images 6 wide, 4 high; episode 1's camera_info says 640x480
    specs = [EpisodeSpec(steps=4, camera_info=(6, 4)), EpisodeSpec(steps=4, camera_info=(640, 480))]
    make_session(root, [*specs, EpisodeSpec(steps=4)])
    report = load_session(root).report
    assert [e.camera_info_mismatch for e in report.episodes] == [0, 5, 0]  # 4 steps, 1 terminal
    assert report.total["samples"] == 12  # all three train: the images are what they are
    expected = ("episode_0001: hsr/head_camera/camera_info at stamp ",
                " has width 640, height 480; expected the image's width 6, height 4 (5 of 5 "
                "images)")  # fmt: skip
    assert all(part in report.summary() for part in expected), report.summary()
    code, output = run(["ros2", "run", "dart_trainer", "train", "--sessions", str(root),
                        "--out", str(tmp_path / "ckpt"), "--epochs", "1",
                        "--heldout-fraction", "0.34", "--val-fraction", "0"], tmp_path)  # fmt: skip
    assert code == 0, output
    assert f"train: warning: {root}/episode_0001: " in output and expected[1] in output, output


def test_the_recorder_names_a_camera_info_that_does_not_match_its_images_as_they_come(
    tmp_path, domain, ros_context
):
    """Live, over DDS: the recorder logs the mismatch (field and expected value) and still
    records both; a matching pair afterwards says nothing more."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import CameraInfo

    from dart_interface.qos import LATCHED_QOS, LOCKSTEP_QOS
    from dart_interface.status import EpisodeStatus, RecorderStatus

    data = tmp_path / "data"
    recorder = NodeProcess("dart_teleop", "recorder", {"data_dir": str(data), "session": "s"},
                           domain=domain, log_dir=tmp_path)  # fmt: skip
    node = rclpy.create_node("camera_source", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    status = node.create_publisher(DiagnosticStatus, "hsr/episode", LATCHED_QOS)
    image = node.create_publisher(Image, "hsr/head_camera/image_raw", LOCKSTEP_QOS)
    info = node.create_publisher(CameraInfo, "hsr/head_camera/camera_info", LOCKSTEP_QOS)
    # Both sides matched: DDS matches writer and reader separately, and a sample sent before
    # the recorder's reader knows the writer is lost to it (the first pair was, once, in CI).
    heard = []
    node.create_subscription(
        DiagnosticStatus,
        "dart/recorder/status",
        lambda m: heard.append(RecorderStatus.from_msg(m)),
        LATCHED_QOS,
    )
    topics = ("/hsr/episode", "/hsr/head_camera/image_raw", "/hsr/head_camera/camera_info")
    try:
        deadline = time.monotonic() + 30
        while min(p.get_subscription_count() for p in (status, image, info)) < 1 or not (
            heard and all(heard[-1].matched.get(t, 0) >= 1 for t in topics)
        ):
            assert time.monotonic() < deadline, recorder.log()
            executor.spin_once(timeout_sec=0.1)
        for k, (height, width) in enumerate([(480, 640), (480, 640), (4, 6)]):
            ns = 10**9 + k * 10**8
            stamp = divmod(ns, 10**9)
            msg = Image(height=4, width=6, encoding="rgb8", step=18, data=bytes(72))
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
            image.publish(msg)
            cam = CameraInfo(height=height, width=width)
            cam.header.stamp.sec, cam.header.stamp.nanosec = stamp
            info.publish(cam)
            status.publish(EpisodeStatus(episode=0, stamp=ns, start_stamp=10**9, step=k).to_msg())
            executor.spin_once(timeout_sec=0.2)
        line = "hsr/head_camera/camera_info at stamp 1000000000 has width 640, height 480; " \
               "expected the image's width 6, height 4 (both recorded)"  # fmt: skip
        deadline = time.monotonic() + 20
        while line not in recorder.log():
            assert time.monotonic() < deadline, recorder.log()
            time.sleep(0.2)
    finally:
        node.destroy_node()
        assert recorder.stop() == 0, recorder.log()
    assert recorder.log().count("expected the image's width") == 1, recorder.log()
    (entry,) = json.loads((data / "s" / "manifest.json").read_text())["episodes"]
    counts = entry["counts"]
    assert counts["/hsr/head_camera/image_raw"] == counts["/hsr/head_camera/camera_info"] == 3

"""`ros2 topic|node|param|service|bag` of the minimal ros2, against a real sim over real DDS.

Every command runs as its own process: the checkout's launch_scripts/ros2 (what set-up installs
as .venv/bin/ros2) on the test's domain. The expected output is ros2cli's (Jazzy) format,
written as a regex beside the ros2cli source that prints it.
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from bagmaker import EpisodeSpec, make_session

from dart_bringup.launch import NodeProcess, default_signals, free_domain, graph_env

ROOT = Path(__file__).resolve().parents[1]
ROS2 = ROOT / "launch_scripts" / "ros2"
graph = pytest.mark.graph
SIM_PARAMS = {
    "lockstep": False,
    "image_width": 32,
    "image_height": 32,
    "control_rate_hz": 10.0,
    "horizon": 100000,
}
EPISODE_KEYS = {
    "episode",
    "seed",
    "step",
    "done",
    "success",
    "goal_visible",
    "path_clear",
    "goal_pixels",
    "stamp",
    "start_stamp",
}  # docs/interface.md


def ros2(*args, domain=0, timeout=60) -> subprocess.CompletedProcess:
    env = {**os.environ, **graph_env(domain)}
    return subprocess.run(
        [sys.executable, str(ROS2), *args], env=env, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One real-time sim for the module's graph tests; yields its domain."""
    with free_domain() as domain:
        logs = tmp_path_factory.mktemp("logs")
        with NodeProcess("hsr_sim", "sim", SIM_PARAMS, domain=domain, log_dir=logs) as node:
            assert node.wait_for_log("episode 0 seed 0", timeout=90), node.log()
            yield domain
            assert node.alive(), node.log()


@graph
def test_topic_list_shows_the_contracts_topics_with_their_types(sim):
    out = ros2("topic", "list", "-t", domain=sim)
    assert out.returncode == 0, out.stderr
    # ros2topic/verb/list.py: print(f"{topic_name} [{', '.join(topic_types)}]"), sorted by name
    lines = out.stdout.splitlines()
    pairs = dict(re.fullmatch(r"(/\S+) \[([\w/, ]+)\]", line).groups() for line in lines)
    assert lines == sorted(lines)
    assert {
        "/clock": "rosgraph_msgs/msg/Clock",
        "/hsr/head_camera/image_raw": "sensor_msgs/msg/Image",
        "/hsr/head_camera/camera_info": "sensor_msgs/msg/CameraInfo",
        "/hsr/joint_states": "sensor_msgs/msg/JointState",
        "/hsr/objects": "geometry_msgs/msg/PoseArray",
        "/hsr/episode": "diagnostic_msgs/msg/DiagnosticStatus",
        "/hsr/cmd_vel": "geometry_msgs/msg/TwistStamped",  # the sim subscribes
    }.items() <= pairs.items()
    plain = ros2("topic", "list", domain=sim).stdout.splitlines()
    assert plain == list(pairs)


@graph
def test_topic_echo_once_prints_the_episode_status_as_yaml(sim):
    out = ros2("topic", "echo", "hsr/episode", "--once", domain=sim)
    assert out.returncode == 0, out.stderr
    # ros2topic/verb/echo.py: print(message_to_yaml(msg, ...), end='---\n')
    assert out.stdout.endswith("\n---\n") and out.stdout.count("---\n") == 1
    status = yaml.safe_load(out.stdout.removesuffix("---\n"))
    assert list(status) == ["level", "name", "message", "hardware_id", "values"]
    assert status["level"] == "\0" and status["name"] == "hsr/episode"  # a byte: its character
    values = {kv["key"]: kv["value"] for kv in status["values"]}
    assert set(values) == EPISODE_KEYS
    assert all(isinstance(v, str) for v in values.values()) and values["done"] == "false"


@graph
def test_echo_truncates_an_images_data_as_ros2_does(sim):
    image = ros2("topic", "echo", "/hsr/head_camera/image_raw", "--once", domain=sim)
    assert image.returncode == 0, image.stderr
    msg = yaml.safe_load(image.stdout.removesuffix("---\n"))
    assert (msg["height"], msg["width"], msg["encoding"], msg["step"]) == (32, 32, "rgb8", 96)
    assert set(msg["header"]) == {"stamp", "frame_id"} and set(msg["header"]["stamp"]) == {
        "sec",
        "nanosec",
    }
    # rosidl_runtime_py convert.py: a sequence over truncate_length (128) keeps 128 items + '...'
    assert len(msg["data"]) == 129 and msg["data"][-1] == "..."
    assert all(isinstance(v, int) and 0 <= v <= 255 for v in msg["data"][:-1])

    no_arr = ros2("topic", "echo", "hsr/head_camera/image_raw", "--once", "--no-arr", domain=sim)
    assert yaml.safe_load(no_arr.stdout.removesuffix("---\n"))["data"] == (
        "<sequence type: uint8, length: 3072>"
    )
    field = ros2(
        "topic", "echo", "hsr/joint_states", "--once", "--field", "header.stamp", domain=sim
    )
    assert set(yaml.safe_load(field.stdout.removesuffix("---\n"))) == {"sec", "nanosec"}
    bad = ros2("topic", "echo", "hsr/joint_states", "--once", "--field", "header.stmp", domain=sim)
    assert bad.returncode == 1 and "Invalid field 'header.stmp'" in bad.stderr
    assert "'stamp'" in bad.stderr  # what is there


# ros2topic/verb/hz.py, ROSTopicHz.print_hz:
# 'average rate: %.3f\n\tmin: %.3fs max: %.3fs std dev: %.5fs window: %s'
HZ = re.compile(
    r"average rate: (\d+\.\d{3})\n\tmin: (\d+\.\d{3})s max: (\d+\.\d{3})s "
    r"std dev: (\d+\.\d{5})s window: (\d+)\n"
)


@graph
def test_topic_hz_reports_the_sims_control_rate(sim, tmp_path):
    log = tmp_path / "hz.out"
    env = {**os.environ, **graph_env(sim)}
    with open(log, "w") as out:
        hz = subprocess.Popen(
            [sys.executable, str(ROS2), "topic", "hz", "hsr/joint_states"],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            preexec_fn=default_signals,  # SIGINT may be ignored here (pytest started as `cmd &`)
        )
    try:
        deadline = time.monotonic() + 60
        while len(HZ.findall(log.read_text())) < 3 and hz.poll() is None:
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
    finally:
        hz.send_signal(signal.SIGINT)
        code = hz.wait(20)
    reports = HZ.findall(log.read_text())
    assert len(reports) >= 3, log.read_text()
    assert code == 0, log.read_text()  # Ctrl-C ends it cleanly
    rate, low, high, std_dev, window = (float(x) for x in reports[-1])
    assert 5.0 < rate < 15.0  # control_rate_hz 10 in real time, on a loaded machine
    assert low <= 1 / rate <= high and std_dev < high
    assert [int(r[4]) for r in reports] == sorted(int(r[4]) for r in reports) and window > 10


@graph
def test_topic_info_counts_publishers_and_subscriptions(sim):
    # ros2topic/verb/info.py: 'Type: %s', 'Publisher count: %d', 'Subscription count: %d'
    out = ros2("topic", "info", "hsr/cmd_vel", domain=sim)
    assert out.stdout == (
        "Type: geometry_msgs/msg/TwistStamped\nPublisher count: 0\nSubscription count: 1\n"
    )
    verbose = ros2("topic", "info", "/hsr/joint_states", "-v", domain=sim).stdout
    # with -v every line ends in a blank line, and each endpoint is rclpy's TopicEndpointInfo
    assert verbose.startswith("Type: sensor_msgs/msg/JointState\n\nPublisher count: 1\n\n")
    assert (
        "Node name: sim\nNode namespace: /\n" in verbose and "Endpoint type: PUBLISHER" in verbose
    )
    unknown = ros2("topic", "info", "/no/such/topic", domain=sim)
    assert unknown.returncode == 1 and unknown.stderr == "Unknown topic '/no/such/topic'\n"


@graph
def test_node_list_shows_the_sim(sim):
    # ros2node/verb/list.py: one fully qualified name per line, sorted, hidden ones left out
    out = ros2("node", "list", domain=sim)
    assert out.returncode == 0 and out.stdout == "/sim\n", out.stderr


@graph
def test_param_list_and_get_answer_in_ros2params_words(sim):
    # ros2param/verb/list.py: '  ' + name per line, sorted
    names = ros2("param", "list", "/sim", domain=sim).stdout.splitlines()
    assert names == sorted(names) and all(n.startswith("  ") for n in names)
    assert {"  control_rate_hz", "  horizon", "  seed", "  object_names"} <= set(names)
    # ros2param/verb/get.py: print(label, value), the label by the parameter's type
    expected = {
        "control_rate_hz": "Double value is: 10.0",
        "image_width": "Integer value is: 32",
        "lockstep": "Boolean value is: False",
        "object_names": re.escape("String values are: ['mustard_bottle', ") + r".*\]",
    }
    for name, line in expected.items():
        out = ros2("param", "get", "/sim", name, domain=sim)
        assert out.returncode == 0 and re.fullmatch(line + "\n", out.stdout), (name, out)
    missing = ros2("param", "get", "/sim", "width", domain=sim)
    assert missing.returncode == 1 and "Parameter not set" in missing.stderr
    assert "width" in missing.stderr


@graph
def test_param_set_changes_a_settable_parameter_and_says_why_not(sim):
    # ros2param/verb/set.py: 'Set parameter successful' / 'Setting parameter failed: ' + reason
    out = ros2("param", "set", "/sim", "seed", "7", domain=sim)
    assert (out.returncode, out.stdout) == (0, "Set parameter successful\n"), out.stderr
    assert ros2("param", "get", "/sim", "seed", domain=sim).stdout == "Integer value is: 7\n"
    refused = {
        ("seed", "-1"): "Parameter seed out of range. Min: 0, Max: 2147483647, value: -1",
        ("image_width", "64"): "Trying to set a read-only parameter: image_width.",
        ("seed", "abc"): "seed: Wrong parameter type, expected 'Type.INTEGER' got "
        "'Type.STRING'; got 'abc'",
    }
    for (name, value), reason in refused.items():
        out = ros2("param", "set", "/sim", name, value, domain=sim)
        assert (out.returncode, out.stdout) == (1, ""), out
        assert out.stderr == f"Setting parameter failed: {reason}\n"
    assert ros2("param", "get", "/sim", "seed", domain=sim).stdout == "Integer value is: 7\n"
    assert ros2("param", "get", "/sim", "image_width", domain=sim).stdout == (
        "Integer value is: 32\n"
    )


@graph
def test_service_list_and_call_reset_the_sim(sim):
    listed = ros2("service", "list", "-t", domain=sim).stdout.splitlines()
    assert listed == sorted(listed)
    assert {
        "/hsr/reset [std_srvs/srv/Trigger]",
        "/sim/set_parameters [rcl_interfaces/srv/SetParameters]",
    } <= set(listed)
    out = ros2("service", "call", "hsr/reset", "std_srvs/srv/Trigger", domain=sim)
    # ros2service/verb/call.py: print('requester: making request: %r\n' % request), then
    # print('response:\n%r\n' % response)
    match = re.fullmatch(
        r"requester: making request: std_srvs\.srv\.Trigger_Request\(\)\n\n"
        r"response:\nstd_srvs\.srv\.Trigger_Response\(success=True, "
        r"message='episode (\d+) seed (\d+)'\)\n\n",
        out.stdout,
    )
    assert out.returncode == 0 and match, out
    status = yaml.safe_load(
        ros2("topic", "echo", "hsr/episode", "--once", domain=sim).stdout.removesuffix("---\n")
    )
    values = {kv["key"]: kv["value"] for kv in status["values"]}
    assert (values["episode"], values["seed"]) == match.groups()  # the episode it started

    bad = ros2("service", "call", "hsr/reset", "std_srvs/srv/Trigger", "{data: true}", domain=sim)
    assert bad.returncode == 1 and "Failed to populate field 'data'" in bad.stderr
    wrong = ros2("service", "call", "hsr/reset", "std_srvs/srv/SetBool", "{data: 1}", domain=sim)
    assert wrong.returncode == 1 and "field 'data': expected true or false" in wrong.stderr
    other = ros2("service", "call", "hsr/reset", "std_srvs/srv/SetBool", domain=sim)
    assert other.returncode == 1
    assert "/hsr/reset has the type std_srvs/srv/Trigger, not std_srvs/srv/SetBool" in other.stderr


@graph
def test_bag_play_runs_the_replay(sim, tmp_path):
    truth = make_session(tmp_path / "s", [EpisodeSpec(steps=12)])
    bag = truth.path / truth.episodes[0].dir
    out = ros2(
        "bag",
        "play",
        str(bag),
        "--rate",
        "4",
        "--topics",
        "dart/supervisor/cmd_vel",
        "--delay",
        "0.1",
        domain=sim,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "done: published 12 messages" in out.stderr and "at rate 4.0" in out.stderr


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_info_prints_rosbag2s_table_with_the_counts_written(tmp_path, storage):
    truth = make_session(tmp_path / "s", [EpisodeSpec(steps=12)], storage=storage)
    bag = truth.path / truth.episodes[0].dir
    out = ros2("bag", "info", str(bag))
    assert out.returncode == 0, out.stderr
    (file,) = [p for p in bag.iterdir() if p.name != "metadata.yaml"]
    size = file.stat().st_size / 1024
    # rosbag2_py/format_output (Jazzy): 19-column labels, sizes in KiB with one decimal,
    # time points as '%b %e %Y %H:%M:%S.<ns> (<sec>.<ns>)', one line per topic
    start, end = (int(truth.episodes[0].stamps[i]) for i in (0, -1))
    table = (
        "\n"
        f"Files:             {file.name}\n"
        f"Bag size:          {size:.1f} KiB\n"
        f"Storage id:        {storage}\n"
        "ROS Distro:        rosbags\n"
        "Duration:          1.200000000s\n"
        rf"Start:             \w{{3}} [ \d]\d \d{{4}} [\d:]{{8}}\.000000007 \(1000\.000000007\)\n"
        rf"End:               \w{{3}} [ \d]\d \d{{4}} [\d:]{{8}}\.200000007 \(1001\.200000007\)\n"
        "Messages:          51\n"
        "Topic information: "
    )
    assert re.match(table, out.stdout), out.stdout
    assert end - start == 1_200_000_000
    topics = re.findall(
        r"Topic: (\S+) \| Type: (\S+) \| Count: (\d+) \| Serialization "
        r"Format: cdr\n",
        out.stdout,
    )
    assert {t: (ty, int(n)) for t, ty, n in topics} == {
        "/hsr/head_camera/image_raw": ("sensor_msgs/msg/Image", 13),  # 12 steps + terminal
        "/hsr/episode": ("diagnostic_msgs/msg/DiagnosticStatus", 13),
        "/dart/supervisor/cmd_vel": ("geometry_msgs/msg/TwistStamped", 12),
        "/hsr/cmd_vel": ("geometry_msgs/msg/TwistStamped", 12),
        "/dart/sigma": ("std_msgs/msg/Float64MultiArray", 1),
    }
    assert out.stdout.endswith("Service:           0\nService information: \n")
    session = ros2("bag", "info", str(truth.path))
    assert session.returncode == 1 and "session directory" in session.stderr
    assert "episode_0000" in session.stderr


@pytest.mark.parametrize(
    ("argv", "what", "advice"),
    [
        (["launch", "dart_bringup", "x.launch.py"], "ros2 launch", "install a full ROS 2 Jazzy"),
        (["doctor"], "ros2 doctor", "install a full ROS 2 Jazzy"),
        (["topic", "pub", "/x", "std_msgs/msg/String"], "ros2 topic pub", "a full ROS 2 Jazzy"),
        (["bag", "record", "-a"], "ros2 bag record", "ros2 run dart_teleop recorder"),
    ],
)
def test_what_is_not_here_exits_2_with_what_to_do(argv, what, advice):
    out = ros2(*argv)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.startswith(f"{what} is not available in this pip-only ROS 2 set-up")
    assert advice in out.stderr


def test_ros2_run_imports_none_of_the_inspection_commands():
    # `ros2 run` starts every node: it must not pay for rclpy or this package
    out = subprocess.run(
        [
            sys.executable,
            "-X",
            "importtime",
            str(ROS2),
            "run",
            "--prefix",
            "echo",
            "dart_teleop",
            "injector",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and out.stdout.strip().endswith("lib/dart_teleop/injector")
    imported = {line.split("|")[-1].strip() for line in out.stderr.splitlines()}
    assert "argparse" in imported  # the trace is there
    assert not {m for m in imported if m.startswith(("dart_bringup", "rclpy"))}
    helped = subprocess.run(
        [sys.executable, str(ROS2), "--help"], capture_output=True, text=True, timeout=60
    )
    assert all(
        f"  {c}" in helped.stdout for c in ("run", "topic", "node", "param", "service", "bag")
    )


def test_yaml_abbreviates_and_truncates_like_rosidl_runtime_py():
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from sensor_msgs.msg import CameraInfo

    from dart_bringup.ros2cli.yaml_format import message_to_yaml

    info = CameraInfo(d=[0.1, 0.2], k=[float(i) for i in range(9)])
    # rosidl_runtime_py convert.py, __abbreviate_array_info and the no_str text
    abbreviated = yaml.safe_load(message_to_yaml(info, no_arr=True, no_str=True))
    assert abbreviated["d"] == "<sequence type: double, length: 2>"
    assert abbreviated["k"] == "<array type: double[9]>"
    assert abbreviated["distortion_model"] == "<string length: <0>>"
    full = message_to_yaml(info)
    assert "\nk:\n- 0.0\n- 1.0\n" in full and yaml.safe_load(full)["d"] == [0.1, 0.2]
    status = DiagnosticStatus(level=b"\x02", name="x" * 10, values=[KeyValue(key="a", value="1")])
    text = message_to_yaml(status, truncate_length=4)
    assert text == (
        "level: \"\\x02\"\nname: xxxx...\nmessage: ''\nhardware_id: ''\nvalues:\n"
        "- key: a\n  value: '1'\n"
    )

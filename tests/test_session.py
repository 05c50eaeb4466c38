"""The session command end to end with the simulated human: real DDS, the real sim, real bags
read back with rosbags (a reader we did not write).

- in real time, its episodes' bags pass the algorithmic ones' checks: every observation but the
  terminal one has its label and its executed command, stamped alike;
- episode keys from dart/operator/key (what the console's buttons send): pause, discard and
  re-record the same start, quit; and a DART round inside the session: the trainer fits after
  the first episodes, publishes Sigma, and later episodes are recorded with it;
- an existing session is refused naming what a kill left open; --resume and the restart
  policy (--respawn-delay, --respawn-max) in the plan.
"""

import re
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from ports import free_port
from std_msgs.msg import String

from dart_bringup import session
from dart_bringup.probe import EpisodeProbe
from dart_interface import names, qos
from dart_interface.manifest import EpisodeRecord, read_manifest
from dart_interface.status import TeleopStatus, TrainerStatus
from dart_teleop.bag import header_stamps
from dart_teleop.session import Session

pytestmark = pytest.mark.graph


def session_command(tmp_path, *argv, console=False):
    ui = ["--port", str(free_port())] if console else ["--no-console"]
    return [sys.executable, "-m", "dart_bringup.session", "--data-dir", str(tmp_path / "data"),
            "--session", "s", *ui, "--source", "simulated", *argv]  # fmt: skip


# With the operator console (the default), the teleop's labels have 3 readers: the session
# waits for all 3 before episode 0 (with 2, the console matched first could leave the recorder
# without the first labels).
@pytest.mark.parametrize("console", [False, True], ids=["no_console", "console"])
def test_a_real_time_simulated_human_session_records_whole_episodes(tmp_path, console):
    run = subprocess.run(
        session_command(tmp_path, "--episodes", "2", "--horizon", "40", "--image", "48x48",
                        "-p", "next_delay:=0.2", console=console),
        capture_output=True, text=True, timeout=240, cwd=tmp_path,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "in real time at 10 Hz" in run.stdout
    assert ("operator console: http://" in run.stdout) == console, run.stdout
    assert "summary: 2 episodes kept" in run.stdout, run.stdout
    records = read_manifest(tmp_path / "data" / "s").episodes
    assert [r.status for r in records] == ["complete", "complete"]
    for record in records:
        assert not any(record.unmatched.values()), record.unmatched
        stamps = header_stamps(tmp_path / "data" / "s" / record.dir)
        images = set(stamps["/hsr/head_camera/image_raw"])
        labels, executed = set(stamps["/dart/supervisor/cmd_vel"]), set(stamps["/hsr/cmd_vel"])
        assert len(images) == record.steps + 1  # the first observation and one per step
        terminal = max(images)  # the observation that ends the episode answers nothing
        assert images - {terminal} <= labels and images - {terminal} <= executed
        assert labels <= images and executed <= images


class KeyProbe(EpisodeProbe):
    def __init__(self, context):
        super().__init__(context, "key_probe")
        self.teleop = None
        self.trainer = TrainerStatus()
        self.keys = self.node.create_publisher(String, names.OPERATOR_KEY, 10)
        self.subscribe(DiagnosticStatus, names.TELEOP_STATUS, self._teleop, qos.LATCHED_QOS)
        self.subscribe(DiagnosticStatus, names.TRAINER_STATUS, self._trainer, qos.LATCHED_QOS)

    def _teleop(self, msg):
        self.teleop = TeleopStatus.from_msg(msg)

    def _trainer(self, msg):
        self.trainer = TrainerStatus.from_msg(msg)

    def press(self, key: str) -> None:
        self.wait(lambda: self.keys.get_subscription_count() >= 1, 30, "the teleop to listen")
        self.keys.publish(String(data=key))


def read_domain(process, lines: list) -> int:
    """The session's ROS_DOMAIN_ID, from its first lines; the rest keep being collected."""
    found = threading.Event()
    domain = []

    def pump():
        for line in process.stdout:
            lines.append(line)
            if not found.is_set() and (m := re.search(r"ROS_DOMAIN_ID=(\d+)", line)):
                domain.append(int(m.group(1)))
                found.set()

    threading.Thread(target=pump, daemon=True).start()
    assert found.wait(60), "".join(lines)
    return domain[0]


def test_episode_keys_and_a_dart_round_inside_a_session(tmp_path):
    lines = []
    process = subprocess.Popen(
        session_command(tmp_path, "--mode", "dart3", "--lockstep", "--train-after", "3",
                        "--epochs", "2", "--horizon", "60", "--image", "48x48",
                        "-p", "next_delay:=0.3"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
    )  # fmt: skip
    context = rclpy.Context()
    try:
        rclpy.init(context=context, domain_id=read_domain(process, lines))
        probe = KeyProbe(context)
        running = lambda episode: lambda: (  # noqa: E731
            episode in probe.statuses and probe.statuses[episode].step >= 5
            and not probe.statuses[episode].done
        )  # fmt: skip
        probe.wait(running(1), 120, "episode 1 to run")
        # The same result twice is printed twice: each is a message on dart/teleop/key_results.
        # (Read as changes of dart/teleop/status, the second went unsaid.)
        probe.press("jump")
        probe.press("jump")
        seed = probe.statuses[1].seed
        probe.press("discard")
        probe.wait(lambda: 2 in probe.statuses, 60, "the re-recorded episode")
        assert probe.statuses[2].seed == seed  # the same start again
        probe.press("pause")
        probe.wait(lambda: probe.teleop is not None and probe.teleop.paused
                   and probe.recorder.paused, 30, "the pause")  # fmt: skip
        probe.press("pause")
        probe.wait(lambda: not probe.teleop.paused and not probe.recorder.paused, 30, "resume")
        probe.wait(lambda: probe.trainer.state in ("done", "failed"), 300, "the first round")
        assert probe.trainer.state == "done", probe.trainer.message
        after = max(probe.statuses) + 1  # starts after the round: recorded with its Sigma
        probe.wait(lambda: after in probe.statuses and probe.statuses[after].done, 120,
                   f"episode {after} to end")  # fmt: skip
        probe.press("quit")
        assert process.wait(60) == 0, "".join(lines)
    finally:
        if process.poll() is None:  # SIGTERM: the session stops its nodes (SIGKILL would not)
            process.terminate()
            try:
                process.wait(60)
            except subprocess.TimeoutExpired:
                process.kill()
        context.try_shutdown()
    time.sleep(0.1)
    output = "".join(lines)
    assert "discard: moved to discarded/episode_0001" in output, output
    assert output.count("jump: refused: episode key must be one of") == 2, output
    assert "summary: round 1 Sigma diag" in output
    records = read_manifest(tmp_path / "data" / "s").episodes
    by_status = {}
    for record in records:
        by_status.setdefault(record.status, []).append(record)
    assert [r.seed for r in by_status["discarded"]] == [seed]
    assert [r.seed for r in records].count(seed) == 2
    later = [r for r in records if r.status == "complete" and r.episode >= after]
    assert later and all(r.mode == "gaussian" and any(r.sigma) for r in later)
    first = [r for r in records if r.episode == 0]
    assert not any(first[0].sigma)  # no noise before the first round


def left_open(data, seeds=(5, 6)):
    """A session a SIGKILL left behind: its last episode still `recording`."""
    recorded = Session(data / "s", storage="mcap")
    for number, seed in enumerate(seeds):
        status = "recording" if number == len(seeds) - 1 else "complete"
        recorded.put(EpisodeRecord(number, f"episode_{number:04d}", seed=seed, status=status))
    return recorded.root


def test_an_existing_session_is_refused_naming_what_a_kill_left_open(tmp_path, capsys):
    root = left_open(tmp_path / "data")
    argv = ["--data-dir", str(tmp_path / "data"), "--session", "s", "--no-console",
            "--source", "simulated"]  # fmt: skip
    assert session.main(argv) == 2
    err = capsys.readouterr().err
    assert "1 episode(s) left open" in err and "(episode_0001)" in err, err
    assert f"ros2 run dart_teleop recorder --repair {root}" in err and "--resume" in err
    assert session.main([*argv[:3], "nope", *argv[4:], "--resume"]) == 2
    assert "--resume: no session to continue" in capsys.readouterr().err


def test_resume_and_the_restart_policy_in_the_plan(tmp_path):
    left_open(tmp_path / "data")
    argv = ["--data-dir", str(tmp_path / "data"), "--session", "s", "--no-console",
            "--source", "simulated", "--resume"]  # fmt: skip
    specs = {s.executable: s for s in session.plan(session.parser().parse_args(argv))["specs"]}
    assert specs["recorder"].params["resume"] is True
    assert specs["sim"].params["seed"] == 7  # one above the session's last seed
    assert specs["injector"].params["seed"] == 7
    assert not specs["sim"].respawn
    for name in ("recorder", "injector", "teleop"):
        spec = specs[name]
        assert (spec.respawn, spec.respawn_delay, spec.respawn_max_retries) == (True, 1.0, 3)
    argv += ["--seed", "40", "--respawn-max", "0"]
    specs = {s.executable: s for s in session.plan(session.parser().parse_args(argv))["specs"]}
    assert specs["sim"].params["seed"] == 40
    assert not any(s.respawn for s in specs.values())
    with pytest.raises(session.SessionError, match="--respawn-delay must be in"):
        session.plan(session.parser().parse_args([*argv, "--respawn-delay", "-1"]))


def test_the_foxglove_bridge_joins_the_session_on_request(tmp_path):
    argv = ["--data-dir", str(tmp_path / "data"), "--session", "s", "--no-console",
            "--source", "simulated"]  # fmt: skip
    plan = session.plan(session.parser().parse_args(argv))
    assert plan["foxglove"] is None and "foxglove" not in {s.executable for s in plan["specs"]}
    plan = session.plan(session.parser().parse_args([*argv, "--foxglove"]))
    (bridge,) = [s for s in plan["specs"] if s.executable == "foxglove"]
    assert bridge.params == {"port": 8765} and plan["foxglove"] == "ws://127.0.0.1:8765"
    plan = session.plan(session.parser().parse_args([*argv, "--foxglove", "9001"]))
    assert plan["foxglove"] == "ws://127.0.0.1:9001"
    with pytest.raises(session.SessionError, match=r"--foxglove PORT must be in \[1, 65535\]"):
        session.plan(session.parser().parse_args([*argv, "--foxglove", "0"]))


def test_prefix_and_discovery_range_in_the_plan(tmp_path):
    argv = ["--data-dir", str(tmp_path / "data"), "--session", "s", "--no-console",
            "--source", "simulated", "--mode", "dart3"]  # fmt: skip
    plan = session.plan(session.parser().parse_args(argv))
    assert plan["discovery_env"] == {} and not any(s.prefix for s in plan["specs"])
    plan = session.plan(
        session.parser().parse_args(
            [*argv, "--prefix", "trainer=ip netns exec 'host b'", "--discovery-range", "subnet"]
        )
    )
    specs = {s.executable: s for s in plan["specs"]}
    assert specs["trainer"].prefix == ("ip", "netns", "exec", "host b")
    assert not any(s.prefix for name, s in specs.items() if name != "trainer")
    assert plan["discovery_env"] == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert all(s.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" for s in specs.values())
    for bad, reason in (("trainer", "--prefix must be NODE=COMMAND"),
                        ("trainer=", "--prefix must be NODE=COMMAND"),
                        ("policy=nice", r"NODE must be one of this session's nodes \['recorder'"),
                        ("sim=nice 'x", "--prefix sim: COMMAND")):  # fmt: skip
        with pytest.raises(session.SessionError, match=reason):
            session.plan(session.parser().parse_args([*argv, "--prefix", bad]))

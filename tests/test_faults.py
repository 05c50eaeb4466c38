"""Node faults: SIGKILLed nodes mid-session, over real DDS with the real sim and recorder.

- the restart policy (launch.restart_decision, NodeSpec's respawn fields) without processes;
- a real-time session graph (session_graph with respawn): the injector SIGKILLed mid-episode
  -> the base stops within watchdog_timeout (positions in hsr/joint_states) and hsr/episode
  says why; the respawned injector's commands move it again; the recorder SIGKILLed -> its
  respawn (resume:=true) repairs the open episode and records the next ones; closed episodes
  stay `complete`;
- lockstep: no command for watchdog_timeout -> hsr/episode warns, the sim does not step;
- the session command: a SIGKILLed teleop is restarted; a SIGKILLed session leaves no node
  (and a node whose shutdown hangs exits stop_grace after its SIGTERM, code 3);
  a recorder or session started on what a kill left open names the repair, and `--resume`
  repairs it and records on.
"""

import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import CameraInfo, JointState

from dart_bringup.graphs import STOP_FIRST, SessionSpec, session_graph
from dart_bringup.launch import Graph, NodeProcess, NodeSpec, restart_decision
from dart_bringup.probe import RECORDED, SimProbe
from dart_interface import names, qos
from dart_interface.manifest import EpisodeRecord, read_manifest
from dart_teleop.session import Session

pytestmark = pytest.mark.graph
RATE = 10.0  # Hz: the real-time sim
WATCHDOG = 0.5  # s
BASE = ("base_x", "base_y", "base_theta")
STILL = 1e-5  # m or rad per step: a base that moves less is standing (driven: ~1e-2)
MOVING = 1e-3  # m or rad over several steps: a base that moves more is driven
SETTLE = 2  # steps the base's velocity takes to decay after the zero command (~1e-4, 1e-5)
STALL = "no command on /hsr/cmd_vel"  # how hsr/episode's message starts, level WARN


# --- the restart policy -------------------------------------------------------------------
def test_the_restart_policy_follows_respawn_delay_and_max_retries():
    never = NodeSpec("p", "n")
    assert restart_decision(never, 0, 100.0, code=-9) == "end"
    spec = NodeSpec("p", "n", respawn=True, respawn_delay=2.0, respawn_max_retries=2)
    assert restart_decision(spec, 0, 1.9, code=-9) == "wait"
    assert restart_decision(spec, 0, 2.0, code=-9) == "restart"
    assert restart_decision(spec, 1, 5.0, code=1) == "restart"
    assert restart_decision(spec, 2, 5.0, code=-9) == "end"  # the most restarts were used
    always = NodeSpec("p", "n", respawn=True)
    assert restart_decision(always, 1000, 0.0, code=0) == "restart"  # -1: no limit
    # A node whose clean exit ends its part (the teleop's quit) is not restarted; killed, it is.
    assert restart_decision(always, 0, 0.0, expected=True, code=0) == "end"
    assert restart_decision(always, 0, 0.0, expected=True, code=-9) == "restart"
    with pytest.raises(ValueError, match="respawn_delay must be >= 0"):
        NodeSpec("p", "n", respawn=True, respawn_delay=-1.0)
    with pytest.raises(ValueError, match="respawn_max_retries must be -1"):
        NodeSpec("p", "n", respawn=True, respawn_max_retries=-2)


def test_session_graph_respawns_all_but_the_sim_and_resumes_the_recorder(tmp_path):
    spec = SessionSpec(tmp_path, "s")
    plain = dict(source="algorithmic", source_params={}, injector={"mode": "none"}, sim={})
    assert not any(s.respawn for s in session_graph(spec, **plain))
    specs = {s.executable: s for s in session_graph(spec, **plain, respawn=(1.5, 3))}
    assert not specs["sim"].respawn  # a new sim would start its episodes and clock over
    for name in ("recorder", "injector", "teleop"):
        assert specs[name].respawn and specs[name].respawn_delay == 1.5
        assert specs[name].respawn_max_retries == 3
    assert specs["recorder"].respawn_params == {"resume": True}
    assert "resume" not in specs["recorder"].params  # the first one creates the session


# --- a real-time session graph --------------------------------------------------------------
def base(probe, stamp) -> np.ndarray:
    return np.array([probe.joints[stamp][j] for j in BASE])


def moving(probe) -> bool:
    """The base moved over the latest 5 joint states."""
    latest = sorted(probe.joints)[-5:]
    return len(latest) == 5 and np.abs(base(probe, latest[-1]) - base(probe, latest[0])).max() > (
        MOVING)  # fmt: skip


def running(probe, episode, steps):
    return lambda: (episode in probe.statuses and probe.statuses[episode].step >= steps
                    and not probe.statuses[episode].done)  # fmt: skip


def nanoseconds(stamp: tuple) -> int:
    return stamp[0] * 10**9 + stamp[1]


def steps(start_ns: int, end_ns: int) -> float:
    return (end_ns - start_ns) * RATE * 1e-9


def stall(probe, episode, after: int = -1):
    """The first hsr/episode of `episode` stamped after `after` with the watchdog's warning,
    and its stamp."""
    for status in probe.episodes:
        if (status["episode"] == str(episode) and int(status["stamp"]) > after
                and status["message"].startswith(STALL)):  # fmt: skip
            return status, int(status["stamp"])
    return None


def rejoined(probe, episode, after: int):
    """The stamp of the first status of `episode` after `after` that says running again."""
    for status in probe.episodes:
        if (status["episode"] == str(episode) and int(status["stamp"]) > after
                and status["message"] == "running"):  # fmt: skip
            return int(status["stamp"])
    return None


def kill(graph, name) -> int:
    pid = graph.nodes[name].pid
    os.killpg(pid, signal.SIGKILL)
    return pid


def closed(session_dir) -> int:
    return sum(e.status != "recording" for e in read_manifest(session_dir).episodes)


def levels(probe) -> set:
    return {level for level, _ in probe.levels}


class FaultProbe(SimProbe):
    """A SimProbe that counts the recorder's status messages (a respawned one's included)
    and keeps hsr/episode's levels with its messages."""

    def __init__(self, context, *, graph=None):
        super().__init__(context, graph=graph)
        self.recorder_messages = 0
        self.levels = set()  # (level, message) of hsr/episode

    def _episode(self, msg):
        super()._episode(msg)
        self.levels.add((int.from_bytes(msg.level), msg.message))

    def _recorder(self, msg):
        super()._recorder(msg)
        self.recorder_messages += 1


def test_sigkilled_nodes_stop_the_base_rejoin_and_the_recorder_repairs(ros_context, domain,
                                                                        tmp_path):  # fmt: skip
    session = SessionSpec(tmp_path / "data", "s")
    sim = {"lockstep": False, "control_rate_hz": RATE, "horizon": 400, "seed": 3,
           "image_width": 32, "image_height": 32, "watchdog_timeout": WATCHDOG}  # fmt: skip
    # respawn_delay 2 s: the base stands still for a while before the new injector drives it
    specs = session_graph(session, source="algorithmic", source_params={},
                          injector={"mode": "none"}, sim=sim, respawn=(2.0, 2))  # fmt: skip
    with Graph(specs, domain=domain, log_dir=tmp_path / "logs") as graph:
        probe = FaultProbe(ros_context, graph=graph)
        probe.wait(lambda: probe.reset_client.service_is_ready()
                   and probe.node.count_subscribers(names.EXECUTED_CMD) >= 2
                   and probe.node.count_subscribers(names.OBJECTS) >= 2, 60,
                   "the graph to connect")  # fmt: skip
        probe.wait_recorder(RECORDED, timeout=60)
        probe.spin_for(0.5)

        probe.reset()  # episode 0: closed complete by the next reset
        probe.wait(running(probe, 0, 5), 60, "episode 0 to run")
        probe.reset()
        probe.wait(running(probe, 1, 6), 60, "episode 1 to run")
        # Driven (the sim may match the injector's commands some steps after the probe does).
        probe.wait(lambda: moving(probe) and running(probe, 1, 1)(), 60, "the base to move")

        # The injector dies: the sim holds its last command watchdog_timeout, then stops. (Its
        # warning after the kill: under load, commands can stall for 0.5 s before it; CI29.)
        heard = max(int(status["stamp"]) for status in probe.episodes)
        kill(graph, "injector")
        probe.wait(lambda: stall(probe, 1, heard) is not None, 60, "the sim's watchdog")
        warned, tripped = stall(probe, 1, heard)
        assert warned["message"] == (
            "no command on /hsr/cmd_vel for 0.5 s: the base is stopped (zero command)"
        )
        probe.wait(lambda: graph.restarts["injector"] == 1, 60, "the injector's respawn")
        # The sim says "running" again once it hears the new injector (it may match the probe
        # sooner than the sim: the probe's view of the commands is not the sim's).
        probe.wait(lambda: rejoined(probe, 1, tripped) is not None, 60, "commands to flow")
        resumed = rejoined(probe, 1, tripped)
        probe.wait(lambda: steps(resumed, max(map(nanoseconds, probe.joints))) >= 10, 60,
                   "steps after it")  # fmt: skip
        assert levels(probe) == {0, 1}  # OK, then WARN while stalled, then OK again
        last = max(nanoseconds(s) for s in probe.commands if nanoseconds(s) < tripped)
        # Steps only come slower than RATE under load, never faster: within watchdog_timeout
        # of the dead injector's last command is at most WATCHDOG * RATE steps, +1 for the
        # first tick past it, +2 for the injector's lag behind the sim (measured: 6).
        assert steps(last, tripped) <= round(WATCHDOG * RATE) + 3, steps(last, tripped)
        settled = tripped + round(SETTLE * 1e9 / RATE)
        stalled = sorted(s for s in probe.joints if settled < nanoseconds(s) < resumed)
        assert len(stalled) >= 8, (len(stalled), graph.events)  # respawn_delay: ~20 steps
        poses = np.array([base(probe, s) for s in stalled])
        assert np.abs(np.diff(poses, axis=0)).max() < STILL, poses  # the base stood still
        later = max(probe.joints)
        assert np.abs(base(probe, later) - poses[-1]).max() > MOVING  # and moves again
        assert graph.events == [f"injector exited with code -9; restarted (1 of 2) as pid "
                                f"{graph.nodes['injector'].pid}"]  # fmt: skip

        # The recorder dies mid-episode: its respawn repairs the open bag, then records on.
        probe.reset()
        probe.wait(running(probe, 2, 5), 60, "episode 2 to run")
        probe.wait(lambda: closed(session.dir) == 2, 60, "episodes 0 and 1 to close")
        kill(graph, "recorder")
        probe.wait(lambda: graph.restarts["recorder"] == 1, 60, "the recorder's respawn")
        heard = probe.recorder_messages  # the dead one sends nothing more
        probe.wait(lambda: probe.recorder_messages > heard, 60, "the new recorder's status")
        probe.wait_recorder(RECORDED, timeout=60)
        probe.spin_for(0.5)
        probe.reset()
        probe.wait(running(probe, 3, 5), 60, "episode 3 to run")
        graph.stop(first=STOP_FIRST)  # the recorder last: it closes episode 3 cleanly
        probe.destroy()
    records = read_manifest(tmp_path / "data" / "s").episodes
    assert [(r.episode, r.status) for r in records] == [
        (0, "complete"), (1, "complete"), (2, "repaired"), (3, "complete")]  # fmt: skip
    assert any(records[1].unmatched.values())  # the observations the dead injector left
    assert records[3].seed == records[0].seed + 3  # numbered as the sim counts
    log = (tmp_path / "logs" / "recorder.log").read_text()
    assert "repaired" in log and "joined during the sim's episode 2" in log, log[-2000:]


# --- lockstep: no command, no step, and hsr/episode says so ---------------------------------
def test_lockstep_without_a_command_warns_and_does_not_step(ros_context, domain, tmp_path):
    params = {"lockstep": True, "autostart": True, "image_width": 32, "image_height": 32,
              "watchdog_timeout": 0.3}  # fmt: skip
    with NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path) as sim:
        probe = FaultProbe(ros_context)
        command = probe.node.create_publisher(TwistStamped, names.EXECUTED_CMD,
                                              qos.COMMAND_QOS)  # fmt: skip

        def tripped(step):
            return lambda: any(
                e["step"] == str(step) and e["message"].startswith(STALL) for e in probe.episodes
            )

        probe.wait(tripped(0), 30, "the lockstep watchdog at step 0")
        assert {e["step"] for e in probe.episodes} == {"0"}  # it never stepped on its own
        warning = next(e for e in probe.episodes if e["message"] != "running")["message"]
        assert warning == ("no command on /hsr/cmd_vel for 0.3 s: the base stays stopped "
                           "(lockstep steps only on a command)")  # fmt: skip
        probe.wait(lambda: command.get_subscription_count() >= 1, 30, "the sim to listen")
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(probe.statuses[0].stamp, 10**9)
        command.publish(msg)
        probe.wait(lambda: any(e["step"] == "1" for e in probe.episodes), 30, "step 1")
        first = next(e for e in probe.episodes if e["step"] == "1")
        assert first["message"] == "running"
        assert {(1, warning), (0, "running")} <= probe.levels  # WARN while stalled, then OK
        probe.wait(tripped(1), 30, "the watchdog again at step 1")
        probe.destroy()
        assert "lockstep: no command on /hsr/cmd_vel for step 0 within watchdog_timeout" in (
            sim.log()
        )


# --- the session command: a restarted teleop, and no node outlives a SIGKILLed launcher ------
def gone(pid: int) -> bool:
    """Exited (a zombie nobody reaped counts: it runs nothing)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_line(lines: list, pattern: str, timeout: float, start: int = 0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for index, line in enumerate(lines[start:], start):
            if match := re.search(pattern, line):
                return index, match
        time.sleep(0.05)
    raise AssertionError(f"no line matching {pattern!r} in:\n" + "".join(lines))


def test_a_session_restarts_its_teleop_and_its_nodes_die_with_it(tmp_path):
    command = [sys.executable, "-m", "dart_bringup.session", "--data-dir", str(tmp_path / "d"),
               "--session", "s", "--no-console", "--source", "algorithmic", "--lockstep",
               "--horizon", "150", "--image", "32x32", "--respawn-delay", "0.2"]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, cwd=tmp_path)  # fmt: skip
    lines, pids = [], {}
    pump = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)
    pump.start()
    try:
        started, match = wait_line(lines, r"node pids: (.*)\r?$", 120)
        pids = {name: int(pid) for name, pid in
                (item.split() for item in match[1].strip().split(", "))}  # fmt: skip
        assert set(pids) == {"recorder", "sim", "injector", "teleop"}
        assert not any(gone(pid) for pid in pids.values())
        os.kill(pids["teleop"], signal.SIGKILL)  # lockstep: nothing steps until a new one labels
        restarted, match = wait_line(
            lines, r"teleop exited with code -9; restarted \(1 of 3\) as pid (\d+)", 60
        )
        pids["teleop (restarted)"] = int(match[1])
        ended, _ = wait_line(lines, r"episode 0 \(seed 0\) .* in \d+ steps", 120)
        assert started < restarted < ended  # the new teleop drove the episode to its end
        process.kill()  # SIGKILL: the session cannot stop its nodes; they die with it
        process.wait(30)
        deadline = time.monotonic() + 30
        while not all(gone(pid) for pid in pids.values()) and time.monotonic() < deadline:
            time.sleep(0.1)
        alive = {name: pid for name, pid in pids.items() if not gone(pid)}
        assert not alive, alive
    finally:
        if process.poll() is None:
            process.kill()
        for pid in pids.values():
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)
    records = read_manifest(tmp_path / "d" / "s").episodes
    assert [r.status for r in records] == ["complete"]  # closed on the death signal's SIGTERM


def test_a_recorder_started_on_a_session_a_kill_left_open_names_the_repair(tmp_path):
    session = Session(tmp_path / "s", storage="mcap")
    session.put(EpisodeRecord(0, "episode_0000", seed=1, status="complete"))
    session.put(EpisodeRecord(1, "episode_0001", seed=2))  # `recording`: the recorder was killed
    command = ["ros2", "run", "dart_teleop", "recorder", "--ros-args", "-p",
               f"data_dir:={tmp_path}", "-p", "session:=s"]  # fmt: skip
    run = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stdout + run.stderr
    assert "1 episode(s) left open by a recorder that did not stop cleanly (episode_0001)" in (
        run.stderr)  # fmt: skip
    assert f"`ros2 run dart_teleop recorder --repair {tmp_path / 's'}`" in run.stderr
    assert "pass -p resume:=true to continue it" in run.stderr


def test_a_resumed_session_repairs_what_a_kill_left_open_and_records_on(tmp_path):
    session = Session(tmp_path / "d" / "s", storage="mcap")
    session.put(EpisodeRecord(0, "episode_0000", seed=4, status="complete", steps=9))
    session.put(EpisodeRecord(1, "episode_0001", seed=5))  # left `recording` by a SIGKILL
    command = [sys.executable, "-m", "dart_bringup.session", "--data-dir", str(tmp_path / "d"),
               "--session", "s", "--no-console", "--source", "algorithmic", "--lockstep",
               "--horizon", "15", "--image", "32x32", "--episodes", "1"]  # fmt: skip
    refused = subprocess.run(command, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert refused.returncode == 2 and "(episode_0001)" in refused.stderr, refused.stderr
    run = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=240,
                         cwd=tmp_path)  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    records = read_manifest(tmp_path / "d" / "s").episodes
    # Its bag never reached the disk: nothing to salvage, so `incomplete`, and said why.
    assert [(r.episode, r.status, r.seed) for r in records] == [
        (0, "complete", 4), (1, "incomplete", 5), (2, "complete", 6)]  # fmt: skip
    assert "nothing readable" in records[1].note
    assert 0 < records[2].steps <= 15 and "summary: 2 episodes kept" in run.stdout, run.stdout


# A node whose shutdown hangs (as a middleware teardown or a renderer can), or does not.
STUCK_NODE = """
import sys, time
from rclpy.node import Node
from dart_interface.node_main import run_node
class Node_(Node):
    def __init__(self):
        super().__init__("stuck")
        print("ready", flush=True)
    def destroy_node(self):
        if sys.argv[1] == "hang":
            time.sleep(600)
        return super().destroy_node()
sys.exit(run_node(Node_, "stuck", [], stop_grace=1.0))
"""


@pytest.mark.parametrize("shutdown", ["hang", "clean"])
def test_a_node_whose_shutdown_hangs_still_exits_after_its_grace(domain, shutdown):
    """An orphan gets one SIGTERM (PR_SET_PDEATHSIG) and nothing after it: a hanging
    shutdown must end by itself, with a code and a line that say so; a clean one exits 0."""
    command = [sys.executable, "-c", STUCK_NODE, shutdown]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert process.stdout.readline().strip() == "ready"
        process.send_signal(signal.SIGTERM)
        code = process.wait(30)
    finally:
        if process.poll() is None:
            process.kill()
    err = process.stderr.read()
    if shutdown == "hang":
        assert code == 3, err
        assert "stuck: still shutting down 1 s after SIGTERM; exiting now with code 3" in err
    else:
        assert code == 0 and "still shutting down" not in err, err


@pytest.mark.graph
def test_a_stalled_injectors_backlog_does_not_move_the_real_time_base(
    domain, ros_context, tmp_path
):
    """The injector stops (SIGSTOP: starved of CPU) while the supervisor asks for forward for
    1.5 s and then goes quiet (a teleop killed). Run again, the injector forwards the labels it
    had queued, 1.5-3 s of sim time old: the real-time sim ignores them as stale (more than
    watchdog_timeout old), so the base it had stopped stays where it is."""

    sim = NodeProcess(
        "hsr_sim",
        "sim",
        {"lockstep": False, "image_width": 32, "image_height": 32, "horizon": 100000},
        domain=domain,
        log_dir=tmp_path,
    )
    injector = NodeProcess("dart_teleop", "injector", {"mode": "none"}, domain=domain,
                           log_dir=tmp_path)  # fmt: skip
    probe = SimProbe(ros_context)
    poses, stamp = [], []
    probe.subscribe(
        JointState,
        names.JOINT_STATES,
        lambda m: poses.append(dict(zip(m.name, m.position, strict=True))["base_x"]),
        100,
    )
    probe.subscribe(CameraInfo, names.CAMERA_INFO, lambda m: stamp.append(m.header.stamp), 10)
    labels = probe.node.create_publisher(TwistStamped, names.SUPERVISOR_CMD, qos.COMMAND_QOS)

    def supervise(seconds, vx):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if vx is not None:
                msg = TwistStamped()
                msg.header.stamp, msg.header.frame_id = stamp[-1], "base_footprint"
                msg.twist.linear.x = vx
                labels.publish(msg)
            probe.spin_for(0.1)

    try:
        probe.wait(
            lambda: (
                stamp
                and labels.get_subscription_count() > 0
                and probe.node.count_publishers(names.EXECUTED_CMD) > 0
            ),
            60,
            "the graph",
        )
        supervise(1.0, 0.2)
        assert poses[-1] - poses[0] > 0.05, "the base moves while supervised"
        os.killpg(injector.pid, signal.SIGSTOP)
        try:
            supervise(1.5, 0.2)  # queued in the stopped injector
            supervise(1.5, None)  # the supervisor is gone; the watchdog stops the base
            still = poses[-1]
        finally:
            os.killpg(injector.pid, signal.SIGCONT)
        supervise(1.5, None)
        assert max(abs(x - still) for x in poses[-10:]) < 1e-4, (still, poses[-10:])
        assert sim.wait_for_log("ignored as stale"), sim.log()[-2000:]
        assert sim.alive() and injector.alive()
    finally:
        probe.destroy()
        codes = [injector.stop(), sim.stop()]
    assert codes == [0, 0]

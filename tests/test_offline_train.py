"""Offline training from a session recorded through the real graph, then read by the trainer."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from stats import assert_covariance

from dart_trainer.checkpoint import load_checkpoint
from dart_trainer.dart_math import estimate_sigma
from dart_trainer.dataset import load_session
from dart_trainer.training import predict

ROOT = Path(__file__).resolve().parents[1]


def train(*args: str) -> subprocess.CompletedProcess:
    """`ros2 run dart_trainer train ARGS`, as a user runs it."""
    command = ["ros2", "run", "dart_trainer", "train", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "launch_scripts" / "collect.py"),
            "--episodes",
            "4",
            "--mode",
            "none",
            "--seed",
            "60",
            "--data-dir",
            str(data),
            "--session",
            "bc",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    return data / "bc"


def test_train_cli_fits_estimates_and_scales_sigma(session, tmp_path):
    out = tmp_path / "round1"
    run = train(
        "--sessions",
        str(session),
        "--out",
        str(out),
        "--alpha",
        "3",
        "--heldout-fraction",
        "0.25",
        "--epochs",
        "3",
    )
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads((out / "round.json").read_text())
    assert len(result["heldout"]) == 1 and len(result["trained_on"]) == 3
    # The user's alpha and the absolute multiple it stands for, both said.
    assert f"relative alpha 3: 3 x T tr(Sigma_hat_1) = absolute alpha {result['alpha']:.4g}" in (
        run.stdout
    )
    assert not set(result["heldout"]) & set(result["trained_on"])

    # Sigma_hat is the closed form on the held-out episode's predictions; the relative
    # alpha = 3 (first round: its own reference) makes Sigma exactly 3 Sigma_hat.
    checkpoint = load_checkpoint(out, expect_image_size=(128, 128))
    data = load_session(session)
    names = [f"{session.name}/{e.dir}" for e in data.report.episodes]
    rows = data.episode == names.index(result["heldout"][0])
    error = predict(checkpoint.model, data.images[rows]) - data.labels[rows]
    np.testing.assert_allclose(result["sigma_hat"], error.T @ error / len(error), rtol=1e-6)
    np.testing.assert_allclose(
        estimate_sigma([(error + data.labels[rows], data.labels[rows])]),
        result["sigma_hat"],
        rtol=1e-6,
    )
    np.testing.assert_allclose(result["sigma"], 3 * np.asarray(result["sigma_hat"]), rtol=1e-9)
    assert result["horizon"] == rows.sum()
    np.testing.assert_allclose(checkpoint.sigma_history[-1], result["sigma"])
    assert checkpoint.episodes == result["trained_on"]


def test_train_cli_refuses_bad_input_with_the_reason(session, tmp_path):
    missing = train("--sessions", str(tmp_path / "nope"), "--out", str(tmp_path / "x"))
    assert missing.returncode == 2 and "nope" in missing.stderr
    too_few = train(
        "--sessions", str(session), "--out", str(tmp_path / "y"), "--heldout-fraction", "1.0"
    )
    assert too_few.returncode == 2, too_few.stderr
    assert not (tmp_path / "y").exists()


def test_train_cli_flags_that_its_messages_name_exist(session, tmp_path):
    """An existing --out names --overwrite, which replaces it; --val-fraction 0 trains without
    validation (the message for one episode names it)."""
    out = tmp_path / "ckpt"
    quick = ("--sessions", str(session), "--out", str(out), "--epochs", "1")
    assert train(*quick, "--heldout-fraction", "0").returncode == 0
    again = train(*quick, "--heldout-fraction", "0")
    assert again.returncode == 2 and "`train --overwrite`" in again.stderr
    first = (out / "model.pt").stat().st_mtime_ns
    replaced = train(*quick, "--heldout-fraction", "0", "--overwrite")
    assert replaced.returncode == 0, replaced.stderr
    assert (out / "model.pt").stat().st_mtime_ns != first
    one = tmp_path / "one"
    (one / "episode_0000").parent.mkdir()
    manifest = json.loads((session / "manifest.json").read_text())
    manifest["episodes"] = manifest["episodes"][:1]
    (one / "manifest.json").write_text(json.dumps(manifest))
    (one / "episode_0000").symlink_to(session / "episode_0000")
    lone = ("--sessions", str(one), "--epochs", "1", "--heldout-fraction", "0")
    refused = train(*lone, "--out", str(tmp_path / "a"))
    assert refused.returncode == 2 and "`train --val-fraction 0`" in refused.stderr
    assert train(*lone, "--out", str(tmp_path / "b"), "--val-fraction", "0").returncode == 0


def test_policy_node_drives_the_sim_from_a_checkpoint(session, tmp_path, domain, ros_context):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from dart_bringup.launch import NodeProcess
    from dart_bringup.probe import SimProbe

    out = tmp_path / "policy"
    trained = train(
        "--sessions", str(session), "--out", str(out), "--heldout-fraction", "0", "--epochs", "2"
    )
    assert trained.returncode == 0, trained.stderr
    # The sim's camera and the policy's commands wait until their writers have matched both
    # readers (policy and probe; sim and probe): DDS matches each side on its own, and the
    # probe counts every image and command.
    params = {"checkpoint": str(out), "output": "hsr/cmd_vel", "wait_for_subscribers": 2}
    nodes = [
        NodeProcess(
            "hsr_sim",
            "sim",
            {"seed": 70, "horizon": 25, "autostart": False, "wait_for_subscribers": 2},
            domain=domain,
            log_dir=tmp_path,
        ),
        NodeProcess("dart_trainer", "policy", params, domain=domain, log_dir=tmp_path),
    ]
    probe = SimProbe(ros_context)
    try:
        assert probe.spin_until(
            lambda: (
                probe.node.count_subscribers("hsr/head_camera/image_raw") >= 2
                and probe.hears("hsr/head_camera/image_raw", "hsr/cmd_vel")
            ),
            60,
        )
        probe.reset()
        status = probe.wait_episode_done(0, timeout=120)  # the policy alone drives lockstep
        assert status["step"] == "25" or status["success"] == "true"

        # Every step answered, stamped like its image (the last command may reach the probe
        # after the episode's status: two topics, no order between them).
        def answered():
            return len([s for s in probe.images if s in probe.commands])

        assert probe.spin_until(lambda: answered() >= int(status["step"]), 10), answered()
        setter = probe.node.create_client(SetParameters, "policy/set_parameters")
        bad = Parameter("checkpoint", value=str(tmp_path / "missing")).to_parameter_msg()
        result = probe.call(setter, SetParameters.Request(parameters=[bad])).results[0]
        assert not result.successful and "missing" in result.reason
        assert nodes[1].alive()
    finally:
        probe.destroy()
        codes = [n.stop() for n in nodes]
    assert codes == [0, 0], [n.log() for n in nodes]


def test_trainer_node_publishes_a_sigma_the_injector_applies(
    session, tmp_path, domain, ros_context
):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_msgs.msg import Float64MultiArray, String
    from std_srvs.srv import Trigger

    from dart_bringup.launch import NodeProcess
    from dart_bringup.probe import InjectorProbe
    from dart_interface.qos import LATCHED_QOS
    from dart_interface.status import TrainerStatus

    trainer_params = {
        "sessions": [str(session)],
        "out_dir": str(tmp_path / "runs"),
        "heldout_fraction": 0.25,
        "epochs": 2,
        "alpha": 3.0,
    }
    nodes = [
        # Limits far above the noise: nothing is clipped, the noise is exactly the Sigma.
        NodeProcess(
            "dart_teleop",
            "injector",
            {"mode": "gaussian", "max_linear": 2.0, "max_angular": 3.0},
            domain=domain,
            log_dir=tmp_path,
        ),
        NodeProcess("dart_trainer", "trainer", trainer_params, domain=domain, log_dir=tmp_path),
    ]
    probe = InjectorProbe(ros_context)
    checkpoints, statuses = [], []
    probe.node.create_subscription(
        String,
        "dart/trainer/checkpoint",
        lambda m: checkpoints.append(m.data),
        LATCHED_QOS,
    )
    probe.subscribe(DiagnosticStatus, "dart/trainer/status",
                    lambda m: statuses.append(TrainerStatus.from_msg(m)), LATCHED_QOS)  # fmt: skip
    try:
        probe.wait_for_injector()
        train = probe.node.create_client(Trigger, "dart/trainer/train")
        reply = probe.spin_call(train, Trigger.Request(), settle=True)
        assert reply.success and "round 1 started" in reply.message
        busy = probe.spin_call(train, Trigger.Request(), settle=True)  # answers while it trains
        assert not busy.success and "still training" in busy.message
        assert probe.spin_until(lambda: checkpoints, 240), nodes[1].log()
        assert probe.spin_until(lambda: statuses[-1].state == "done", 10)
        assert (statuses[-1].round, statuses[-1].checkpoint) == (1, checkpoints[-1])
        result = json.loads((Path(checkpoints[-1]) / "round.json").read_text())
        assert probe.wait_for_sigma(np.asarray(result["sigma"]), timeout=20)
        labels = np.random.default_rng(0).uniform(-0.02, 0.02, size=(2000, 3))
        executed = probe.execute(labels)
        assert_covariance(executed - labels, np.asarray(result["sigma"]))

        # A trainer SIGKILLed and started again on its out_dir (the session's respawn) goes
        # on: its latched Sigma, checkpoint and status come back, the next round is round 2.
        nodes[1].process.kill()
        nodes[1].process.wait(30)
        # The reference of the relative alpha comes from round 1's result: made 4x larger
        # there, round 2 must scale by it (its own Sigma_hat, from the same data, would not).
        first = tmp_path / "runs" / "round_01" / "round.json"
        reference = 4 * np.asarray(result["sigma_hat"])
        first.write_text(json.dumps({**result, "sigma_hat": reference.tolist()}))
        sigmas = []
        later = rclpy.create_node("later_joiner", context=ros_context)
        later.create_subscription(Float64MultiArray, "dart/sigma", sigmas.append, LATCHED_QOS)
        probe.executor.add_node(later)
        nodes[1] = NodeProcess("dart_trainer", "trainer", trainer_params, domain=domain,
                               log_dir=tmp_path, append=True)  # fmt: skip
        assert probe.spin_until(lambda: sigmas and statuses[-1].message.startswith(
            "resumed after round 1"), 60), nodes[1].log()  # fmt: skip
        np.testing.assert_allclose(np.reshape(sigmas[-1].data, (3, 3)), result["sigma"])
        assert (statuses[-1].round, statuses[-1].checkpoint) == (1, checkpoints[0])
        # A fresh client for the new server, so that discovery settles before the call
        # (GraphProbe.ready): the old one's answer from the new server was lost once (CI-like
        # load), its call waiting out 30 s.
        train = probe.node.create_client(Trigger, "dart/trainer/train")
        reply = probe.spin_call(train, Trigger.Request(), settle=True)
        assert reply.success and "round 2 started" in reply.message, reply.message
        assert probe.spin_until(lambda: statuses[-1].state == "done" and statuses[-1].round == 2,
                                240), nodes[1].log()  # fmt: skip
        second = json.loads((tmp_path / "runs" / "round_02" / "round.json").read_text())
        expected = 3.0 * second["horizon"] * np.trace(reference)
        assert second["alpha"] == pytest.approx(expected, rel=1e-6), (second, result)
    finally:
        probe.destroy()
        codes = [n.stop() for n in nodes]
    assert codes == [0, 0], [n.log() for n in nodes]


def trainer_watched(params, *, domain, ros_context, log_dir):
    """A trainer node and a probe that collects its statuses (TrainerStatus, in order) and
    publishes ends on hsr/episode_end as the sim does: (trainer, probe, statuses, end
    publisher)."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from dart_bringup.launch import NodeProcess
    from dart_bringup.probe import GraphProbe
    from dart_interface import names
    from dart_interface.qos import EVENT_LOG_QOS, LATCHED_EVENTS_QOS
    from dart_interface.status import TrainerStatus

    trainer = NodeProcess("dart_trainer", "trainer", params, domain=domain, log_dir=log_dir)
    probe = GraphProbe(ros_context, "trainer_probe")
    seen = []
    # Deep enough for every status: a failed round's "training" and "failed" come moments
    # apart, and a depth-1 reader kept only the second (once, under load).
    probe.subscribe(DiagnosticStatus, "dart/trainer/status",
                    lambda m: seen.append(TrainerStatus.from_msg(m)),
                    LATCHED_EVENTS_QOS)  # fmt: skip
    episodes = probe.node.create_publisher(DiagnosticStatus, names.EPISODE_END, EVENT_LOG_QOS)
    return trainer, probe, seen, episodes


def test_trainer_status_tells_a_failed_round_from_a_done_one(
    session, tmp_path, domain, ros_context
):
    """dart/trainer/status (latched): training, then done with the checkpoint, or failed with
    the reason; and an ended episode with no train_after set trains nothing and kills nothing."""
    from std_srvs.srv import Trigger

    from dart_interface.status import EpisodeStatus

    broken = tmp_path / "broken"
    broken.mkdir()
    params = {"sessions": [str(session), str(broken)], "out_dir": str(tmp_path / "runs"),
              "heldout_fraction": 0.0, "epochs": 1}  # fmt: skip
    watched = trainer_watched(params, domain=domain, ros_context=ros_context, log_dir=tmp_path)
    trainer, probe, seen, episodes = watched
    try:
        assert probe.spin_until(lambda: seen, 30) and seen[-1].state == "idle"
        episodes.publish(EpisodeStatus(0, 5, 0, done=True).to_msg())
        train = probe.node.create_client(Trigger, "dart/trainer/train")
        assert probe.call(train, Trigger.Request()).success
        assert probe.spin_until(lambda: seen[-1].state == "failed", 120), trainer.log()
        assert seen[-1].round == 1 and "broken" in seen[-1].message
        assert "training" in [s.state for s in seen]
    finally:
        probe.destroy()
        code = trainer.stop()
    assert code == 0, trainer.log()


def episodes_in(ended: list) -> list[int]:
    """The episodes of episodes_ended.json's [episode, seed] pairs."""
    return [episode for episode, _ in ended]


def wait_round_one(probe, trainer, seen) -> None:
    """Until the third end has started round 1 and the round has finished."""
    assert probe.spin_until(lambda: "3 episodes ended: round 1 started" in trainer.log(), 30)
    assert probe.spin_until(lambda: seen[-1].state in ("done", "failed"), 240)


@pytest.mark.parametrize("third", [(2, 12), (0, 7)], ids=["same_sim", "resumed_sim"])
def test_a_respawned_trainer_counts_train_after_on_from_the_episodes_before_its_crash(
    session, tmp_path, domain, ros_context, third
):
    """train_after [3]: two episodes end, the trainer is SIGKILLed and started again; both
    ends come again on hsr/episode_end (not counted twice) and the third end starts round 1:
    episode 2's, or episode 0's of the new sim of a resumed session (its numbers start at 0
    again, its seeds go on). Before, the count started again at 0 (no round), and later
    episode numbers alone hid a resumed session's ends (no round)."""
    from dart_bringup.launch import NodeProcess
    from dart_interface.status import EpisodeStatus

    params = {"sessions": [str(session)], "out_dir": str(tmp_path / "runs"),
              "heldout_fraction": 0.25, "epochs": 1, "train_after": [3]}  # fmt: skip
    watched = trainer_watched(params, domain=domain, ros_context=ros_context, log_dir=tmp_path)
    trainer, probe, seen, episodes = watched
    ended = tmp_path / "runs" / "episodes_ended.json"

    def kept(path):
        return json.loads(path.read_text())["ended"] if path.exists() else []

    try:
        assert probe.spin_until(lambda: seen and episodes.get_subscription_count(), 30)
        for episode in (0, 1):
            end = EpisodeStatus(episode, 5 + episode, episode, seed=10 + episode, done=True)
            episodes.publish(end.to_msg())
            assert probe.spin_until(lambda e=episode: kept(ended)[-1:] == [[e, 10 + e]], 20), (
                trainer.log())  # fmt: skip
        trainer.process.kill()
        trainer.process.wait(30)
        seen.clear()
        trainer = NodeProcess("dart_trainer", "trainer", params, domain=domain,
                              log_dir=tmp_path, append=True)  # fmt: skip
        assert probe.spin_until(lambda: "2 episodes had ended" in trainer.log(), 30), trainer.log()
        assert probe.spin_until(lambda: episodes.get_subscription_count(), 30)
        probe.spin_for(1.0)  # the ends of episodes 0 and 1 reach it again
        assert not [s for s in seen if s.round >= 1], seen
        episodes.publish(EpisodeStatus(third[0], 7, 2, seed=third[1], done=True).to_msg())
        assert probe.spin_until(lambda: any(s.round == 1 for s in seen), 30), trainer.log()
        wait_round_one(probe, trainer, seen)
    finally:
        probe.destroy()
        code = trainer.stop()
    assert code == 0, trainer.log()
    assert json.loads(ended.read_text()) == {"ended": sorted([[0, 10], [1, 11], list(third)])}


def test_a_trainer_that_ran_late_counts_every_end(session, tmp_path, domain, ros_context):
    """train_after [3]: episode 0 ends; then the trainer is stopped (SIGSTOP: starved of CPU)
    while episodes 1 and 2 end: it counts both when it runs again, and round 1 starts. On
    the latched hsr/episode (a writer of depth 1), where it counted ends before, it got the
    newest status only: the count was 2 and no round began."""
    from dart_interface.status import EpisodeStatus

    params = {"sessions": [str(session)], "out_dir": str(tmp_path / "runs"),
              "heldout_fraction": 0.25, "epochs": 1, "train_after": [3]}  # fmt: skip
    watched = trainer_watched(params, domain=domain, ros_context=ros_context, log_dir=tmp_path)
    trainer, probe, seen, episodes = watched
    ended = tmp_path / "runs" / "episodes_ended.json"

    def kept():
        return json.loads(ended.read_text())["ended"] if ended.exists() else []

    try:
        assert probe.spin_until(lambda: seen and episodes.get_subscription_count(), 30)
        episodes.publish(EpisodeStatus(0, 5, 0, step=5, done=True).to_msg())
        assert probe.spin_until(lambda: episodes_in(kept()) == [0], 20), trainer.log()
        os.killpg(trainer.pid, signal.SIGSTOP)
        try:
            for episode in (1, 2):
                end = 5 * episode + 5
                episodes.publish(EpisodeStatus(episode, end, end - 5, step=5, done=True).to_msg())
                probe.spin_for(0.2)
        finally:
            os.killpg(trainer.pid, signal.SIGCONT)
        assert probe.spin_until(lambda: episodes_in(kept()) == [0, 1, 2], 20), (
            kept(),
            trainer.log(),
        )
        wait_round_one(probe, trainer, seen)
    finally:
        probe.destroy()
        code = trainer.stop()
    assert code == 0, trainer.log()


@pytest.mark.parametrize("text", ["not json", '{"ended": [[1]]}'], ids=["text", "short_pair"])
def test_a_train_after_count_file_that_is_not_one_is_named_and_the_count_starts_at_0(
    session, tmp_path, domain, ros_context, text
):
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "episodes_ended.json").write_text(text)
    params = {"sessions": [str(session)], "out_dir": str(runs), "train_after": [3]}
    trainer, probe, seen, _ = trainer_watched(params, domain=domain, ros_context=ros_context,
                                              log_dir=tmp_path)  # fmt: skip
    try:
        expected = f"out_dir: {runs / 'episodes_ended.json'} is not a list of ended episodes ("
        assert probe.spin_until(lambda: expected in trainer.log(), 30), trainer.log()
        assert "the train_after count starts at 0" in trainer.log()
        assert probe.spin_until(lambda: seen, 30) and seen[-1].state == "idle"
    finally:
        probe.destroy()
        code = trainer.stop()
    assert code == 0, trainer.log()


def test_a_count_file_of_an_older_trainer_still_counts_its_episodes_once(
    session, tmp_path, domain, ros_context
):
    """episodes_ended.json as older trainers wrote it (bare episode numbers, no seeds): its
    episodes count, whatever seed their ends come with again, and the next end is the third."""
    from dart_interface.status import EpisodeStatus

    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "episodes_ended.json").write_text('{"ended": [0, 1]}')
    params = {"sessions": [str(session)], "out_dir": str(runs), "heldout_fraction": 0.25,
              "epochs": 1, "train_after": [3]}  # fmt: skip
    watched = trainer_watched(params, domain=domain, ros_context=ros_context, log_dir=tmp_path)
    trainer, probe, seen, episodes = watched
    try:
        assert probe.spin_until(lambda: "2 episodes had ended" in trainer.log(), 30)
        assert probe.spin_until(lambda: seen and episodes.get_subscription_count(), 30)
        episodes.publish(EpisodeStatus(1, 6, 1, seed=11, done=True).to_msg())  # heard again
        probe.spin_for(1.0)
        assert not [s for s in seen if s.round >= 1], seen
        episodes.publish(EpisodeStatus(2, 7, 2, seed=12, done=True).to_msg())
        wait_round_one(probe, trainer, seen)
    finally:
        probe.destroy()
        code = trainer.stop()
    assert code == 0, trainer.log()
    assert json.loads((runs / "episodes_ended.json").read_text()) == {"ended": [0, 1, [2, 12]]}

"""The parts every human source shares, without ROS: the held command and its stop rules, the
simulated person, the episode keys, the operator-facing statuses, and the session's plan."""

import math
import types

import numpy as np
import pytest

from dart_bringup import session
from dart_interface.human import HeldCommand
from dart_interface.keys import EPISODE_KEYS, check_key
from dart_interface.status import (
    InjectorStatus,
    KeyResult,
    NewKeyResults,
    RecorderStatus,
    TeleopStatus,
)
from dart_teleop.keymap import MOVE_BINDINGS, Speeds
from hsr_sim.expert import GAIN
from hsr_sim.human import PersonModel, adapted_gain


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_a_held_command_lasts_its_hold_then_is_zero():
    clock = FakeClock()
    held = HeldCommand(clock=clock)
    held.set([0.1, 0.0, -0.05], hold=0.5, input="'i' held")
    clock.now = 0.49
    assert held.current().tolist() == [0.1, 0.0, -0.05]
    clock.now = 0.5
    assert held.current().tolist() == [0.0, 0.0, 0.0]
    assert "timed out" in held.input
    held.set([0.1, 0.0, 0.0])  # no hold: until the next call
    clock.now = 1e6
    assert held.current()[0] == 0.1


def test_a_latching_held_command_waits_for_a_zero_after_a_hold_ran_out():
    """The console's and joy's rule: what comes after a silence may be old (a driver's queue
    read late), so a moving command then moves nothing until the device asks for zero."""
    clock = FakeClock()
    held = HeldCommand(clock=clock, latch=True)
    held.set([0.1, 0.0, 0.0], hold=0.5, input="console: vx +0.10")
    clock.now = 0.3
    held.set([0.1, 0.0, 0.0], hold=0.5, input="console: vx +0.10")  # refreshed in time
    clock.now = 0.79
    assert held.current()[0] == 0.1
    clock.now = 0.8
    assert not held.current().any()
    assert held.input == "console: vx +0.10: timed out, stopped; moves again after a release"
    assert held.set([0.1, 0.0, 0.0], hold=0.5, input="console: vx +0.10").tolist() == [0, 0, 0]
    assert not held.current().any() and held.latched
    assert held.input.endswith("moves again after a release")
    held.set([0.0, 0.0, 0.0], hold=0.5, input="console: released")
    assert held.input == "console: released" and not held.latched
    assert held.set([0.0, 0.1, 0.0], hold=0.5).tolist() == [0.0, 0.1, 0.0]
    clock.now = 2.0  # ran out again; a stop that is no release (a refused command) keeps it
    assert not held.current().any() and held.latched
    held.stop("malformed Joy", release=False)
    assert held.latched and not held.set([0.1, 0.0, 0.0], hold=0.5).any()
    held.stop("deadman released")  # a release unlatches
    assert held.set([0.1, 0.0, 0.0], hold=0.5)[0] == 0.1
    # Ran out, and the next moving command comes before anything read the held command: the
    # expiry is seen there too (a source setting commands from its own thread).
    clock.now = 3.0
    assert not held.set([0.1, 0.0, 0.0], hold=0.5).any() and held.latched
    # Without the latch (the terminal keyboard: its release is the timeout) it moves at once.
    plain = HeldCommand(clock=clock)
    plain.set([0.1, 0.0, 0.0], hold=0.5)
    clock.now = 4.0
    assert not plain.current().any() and not plain.latched
    assert plain.set([0.1, 0.0, 0.0], hold=0.5)[0] == 0.1


def test_a_held_command_says_how_long_it_has_left():
    clock = FakeClock()
    held = HeldCommand(clock=clock)
    assert held.time_left() == math.inf  # nothing held
    held.set([0.1, 0.0, 0.0], hold=0.5)
    clock.now = 0.2
    assert held.time_left() == pytest.approx(0.3)
    clock.now = 0.7
    assert held.time_left() == 0.0  # ran out; current() zeroes it
    held.current()
    assert held.time_left() == math.inf
    held.set([0.1, 0.0, 0.0])  # no hold: nothing runs out
    assert held.time_left() == math.inf
    held.set([0.0, 0.0, 0.0], hold=0.5)  # a zero command: nothing to stop
    assert held.time_left() == math.inf


def test_a_held_command_is_clipped_and_a_bad_one_refused_naming_the_field():
    held = HeldCommand()
    assert held.set([5.0, -5.0, 1.0]).tolist() == [0.2, -0.2, 0.2]
    with pytest.raises(ValueError, match=r"command must be finite"):
        held.set([math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"command must have 3 values \[vx, vy, wz\]"):
        held.set([0.1, 0.0])
    assert held.current().tolist() == [0.2, -0.2, 0.2]  # the refused ones changed nothing
    held.stop("released")
    assert held.current().tolist() == [0.0, 0.0, 0.0] and held.input == "released"


def test_keyboard_speeds_scale_and_stay_under_the_limits():
    speeds = Speeds()
    assert speeds.action("i").tolist() == [0.2, 0.0, 0.0]
    assert speeds.action("J").tolist() == [0.0, 0.2, 0.0]  # Shift strafes
    assert speeds.action("j").tolist() == [0.0, 0.0, 0.2]
    assert speeds.action("?") is None
    assert speeds.scale("q") and speeds.linear == 0.2  # capped at the limit
    assert speeds.scale("x") and speeds.linear == pytest.approx(0.18)
    assert speeds.scale("c") and speeds.angular == pytest.approx(0.18)
    assert not speeds.scale("i")
    assert set("uiojklm,.") <= set(MOVE_BINDINGS)


def test_the_person_answers_what_the_expert_said_a_reaction_delay_ago():
    person = PersonModel(reaction_delay=0.3, update_rate=1000.0, imprecision=0.0)
    labels = {round(0.1 * k, 1): np.array([0.01 * k, 0.0, 0.0]) for k in range(20)}
    commands = {t: person.observe(t, label) for t, label in labels.items()}
    assert commands[0.0].tolist() == [0.0, 0.0, 0.0]  # nothing perceived yet: still
    assert commands[0.2].tolist() == [0.0, 0.0, 0.0]
    for t in (0.3, 0.9, 1.5):
        assert commands[t] == pytest.approx(labels[round(t - 0.3, 1)])


def test_the_person_holds_a_command_between_updates():
    person = PersonModel(reaction_delay=0.0, update_rate=2.0, imprecision=0.0)
    out = [person.observe(0.1 * k, [0.01 * k, 0.0, 0.0])[0] for k in range(12)]
    # updates at t = 0, 0.5, 1.0: held in between
    assert out == pytest.approx([0.0] * 5 + [0.05] * 5 + [0.10] * 2)


def test_the_persons_imprecision_grows_with_the_command():
    person = PersonModel(reaction_delay=0.0, update_rate=1e6, imprecision=0.1, seed=3)
    big = np.array([person.observe(k * 1e-3, [0.2, 0.02, 0.0]) for k in range(4000)])
    assert big[:, 0].std() == pytest.approx(0.02, rel=0.1)  # 10% of 0.2
    assert big[:, 1].std() == pytest.approx(0.002, rel=0.1)  # 10% of 0.02
    assert np.all(big[:, 2] == 0.0)  # no command, no error
    person.reset()
    assert person.observe(10.0, [0.2, 0.0, 0.0]).tolist() != [0.0, 0.0, 0.0]  # delay 0


def test_the_person_model_refuses_impossible_figures():
    with pytest.raises(ValueError, match="update_rate > 0"):
        PersonModel(update_rate=0.0)


def test_the_person_corrects_with_the_gain_their_delay_allows():
    # The crossover model's 45 degree margin at tau = delay + half an update period.
    assert adapted_gain(0.25, 2.0) == pytest.approx(math.pi / 4 / 0.5)
    assert PersonModel(0.25, 2.0).gain == pytest.approx(1.5708, abs=1e-4)
    assert adapted_gain(0.0, 1000.0) == GAIN  # a person as quick as the expert: its gain
    assert adapted_gain(0.5, 1.0) < adapted_gain(0.25, 2.0)


def test_the_simulated_human_following_its_adapted_gain_finishes_demonstrations():
    """With the adapted gain the delayed, held, imprecise person finishes; copying the
    expert's gain-4 corrections through the same delay hunts and runs out of time."""
    from dart_bringup.config import load_profile, seeds_of, start_seeds
    from dart_bringup.screen import collect
    from dart_bringup.supervisor import Supervisor
    from dart_teleop.noise import NoiseConfig, make_noise_model
    from hsr_sim.env import HsrClutterEnv

    fields = {"supervisor": "simulated", "supervisor_params": {}, "horizon": 200}
    profile = load_profile("paper").override(fields)
    starts, clean = start_seeds(0, "more", 6), make_noise_model(NoiseConfig(mode="none"))
    with HsrClutterEnv(horizon=200, image_width=32, image_height=32) as env:
        person = Supervisor(profile, env.action_limits, seeds_of(0, "more"))
        adapted = collect(env, person, starts, clean, np.random.default_rng(0))
        person.expert.gain = GAIN
        copying = collect(env, person, starts, clean, np.random.default_rng(0))
    assert adapted.successes >= 5 and copying.successes < adapted.successes
    assert len(adapted.labels) < len(copying.labels)


def test_episode_keys_are_one_vocabulary():
    assert EPISODE_KEYS == ("next", "discard", "pause", "quit")
    assert check_key("next") == "next"
    with pytest.raises(ValueError, match=r"episode key must be one of \['next'"):
        check_key("nxt")


def test_operator_statuses_round_trip():
    teleop = TeleopStatus("keyboard", "'i' held", True, "pause", "paused", 12, 2)
    assert TeleopStatus.from_msg(teleop.to_msg()) == teleop
    latched = TeleopStatus("joy", "joy: timed out, stopped; moves again after a release",
                           latched=True)  # fmt: skip
    assert TeleopStatus.from_msg(latched.to_msg()) == latched
    old = latched.to_msg()  # a teleop from before the latched value: not latched
    old.values = [v for v in old.values if v.key != "latched"]
    assert TeleopStatus.from_msg(old).latched is False
    injector = InjectorStatus("gaussian", True, tuple(np.eye(3).ravel() * 1e-3), 0.5, 0.1)
    assert InjectorStatus.from_msg(injector.to_msg()) == injector
    recorder = RecorderStatus({"/hsr/cmd_vel": 1}, None, True, {"late": 2, "duplicates": 0})
    back = RecorderStatus.from_msg(recorder.to_msg())
    assert back == recorder and back.message == "paused"


def test_key_results_round_trip_and_a_bad_one_names_its_value():
    waits = KeyResult("discard", "waits for next to be done", 3, False, "keyboard", 17)
    assert KeyResult.from_msg(waits.to_msg()) == waits
    msg = KeyResult("next", "episode 2 seed 102", 4).to_msg()
    assert (msg.name, msg.message) == ("teleop key", "episode 2 seed 102")
    msg.values = [v for v in msg.values if v.key not in ("final", "started")]
    assert KeyResult.from_msg(msg) == KeyResult("next", "episode 2 seed 102", 4)  # defaults
    msg.values[[v.key for v in msg.values].index("number")].value = "four"
    with pytest.raises(ValueError, match=r"key_results value 'number' must be an integer; "
                                         r"got 'four'"):  # fmt: skip
        KeyResult.from_msg(msg)
    msg.values = [v for v in msg.values if v.key != "key"]
    with pytest.raises(ValueError, match=r"dart/teleop/key_results lacks the value 'key'"):
        KeyResult.from_msg(msg)


def test_a_key_result_taken_in_already_is_not_new_a_restarted_teleops_are():
    seen = NewKeyResults()
    first, second = KeyResult("next", "a", 0, started=1), KeyResult("next", "b", 1, started=1)
    assert seen.take(first) and seen.take(second)
    assert not seen.take(first) and not seen.take(second)  # a resent history
    assert seen.take(KeyResult("next", "c", 0, started=2))  # another teleop process: from 0


def test_the_session_says_each_key_result_once_and_names_a_bad_one(capsys):
    """The session's monitor on dart/teleop/key_results (its callbacks; the graph's own in
    test_session): a result resent is not said again, a bad one is refused by name."""
    subscriptions = {}
    driver = types.SimpleNamespace(
        subscribe=lambda cls, topic, callback, profile: subscriptions.update({topic: callback})
    )
    monitor = session.Monitor(driver)
    results = subscriptions["dart/teleop/key_results"]
    msg = KeyResult("pause", "resumed", 0, started=5).to_msg()
    results(msg)
    results(msg)
    bad = KeyResult("next", "x", 1).to_msg()
    bad.values = [v for v in bad.values if v.key != "number"]
    results(bad)
    said = capsys.readouterr().out
    assert said.count("session: pause: resumed") == 1, said
    assert "a key result on dart/teleop/key_results was refused: dart/teleop/key_results lacks " \
           "the value 'number'" in said  # fmt: skip
    assert monitor.teleop is None


def test_a_bad_operator_status_names_its_value():
    msg = TeleopStatus("joy").to_msg()
    msg.values[[v.key for v in msg.values].index("paused")].value = "maybe"
    with pytest.raises(ValueError, match=r"dart/teleop/status value 'paused' must be 'true'"):
        TeleopStatus.from_msg(msg)
    msg = TeleopStatus("joy").to_msg()
    msg.values[[v.key for v in msg.values].index("latched")].value = "1"
    with pytest.raises(ValueError, match=r"dart/teleop/status value 'latched' must be 'true'"):
        TeleopStatus.from_msg(msg)
    msg = InjectorStatus("gaussian", True, (0.0,) * 9).to_msg()
    msg.values[2].value = "1 2 3"
    with pytest.raises(ValueError, match=r"'sigma' must have 9 numbers; got 3"):
        InjectorStatus.from_msg(msg)


def _args(tmp_path, *argv):
    return session.parser().parse_args(["--data-dir", str(tmp_path), *argv])


@pytest.mark.parametrize(
    ("argv", "error"),
    [
        (["--mode", "dagger"], "DAgger needs a learned policy"),
        (["--mode", "dart9p99999"], r"--mode must be one of .* or dart<alpha>"),
        (["--mode", "gauss"], r"--mode must be one of .* or dart<alpha>"),
        (["--source", "telepathy"], "--source must be one of"),
        (["--source", "keyboard", "--lockstep"], "a person needs the sim in real time"),
        (["--image", "big"], "--image must be WIDTHxHEIGHT"),
        (["-p", "key_timeout"], "--source-param must be NAME:=VALUE"),
        (["--train-after", "1"], "--train-after must be >= 2"),
        (["--rate", "1000"], r"--rate must be in \[0.5, 200\]"),
        # These wheels' Fast DDS has no security plugins: refused before any node starts.
        (["--secure", "keystore"], r"^--secure: .* has no DDS-Security plugins"),
    ],
)
def test_the_session_refuses_bad_arguments_naming_them(tmp_path, argv, error):
    with pytest.raises(session.SessionError, match=error):
        session.plan(_args(tmp_path, *argv))


def test_a_session_runs_dart_at_any_alpha(tmp_path):
    plan = session.plan(_args(tmp_path, "--mode", "dart2", "--session", "a2"))
    assert (plan["method"].label, plan["method"].alpha) == ("DART (alpha=2)", 2.0)
    trainer = next(s for s in plan["specs"] if s.executable == "trainer")
    assert trainer.params["alpha"] == 2.0 and trainer.params["relative"] is True


def test_a_dart_session_plans_the_trainer_and_a_human_label_offset(tmp_path):
    plan = session.plan(_args(tmp_path, "--source", "console", "--mode", "dart", "--session",
                              "s", "--train-after", "4", "--host", "0.0.0.0"))  # fmt: skip
    specs = {s.executable: s for s in plan["specs"]}
    assert set(specs) == {"recorder", "sim", "injector", "teleop", "console", "trainer"}
    assert specs["sim"].params["lockstep"] is False  # a person drives the sim in real time
    assert specs["injector"].params["mode"] == "gaussian"
    trainer = specs["trainer"].params
    assert trainer["train_after"] == [4] and trainer["alpha"] == 3.0
    assert trainer["label_offset"] == 2  # 0.25 s at 10 Hz, rounded
    token = specs["console"].params["token"]
    assert len(token) >= 16 and plan["url"].endswith(f"?token={token}")
    assert not specs["teleop"].terminal
    keyboard = session.plan(_args(tmp_path, "--session", "k"))
    teleop = next(s for s in keyboard["specs"] if s.executable == "teleop")
    assert teleop.terminal and "trainer" not in {s.executable for s in keyboard["specs"]}
    assert "token" not in keyboard["url"]  # loopback: no token needed


def test_a_session_never_overwrites_one(tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(session.SessionError, match="exists already"):
        session.plan(_args(tmp_path, "--session", "taken"))


def test_the_session_prints_each_sources_key_map():
    assert "Ctrl-C" in session.key_help("keyboard")
    assert session.key_help("simulated").startswith("simulated human")


def test_the_summary_counts_kept_discarded_and_cut_short(tmp_path):
    from dart_interface.manifest import EpisodeRecord, Manifest, write_manifest

    root = tmp_path / "s"
    root.mkdir()
    records = [EpisodeRecord(episode=0, dir="episode_0000", steps=40, success=True,
                             status="complete"),
               EpisodeRecord(episode=1, dir="discarded/episode_0001", steps=12,
                             status="discarded"),
               EpisodeRecord(episode=2, dir="episode_0002", steps=7, status="complete",
                             late=1)]  # fmt: skip
    write_manifest(root, Manifest(session="s", storage="mcap", episodes=records))
    monitor = types.SimpleNamespace(rounds=[(1, np.eye(3) * 1e-3)])
    spec = session.SessionSpec(tmp_path, "s")
    text = "\n".join(session.summary(spec, monitor, {"teleop": 0}, tmp_path, horizon=300))
    assert "2 episodes kept" in text and "1 discarded" in text and "1/2 successful" in text
    assert "1 cut short" in text and "1 late" in text and "round 1 Sigma diag [0.001" in text


def test_an_empty_string_parameter_reaches_the_node_as_one():
    from dart_bringup.launch import ros_args

    # rcl refuses `-p token:=`; the console's token is empty on loopback
    assert ros_args({"token": "", "host": "127.0.0.1"})[1:3] == ["-p", 'token:=""']


def test_a_parameter_given_by_name_overrides_the_params_file():
    from dart_bringup.launch import node_command

    command = node_command("dart_teleop", "teleop", {"joy_timeout": 0.3},
                           args=("--params-file", "joy_xbox.yaml"))  # fmt: skip
    # rcl lets the later argument win: the file first, then -p
    assert command[4:] == ["--ros-args", "--params-file", "joy_xbox.yaml", "-p",
                           "joy_timeout:=0.3"]  # fmt: skip

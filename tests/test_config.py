"""The protocol config: profiles and methods from YAML, validated; one registry, one seed
scheme for the graph experiment and the in-process screen."""

import subprocess
from dataclasses import replace

import numpy as np
import pytest
import yaml

from dart_bringup import experiment, screen
from dart_bringup.config import (
    CONFIG_DIR,
    METHODS,
    ConfigError,
    Method,
    MethodRegistry,
    Profile,
    alpha_method_id,
    load_profile,
    load_profiles,
    seeds_of,
    start_seeds,
)
from dart_trainer.stats import wilson_interval


def test_the_shipped_profiles_keep_their_sizes():
    profiles = load_profiles()
    assert sorted(profiles) == ["debug", "paper", "quick"]
    paper, quick = profiles["paper"], profiles["quick"]
    assert (paper.demos_initial, paper.demos_more, paper.evaluations) == (10, 30, 100)
    assert (paper.seeds, paper.epochs, paper.horizon) == ((0, 1, 2, 3, 4), 30, 150)
    # The power the issue asks for: 5 seeds x 100 starts, intervals about +-4.4 points.
    low, high = wilson_interval(250, 500)
    assert len(paper.seeds) * paper.evaluations >= 500 and (high - low) / 2 < 0.045
    # The noise the alpha says: the expert's top speed well inside the limits.
    assert paper.supervisor_params == {"top_speed": 0.12} and paper.trunk == "default"
    assert (quick.demos_initial, quick.demos_more, quick.evaluations) == (4, 8, 45)
    # make run: every interval at most +-15 points (Wilson, worst case p = 0.5).
    low, high = wilson_interval(22, 45)
    assert (high - low) / 2 <= 0.15
    assert (quick.seeds, quick.epochs, quick.horizon) == ((0,), 12, 120)
    assert paper.methods == ("bc", "dart3", "dart6", "isotropic", "dagger", "dagger_b")


def test_a_profile_survives_a_yaml_round_trip(tmp_path):
    profile = replace(load_profile("quick"), seeds=(3, 4), methods=("bc", "dart6"))
    path = tmp_path / "profiles.yaml"
    path.write_text(yaml.safe_dump({"mine": profile.to_dict()}))
    assert load_profile("mine", path=path) == profile


def test_methods_come_from_the_shipped_yaml_with_their_labels():
    assert METHODS.ids() == ["bc", "dart3", "dart6", "isotropic", "dagger", "dagger_b"]
    labels = [m.label for m in METHODS]
    assert labels == ["BC", "DART (alpha=3)", "DART (alpha=6)", "Isotropic", "DAgger", "DAgger-B"]
    assert METHODS["dart6"].sigma([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])[::4] == [6, 12, 18]
    assert METHODS["bc"].sigma([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]) == [0.0] * 9
    assert [m.id for m in METHODS if m.needs_policy] == ["dagger", "dagger_b"]
    assert (METHODS["dagger"].retrain, METHODS["dagger_b"].retrain) == ("every", "rounds")
    assert (CONFIG_DIR / "methods.yaml").is_file()


def test_an_override_changes_only_its_fields(tmp_path):
    override = tmp_path / "my.yaml"
    override.write_text("epochs: 5\nseeds: [7]\n")
    quick, mine = load_profile("quick"), load_profile("quick", override)
    assert (mine.epochs, mine.seeds) == (5, (7,))
    assert replace(mine, epochs=quick.epochs, seeds=quick.seeds) == quick


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"epoch": 5}, r"unknown profile field\(s\) \['epoch'\]"),
        ({"epochs": 0}, "epochs must be an integer >= 1; got 0"),
        ({"demos_initial": 1}, r"demos_initial must be an integer in \[2, 1000\]; got 1"),
        ({"seeds": []}, "seeds must be a non-empty list"),
        ({"seeds": [0, 90]}, r"seeds entry must be an integer in \[0, 89\]; got 90"),
        ({"horizon": "long"}, "horizon must be an integer"),
        ({"methods": ["bc", "bc"]}, "methods must not repeat an entry"),
    ],
)
def test_a_bad_override_is_refused_naming_the_file_and_field(tmp_path, data, message):
    override = tmp_path / "bad.yaml"
    override.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=message) as err:
        load_profile("quick", override)
    assert str(override) in str(err.value)


def test_a_profile_missing_a_field_is_refused(tmp_path):
    path = tmp_path / "profiles.yaml"
    path.write_text(yaml.safe_dump({"short": {"demos_initial": 3}}))
    with pytest.raises(ConfigError, match=r"profile 'short': missing profile field\(s\) \['de"):
        load_profiles(path)
    path.write_text(yaml.safe_dump({"short": load_profile("debug").to_dict()}))
    with pytest.raises(ConfigError, match=r"profile must be one of \['short'\]; got 'quick'"):
        load_profile("quick", path=path)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"mode": "gaussian"}, "alpha must be a number > 0 for mode gaussian; got None"),
        ({"mode": "none", "alpha": 3.0}, "alpha applies to gaussian and isotropic only"),
        ({"mode": "noisy"}, r"mode must be one of \['none', 'gaussian', 'isotropic', 'dagger'\]"),
        ({"mode": "dagger"}, r"retrain must be one of \['every', 'rounds'\]"),
        ({"mode": "dagger", "retrain": "every", "beta": 2}, r"beta must be a number in \[0, 1\]"),
        ({"mode": "none", "retrain": "every"}, "retrain applies to mode dagger only"),
        ({"mode": "none", "id": "BC"}, "id must be lowercase"),
        ({"mode": "none", "colour": "red"}, r"unknown method field\(s\) \['colour'\]"),
    ],
)
def test_a_bad_method_is_refused_naming_the_field(fields, message):
    with pytest.raises(ConfigError, match=message):
        Method.from_dict({"id": "m", "label": "M", **fields})


def test_the_registry_refuses_a_second_registration():
    registry = MethodRegistry()
    registry.register(Method("bc", "BC", "none"))
    with pytest.raises(ConfigError, match="method 'bc' is registered twice"):
        registry.register(Method("bc", "Another BC", "none"))
    with pytest.raises(ConfigError, match="method label 'BC' is registered twice"):
        registry.register(Method("bc2", "BC", "none"))
    with pytest.raises(ConfigError, match=r"methods: unknown method 'dagger9'; known: \['bc'\]"):
        registry.select(["bc", "dagger9"])


def test_a_methods_file_with_a_duplicate_is_refused(tmp_path):
    path = tmp_path / "methods.yaml"
    path.write_text(yaml.safe_dump([{"id": "bc", "label": "BC", "mode": "none"}] * 2))
    with pytest.raises(ConfigError, match=f"{path}: method 'bc' is registered twice"):
        MethodRegistry.from_yaml(path)


def test_experiment_and_screen_use_the_same_start_seeds():
    assert [seeds_of(s, p) for s in (0, 2) for p in ("initial", "more", "eval")] == [
        0, 1000, 900_000, 20_000, 21_000, 920_000,
    ]  # fmt: skip
    assert start_seeds(1, "eval", 3) == [910_000, 910_001, 910_002]
    # Both import the one scheme, not a copy of it.
    assert experiment.seeds_of is seeds_of and screen.start_seeds is start_seeds
    # Every phase of every allowed seed is disjoint from every other.
    profile = load_profile("paper")
    starts = [
        set(start_seeds(s, phase, n))
        for s in range(90)
        for phase, n in (
            ("initial", 1000),
            ("more", 7000),
            ("val", 2000),
            ("eval", profile.evaluations),
        )
    ]
    assert sum(map(len, starts)) == len(set().union(*starts))


def test_screen_and_experiment_refuse_a_bad_config_before_running(tmp_path):
    override = tmp_path / "bad.yaml"
    override.write_text("epochs: -1\n")
    for command in ("experiment", "screen"):
        run = subprocess.run(
            ["ros2", "run", "dart_bringup", command, "--config", str(override), "--out",
             str(tmp_path / command)],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert run.returncode == 2, run.stderr
        assert f"{override}: epochs must be an integer >= 1; got -1" in run.stderr
    assert not (tmp_path / "experiment").exists()


def test_dart_at_any_alpha_has_an_id_the_registry_resolves():
    assert METHODS[alpha_method_id(3)] is METHODS["dart3"]  # the registered one
    assert METHODS[alpha_method_id(6.0)] is METHODS["dart6"]
    half = METHODS["dart0p5"]
    assert (half.id, half.label, half.mode, half.alpha) == ("dart0p5", "DART (alpha=0.5)",
                                                           "gaussian", 0.5)  # fmt: skip
    assert half.sigma(np.eye(3)) == pytest.approx((0.5 * np.eye(3)).ravel())
    assert [alpha_method_id(a) for a in (10, 12.25, 0.0001, 1000)] == [
        "dart10", "dart12p25", "dart0p0001", "dart1000"]  # fmt: skip
    assert [METHODS[i].alpha for i in ("dart10", "dart12p25")] == [10.0, 12.25]
    # Only the canonical spelling names a method; the message says how to name one.
    for bad in ("dart3p0", "dart0", "dart1001", "dart0p00001", "dart03", "dartx"):
        with pytest.raises(ConfigError, match=f"unknown method '{bad}'.*dart<alpha>"):
            METHODS[bad]
    for bad in (0, -1, float("nan"), float("inf"), 1e-5, 0.12345, 1001, True, "3"):
        with pytest.raises(ConfigError, match=r"alpha must be a number in \[0.0001, 1000\]"):
            alpha_method_id(bad)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--alphas", "0"], "--alphas: alpha must be a number in [0.0001, 1000]"),
        (["--alphas", "nan"], "--alphas: alpha must be a number in [0.0001, 1000]"),
        (["--alphas", "x"], "argument --alphas: invalid float value: 'x'"),
        (["--methods", "bc", "dart3", "--alphas", "3"], "methods must not repeat an entry"),
        (["--methods", "dartx"], "unknown method 'dartx'"),
        (["--threads", "0"], "--threads must be an integer >= 1; got 0"),
        (["--ray", "--workers", "0"], "--workers must be an integer >= 1; got 0"),
        (["--workers", "2"], "--workers sizes the local Ray: it needs --ray without an address"),
        (["--ray", "h:1", "--workers", "2"], "--workers sizes the local Ray"),
    ],
)
def test_the_experiment_refuses_a_bad_sweep_before_running(tmp_path, args, message):
    run = subprocess.run(
        ["ros2", "run", "dart_bringup", "experiment", "--profile", "debug", *args, "--out",
         str(tmp_path / "run")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert message in run.stderr
    assert not (tmp_path / "run").exists()


def test_profile_dataclass_checks_types_directly():
    with pytest.raises(ConfigError, match="evaluations must be an integer"):
        Profile(3, 2, True, (0,), 1)


def test_the_supervisor_is_a_profile_field_the_experiment_hands_to_its_teleop(tmp_path):
    from dart_bringup.experiment import Experiment

    fields = {"supervisor": "simulated", "supervisor_params": {"reaction_delay": 0.4}}
    human = load_profile("debug").override(fields)
    assert Experiment(human, tmp_path).supervisor(7) == {
        "source": "simulated",
        # the driver resets episodes: the simulated human must not press next itself
        "source_params": {"human_seed": 7, "reaction_delay": 0.4, "next_delay": -1.0},
    }
    assert Experiment(load_profile("debug"), tmp_path).supervisor(7) == {
        "source": "algorithmic",
        "source_params": {},
    }
    slower = load_profile("debug").override({"supervisor_params": {"top_speed": 0.14}})
    assert Experiment(slower, tmp_path).supervisor(7)["source_params"] == {"top_speed": 0.14}
    with pytest.raises(ConfigError, match=r"supervisor must be one of \['algorithmic', "
                                          r"'simulated'\].*got 'keyboard'"):  # fmt: skip
        load_profile("debug").override({"supervisor": "keyboard"})
    # A person's parameters are not the expert's: refused by name, with what it takes.
    with pytest.raises(
        ConfigError,
        match=r"supervisor_params \['reaction_delay'\] are not "
        r"parameters of the algorithmic supervisor; it takes \['top_speed'\]",
    ):
        load_profile("debug").override({"supervisor_params": {"reaction_delay": 0.4}})


def test_the_supervisors_top_speed_reaches_every_labelling_expert(tmp_path):
    """Collection, the graph's evaluation teleop and the in-process robot loss all label at
    the profile's top speed; the simulated human's expert corrects at the person's gain."""
    from dart_bringup.graphs import SessionSpec, collection_graph, evaluation_graph
    from dart_bringup.supervisor import Supervisor, labelling_expert
    from hsr_sim.human import adapted_gain

    slower = load_profile("debug").override({"supervisor_params": {"top_speed": 0.12}})
    session = SessionSpec(tmp_path, "s")
    teleop = [s for s in evaluation_graph(session, seed=0, horizon=5, checkpoint="c",
                                          labeller={"top_speed": 0.12})
              if s.executable == "teleop"]  # fmt: skip
    assert [t.params for t in teleop] == [{"source": "algorithmic", "top_speed": 0.12}]
    collect = collection_graph(session, seed=0, horizon=5, injector={"mode": "none"},
                               **experiment.Experiment(slower, tmp_path).supervisor(3))  # fmt: skip
    assert [s.params["top_speed"] for s in collect if s.executable == "teleop"] == [0.12]
    assert labelling_expert(slower).speed == 0.12 and labelling_expert(slower).gain == 4.0
    human = slower.override({"supervisor": "simulated"})
    person = Supervisor(human)
    assert person.expert.speed == 0.12
    assert person.expert.gain == pytest.approx(adapted_gain(0.25, 2.0))
    assert labelling_expert(human).gain == 4.0  # the robot loss: the expert's own labels


def test_a_methods_intended_noise_is_what_its_noise_model_adds():
    sigma_hat = np.diag([1e-3, 4e-3, 1e-3])
    np.testing.assert_allclose(METHODS["dart3"].intended(sigma_hat), 3 * sigma_hat)
    np.testing.assert_allclose(METHODS["isotropic"].intended(sigma_hat), 6e-3 * np.eye(3))
    np.testing.assert_allclose(METHODS["bc"].intended(sigma_hat), np.zeros((3, 3)))

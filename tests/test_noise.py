"""The noise models against the paper's definitions, with stated statistical tolerances."""

import numpy as np
import pytest
from stats import Z, assert_covariance

from dart_teleop.noise import NOISE_MODES, NoiseConfig, grid_actions, make_noise_model, register

SIGMA = np.array([[4e-4, 1e-4, -5e-5], [1e-4, 2e-4, 0.0], [-5e-5, 0.0, 9e-4]])
N = 20_000


def labels(n=N, seed=0):
    return np.random.default_rng(seed).uniform(-0.05, 0.05, size=(n, 3))


def model(mode, **kwargs):
    return make_noise_model(NoiseConfig(mode=mode, **kwargs))


def test_registry_has_the_papers_modes_and_refuses_duplicates():
    assert set(NOISE_MODES) == {"none", "gaussian", "isotropic", "epsilon_greedy", "dagger"}
    with pytest.raises(ValueError, match="registered twice"):
        register("gaussian")(object)


def test_unknown_mode_names_the_choices():
    with pytest.raises(ValueError, match=r"mode must be one of \['dagger', .*got 'gauss'"):
        NoiseConfig(mode="gauss")


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gaussian_executed_minus_label_has_covariance_sigma(seed):
    lab = labels()
    executed = model("gaussian", sigma=SIGMA, limits=np.ones(3))(lab, np.random.default_rng(seed))
    assert_covariance(executed - lab, SIGMA)


def test_gaussian_single_label_and_batch_agree_for_equal_seeds():
    m = model("gaussian", sigma=SIGMA)
    lab = labels(5)
    rng = np.random.default_rng(4)
    one_by_one = np.array([m(label, rng) for label in lab])
    batch = m(lab, np.random.default_rng(4))
    np.testing.assert_allclose(one_by_one, batch, rtol=0, atol=1e-15)


def test_isotropic_has_the_trace_of_sigma_spread_evenly():
    lab = labels()
    m = model("isotropic", sigma=SIGMA, limits=np.ones(3))
    executed = m(lab, np.random.default_rng(5))
    assert_covariance(executed - lab, np.trace(SIGMA) / 3 * np.eye(3))


def test_commands_are_clipped_to_the_actuator_limits():
    limits = np.array([0.2, 0.1, 0.3])
    m = model("gaussian", sigma=np.eye(3) * 0.04, limits=limits)
    executed = m(labels(), np.random.default_rng(6))
    assert np.all(np.abs(executed) <= limits)
    # Far beyond the limits the noise saturates: both bounds are reached on every axis.
    np.testing.assert_allclose(executed.max(axis=0), limits)
    np.testing.assert_allclose(executed.min(axis=0), -limits)
    np.testing.assert_allclose(
        model("none", limits=limits)(np.array([1.0, -1.0, 0.1]), None), [0.2, -0.1, 0.1]
    )


def test_none_returns_the_label():
    lab = labels(100)
    np.testing.assert_array_equal(model("none")(lab, np.random.default_rng(0)), lab)


def test_equal_seeds_give_equal_commands():
    m = model("gaussian", sigma=SIGMA)
    a = m(labels(50), np.random.default_rng(11))
    b = m(labels(50), np.random.default_rng(11))
    c = m(labels(50), np.random.default_rng(12))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_epsilon_greedy_replaces_with_probability_epsilon_by_another_action():
    limits = np.array([0.2, 0.2, 0.2])
    actions = grid_actions(limits)
    assert actions.shape == (27, 3)
    rng = np.random.default_rng(7)
    idx = rng.integers(0, 27, size=N)
    lab = actions[idx]
    executed = model("epsilon_greedy", epsilon=0.3, limits=limits)(lab, rng)
    changed = np.any(executed != lab, axis=1)
    p = changed.mean()
    assert abs(p - 0.3) <= Z * np.sqrt(0.3 * 0.7 / N)
    # Every executed command is an action of the set; a replacement is never the label's own.
    executed_idx = np.argmax(np.all(np.isclose(executed[:, None], actions[None]), axis=-1), axis=1)
    np.testing.assert_array_equal(actions[executed_idx], executed)
    # Replacements are uniform over the K-1 other actions: shift by the label's index.
    offsets = ((executed_idx - idx) % 27)[changed]
    counts = np.bincount(offsets, minlength=27)
    assert counts[0] == 0
    expected = changed.sum() / 26
    assert np.all(np.abs(counts[1:] - expected) <= Z * np.sqrt(expected))


def test_epsilon_greedy_on_a_label_outside_the_set_draws_from_all_actions():
    actions = np.array([[0.1, 0, 0], [-0.1, 0, 0]])
    m = model("epsilon_greedy", epsilon=1.0, actions=actions)
    executed = m(np.zeros((2000, 3)), np.random.default_rng(8))
    share = np.mean(executed[:, 0] > 0)
    assert abs(share - 0.5) <= Z * np.sqrt(0.25 / 2000)


def test_dagger_executes_the_supervisor_with_probability_beta():
    lab = labels()
    robot = lab + 1.0  # distinguishable; the limits keep it unclipped
    executed = model("dagger", beta=0.5, limits=np.full(3, 2.0))(
        lab, np.random.default_rng(9), robot
    )
    from_supervisor = np.all(executed == lab, axis=1)
    from_robot = np.all(executed == robot, axis=1)
    assert np.all(from_supervisor ^ from_robot)
    assert abs(from_supervisor.mean() - 0.5) <= Z * np.sqrt(0.25 / N)


def test_dagger_without_the_robot_command_says_so():
    with pytest.raises(ValueError, match="needs the robot's command"):
        model("dagger", beta=0.5)(np.zeros(3), np.random.default_rng(0))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"epsilon": 1.5}, r"epsilon must be a probability in \[0, 1\]; got 1.5"),
        ({"beta": -0.1}, r"beta must be a probability in \[0, 1\]; got -0.1"),
        (
            {"limits": np.array([0.2, 0.0, 0.2])},
            r"limits must be positive finite numbers, one per action axis",
        ),
        ({"sigma": np.eye(2)}, r"shape \(3, 3\)"),
        ({"actions": np.zeros((3, 2))}, r"actions must have shape \(K>=2, 3\)"),
    ],
)
def test_bad_config_is_refused_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        NoiseConfig(mode="gaussian", **kwargs)


def test_label_of_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"label must have shape \(3,\) or \(N, 3\); got \(2,\)"):
        model("none")(np.zeros(2), np.random.default_rng(0))


def test_any_action_size_gets_the_same_models():
    """A 6-D action space (HalfCheetah): Sigma's shape and the label's follow the limits."""
    rng = np.random.default_rng(3)
    a = rng.standard_normal((6, 6))
    sigma, limits = 0.01 * a @ a.T, np.full(6, 10.0)
    gaussian = make_noise_model(NoiseConfig(mode="gaussian", sigma=sigma, limits=limits))
    labels = rng.uniform(-0.5, 0.5, (20000, 6))
    assert_covariance(gaussian(labels, np.random.default_rng(4)) - labels, sigma)
    iso = make_noise_model(NoiseConfig(mode="isotropic", sigma=sigma, limits=limits))
    np.testing.assert_allclose(iso.covariance, np.trace(sigma) / 6 * np.eye(6))
    assert NoiseConfig(limits=limits).sigma.shape == (6, 6)
    with pytest.raises(ValueError, match=r"shape \(6, 6\)"):
        NoiseConfig(mode="gaussian", sigma=np.eye(3), limits=limits)
    with pytest.raises(ValueError, match=r"label must have shape \(6,\) or \(N, 6\)"):
        gaussian(np.zeros(3), rng)

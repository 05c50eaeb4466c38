"""DART's estimates (Sec. 4.1, appendix) checked against their definitions."""

import numpy as np
import pytest

from dart_teleop.noise import NoiseConfig, make_noise_model
from dart_trainer.dart_math import (
    estimate_epsilon,
    estimate_sigma,
    expected_deviation,
    noise_scale,
    realised_covariance,
    relative_alpha,
    scale_sigma,
)

SIGMA_HAT = np.array([[4e-4, 1e-4, 0.0], [1e-4, 2e-4, 0.0], [0.0, 0.0, 9e-4]])


def test_sigma_hat_is_the_mean_over_trajectories_of_each_ones_1_over_T_sum():
    e1 = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])  # T = 2
    e2 = np.array([[0.0, 0.0, 3.0]])  # T = 1
    labels1, labels2 = np.zeros((2, 3)), np.ones((1, 3))
    got = estimate_sigma([(labels1 + e1, labels1), (labels2 + e2, labels2)])
    by_hand = 0.5 * (np.diag([1.0, 4.0, 0.0]) / 2 + np.diag([0.0, 0.0, 9.0]))
    np.testing.assert_allclose(got, by_hand)


def test_sigma_hat_recovers_the_covariance_of_gaussian_policy_errors():
    rng = np.random.default_rng(0)
    factor = np.linalg.cholesky(SIGMA_HAT)
    trajectories = []
    for _ in range(40):
        label = rng.uniform(-0.2, 0.2, size=(100, 3))
        trajectories.append((label + rng.standard_normal((100, 3)) @ factor.T, label))
    # 5 standard errors of a sample covariance entry of 4,000 draws (largest variance 9e-4).
    stderr = np.sqrt(2 * 9e-4**2 / 4000)
    np.testing.assert_allclose(estimate_sigma(trajectories), SIGMA_HAT, rtol=0, atol=5 * stderr)


def test_sigma_hat_refuses_mismatched_trajectories():
    with pytest.raises(ValueError, match=r"trajectory 1: .*got \(2, 3\) and \(3, 3\)"):
        estimate_sigma([(np.zeros((1, 3)), np.zeros((1, 3))), (np.zeros((2, 3)), np.zeros((3, 3)))])
    with pytest.raises(ValueError, match="at least one held-out trajectory"):
        estimate_sigma([])


def test_alpha_scaling_closed_form():
    T = 50
    scaled = scale_sigma(SIGMA_HAT, alpha=0.3, horizon=T)
    np.testing.assert_allclose(scaled, 0.3 / (T * np.trace(SIGMA_HAT)) * SIGMA_HAT)
    # The scaled noise has exactly the anticipated error alpha: T tr(Sigma_alpha) == alpha.
    assert expected_deviation(scaled, T) == pytest.approx(0.3)


def test_relative_alpha_is_a_multiple_of_the_first_estimate():
    T = 50
    alpha = relative_alpha(3, SIGMA_HAT, T)
    assert alpha == pytest.approx(3 * T * np.trace(SIGMA_HAT))
    np.testing.assert_allclose(scale_sigma(SIGMA_HAT, alpha, T), 3 * SIGMA_HAT)
    # Later rounds keep the first round's alpha: the new estimate's shape, the old total.
    later = np.diag([1e-4, 1e-4, 1e-4])
    np.testing.assert_allclose(np.trace(scale_sigma(later, alpha, T)), 3 * np.trace(SIGMA_HAT))


def test_closed_form_beta_equals_brute_force_minimisation_of_the_appendix_objective():
    """argmin_beta |alpha - E sum_t ||u_t - pi*(x_t)||^2|, u_t ~ N(pi*, beta Sigma_hat).

    The expectation is estimated by Monte Carlo through the injector's own Gaussian model
    (common random numbers across beta), and beta is searched on a fine 1-D grid.
    """
    T, trajectories, alpha = 20, 500, 0.05
    rng_seed = 3
    label = np.random.default_rng(0).uniform(-0.05, 0.05, size=(trajectories, T, 3))

    def objective(beta):
        m = make_noise_model(NoiseConfig("gaussian", sigma=beta * SIGMA_HAT, limits=np.ones(3)))
        u = m(label, np.random.default_rng(rng_seed))
        deviation = np.sum((u - label) ** 2, axis=(1, 2)).mean()
        return abs(alpha - deviation)

    closed = noise_scale(SIGMA_HAT, alpha, T)
    grid = np.linspace(0.0, 3 * closed, 601)
    brute = grid[np.argmin([objective(b) for b in grid])]
    # Monte Carlo error of the mean deviation over 500*20*3 draws is under 1%; grid step 0.5%.
    assert brute == pytest.approx(closed, rel=0.02)
    assert objective(closed) < 0.02 * alpha


def test_noise_scale_refuses_meaningless_inputs():
    with pytest.raises(ValueError, match="zero trace"):
        noise_scale(np.zeros((3, 3)), 1.0, 10)
    with pytest.raises(ValueError, match="alpha must be >= 0"):
        noise_scale(SIGMA_HAT, -1.0, 10)
    with pytest.raises(ValueError, match="horizon T must be a positive"):
        noise_scale(SIGMA_HAT, 1.0, 0)


def test_epsilon_hat_is_the_disagreement_rate():
    a = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 0, 0]])
    b = a.copy()
    b[1] = [1.0, 0, 0]  # 1 disagreement of 4
    c = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    d = np.array([[1.0, 0, 0], [0, 0, 1.0]])  # 1 of 2
    assert estimate_epsilon([(b, a), (d, c)]) == pytest.approx(0.5 * (1 / 4 + 1 / 2))


def test_the_realised_covariance_is_of_executed_minus_label_over_finite_frames():
    labels = np.zeros((4, 3))
    executed = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0, 0.2, 0], [np.nan, 0, 0]])
    realised = realised_covariance(labels, executed)
    np.testing.assert_allclose(realised, np.diag([0.02 / 3, 0.04 / 3, 0.0]))
    np.testing.assert_array_equal(realised_covariance(labels, labels), np.zeros((3, 3)))

"""DART's noise estimates (Laskey et al., CoRL 2017, Sec. 4.1, Eq. 3-4 and the appendix).

Estimates use held-out demonstrations collected with the current noise: for each trajectory
the robot policy's predictions `pi_hat(x_t)` beside the supervisor's clean labels `pi*(x_t)`.

  Sigma_hat = 1/T E[ sum_t (pi_hat - pi*)(pi_hat - pi*)^T ]   (Gaussian MLE)
  eps_hat   = E[J] / T,  J = number of disagreements        (epsilon-greedy MLE)
  Sigma_alpha = beta* Sigma_hat, beta* = argmin_{beta>=0} |alpha - E sum_t ||u_t - pi*||^2|
              = alpha / (T tr Sigma_hat)                    (Gaussian closed form)

The expectation over trajectories is the mean over trajectories of each one's own 1/T sum,
so a long demonstration does not outweigh a short one.
"""

from collections.abc import Iterable

import numpy as np

from dart_interface.sigma import validate_sigma

__all__ = [
    "estimate_epsilon",
    "estimate_sigma",
    "expected_deviation",
    "noise_scale",
    "realised_covariance",
    "relative_alpha",
    "scale_sigma",
]


def _pairs(trajectories: Iterable) -> list[tuple[np.ndarray, np.ndarray]]:
    pairs = []
    for k, (predicted, label) in enumerate(trajectories):
        predicted, label = np.asarray(predicted, dtype=float), np.asarray(label, dtype=float)
        if predicted.shape != label.shape or predicted.ndim != 2 or len(label) == 0:
            raise ValueError(
                f"trajectory {k}: predictions and labels must both have shape (T>0, d); "
                f"got {predicted.shape} and {label.shape}"
            )
        pairs.append((predicted, label))
    if not pairs:
        raise ValueError("need at least one held-out trajectory")
    return pairs


def estimate_sigma(trajectories: Iterable) -> np.ndarray:
    """Sigma_hat from (predictions (T, d), clean labels (T, d)) pairs, one per trajectory."""
    per_trajectory = []
    for predicted, label in _pairs(trajectories):
        error = predicted - label
        per_trajectory.append(error.T @ error / len(error))
    return validate_sigma(np.mean(per_trajectory, axis=0), dim=per_trajectory[0].shape[0])


def realised_covariance(labels, executed) -> np.ndarray:
    """E[(u - pi*)(u - pi*)^T] over the frames where both are finite: the noise demonstrations
    really had after the clip (DAgger: the robot's deviations from the labels)."""
    deviation = np.asarray(executed, dtype=float) - np.asarray(labels, dtype=float)
    deviation = deviation[np.all(np.isfinite(deviation), axis=1)]
    return deviation.T @ deviation / max(1, len(deviation))


def estimate_epsilon(trajectories: Iterable) -> float:
    """eps_hat = J / T from (predicted actions (T, d), labels (T, d)) of a discrete action set."""
    rates = [
        np.mean(np.any(~np.isclose(predicted, label), axis=1))
        for predicted, label in _pairs(trajectories)
    ]
    return float(np.mean(rates))


def expected_deviation(sigma: np.ndarray, horizon: int) -> float:
    """E sum_{t<T} ||u_t - pi*(x_t)||^2 under N(pi*, Sigma) without clipping: T tr(Sigma)."""
    return horizon * float(np.trace(validate_sigma(sigma, dim=len(sigma))))


def noise_scale(sigma_hat: np.ndarray, alpha: float, horizon: int) -> float:
    """The closed-form beta* = alpha / (T tr Sigma_hat) of the appendix."""
    if alpha < 0:
        raise ValueError(f"alpha must be >= 0 (the anticipated final error); got {alpha}")
    if horizon <= 0:
        raise ValueError(f"horizon T must be a positive number of steps; got {horizon}")
    deviation = expected_deviation(sigma_hat, horizon)
    if deviation <= 0:
        raise ValueError("Sigma_hat has zero trace: the policy matched every label, no scale fits")
    return alpha / deviation


def scale_sigma(sigma_hat: np.ndarray, alpha: float, horizon: int) -> np.ndarray:
    """Sigma_alpha = alpha / (T tr Sigma_hat) * Sigma_hat (absolute alpha)."""
    return noise_scale(sigma_hat, alpha, horizon) * validate_sigma(sigma_hat, dim=len(sigma_hat))


def relative_alpha(multiple: float, sigma_reference: np.ndarray, horizon: int) -> float:
    """The paper's "alpha = 3": alpha = multiple * T tr(Sigma_hat_1), of the first estimate.

    With it, scale_sigma(Sigma_hat_1, alpha, T) == multiple * Sigma_hat_1.
    """
    if multiple < 0:
        raise ValueError(f"alpha multiple must be >= 0; got {multiple}")
    return multiple * expected_deviation(sigma_reference, horizon)

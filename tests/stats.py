"""Statistical assertions with stated tolerances, shared by the noise tests."""

import numpy as np

Z = 5.0  # tolerances are 5 standard errors: a correct model fails with p < 1e-5 per entry


def covariance_within(samples: np.ndarray, sigma: np.ndarray, z: float = Z) -> bool:
    """Each entry of the sample covariance within z standard errors of sigma's, mean ~ 0.

    For Gaussian data Var(S_ij) = (sigma_ii sigma_jj + sigma_ij^2) / (n - 1).
    """
    n = len(samples)
    empirical = np.cov(samples.T)
    stderr = np.sqrt((np.outer(np.diag(sigma), np.diag(sigma)) + sigma**2) / (n - 1))
    mean_stderr = np.sqrt(np.diag(sigma) / n)
    return bool(
        np.all(np.abs(empirical - sigma) <= z * stderr)
        and np.all(np.abs(samples.mean(axis=0)) <= z * mean_stderr + 1e-12)
    )


def assert_covariance(samples: np.ndarray, sigma: np.ndarray, z: float = Z) -> None:
    assert covariance_within(samples, sigma, z), (np.cov(samples.T), sigma)

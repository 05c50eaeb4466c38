import numpy as np
import pytest

from dart_interface.sigma import cholesky_factor, sigma_from_flat, validate_sigma

GOOD = np.array([[4e-4, 1e-4, 0.0], [1e-4, 2e-4, 0.0], [0.0, 0.0, 9e-4]])


def test_valid_sigma_comes_back_symmetric():
    out = validate_sigma(GOOD)
    np.testing.assert_array_equal(out, GOOD)


@pytest.mark.parametrize(
    ("sigma", "message"),
    [
        (np.full((3, 3), np.nan), r"Sigma must be finite; non-finite entries at \(0, 0\)=nan"),
        (np.diag([1e-4, np.inf, 1e-4]), r"must be finite; non-finite entries at \(1, 1\)=inf"),
        (np.eye(2) * 1e-4, r"square of the action dimension, shape \(3, 3\).*got shape \(2, 2\)"),
        (np.zeros((3, 4)), r"got shape \(3, 4\)"),
        (np.array([[1e-4, 5e-5, 0], [0, 1e-4, 0], [0, 0, 1e-4]]), r"Sigma must be symmetric"),
        (np.diag([1e-4, -1e-4, 1e-4]), r"positive semi-definite; .*eigenvalue is -0.0001"),
        # Symmetric with positive diagonal but indefinite: the eigenvalue test catches it.
        (np.array([[1e-4, 2e-4, 0], [2e-4, 1e-4, 0], [0, 0, 1e-4]]), r"semi-definite"),
        ([[1, 2, 3], [4, 5]], r"Sigma must be a 3x3 array of numbers"),
    ],
)
def test_invalid_sigma_is_rejected_with_its_reason(sigma, message):
    with pytest.raises(ValueError, match=message):
        validate_sigma(sigma)


def test_tiny_asymmetry_from_rounding_is_accepted():
    sigma = GOOD.copy()
    sigma[0, 1] += 1e-18
    out = validate_sigma(sigma)
    np.testing.assert_allclose(out, out.T, rtol=0, atol=0)


def test_sigma_from_flat_names_the_count():
    np.testing.assert_array_equal(sigma_from_flat(GOOD.ravel()), GOOD)
    with pytest.raises(ValueError, match=r"sigma must have 9 values .*got 4"):
        sigma_from_flat([1.0, 0.0, 0.0, 1.0])


@pytest.mark.parametrize(
    "sigma",
    [GOOD, np.zeros((3, 3)), np.diag([4e-4, 0.0, 1e-4]), np.outer([1, 2, 0.5], [1, 2, 0.5]) * 1e-4],
    ids=["definite", "zero", "one-axis-silent", "rank-one"],
)
def test_cholesky_factor_reproduces_sigma_even_when_singular(sigma):
    factor = cholesky_factor(sigma)
    np.testing.assert_array_equal(factor, np.tril(factor))
    np.testing.assert_allclose(factor @ factor.T, sigma, rtol=0, atol=1e-15)

"""The noise covariance Sigma: the one place that says what a valid Sigma is.

Sigma is the covariance of (executed command - clean label) over the action vector
`[vx, vy, wz]` (design card, "Interface contract v1"). Every path that takes a Sigma from the
outside (a parameter, a `/dart/sigma` message, a trainer estimate) goes through
`validate_sigma`, so a bad one is refused with the same message wherever it comes from.
"""

import numpy as np

from dart_interface.actions import ACTION_DIM, ACTION_NAMES

# Relative tolerances: Sigma entries are squared velocities (~1e-4), so both scale with the
# largest entry instead of being absolute.
SYMMETRY_RTOL = 1e-8
PSD_RTOL = 1e-10

__all__ = [
    "cholesky_factor",
    "sigma_from_flat",
    "validate_sigma",
]


def validate_sigma(sigma, *, dim: int = ACTION_DIM) -> np.ndarray:
    """Return Sigma as a symmetric float array, or raise ValueError naming what is wrong.

    Checks, in order: square of the action dimension, finite, symmetric within
    SYMMETRY_RTOL of its largest entry, positive semi-definite within PSD_RTOL.
    """
    try:
        arr = np.asarray(sigma, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"Sigma must be a {dim}x{dim} array of numbers: {err}") from err
    if arr.shape != (dim, dim):
        raise ValueError(
            f"Sigma must be square of the action dimension, shape ({dim}, {dim}) over "
            f"[{', '.join(ACTION_NAMES)}]; got shape {arr.shape}"
        )
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        where = ", ".join(f"({i}, {j})={arr[i, j]}" for i, j in bad[:3])
        raise ValueError(f"Sigma must be finite; non-finite entries at {where}")
    scale = float(np.max(np.abs(arr)))
    asym = np.abs(arr - arr.T)
    if asym.max() > SYMMETRY_RTOL * scale:
        i, j = np.unravel_index(np.argmax(asym), asym.shape)
        raise ValueError(
            f"Sigma must be symmetric; Sigma[{i}, {j}]={arr[i, j]:.6g} but "
            f"Sigma[{j}, {i}]={arr[j, i]:.6g}"
        )
    sym = 0.5 * (arr + arr.T)
    smallest = float(np.linalg.eigvalsh(sym)[0])
    if smallest < -PSD_RTOL * scale:
        raise ValueError(
            f"Sigma must be positive semi-definite; its smallest eigenvalue is {smallest:.6g}"
        )
    return sym


def sigma_from_flat(values, *, dim: int = ACTION_DIM) -> np.ndarray:
    """Sigma from `dim*dim` numbers in row-major order (the `sigma` parameter, `/dart/sigma`)."""
    flat = np.asarray(values, dtype=float).ravel()
    if flat.size != dim * dim:
        raise ValueError(
            f"sigma must have {dim * dim} values ({dim}x{dim} row-major over "
            f"[{', '.join(ACTION_NAMES)}]); got {flat.size}"
        )
    return validate_sigma(flat.reshape(dim, dim), dim=dim)


def cholesky_factor(sigma: np.ndarray) -> np.ndarray:
    """A lower-triangular L with L @ L.T == Sigma, also for a singular (PSD) Sigma.

    numpy's Cholesky needs Sigma positive definite. A singular Sigma (a zero matrix, or noise
    on some axes only) is factored by a pivot-free Cholesky that skips zero pivots, which
    still gives a lower-triangular factor of the same matrix.
    """
    sigma = validate_sigma(sigma, dim=len(sigma))
    try:
        return np.linalg.cholesky(sigma)
    except np.linalg.LinAlgError:
        pass
    dim = len(sigma)
    factor = np.zeros_like(sigma)
    tol = PSD_RTOL * max(float(np.max(np.abs(sigma))), np.finfo(float).tiny)
    for j in range(dim):
        pivot = sigma[j, j] - factor[j, :j] @ factor[j, :j]
        if pivot <= tol:
            continue
        factor[j, j] = np.sqrt(pivot)
        for i in range(j + 1, dim):
            factor[i, j] = (sigma[i, j] - factor[i, :j] @ factor[j, :j]) / factor[j, j]
    return factor

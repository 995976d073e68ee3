"""The slip-robust axis: a revolute tip moves perpendicular to its axis, so the axis is normal to its local chords."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.articulation.circle import plane_basis
from artisg.articulation.rotation_axis import RotationAxis

# Lags (in thinned poses) of the chords p[i + lag] - p[i]. At the default thinning a lag
# of 2 spans ~2 % of the track: short enough that a slip along the handle is a few
# outlying chords, not a tilt of the whole track. The first pass uses BASE_LAGS only and
# fixes the residual scale; the second adds the longer LONG_LAGS (more leverage, so a
# more precise axis) at that scale, so long chords bent by a slip stay outliers.
BASE_LAGS = (2,)
LONG_LAGS = (1, 2, 4, 8)
# Cauchy tuning constant (in units of the robust residual scale) of the reweighting.
CAUCHY_C = 2.385
# Reweighting passes at most per stage; a stage stops once the axis moves less than
# ~sqrt(2 IRLS_TOL) [rad].
N_IRLS = 10
IRLS_TOL = 1e-7
# MAD to Gaussian sigma.
MAD_SIGMA = 1.4826


@dataclass(frozen=True)
class VelocityAxis:
    """Axis normal to the track's local chords (and, with rotations, along the rotation vectors).

    Attributes:
        direction: unit axis (3,), sign not fixed.
        covariance: 2x2 covariance [rad^2] of its tilt about plane_basis(direction).
        sigma: robust scale of the chords' axial components [m].
    """

    direction: np.ndarray
    covariance: np.ndarray
    sigma: float


def local_chords(points: np.ndarray, lags) -> np.ndarray:
    """Chords p[i + lag] - p[i] of points (N, 3) [m] in time order for each lag; shape (M, 3) [m]."""
    parts = [points[lag:] - points[:-lag] for lag in lags if 0 < lag < len(points)]
    return np.vstack(parts) if parts else np.zeros((0, 3))


def velocity_axis(points: np.ndarray, *, min_sigma: float, rotation: RotationAxis | None = None,
                  start: np.ndarray | None = None) -> VelocityAxis:
    """The unit a minimising sum rho((t_k . a) / s) [+ sum rho(|w_j x a| / s_rot)], Cauchy rho; reweighted eigenvectors.

    t_k are local_chords of points (N, 3) [m] in time order; w_j, s_rot come from
    ``rotation`` when the track has orientations. Each pass takes the eigenvector of the
    smallest eigenvalue of M = sum w_k t_k t_k^T / s^2 + sum v_j (|w_j|^2 I - w_j w_j^T) /
    s_rot^2 with Cauchy weights w_k, v_j, from the unit ``start`` (3,) if given (else from
    the unweighted eigenvector). Pass one (BASE_LAGS) re-estimates s by MAD, floored at
    sqrt(2) min_sigma [m]; pass two (LONG_LAGS) keeps it. A slip along the axis is a short
    burst of axial velocity: a few chords far out, which the weights drop; so are the
    chords of outlying points.
    """
    floor = np.sqrt(2.0) * min_sigma
    T = local_chords(points, BASE_LAGS)
    s0 = None
    if start is not None:
        s0 = max(MAD_SIGMA * float(np.median(np.abs(T @ start))), floor) if len(T) else floor
    a, s = _irls(T, start, s0, rotation, floor, rescale=True)
    T = local_chords(points, LONG_LAGS)
    a, _ = _irls(T, a, s, rotation, floor)
    e = T @ a
    w = 1.0 / (1.0 + (e / (CAUCHY_C * s)) ** 2)
    v = None if rotation is None else 1.0 / (1.0 + (rotation.residuals(a) / (CAUCHY_C * rotation.sigma)) ** 2)
    e1, e2 = plane_basis(a)
    B = np.stack([e1, e2], axis=1)
    return VelocityAxis(a, np.linalg.pinv(B.T @ _information(T, w, s, rotation, v) @ B), s)


def _irls(T, a, s, rotation, floor, rescale=False):
    """Cauchy-reweighted smallest eigenvector of the chords T (M, 3) from a (unweighted if None) at scale s.

    rescale: re-estimate s by MAD each pass (s None starts from the floor).
    """
    s = s if s is not None else floor
    w = np.ones(len(T))
    v = None if rotation is None else np.ones(len(rotation.rotvecs))
    if a is not None:
        e = T @ a
        w = 1.0 / (1.0 + (e / (CAUCHY_C * s)) ** 2)
        if rotation is not None:
            v = 1.0 / (1.0 + (rotation.residuals(a) / (CAUCHY_C * rotation.sigma)) ** 2)
    for _ in range(N_IRLS + 1):
        _, vecs = np.linalg.eigh(_information(T, w, s, rotation, v))
        converged = a is not None and abs(float(vecs[:, 0] @ a)) > 1.0 - IRLS_TOL
        a = vecs[:, 0]
        if converged:
            break
        e = T @ a
        if rescale:
            s = max(MAD_SIGMA * float(np.median(np.abs(e))), floor) if len(e) else floor
        w = 1.0 / (1.0 + (e / (CAUCHY_C * s)) ** 2)
        if rotation is not None:
            v = 1.0 / (1.0 + (rotation.residuals(a) / (CAUCHY_C * rotation.sigma)) ** 2)
    return a, s


def _information(T, w, s, rotation, v) -> np.ndarray:
    M = (T * w[:, None]).T @ T / s**2
    if rotation is not None:
        om = rotation.rotvecs
        sq = np.einsum("nj,nj->n", om, om)
        M = M + (np.sum(v * sq) * np.eye(3) - (om * v[:, None]).T @ om) / rotation.sigma**2
    return M
